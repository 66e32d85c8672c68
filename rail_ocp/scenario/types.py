"""The scenario's data types: a train of bodies, links and motors, and a route as profiles.

Plain frozen dataclasses, shared by every later stage; loading and validation live in
:mod:`rail_ocp.scenario.loader`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rail_ocp.errors import RailOcpError

__all__ = [
    "Adhesion",
    "Body",
    "DrivingLimits",
    "EtcsTrackData",
    "EtcsTrainData",
    "Journey",
    "Link",
    "Motor",
    "Route",
    "ScenarioError",
    "TimingPoint",
    "Train",
    "Tunnel",
    "Vehicle",
]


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
    # mass whose weight rests on each wheelset the motor drives (the adhesive load); None
    # where the file does not say (a TTOBench train)
    axle_load_kg: float | None = None


@dataclass(frozen=True)
class Adhesion:
    """The wheel-rail adhesion law of a train's file (its ``[adhesion]`` table).

    The law is Curtius-Kniffler's for dry rail, ``mu(v) = 7.5 / (v_kmh + 44) + 0.161``;
    on wet rail it is multiplied by ``wet_rail_factor``.
    """

    wet_rail_factor: float
    law: str = "curtius_kniffler"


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
class EtcsTrainData:
    """Train-side parameters of the simplified ETCS braking curves (TTOBench v1.5).

    Curves are ``(speed_mps, deceleration_mps2)`` rows, speeds strictly increasing,
    decelerations positive.
    """

    emergency_brake_mps2: tuple[tuple[float, float], ...]
    service_brake_mps2: tuple[tuple[float, float], ...]
    dry_rail_correction: float  # K_dry_rst [-]
    wet_rail_correction: float  # K_wet_rst [-]
    traction_cutoff_delay_s: float  # T_traction
    emergency_brake_build_up_s: float  # T_be
    service_brake_build_up_s: float  # T_bs
    speed_uncertainty: float  # v_uncertainty, a fraction of the speed [-]


@dataclass(frozen=True)
class DrivingLimits:
    """A point-mass train's force, power and comfort limits, as TTOBench defines them.

    The data of the energy-optimal problem (issue #17) that the voltage-driven
    :class:`~rail_ocp.model.train_model.TrainModel` does not read itself; everything in SI
    units, forces and powers positive. ``None``: the file does not give the limit.

    Attributes
    ----------
    static_mass_kg
        The train's mass (gravity and adhesion act on it).
    rotating_mass_factor
        ``rho``: the inertial mass is ``static_mass_kg * (1 + rho)``.
    traction_force_max_N, traction_power_max_W
        Limits of the traction force and of the traction power at the wheel.
    regen_force_max_N, regen_power_max_W
        Limits of the regenerative (electric) braking force and power.
    pneumatic_force_max_N
        Limit of the friction (pneumatic) brake force; 0 without one.
    traction_efficiency, regen_efficiency
        Wheel-to-supply efficiencies in (0, 1] of traction and of regenerative braking.
    acceleration_max_mps2, deceleration_max_mps2
        Passenger-comfort limits (deceleration positive).
    speed_max_mps
        The train's top speed.
    davis_N, davis_Ns_per_m, davis_Ns2_per_m2
        Davis resistance ``r0 + r1 v + r2 v^2`` in N, N/(m/s) and N/(m/s)^2 (open air).
    tunnel_resistance_Ns2_per_m2
        ``(cross_section_m2, coefficient_Ns2_per_m2)`` rows: the extra quadratic
        resistance in a tunnel of that cross-section (used with ``Route.tunnels``).
    etcs
        Train-side ETCS braking data.
    seats, coaches, length_m
        Descriptive data.
    """

    static_mass_kg: float
    rotating_mass_factor: float
    traction_force_max_N: float
    traction_power_max_W: float
    regen_force_max_N: float
    regen_power_max_W: float
    pneumatic_force_max_N: float
    speed_max_mps: float
    davis_N: float
    davis_Ns_per_m: float
    davis_Ns2_per_m2: float
    traction_efficiency: float | None = None
    regen_efficiency: float | None = None
    acceleration_max_mps2: float | None = None
    deceleration_max_mps2: float | None = None
    tunnel_resistance_Ns2_per_m2: tuple[tuple[float, float], ...] = ()
    etcs: EtcsTrainData | None = None
    seats: int | None = None
    coaches: int | None = None
    length_m: float | None = None

    @property
    def inertial_mass_kg(self) -> float:
        """Mass including the rotating-mass allowance, ``m (1 + rho)``."""
        return self.static_mass_kg * (1.0 + self.rotating_mass_factor)


@dataclass(frozen=True)
class Train:
    """A whole consist: bodies front to back, links, motors and vehicle data.

    A TTOBench train (``limits`` set, :mod:`rail_ocp.scenario.ttobench_train`) is one body
    whose mass is the inertial mass ``m (1 + rho)``, with ``gravity_mps2 = 9.81 / (1 + rho)``
    so that ``mass_kg * gravity_mps2`` is its weight; ``limits.static_mass_kg`` is ``m``.
    """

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
    limits: DrivingLimits | None = None  # a TTOBench train's limits (rail_ocp.scenario.ttobench_train)
    adhesion: Adhesion | None = None  # None: no adhesion limit (the file has no [adhesion])
    max_coupler_force_N: float | None = None  # |coupler force| limit of [coupler], if given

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
class Tunnel:
    """A tunnel section of a route: from ``position_m`` over ``length_m`` of chainage."""

    position_m: float
    length_m: float
    cross_section_m2: float


@dataclass(frozen=True)
class EtcsTrackData:
    """Infrastructure-side ETCS braking parameters of a TTOBench v1.5 track."""

    brake_delay_national_value: float  # M_NVAVADH [-]
    intervention_correction: float  # Kt_int [-]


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
    tunnels: tuple[Tunnel, ...] = ()
    etcs: EtcsTrackData | None = None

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


# --------------------------------------------------------------------------- timetable


@dataclass(frozen=True)
class TimingPoint:
    """One timing point of a journey; ``None`` where the file sets no constraint.

    A *stopping point* has both speed bounds 0; an intermediate station is an arrival
    and a departure stopping point at the same position, the dwell between their times.
    """

    position_m: float
    earliest_s: float | None
    latest_s: float | None
    speed_min_mps: float | None
    speed_max_mps: float | None

    @property
    def is_stop(self) -> bool:
        """Whether the train stands here (both speed bounds 0)."""
        return self.speed_min_mps == 0.0 and self.speed_max_mps == 0.0


@dataclass(frozen=True)
class Journey:
    """A timetabled run over a route: timing points in order, times from the departure.

    Attributes
    ----------
    name
        The journey's ID, e.g. ``CH_StGallen_Wil_Journey_01``.
    route
        The track it runs on, resolved.
    timing_points
        In order of non-decreasing position; first and last are stops.
    source
        The file it came from.
    """

    name: str
    route: Route
    timing_points: tuple[TimingPoint, ...]
    source: str = ""

    @property
    def sections(self) -> tuple[tuple[int, int], ...]:
        """``(departure, arrival)`` indices of each stop-to-stop journey section."""
        points = self.timing_points
        departures = [0]
        arrivals = []
        for i in range(1, len(points)):
            if points[i].position_m == points[i - 1].position_m:
                arrivals.append(i - 1)
                departures.append(i)
        arrivals.append(len(points) - 1)
        return tuple(zip(departures, arrivals, strict=True))

    @property
    def dwell_times_s(self) -> tuple[tuple[float, float | None, float | None], ...]:
        """``(position_m, shortest, longest)`` dwell at each intermediate station: the
        departure's earliest minus the arrival's latest time, and the departure's latest
        minus the arrival's earliest (``None`` where a time is not set)."""
        out = []
        for (_, arr), (dep, _) in zip(self.sections, self.sections[1:], strict=False):
            a, d = self.timing_points[arr], self.timing_points[dep]
            shortest = None if d.earliest_s is None or a.latest_s is None else d.earliest_s - a.latest_s
            longest = None if d.latest_s is None or a.earliest_s is None else d.latest_s - a.earliest_s
            out.append((a.position_m, shortest, longest))
        return tuple(out)
