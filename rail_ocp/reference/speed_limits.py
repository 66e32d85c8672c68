"""Distance-based reference speed from a route's speed-limit profile (issue #4).

The time references of :mod:`rail_ocp.reference` (Eq. 18 of the paper and its variants)
know one speed restriction only. On a real line the driver follows the *speed-limit
profile*: 90 % of the limit where it is constant, a bounded acceleration after a limit
rises, a service-braking curve before a limit drops and before the final stop.
:class:`SpeedProfile` builds that reference as a function of the position ``s`` of the
**front** of the train,

    v_ref(s) = max { v : v(s) <= f * L_eff(s),
                         d(v^2/2)/ds <= a,   d(v^2/2)/ds >= -b,
                         v(start) <= v_creep, v(finish) <= v_final },

the largest speed profile that respects the limit, the acceleration ``a`` and the braking
``b(s)``. ``f`` is ``limit_fraction`` and ``L_eff`` the *effective* limit of a train of
length ``l``: the front obeys a lower limit as soon as it reaches it, the rear obeys a lower
limit until it has left it, so

    L_eff(s) = min { L(x) : s - l - margin <= x <= s + margin }.

A train therefore accelerates after a limit rises only once its rear has passed the change.

Braking on the gradient
-----------------------
Without the train's brakes (``brake_deceleration_mps2 = None``) the braking curves use the
constant service rate ``b = braking_mps2``. A train whose full brake force gives the
deceleration ``d = F_b,max / M`` on the level gets less on a descent, where gravity pulls
with ``g sin(theta)``; on -25 permil a 0.5 m/s2 freight train keeps only about 0.25 m/s2,
and cannot follow a 0.4 m/s2 curve. With ``d`` given, the braking rate depends on the
position,

    b(s) = min( braking_mps2,  brake_fraction * (d + g sin(theta_mean(s))) ),

where ``theta_mean(s)`` is the slope of the mean gradient under the train, over front
positions ``[s - l, s]`` (:meth:`rail_ocp.model.geometry.RouteGeometry.mean_gradient_at`, the
smoothed gradient the model sees, for a train of evenly spread mass). ``brake_fraction``
(0.8) keeps a margin so that the controller need not saturate the brakes to follow the
curve, and covers the heavier locomotive and the brakes' build-up, which the mean does not
see; the running resistance, which helps braking, is left out. Where the brakes leave less
than ``min_braking_mps2`` (0.05 m/s2), or cannot hold the train at all, ``b`` is held at
that floor and a warning is logged: no reference the train can follow exists there.

Computation
-----------
On a uniform grid ``s_0 < ... < s_N`` of front positions, from the start (the rear at
``Route.start_rear_position_m``) to the finish (``Route.finish_position_m`` or the route
length, reached by ``Route.finish_body``), every node ``i`` is capped by ``f`` times the
minimum of ``L`` over its two adjacent cells ``[s_{i-1} - l - margin, s_{i+1} + margin]``.
Both ends of a cell are then below ``f * L_eff`` everywhere in the cell, so the linear
interpolant between two nodes never exceeds the limit either, whatever the grid. In terms
of the kinetic energy per mass ``e = v^2 / 2``, with ``B(s)`` the integral of ``b`` (the
trapezoidal rule on the grid, ``B_{i+1} - B_i = (b_i + b_{i+1}) (s_{i+1} - s_i) / 2``; for a
constant ``b`` simply ``b s``), the constraints ``e_i <= e_{i+1} + B_{i+1} - B_i``
(braking, backwards) and ``e_i <= e_{i-1} + a (s_i - s_{i-1})`` (acceleration, forwards)
are solved exactly in closed form: ``e_i = min_{j >= i} (e_cap_j + B_j) - B_i`` by a
reversed running minimum, and likewise forwards. Both passes are vectorised and exact on
the nodes, and the result never exceeds the cap.

Start at a creep speed
----------------------
A start from ``v = 0`` gives ``v = sqrt(2 a (s - s_0))``, whose slope is infinite at
``s_0``, and tracking it in the time domain is ill posed: ``s = s_0`` is an equilibrium
of ``ds/dt = v_ref(s)``, whose solution is not unique as the square root is not Lipschitz
there, and a controller that follows ``v_ref(s)`` never leaves it. The profile therefore
starts at a small creep speed (``creep_speed_mps``, 0.1 m/s by default):
``v = sqrt(v_creep^2 + 2 a (s - s_0))``, whose slope ``a / v_creep`` is finite. The final
stop may be at ``v = 0`` (the default): ``v_ref`` then falls as ``sqrt(2 B(s_f) - 2 B(s))``,
which the train reaches in finite time at the (positive) deceleration ``b``.

The CasADi expression
---------------------
In CasADi 3.8 a :func:`casadi.interpolant` (``"linear"`` or ``"bspline"``) *can* be called
with SX arguments: the call is embedded in the SX graph as a single call node
(``OP_CALL``) and is differentiated through the interpolant's own derivative functions,
so ``casadi.jacobian`` and ``casadi.hessian`` work, and so do :func:`casadi.nlpsol` and
:func:`casadi.integrator` (CVODES, IDAS) on such graphs. :meth:`SpeedProfile.speed_expr`
uses a ``"linear"`` interpolant of the node values: a handful of SX instructions whatever
the number of nodes (7 for a scalar, 16 for its Jacobian, 27-28 for its Hessian), and an
``O(1)`` lookup of the cell inside the call (``lookup_mode = "exact"``: the grid is
uniform). No binary search has to be built from SX operations.

Smoothness: the expression is C0 and piecewise linear. Its slope jumps at the nodes (by
little on a fine grid, except at the corners of the profile) and its second derivative is
zero almost everywhere, so the Hessian of an NLP sees no curvature of the reference. It
equals :meth:`SpeedProfile.speed_at` (``numpy.interp``) to rounding. Smoother variants
were tried and rejected: a ``"bspline"`` interpolant *through* the nodes overshoots at the
corners and would exceed the limit; a cubic B-spline whose control points are the node
minima over each basis function's support stays below the limit but lags the profile by
two cells, so it holds the train at the creep speed for two cells at the start; with
control points at the node values capped by the target, the acceleration over one cell
reaches twice the bound at every limit change. (:func:`casadi.Function.bspline` has no SX
evaluation; wrapped in a Function with ``never_inline = True`` it is embedded as a call
node too.)

Outside ``[start, finish]`` the argument is clamped: the reference is the creep speed
before the start and the final speed beyond the finish.

Stops other than the finish (``Route.stops_m``) are not stops of this reference: a
distance-based reference cannot describe a dwell. Build one profile per leg instead.
"""

from __future__ import annotations

import logging
import math
import time

import casadi as ca
import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.model.geometry import RouteGeometry
from rail_ocp.scenario import Route
from rail_ocp.settings_validation import NonNegativeFloat, PositiveFloat, UnitInterval, settings_dataclass

__all__ = ["SpeedProfile", "SpeedProfileSettings", "window_min_limit"]

logger = logging.getLogger(__name__)

_DEFAULT_NODES = 5000  # the default grid: route length / 5000 ...
_GRID_MIN_M, _GRID_MAX_M = 0.01, 10.0  # ... clipped to [1 cm, 10 m]
_MAX_NODES = 5_000_000


@settings_dataclass
class SpeedProfileSettings:
    """How the distance-based reference speed is shaped.

    Attributes
    ----------
    limit_fraction
        Target speed as a fraction of the (effective) limit; the paper's driver uses 90 %.
    acceleration_mps2
        Bound on the acceleration, ``d(v^2/2)/ds <= a``.
    braking_mps2
        Service braking used for the approach curves to lower limits and to the final
        stop, ``d(v^2/2)/ds >= -b``; with ``brake_deceleration_mps2`` the most ``b(s)``
        may be.
    final_speed_mps
        Speed at the finish.
    margin_m
        Safety distance: braking for a lower limit ends ``margin_m`` before it, and the
        train accelerates only when its rear is ``margin_m`` past a limit increase.
    grid_m
        Largest spacing of the grid of front positions; ``None`` takes the distance from
        start to finish / 5000, clipped to [0.01, 10] m.
    train_length_m
        Length of the train (e.g. :attr:`rail_ocp.scenario.Train.length_m`). The effective
        limit at front position ``s`` is the lowest limit over ``[s - length, s]``; it
        also places the front at the start and, for ``Route.finish_body == "rear"``, at
        the finish.
    creep_speed_mps
        Speed at the start, so that ``ds/dt = v_ref(s)`` can leave the start and the slope
        ``dv/ds = a / v`` of the start curve stays finite; 0 starts from rest exactly.
    brake_deceleration_mps2
        Deceleration of the train's full brake force on the level, its brake force over
        its mass (:attr:`rail_ocp.scenario.Train.brake_deceleration_mps2`). ``None``
        brakes at the constant ``braking_mps2``; otherwise the braking rate is
        ``b(s) = min(braking_mps2, brake_fraction * (d + g sin(theta_mean(s))))`` with the
        mean gradient under the train (see the module docstring).
    brake_fraction
        Share of the brakes' deceleration (net of gravity) the braking curves may use, in
        (0, 1]; the rest is a margin so that the controller does not saturate the brakes.
    min_braking_mps2
        Floor of ``b(s)`` where the brakes give less (a warning is logged): the braking
        curves stay finite, but the train cannot follow them there.
    gravity_mps2
        Gravitational acceleration ``g`` (:attr:`rail_ocp.scenario.Train.gravity_mps2`).
    """

    limit_fraction: UnitInterval = 0.9
    acceleration_mps2: PositiveFloat = 0.3
    braking_mps2: PositiveFloat = 0.4
    final_speed_mps: NonNegativeFloat = 0.0
    margin_m: NonNegativeFloat = 0.0
    grid_m: PositiveFloat | None = None
    train_length_m: NonNegativeFloat = 0.0
    creep_speed_mps: NonNegativeFloat = 0.1
    brake_deceleration_mps2: PositiveFloat | None = None
    brake_fraction: UnitInterval = 0.8
    min_braking_mps2: PositiveFloat = 0.05
    gravity_mps2: PositiveFloat = 9.81

    def grid_for(self, distance_m: float) -> float:
        """Largest grid spacing used over a distance ``distance_m`` from start to finish."""
        if self.grid_m is not None:
            return float(self.grid_m)
        return float(np.clip(distance_m / _DEFAULT_NODES, _GRID_MIN_M, _GRID_MAX_M))


def window_min_limit(route: Route, lo_m: np.ndarray, hi_m: np.ndarray) -> np.ndarray:
    """Lowest speed limit of ``route`` over each closed interval ``[lo_m, hi_m]``.

    The first limit also holds before its position and the last one beyond the route end,
    as in :meth:`rail_ocp.scenario.Route.speed_limit_at`.

    Parameters
    ----------
    route
        Gives the piecewise-constant speed limits.
    lo_m, hi_m
        Interval ends (m), arrays of one shape with ``lo_m <= hi_m``.

    Returns
    -------
    numpy.ndarray
        The minimum limit (m/s) per interval.
    """
    lo_m = np.asarray(lo_m, dtype=float)
    hi_m = np.asarray(hi_m, dtype=float)
    pieces = sorted(route.speed_limits_mps, key=lambda p: p[0])
    starts = np.array([p for p, _ in pieces], dtype=float)
    limits = np.array([v for _, v in pieces], dtype=float)
    ends = np.append(starts[1:], np.inf)
    starts[0] = -np.inf
    out = np.full(np.broadcast(lo_m, hi_m).shape, np.inf)
    for begin, end, limit in zip(starts, ends, limits, strict=True):
        # piece [begin, end) meets [lo, hi] iff lo < end and hi >= begin
        overlap = (lo_m < end) & (hi_m >= begin)
        out = np.where(overlap, np.minimum(out, limit), out)
    return out


class SpeedProfile:
    """Reference speed ``v_ref(s)`` of the front of the train from the speed-limit profile.

    Parameters
    ----------
    route
        The route: its speed limits, start, finish and finish body.
    settings
        Shape of the reference; defaults to :class:`SpeedProfileSettings` ``()``.

    Attributes
    ----------
    positions_m
        The uniform grid of front positions, from :attr:`start_m` to :attr:`finish_m`.
    speeds_mps
        The reference speed at the grid nodes.
    targets_mps
        ``limit_fraction`` times the effective limit at each node (lowest over its cells).
    braking_rates_mps2
        The braking rate ``b`` at each node: ``braking_mps2`` everywhere, or ``b(s)`` from
        the brakes and the gradient under the train.
    grid_m
        Actual grid spacing (at most ``settings.grid_m``).
    start_m, finish_m
        Front positions at the start and at the finish.
    function
        CasADi function ``s_m -> speed_mps`` (SX), :meth:`speed_expr` of a scalar.

    Raises
    ------
    SettingsError
        If the finish does not lie ahead of the start, or the grid would be too fine.
    """

    def __init__(self, route: Route, settings: SpeedProfileSettings | None = None) -> None:
        tic = time.perf_counter()
        self.route = route
        self.settings = st = settings if settings is not None else SpeedProfileSettings()
        length = st.train_length_m
        self.start_m = float(route.start_rear_position_m + length)
        finish = route.finish_position_m if route.finish_position_m is not None else route.length_m
        self.finish_m = float(finish + (length if route.finish_body == "rear" else 0.0))
        distance = self.finish_m - self.start_m
        if not distance > 0:
            raise SettingsError(
                f"speed profile: the finish (front at {self.finish_m:g} m) must lie ahead of the start "
                f"(front at {self.start_m:g} m) on route {route.name!r}; is train_length_m = {length:g} m "
                "right?"
            )
        n_cells = max(1, math.ceil(distance / st.grid_for(distance) * (1.0 - 1e-12)))
        if n_cells + 1 > _MAX_NODES:
            raise SettingsError(
                f"speed profile: a grid of {st.grid_for(distance):g} m needs {n_cells + 1} nodes over "
                f"{distance:g} m; "
                f"at most {_MAX_NODES} are allowed, choose a coarser grid"
            )
        s = self.start_m + distance * np.arange(n_cells + 1) / n_cells
        s[-1] = self.finish_m
        self.positions_m = s
        self.grid_m = distance / n_cells

        # Lowest limit over each cell's window [s_i - l - margin, s_{i+1} + margin]; a
        # node takes the lower of its two cells, so linear interpolation stays below.
        cell = window_min_limit(route, s[:-1] - length - st.margin_m, s[1:] + st.margin_m)
        node = np.minimum(np.append(cell, cell[-1]), np.insert(cell, 0, cell[0]))
        self.targets_mps = st.limit_fraction * node

        cap = self.targets_mps.copy()
        cap[0] = min(cap[0], st.creep_speed_mps)
        if st.final_speed_mps > cap[-1]:
            logger.warning(
                "speed profile: final speed %.3g m/s exceeds the target %.3g m/s at the finish; capped",
                st.final_speed_mps,
                cap[-1],
            )
        cap[-1] = min(cap[-1], st.final_speed_mps)
        # Exact solution of the braking (backwards) and acceleration (forwards) bounds on
        # the nodes, in terms of the kinetic energy per mass e = v^2 / 2 and the integral
        # B of the braking rate.
        a = st.acceleration_mps2
        if st.brake_deceleration_mps2 is None:
            self.braking_rates_mps2 = np.full(s.shape, st.braking_mps2)
            braked = st.braking_mps2 * s
        else:
            self.braking_rates_mps2 = self._braking_rates(s)
            rates = self.braking_rates_mps2
            braked = np.concatenate([[0.0], np.cumsum(0.5 * (rates[1:] + rates[:-1]) * np.diff(s))])
        e_cap = 0.5 * cap**2
        e_brake = np.minimum.accumulate((e_cap + braked)[::-1])[::-1] - braked
        e_ref = np.minimum.accumulate(e_brake - a * s) + a * s
        self.speeds_mps = np.minimum(np.sqrt(np.maximum(2.0 * e_ref, 0.0)), cap)

        self._interpolant = self._build_interpolant()
        s_sym = ca.SX.sym("s")
        self.function = ca.Function(
            "speed_profile", [s_sym], [self.speed_expr(s_sym)], ["s_m"], ["speed_mps"]
        )
        logger.info(
            "speed profile of %s: %d nodes every %.3g m from %.6g to %.6g m, top speed %.4g m/s (%.2f s)",
            route.name,
            s.size,
            self.grid_m,
            self.start_m,
            self.finish_m,
            float(self.speeds_mps.max()),
            time.perf_counter() - tic,
        )

    # ------------------------------------------------------------------ construction
    def _braking_rates(self, s: np.ndarray) -> np.ndarray:
        """The braking rate ``b(s)`` (m/s2) at front positions ``s`` (sorted): the brakes'
        share net of gravity on the mean gradient under the train, at most
        ``braking_mps2``, at least ``min_braking_mps2`` (with a warning)."""
        st = self.settings
        grad = RouteGeometry(self.route).mean_gradient_at(s, st.train_length_m)
        gravity = st.gravity_mps2 * grad / np.sqrt(1.0 + grad**2)  # g sin(theta), as in the model
        available = st.brake_fraction * (st.brake_deceleration_mps2 + gravity)
        floor = min(st.min_braking_mps2, st.braking_mps2)
        weak = available < floor
        if weak.any():
            worst = int(np.argmin(available))
            logger.warning(
                "speed profile of %s: %s at %d of %d nodes (front %.6g to %.6g m; worst %.3g m/s2 at "
                "%.6g m, mean gradient %.4g under the train); braking curves there at %.3g m/s2, which "
                "the train cannot follow",
                self.route.name,
                "the brakes cannot hold the train"
                if available[worst] <= 0.0
                else f"the brakes leave less than {floor:g} m/s2 of deceleration",
                int(weak.sum()),
                s.size,
                float(s[weak][0]),
                float(s[weak][-1]),
                float(available[worst]),
                float(s[worst]),
                float(grad[worst]),
                floor,
            )
        return np.minimum(np.maximum(available, floor), st.braking_mps2)

    def _build_interpolant(self) -> ca.Function:
        """The CasADi function of one scalar that :meth:`speed_expr` embeds as a call."""
        return ca.interpolant(
            "speed_profile_linear", "linear", [self.positions_m], self.speeds_mps, {"lookup_mode": ["exact"]}
        )

    # ------------------------------------------------------------------ evaluation
    def effective_limit_at(self, s_m: np.ndarray) -> np.ndarray:
        """Effective speed limit (m/s) at front positions ``s_m``: the lowest limit over
        ``[s - train_length - margin, s + margin]``."""
        s_m = np.asarray(s_m, dtype=float)
        st = self.settings
        return window_min_limit(self.route, s_m - st.train_length_m - st.margin_m, s_m + st.margin_m)

    def speed_at(self, s_m: np.ndarray) -> np.ndarray:
        """Reference speed (m/s) at front positions ``s_m`` (any shape).

        Linear interpolation of the node values, held constant outside
        ``[start_m, finish_m]``: the creep speed before the start, the final speed beyond
        the finish.
        """
        return np.interp(np.asarray(s_m, dtype=float), self.positions_m, self.speeds_mps)

    def speed_expr(self, s: ca.SX) -> ca.SX:
        """Reference speed as a CasADi expression of the front position ``s``.

        Parameters
        ----------
        s
            Front position (m), an SX (or MX) of any shape.

        Returns
        -------
        casadi.SX
            ``v_ref(s)`` elementwise, of the shape of ``s``: one call node per element
            plus the clamp of ``s`` to ``[start_m, finish_m]``.
        """
        clamped = ca.fmin(ca.fmax(s, self.start_m), self.finish_m)
        if clamped.numel() == 1:
            return self._interpolant(clamped)
        n = clamped.numel()
        row = ca.reshape(clamped, 1, n)
        return ca.reshape(self._interpolant.map(n)(row), clamped.shape)

    def speed_expr_with_exponential_start(
        self, s: ca.SX, t: ca.SX, sigma_per_s: float = 8.0, desired_speed_mps: float | None = None
    ) -> ca.SX:
        """The profile, limited at the start by the exponential of Eq. (18).

        ``min(v_ref(s), v_d (1 - exp(-sigma t)))``: the paper's smooth start in time
        (:mod:`rail_ocp.reference`) combined with the limits ahead in distance. The
        ``fmin`` makes it C0 where the two curves cross. Keep a positive creep speed:
        otherwise ``v_ref(start) = 0`` still holds the train at the start.

        Parameters
        ----------
        s
            Front position (m).
        t
            Time (s).
        sigma_per_s
            Rate of the exponential; the paper uses 8.
        desired_speed_mps
            ``v_d``; ``None`` takes the top speed of the profile.
        """
        if not (math.isfinite(sigma_per_s) and sigma_per_s > 0):
            raise SettingsError(f"speed profile: sigma must be positive, got {sigma_per_s!r}")
        vd = float(self.speeds_mps.max()) if desired_speed_mps is None else float(desired_speed_mps)
        if not (math.isfinite(vd) and vd > 0):
            raise SettingsError(f"speed profile: desired speed must be positive, got {desired_speed_mps!r}")
        return ca.fmin(self.speed_expr(s), vd * (1.0 - ca.exp(-sigma_per_s * t)))
