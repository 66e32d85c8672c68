"""The scenario's data types: a train of bodies, links and motors, and a route as profiles.

Plain frozen dataclasses, shared by every later stage; loading and validation live in
:mod:`rail_ocp.scenario.loader`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rail_ocp.errors import RailOcpError

__all__ = ["Body", "Link", "Motor", "Route", "ScenarioError", "Train", "Vehicle"]


# --------------------------------------------------------------------------- errors


class ScenarioError(RailOcpError, ValueError):
    """A scenario file is missing, malformed, or holds a value out of range."""

    def __init__(self, source: str | Path, field_name: str, message: str) -> None:
        self.source = str(source)
        self.field = field_name
        super().__init__(f"{source}: field '{field_name}': {message}")


# --------------------------------------------------------------------------- train data


@dataclass(frozen=True)
class Body:
    """One rigid body of the train (wheelset, bogie frame or carbody)."""

    name: str
    vehicle: str
    kind: str  # "wheelset", "bogie" or "carbody"
    mass_kg: float
    yaw_inertia_kgm2: float
    offset_m: float  # distance behind the front of the train, along the track
    guided: bool  # True: yaw follows the track through Eq. (10); else Eq. (15)


@dataclass(frozen=True)
class Link:
    """A spring-damper between a leading and a trailing body, Eqs. (2)-(3) and (15)."""

    name: str
    leading: str
    trailing: str
    k_N_per_m: float
    c_Ns_per_m: float
    k_psi_Nm_per_rad: float = 0.0
    c_psi_Nms_per_rad: float = 0.0
    kind: str = "suspension"  # or "coupler"


@dataclass(frozen=True)
class Motor:
    """A DC traction motor geared to one or more wheelsets, Eqs. (4)-(7)."""

    name: str
    wheelsets: tuple[str, ...]
    resistance_ohm: float
    inductance_H: float
    back_emf_V_per_rad_per_s: float
    torque_Nm_per_A: float
    gear_ratio: float
    wheel_diameter_m: float
    count: int = 1  # identical motors in parallel, sharing these wheelsets' speed


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of the consist with its Davis resistance, Eqs. (8)-(9)."""

    name: str
    type: str
    bodies: tuple[str, ...]
    davis_a_N: float
    davis_b_Ns_per_m: float
    davis_c_Ns2_per_m2: float
    length_m: float


@dataclass(frozen=True)
class Train:
    """A whole consist: bodies front to back, links, motors and vehicle data."""

    name: str
    bodies: tuple[Body, ...]
    links: tuple[Link, ...]
    motors: tuple[Motor, ...]
    vehicles: tuple[Vehicle, ...]
    reference_body: str
    voltage_min_V: float = 0.0
    voltage_max_V: float = 20.0
    gravity_mps2: float = 9.81
    sign_speed_mps: float = 0.01
    curving_coefficient_m: float = 0.0
    rectifier: bool = False
    current_max_A: float | None = None
    power_max_W: float | None = None
    brake_max_force_N: float = 0.0
    source: str = ""

    @property
    def motor_count(self) -> int:
        """Number of traction motors, counting identical parallel motors."""
        return sum(m.count for m in self.motors)

    @property
    def mass_kg(self) -> float:
        """Total mass of the train."""
        return sum(b.mass_kg for b in self.bodies)

    @property
    def brake_deceleration_mps2(self) -> float | None:
        """Deceleration of the full brake force, ``brake_max_force_N / mass_kg`` (m/s2);
        ``None`` for a train without brakes."""
        if self.brake_max_force_N <= 0:
            return None
        return self.brake_max_force_N / self.mass_kg

    @property
    def length_m(self) -> float:
        """Distance from the front body to the rear body."""
        offsets = [b.offset_m for b in self.bodies]
        return max(offsets) - min(offsets)

    def body_index(self, name: str) -> int:
        """Index of the body called ``name``."""
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise KeyError(name)

    @property
    def front_index(self) -> int:
        """Index of the foremost body."""
        return min(range(len(self.bodies)), key=lambda i: self.bodies[i].offset_m)

    @property
    def rear_index(self) -> int:
        """Index of the rearmost body."""
        return max(range(len(self.bodies)), key=lambda i: self.bodies[i].offset_m)


# --------------------------------------------------------------------------- route data


@dataclass(frozen=True)
class Route:
    """A route as profiles over chainage ``s`` (plan-view distance from the start).

    Gradients are piecewise constant (rise over run, positive uphill), curvature is
    piecewise linear (clothoids), positive for a left-hand turn, and speed limits are
    piecewise constant. Each profile is a list of ``(position_m, value...)`` starting at 0.
    """

    name: str
    length_m: float
    gradients: tuple[tuple[float, float], ...]
    curvatures: tuple[tuple[float, float, float], ...]  # (position, kappa_start, kappa_end)
    speed_limits_mps: tuple[tuple[float, float], ...]
    sections: tuple[tuple[str, float, float], ...] = ()  # (name, start, end) for reports
    stops_m: tuple[float, ...] = ()
    smoothing_length_m: float = 0.05
    start_rear_position_m: float = 0.0
    finish_position_m: float | None = None
    finish_body: str = "rear"
    altitude_m: float = 0.0
    source: str = ""

    def speed_limit_at(self, s_m: float) -> float:
        """Speed limit at chainage ``s_m``."""
        v = self.speed_limits_mps[0][1]
        for pos, lim in self.speed_limits_mps:
            if s_m >= pos:
                v = lim
        return v

    @property
    def min_speed_limit_mps(self) -> float:
        """The lowest speed limit anywhere on the route."""
        return min(v for _, v in self.speed_limits_mps)
