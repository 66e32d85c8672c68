"""Speed and distance references for inverse simulation (paper §2.5, Eq. 18, Fig. 3)."""

from __future__ import annotations

from dataclasses import replace
from typing import Literal, get_args

import casadi as ca
import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.scenario import Route
from rail_ocp.settings_validation import NonNegativeFloat, PositiveFloat, UnitInterval, settings_dataclass

__all__ = ["PROFILES", "Reference", "ReferenceSettings"]

_END_CELLS = 4
Profile = Literal["auto", "exponential", "step", "ramp", "speed_limits"]
PROFILES: tuple[str, ...] = get_args(Profile)


@settings_dataclass
class ReferenceSettings:
    """How the reference the train must follow is shaped.

    Attributes
    ----------
    profile
        ``"exponential"`` (Eq. 18), ``"step"`` (the speed restriction at once) or
        ``"ramp"`` (constant acceleration up to the desired speed): the curves of Fig. 3.
        ``"speed_limits"``: a distance-based reference at ``limit_fraction`` of the speed
        limit, with bounded acceleration and braking curves (:mod:`rail_ocp.reference.speed_limits`).
        ``"auto"`` takes ``"exponential"`` on a route with one speed limit (the paper's) and
        ``"speed_limits"`` otherwise.
    sigma_per_s
        Rate of the exponential of Eq. (18); the paper uses 8.
    desired_speed_mps
        Desired speed; ``None`` takes ``limit_fraction`` of the route's lowest limit.
    limit_fraction
        The driver's margin below the speed restriction; the paper's driver uses 90 %.
    acceleration_mps2
        Acceleration of the ``"ramp"`` profile.
    line_acceleration_mps2
        Bounded acceleration of the ``"speed_limits"`` profile.
    braking_mps2
        Service braking of the ``"speed_limits"`` approach curves; for a train with brakes
        the most they use, less on a descent (see :class:`Reference`).
    tracking
        ``"speed"`` feeds back the speed error (Eq. 17). ``"distance"`` follows the
        distance-time profile, the integral of the speed reference, and adds the position
        error ``position_gain_per_s * (s_ref - s)`` to the speed error.
    position_gain_per_s
        Weight of the position error in ``"distance"`` tracking.
    """

    profile: Profile = "auto"
    sigma_per_s: PositiveFloat = 8.0
    desired_speed_mps: PositiveFloat | None = None
    limit_fraction: UnitInterval = 0.9
    acceleration_mps2: PositiveFloat = 0.1
    tracking: Literal["speed", "distance"] = "speed"
    position_gain_per_s: NonNegativeFloat = 1.0
    braking_mps2: PositiveFloat = 0.4
    line_acceleration_mps2: PositiveFloat = 0.3


class Reference:
    """A time reference ``(v_ref(t), s_ref(t) - s_start)`` as CasADi expressions.

    Parameters
    ----------
    settings
        Shape of the reference.
    route
        Gives the speed restriction from which the desired speed follows.
    train_length_m
        Length of the train (m): the ``"speed_limits"`` profile holds a lower limit until
        the rear has passed it, and averages the gradient over it.
    brake_deceleration_mps2
        Deceleration of the train's full brake force (m/s2),
        :attr:`rail_ocp.scenario.Train.brake_deceleration_mps2`. Given, the braking curves
        of the ``"speed_limits"`` profile brake at the rate the brakes give on the gradient
        under the train, at most ``braking_mps2``
        (:attr:`rail_ocp.reference.speed_limits.SpeedProfileSettings.brake_deceleration_mps2`);
        ``None`` brakes at ``braking_mps2`` everywhere.
    """

    def __init__(
        self,
        settings: ReferenceSettings,
        route: Route,
        train_length_m: float = 0.0,
        *,
        brake_deceleration_mps2: float | None = None,
    ) -> None:
        if settings.profile == "auto":
            settings = replace(
                settings, profile="exponential" if len(route.speed_limits_mps) == 1 else "speed_limits"
            )
        self.settings = settings
        self.profile = None
        if settings.profile == "speed_limits":
            if settings.limit_fraction > 0.99:
                raise SettingsError(
                    f"limit fraction {settings.limit_fraction} leaves no margin for the smooth reference's "
                    "overshoot at the corners (up to ~0.1 %); use at most 0.99"
                )
            from rail_ocp.reference.speed_limits import SpeedProfile, SpeedProfileSettings

            self.profile = SpeedProfile(
                route,
                SpeedProfileSettings(
                    limit_fraction=settings.limit_fraction,
                    acceleration_mps2=settings.line_acceleration_mps2,
                    braking_mps2=settings.braking_mps2,
                    train_length_m=train_length_m,
                    final_speed_mps=1.0,
                    brake_deceleration_mps2=brake_deceleration_mps2,
                ),
            )
            self.desired_speed_mps = float(self.profile.speeds_mps.max())
            # A cubic B-spline through the profile's nodes: the NLP differentiates the
            # reference twice, and the piecewise-linear profile's kinks (one every grid
            # cell) stall Newton's method. It overshoots the corners by up to ~0.1 % of the
            # target (a cap by min() would bring the kinks back and stall CVODES), so the
            # target must keep a margin below the limit: limit_fraction <= 0.99.
            prof = self.profile
            # The nodes are extended by a few cells beyond both ends, so that the clamp's
            # kink lies away from the train. Behind the start they mirror the start curve:
            # the spline's slope is zero where the train stands at rest (a kink there
            # stalls Ipopt, and a constant extension rings to negative speeds), and a
            # train that rolls back is asked to go forward. Beyond the finish they hold
            # the final speed.
            k, g = _END_CELLS, prof.grid_m
            ahead = g * np.arange(1, k + 1)
            self._nodes_m = np.concatenate(
                [prof.positions_m[0] - ahead[::-1], prof.positions_m, prof.positions_m[-1] + ahead]
            )
            self._smooth = ca.interpolant(
                "reference_profile",
                "bspline",
                [self._nodes_m],
                np.concatenate([prof.speeds_mps[k:0:-1], prof.speeds_mps, np.full(k, prof.speeds_mps[-1])]),
                {"linear_solver": "csparse"},
            )
        else:
            self.desired_speed_mps = (
                settings.desired_speed_mps
                if settings.desired_speed_mps is not None
                else settings.limit_fraction * route.min_speed_limit_mps
            )
        t = ca.SX.sym("t")
        v, d = self.expressions(t)
        self.function = ca.Function("reference", [t], [v, d], ["t_s"], ["speed_mps", "distance_m"])

    def expressions(self, t: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Reference speed and distance travelled at time ``t``."""
        vd = self.desired_speed_mps
        st = self.settings
        if st.profile in ("exponential", "speed_limits"):
            sigma = st.sigma_per_s
            speed = vd * (1.0 - ca.exp(-sigma * t))  # Eq. (18)
            distance = vd * (t - (1.0 - ca.exp(-sigma * t)) / sigma)  # integral of Eq. (18)
        elif st.profile == "step":
            speed = vd + 0.0 * t
            distance = vd * t
        else:
            t_acc = vd / st.acceleration_mps2
            speed = ca.fmin(st.acceleration_mps2 * t, vd)
            distance = ca.if_else(
                t < t_acc, 0.5 * st.acceleration_mps2 * t**2, 0.5 * vd * t_acc + vd * (t - t_acc)
            )
        return speed, distance

    def speed_expr(self, t: ca.SX, front_m: ca.SX) -> ca.SX:
        """Reference speed at time ``t`` with the train's front at chainage ``front_m``."""
        if self.profile is not None:
            lo, hi = self._nodes_m[0], self._nodes_m[-1]
            return self._smooth(ca.fmin(ca.fmax(front_m, lo), hi))
        return self.expressions(t)[0]

    def speed_along(self, t_s: np.ndarray, front_m: np.ndarray) -> np.ndarray:
        """Reference speed along a trajectory (times and front chainages)."""
        if self.profile is not None:
            lo, hi = self._nodes_m[0], self._nodes_m[-1]
            s = np.clip(np.asarray(front_m, dtype=float), lo, hi)
            return np.array(self._smooth(s.reshape(1, -1))).ravel()
        return self.speed_at(t_s)

    def speed_at(self, t_s: np.ndarray) -> np.ndarray:
        """Reference speed on an array of times."""
        return np.array(self.function(np.atleast_1d(t_s).reshape(1, -1))[0]).ravel()

    def distance_at(self, t_s: np.ndarray) -> np.ndarray:
        """Reference distance travelled on an array of times."""
        return np.array(self.function(np.atleast_1d(t_s).reshape(1, -1))[1]).ravel()
