"""Energy-optimal driving under a trip time, and minimum time, declared on the layer.

Issue #17. Both problems are :class:`~rail_ocp.ocp.problem.TrainOcp` declarations, stop
to stop and rest to rest, one NLP over the whole run (the arrival time couples it end to
end), transcribed by :mod:`rail_ocp.ocp.transcription`:

* **objective** (:func:`eco_problem`): the net electrical energy drawn from the supply,
  ``integral(V i / eta_t - eta_b P_regen) dt``. ``V i`` is the motors' terminal power
  (Eqs. 4-7: the rim power plus the copper loss), divided by the traction efficiency of
  the rest of the drive chain; ``P_regen`` is the part of the brake's power the
  regenerative brake takes, ``min(B v, F_reg v, P_reg)`` (a smooth minimum that never
  exceeds it), credited at the braking efficiency; the rest of the brake force is the
  friction brake and dissipates. Trains without ``Train.limits`` (the G-scale train) have
  ``eta_t = 1`` and no regeneration: the energy is ``integral(V i) dt``;
* **constraints**: the speed of the reference body below the route's limit, applied to
  the whole train (:func:`speed_limit_expr`), the controller's voltage limits (force and
  top speed), the traction power limit, the regenerative limits inside the credit, the
  brake within the train's limit (regenerative + pneumatic, at most the maximum
  deceleration), the maximum acceleration where the file gives it, and at the end the
  finish reached at rest, no later than the trip time.

The minimum-time problem (:func:`minimum_time_problem`) has the same constraints and
``integral(1) dt`` as objective.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Annotated, Any, Literal

import casadi as ca
import numpy as np
from pydantic import Field

from rail_ocp.errors import SettingsError
from rail_ocp.model.numeric import call_along
from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.coupler_backoff import coupler_forces_N, hold_coupler_limit
from rail_ocp.ocp.limits import adhesion_limit, max_coupler_force_N, train_limits
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.settings import IpoptSettings
from rail_ocp.ocp.timetable import PassingPoint
from rail_ocp.ocp.transcription import NlpResult, transcribe
from rail_ocp.ocp.transcription import collocation_coefficients as _collocation
from rail_ocp.ocp.warm_start import quasi_static
from rail_ocp.settings_validation import PositiveFloat, PositiveInt, settings_dataclass
from rail_ocp.simulate.integrate import IntegratorSettings, SimulationError, finish_point, per_model_cache

__all__ = [
    "EcoResult",
    "EcoSettings",
    "MinimumTime",
    "PointTrain",
    "eco_problem",
    "energy_terms",
    "minimum_time_problem",
    "solve_eco",
    "solve_minimum_time",
    "speed_limit_expr",
    "trajectory_columns",
    "trajectory_table",
]

log = logging.getLogger(__name__)

J_PER_KWH = 3.6e6
SMOOTH_MIN_W = 1e3
"""Width of the smooth minimum in the regenerative credit, in watts (per metre per second
of speed for the force term)."""


MUMPS_MEM_PERCENT = 5
"""MUMPS's workspace beyond its own estimate, in percent (Ipopt's default: 1000, 52 MB
allocated and touched at every factorization of the 48.5 km benchmark's KKT matrix; Ipopt
raises it itself if MUMPS runs short). On that NLP's first solve, alternating in one
process on the loaded machine, medians of 6: 1.56 against 1.78 s of CPU (5 reps: 1.27
against 1.56 s), the same 41 iterations and objective to the last digit."""


@settings_dataclass
class EcoSettings:
    """The grid and the solver of an eco or minimum-time run.

    The defaults come from mesh refinement (VIRM6 on a 3 km level line at 25 m/s and 1.2
    times the minimum time, ``tests/test_eco.py``; ``docs/performance.md``): with degree 3
    and five halvings of the intervals towards each end, the energy moves by 0.006 % from
    100 m to 50 m intervals and by 0.025 % from 50 m to 25 m; without the halvings
    (``end_refinement=0``) by 0.39 % from 50 m to 25 m: starting from and stopping at rest,
    the speed bends over ``v_eps^2 / (2 a)``, a few metres, far below an interval. 200 m,
    at most 1/60 of the run, keeps a long line fast (``bench/bench_eco.py``); a train of
    one body starts its refined eco run coarser still (``refine_from_m``).
    ``v_eps`` = 5 m/s: with the halvings 2, 5 and 10 m/s give energies within 0.06 %;
    without them 1 m/s left the minimum time 1.7 % above the flat-out run, 5 m/s 0.27 %.
    Degree 2 solved the 48.5 km line 2.8 times faster but its energy on the level line
    lies 0.08 % above degree 3's.

    Attributes
    ----------
    independent
        ``"distance"``: the problems are posed along the track (the pseudo-distance of
        :mod:`rail_ocp.ocp.problem`), on intervals of ``interval_m``; ``"time"``: in time,
        on intervals of ``interval_s`` (slow and less accurate: kept as the baseline).
    interval_m
        Nominal length of a collocation interval along the track, in metres of sigma; at
        most the run's length over ``min_intervals``.
    min_intervals
        The fewest intervals of a run (before the end refinement).
    refine_from_m
        In distance mode, for a train of one body whose energy-optimal run is refined by
        its defects (``refinement_rounds`` > 0): the nominal interval of the first solve in
        place of ``interval_m`` (at most the run's length over ``min_intervals``), since the
        refinement halves every interval whose own error is above ``defect_tolerance``
        wherever the first grid put it; only where that grid has at most
        :data:`COARSE_GRID_SHARE` of the intervals planned at ``interval_m`` (a long plain
        line, not one whose track changes pin most nodes). VIRM6 on
        ``00_var_speed_limit_100`` at 1541 s, one process: from 200 m 263 intervals
        refined to 291 in 33 + 11 + 10 + 9 iterations,
        373.99125 kWh, 3.0 s of ``solve_eco``; from 1000 m (808 m there) 77 refined to 128
        in 26 + 15 + 13 + 7, 373.99617 kWh, 1.1-1.8 s; from 100 m at a tolerance of 5e-6,
        576 intervals, 373.99650 kWh. Every round trip within 2e-5 (``docs/performance.md``,
        "The eco run from a coarse grid"). ``None``: ``interval_m``. The minimum-time NLP
        (behind a time reserve, where it is not refined, or on its own) keeps ``interval_m``.
    interval_s
        In time mode, the nominal duration of an interval.
    degree
        Radau points per interval.
    rest_speed_mps
        ``v_eps`` of the pseudo-distance: below it, sigma advances with time.
    controls
        In distance mode: ``"pointwise"``, a voltage (over the back-emf), a brake force and
        a regenerative power at every collocation point, or ``"piecewise_constant"``, one
        of each per interval (coarser: more energy at the same grid).
    end_refinement
        How many times the intervals are halved towards the start and the finish (two
        intervals of each length).
    limit_width_m
        Width of the smoothed steps of the speed limit (each completed before a lower limit
        begins, begun after the train has passed a higher one's start).
    max_coupler_force_N
        The coupler-force limit (``--max-coupler-force``); ``None``: the train file's
        ``[coupler] max_force_N``, if it has one (:func:`rail_ocp.ocp.limits.train_limits`).
        The adhesion limit is the model's (``ModelOptions.adhesion``).
    couplers_limited
        Whether a coupler limit applies at all (``False``: the run a binding limit is
        compared with).
    defect_tolerance
        In distance mode, an interval whose own error (:func:`interval_defects`: CVODES on
        the NLP's controls from the NLP's state at its start) exceeds this fraction of the
        run's net energy in energy, of its time in time, or of the top speed limit in
        speed, is halved and the problem solved again from the optimum.
    refinement_rounds
        At most this many such rounds (trains of one body only: with couplers, the
        intervals do not resolve the wagons' oscillations, and the NLP is far costlier),
        each started from the previous round's optimum, multipliers included
        (:data:`WARM_IPOPT`).
    coupler_backoff_rounds
        Where the replay's coupler forces exceed a coupler limit (the couplers swing
        between the NLP's points), at most this many solves with the NLP's limit tightened
        where they did (:func:`rail_ocp.ocp.coupler_backoff.hold_coupler_limit`).
    coupled_mu_init
        Ipopt's initial barrier parameter for a train of many bodies (with links), in
        place of ``ipopt.mu_init``: its coupler and adhesion inequalities (one per coupler
        and per driven axle at every point, far from binding) make the barrier at 0.1
        outweigh the objective, and the first iterations slow the train down to the
        longest horizon allowed (the class 232 with 10 wagons on the first 4 km of
        CH_StGallen_Wil: 139 minimum-time iterations at 0.1, 56 at 1e-3, 34 at 1e-4, 49
        at 1e-6; the eco problem 28 at 0.1 and at 1e-4; ``docs/performance.md``).
    coupled_mumps_pivtol
        MUMPS's pivot tolerance (Ipopt's ``mumps_pivtol``, default 1e-6) for a train of many
        bodies, unless ``ipopt.options`` sets one. At 1e-6 the KKT matrix's factorisation
        is inaccurate (the class 232 with 10 wagons on the first 4 km of CH_StGallen_Wil:
        residual ratio 4e-3 after the first solve, up to 10 refinement solves per
        iteration, the tolerance raised by Ipopt three times with a refactorisation each):
        285 solves in the minimum time's 32 iterations, 65 at 1e-3 (83 at 1e-4, 64 at
        1e-2), the same iterations and optimum, 2.1 times less CPU in the search direction
        (``docs/performance.md``, "Trains of many bodies").
    eco_mu_init
        In distance mode, Ipopt's initial barrier parameter for the energy-optimal
        problem's first solve (from the uniformly slowed flat-out run, or the minimum-time
        optimum), in place of ``ipopt.mu_init``. Iterations of that solve at 0.1 and at
        1e-4 (the same optima to 1e-8 after the refinement, one more iteration in the
        first round): 41 and 33 on ``00_var_speed_limit_100`` with the VIRM6 at 1541 s,
        44 and 36 on ``CH_Stadelhofen_Altstetten`` with the VIRM6 and 27 and 25 on
        ``00_var_speed_limit_wind`` with the FLIRT, both at a 10 % reserve (1e-3: 36, 41,
        25). The minimum-time solve keeps ``ipopt.mu_init``: at 1e-4 it took 59 instead of
        55 iterations on ``CH_Stadelhofen_Altstetten`` with the KISS.
    ipopt
        Ipopt's settings for the first solve (``mu_init`` 0.1 from the stretched flat-out
        run), with MUMPS's workspace at :data:`MUMPS_MEM_PERCENT`.
    """

    independent: Literal["distance", "time"] = "distance"
    interval_m: PositiveFloat = 200.0
    min_intervals: PositiveInt = 60
    refine_from_m: PositiveFloat | None = 1000.0
    interval_s: PositiveFloat = 0.5
    degree: PositiveInt = 3
    rest_speed_mps: PositiveFloat = 5.0
    controls: Literal["pointwise", "piecewise_constant"] = "pointwise"
    end_refinement: Annotated[int, Field(ge=0, le=10)] = 5
    limit_width_m: PositiveFloat = 20.0
    max_coupler_force_N: PositiveFloat | None = None
    couplers_limited: bool = True
    defect_tolerance: PositiveFloat = 2e-5
    refinement_rounds: Annotated[int, Field(ge=0, le=10)] = 3
    coupler_backoff_rounds: Annotated[int, Field(ge=0, le=20)] = 5
    coupled_mu_init: PositiveFloat = 1e-4
    coupled_mumps_pivtol: Annotated[float, Field(gt=0.0, lt=1.0)] = 1e-3
    eco_mu_init: PositiveFloat = 1e-4
    ipopt: IpoptSettings = field(
        default_factory=lambda: IpoptSettings(
            tol=1e-8,
            max_iter=3000,
            mu_init=0.1,
            warm_start_init_point=False,
            options={"mumps_mem_percent": MUMPS_MEM_PERCENT},
        )
    )


def settings_with_interval(interval_m: float | None, **given: Any) -> EcoSettings:
    """The eco settings of a run whose user gave ``--interval`` (``None``: the defaults):
    the interval sets the first grid too (:attr:`EcoSettings.refine_from_m` ``None``), so
    that a grid asked for is the grid solved on. ``given``: further fields."""
    grid = {} if interval_m is None else {"interval_m": float(interval_m), "refine_from_m": None}
    return EcoSettings(**grid, **given)


def speed_limit_expr(
    limits_mps: tuple[tuple[float, float], ...], length_m: float, front_m: ca.SX, width_m: float
) -> ca.SX:
    """The route's speed limit for a train whose front is at ``front_m``, smoothed and
    never above the limit of any point the train covers.

    A lower limit from chainage ``s_k`` applies once the front reaches it: its step is
    complete at ``s_k``; a higher one only once the rear has passed ``s_k``: its step begins
    at ``s_k + length_m``. The sum of such steps is at most the minimum of the piecewise
    constant limit over ``[front - length, front]``.
    """
    from rail_ocp.model.geometry import smoothstep

    pieces = sorted(limits_mps)
    out = ca.SX(pieces[0][1])
    for (_, before), (start, after) in itertools.pairwise(pieces):
        delta = after - before
        centre = start - 0.5 * width_m if delta < 0 else start + length_m + 0.5 * width_m
        out = out + delta * smoothstep(front_m - centre, width_m)
    return out


def _smooth_min(a: ca.SX, b: ca.SX, width: float) -> ca.SX:
    """A smooth, concave minimum never above ``min(a, b)``."""
    return 0.5 * (a + b - ca.sqrt((a - b) ** 2 + width**2))


def energy_terms(ocp: TrainOcp, smooth_W: float = SMOOTH_MIN_W) -> dict[str, ca.SX]:
    """The power flows of the declaration's train, in watts.

    ``drawn_W``: electrical power drawn from the supply for traction, ``V i / eta_t``;
    ``terminal_W``: the motors' terminal power ``V i`` (rim power plus copper loss, Eqs.
    4-7); ``brake_W``: the whole brake's power ``B v``; ``regen_brake_W``: the regenerative
    brake's share of it, ``min(B v, F_reg v, P_reg)`` smoothed from below; ``regen_W``: the
    electrical power returned, ``eta_b`` times that. The friction brake dissipates
    ``brake_W - regen_brake_W``. ``smooth_W``: the smooth minimum's width (0: the exact
    minimum, for evaluation).
    """
    train = ocp.model.train
    lim = train.limits
    v = ocp.speed_mps
    eta_t = 1.0 if lim is None or lim.traction_efficiency is None else lim.traction_efficiency
    eta_b = 1.0 if lim is None or lim.regen_efficiency is None else lim.regen_efficiency
    terminal_W = ocp.power_W
    brake_W = ocp.brake_N * v if ocp.braked else ca.SX(0)
    if lim is not None and ocp.braked and lim.regen_force_max_N > 0:
        regen_brake_W = _smooth_min(
            _smooth_min(brake_W, lim.regen_force_max_N * v, smooth_W), lim.regen_power_max_W, smooth_W
        )
    else:
        regen_brake_W = ca.SX(0)
    return {
        "drawn_W": terminal_W / eta_t,
        "regen_W": eta_b * regen_brake_W,
        "terminal_W": terminal_W,
        "brake_W": brake_W,
        "regen_brake_W": regen_brake_W,
    }


def _common(ocp: TrainOcp, settings: EcoSettings) -> None:
    """The constraints both problems share."""
    model, train = ocp.model, ocp.model.train
    if settings.couplers_limited:
        train_limits(ocp, settings.max_coupler_force_N)
    elif model.adhesion_factor is not None:
        adhesion_limit(ocp, model.adhesion_factor)
    route = model.route
    length = float(sum(v.length_m for v in train.vehicles))
    limit = speed_limit_expr(route.speed_limits_mps, length, ocp.front_m, settings.limit_width_m)
    v_unit = max(lim for _, lim in route.speed_limits_mps)
    ocp.subject_to(ocp.speed_mps - limit, upper=0.0, scale=v_unit)
    if train.power_max_W is not None:
        ocp.subject_to(ocp.power_W, upper=train.power_max_W, scale=train.power_max_W)
    lim = train.limits
    if lim is not None and lim.acceleration_max_mps2 is not None:
        accel = model.ode_with_brake(ocp.x, ocp.voltage_V, ocp.brake_N, ocp.p)[ocp.speed_index]
        ocp.subject_to(accel, upper=lim.acceleration_max_mps2, scale=lim.acceleration_max_mps2)
    ocp.free_final_time((0.3, 3.0))
    try:  # a train whose motors are alike, with a current limit
        pt: PointTrain | None = PointTrain.of(model)
    except SettingsError:
        pt = None
    if ocp.in_distance and pt is not None and train.current_max_A is not None:
        # the control is the voltage over the back-emf: it sets the current, so the force
        # does not fall as the speed rises across an interval (a force-controlled train).
        # The track voltage is the same for every motor, so this is a change of variable
        # whatever the fidelity; with raw voltages the class 232's six motors (L/R = 0.5 s)
        # rang from point to point at the current limit (95, 37, 115, 81 V) and the
        # refinement cut 233 intervals into 1,556.
        ocp.drive_voltage(pt.emf_V_per_mps * ocp.speed_mps, pt.resistance_ohm * train.current_max_A)


STOP_SPEED_MPS = 0.1
"""The finish is reached at rest: at most this speed. Exactly zero makes the NLP degenerate
(the brake's force, ``B tanh(v / v_s)``, vanishes with the speed, and so does its column of
the Jacobian at the last node): on a 3 km level line Ipopt then stopped at a stationary point
with the brake on all the way, 63 % slower than the flat-out run."""


def _finish(ocp: TrainOcp, trip_time_s: float | None, earliest_s: float | None = None) -> None:
    """At the finish, at rest, no later than ``trip_time_s`` (and no earlier than ``earliest_s``)."""
    body, finish_m = finish_point(ocp.model)
    lo = -np.inf if earliest_s is None else float(earliest_s)
    window = None if trip_time_s is None else (lo, float(trip_time_s))
    ocp.at_position(finish_m, passed=False, time_s=window, speed_mps=(0.0, STOP_SPEED_MPS), body=body)


def _declaration(model: TrainModel, settings: EcoSettings) -> TrainOcp:
    return TrainOcp(model, settings.independent, settings.rest_speed_mps)


def eco_problem(
    model: TrainModel,
    trip_time_s: float,
    settings: EcoSettings,
    scale_J: float,
    earliest_arrival_s: float | None = None,
) -> TrainOcp:
    """The energy-optimal problem: least net energy, at the finish at rest by ``trip_time_s``
    (and not before ``earliest_arrival_s``).

    In distance mode the regenerative brake's power is a control of its own, ``r``, below
    each term of its minimum (``r <= B v``, ``r <= F_reg v``, ``r <= P_reg``): the credit
    ``eta_b r`` is then exact and smooth. (The smooth minimum of the time mode has a
    curvature of order 1 / :data:`SMOOTH_MIN_W` where the optimum brakes at the
    regenerative limit: on the 3 km level line it took 429 Ipopt iterations, the epigraph
    50.)"""
    ocp = _declaration(model, settings)
    lim = model.train.limits
    if ocp.in_distance and lim is not None and ocp.braked and lim.regen_force_max_N > 0:
        terms = energy_terms(ocp, 0.0)
        p_reg = lim.regen_power_max_W
        regen_W = ocp.control("regen_brake_W", 0.0, p_reg, p_reg)
        ocp.subject_to(regen_W - terms["brake_W"], upper=0.0, scale=p_reg)
        ocp.subject_to(regen_W - lim.regen_force_max_N * ocp.speed_mps, upper=0.0, scale=p_reg)
        eta_b = 1.0 if lim.regen_efficiency is None else lim.regen_efficiency
        ocp.minimize(ocp.integral(terms["drawn_W"] - eta_b * regen_W, scale_J))
    else:
        terms = energy_terms(ocp)
        ocp.minimize(ocp.integral(terms["drawn_W"] - terms["regen_W"], scale_J))
    _common(ocp, settings)
    _finish(ocp, trip_time_s, earliest_arrival_s)
    return ocp


MINIMUM_TIME_ENERGY_WEIGHT = 1e-4
"""Weight of the energy in the minimum-time problem (see :func:`minimum_time_problem`)."""


def minimum_time_problem(model: TrainModel, settings: EcoSettings, scale_s: float) -> TrainOcp:
    """The minimum running time, under the same limits.

    In distance mode with :data:`MINIMUM_TIME_ENERGY_WEIGHT` times the energy drawn (in
    units of the kinetic energy at the speed ``length / scale_s``): without it, wherever
    the train holds a limit, any split between traction and brake with the same net force
    is optimal, and Ipopt returned one that fights itself from point to point (5 kA and
    130 kN, then 1 kA and 16 kN), which the round trip, through the motor's lag, turned into
    a 0.1 m/s excess over the limit."""
    ocp = _declaration(model, settings)
    ocp.minimize_time(scale_s)
    if ocp.in_distance:
        _, finish_m = finish_point(model)
        speed = max(abs(finish_m - float(model.initial_state()[0])) / scale_s, 1.0)
        scale_J = 0.5 * model.train.mass_kg * speed**2 / MINIMUM_TIME_ENERGY_WEIGHT
        ocp.minimize(ocp.integral(energy_terms(ocp, 0.0)["drawn_W"], scale_J))
    _common(ocp, settings)
    _finish(ocp, None)
    return ocp


# ---------------------------------------------------------------------- warm start
@dataclass(frozen=True)
class PointTrain:
    """The constants of a train as one body, in its steady state: the back-emf per speed
    of a motor and the train's force per ampere of every motor's current (Eqs. 4-7; its
    motors are alike, carry the same current and all drive at the train's speed), a
    motor's armature resistance, the Davis coefficients of every vehicle together (Eqs.
    8-9) and the regularisation speed of their constant term."""

    emf_V_per_mps: float
    force_N_per_A: float
    resistance_ohm: float
    davis: tuple[float, float, float]
    sign_speed_mps: float

    @classmethod
    def of(cls, model: TrainModel) -> PointTrain:
        """The constants of ``model``'s train (alike motors, a current limit)."""
        train = model.train
        if not train.motors or train.current_max_A is None:
            raise SettingsError("the flat-out run needs a train with motors and a current limit")

        def constants(motor: Any) -> tuple[float, float, float]:
            radius_m = 0.5 * motor.wheel_diameter_m
            emf = motor.back_emf_V_per_rad_per_s * motor.gear_ratio / radius_m
            force = 2.0 * motor.torque_Nm_per_A * motor.count * len(motor.wheelsets) / radius_m
            return emf, force, motor.resistance_ohm

        each = [constants(m) for m in train.motors]
        if not np.allclose(each, each[0], rtol=1e-9, atol=0.0):
            raise SettingsError("the flat-out run needs a train whose motors are alike")
        emf_V_per_mps, force_N_per_A, resistance_ohm = each[0]
        veh = train.vehicles
        return cls(
            emf_V_per_mps=emf_V_per_mps,
            force_N_per_A=force_N_per_A * len(each),
            resistance_ohm=resistance_ohm,
            davis=(
                sum(v.davis_a_N for v in veh),
                sum(v.davis_b_Ns_per_m for v in veh),
                sum(v.davis_c_Ns2_per_m2 for v in veh),
            ),
            sign_speed_mps=train.sign_speed_mps,
        )

    def resistance_N(self, v: Any) -> Any:
        """Davis resistance at speed ``v`` (a number or an array)."""
        a, b, c = self.davis
        return a * np.tanh(v / self.sign_speed_mps) + b * v + c * v * v


def flat_out_run(model: TrainModel, limit_width_m: float, points: int = 20000) -> Solution:
    """The flat-out run, integrated along the track: full traction within the controller's
    limits (the motor's steady force at the top voltage, the current limit, the electrical
    power ``V i = F v + R i^2`` within the power limit) up
    to the speed limit (:func:`speed_limit_expr`), cruising on it, braking with the whole
    brake at the last moment before each lower limit and the finish. Level track, one
    body, one motor: the minimum-time check and the NLP's first guess.
    """
    train, route = model.train, model.route
    pt = PointTrain.of(model)
    emf_V_per_mps, force_N_per_A, resistance_ohm = pt.emf_V_per_mps, pt.force_N_per_A, pt.resistance_ohm
    veh = train.vehicles
    _, finish_m = finish_point(model)
    s0 = float(model.initial_state()[0])
    s = np.linspace(s0, finish_m, points)
    ds = s[1] - s[0]
    length = float(sum(v.length_m for v in veh))
    sym = ca.SX.sym("s")
    lim_fn = ca.Function("lim", [sym], [speed_limit_expr(route.speed_limits_mps, length, sym, limit_width_m)])
    v_lim = call_along(lim_fn, [s])[0]
    mass = train.mass_kg
    power_W = np.inf if train.power_max_W is None else train.power_max_W

    copper = resistance_ohm / force_N_per_A**2  # R i^2 = copper F^2

    f_max_N = force_N_per_A * train.current_max_A
    a_N, b_Ns_per_m, c_Ns2_per_m2 = pt.davis

    def traction_N(v: float) -> float:
        top = force_N_per_A * (train.voltage_max_V - emf_V_per_mps * v) / resistance_ohm
        # the electrical power V i = F v + R i^2 at most the power limit
        powered = (
            2.0 * power_W / (v + math.sqrt(v * v + 4.0 * copper * power_W)) if power_W < math.inf else top
        )
        return max(min(f_max_N, powered, top), 0.0)

    def resist_N(v: float) -> float:  # PointTrain.resistance_N on floats (a sequential loop)
        return a_N * math.tanh(v / pt.sign_speed_mps) + b_Ns_per_m * v + c_Ns2_per_m2 * v * v

    lim_list = v_lim.tolist()
    vl = [0.0] * points
    for k in range(1, points):  # v dv/ds = a: a step in v^2
        vk = vl[k - 1]
        v2 = vk * vk + 2.0 * ds * (traction_N(max(vk, 0.1)) - resist_N(vk)) / mass
        vl[k] = min(math.sqrt(max(v2, 0.0)), lim_list[k])
    vl[-1] = 0.0
    brake_N = train.brake_max_force_N
    for k in range(points - 1, 0, -1):
        v2 = vl[k] ** 2 + 2.0 * ds * (brake_N + resist_N(vl[k])) / mass
        vl[k - 1] = min(vl[k - 1], math.sqrt(v2))
    v = np.array(vl)
    v_mid = np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3)
    t = np.concatenate([[0.0], np.cumsum(ds / v_mid)])
    accel = np.gradient(v, t)
    force = mass * accel + pt.resistance_N(v)
    current = np.clip(force / force_N_per_A, 0.0, train.current_max_A)
    brake = np.clip(-force, 0.0, train.brake_max_force_N)
    volts = np.clip(emf_V_per_mps * v + resistance_ohm * current, train.voltage_min_V, train.voltage_max_V)
    sl = model.slices()
    x = np.zeros((model.nx, points))
    x[sl["s"]] = s
    x[sl["v"]] = v
    x[sl["i"]] = current
    return Solution(
        model,
        "flat_out",
        t,
        x,
        volts,
        model.p0,
        None,
        None,
        {},
        brake if train.brake_max_force_N > 0 else None,
    )


def _sigma_m(sol: Solution, rest_speed_mps: float) -> np.ndarray:
    """The pseudo-distance along a trajectory, ``integral(sqrt(v^2 + v_eps^2) dt)``."""
    w = np.sqrt(np.asarray(sol.speed_mps) ** 2 + rest_speed_mps**2)
    return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(sol.time_s))])


def _guess_along(tr: Any, warm: Solution, rest_speed_mps: float) -> np.ndarray:
    """The warm start on a distance-mode grid, by its pseudo-distance."""
    sigma = _sigma_m(warm, rest_speed_mps)
    at = tr.t_points * sigma[-1] / tr.t_points[-1]
    states = np.vstack([np.interp(at, sigma, row) for row in warm.states])
    times = np.interp(at, sigma, warm.time_s)
    av = tr.t_voltage * sigma[-1] / tr.t_points[-1]
    volts = np.interp(av, sigma, warm.voltage_V)
    if tr.problem.voltage_offset_V is not None:
        offset = ca.Function("offset", [tr.problem.x], [tr.problem.voltage_offset_V])
        at_v = np.vstack([np.interp(av, sigma, row) for row in warm.states])
        volts = volts - np.array(offset.map(len(av))(at_v)).ravel()
    brake = None if warm.brake_N is None else np.interp(av, sigma, warm.brake_N)
    return tr.guess(states, volts, brake, np.full(tr.n_segments, sigma[-1] / tr.t_points[-1]), times)


def _guess_on_grid(tr: Any, warm: Solution, duration_s: float) -> np.ndarray:
    t = tr.t_points * duration_s / tr.t_points[-1]
    states = np.vstack([np.interp(t, warm.time_s, row) for row in warm.states])
    tv = tr.t_voltage * duration_s / tr.t_points[-1]
    volts = np.interp(tv, warm.time_s, warm.voltage_V)
    brake = None if warm.brake_N is None else np.interp(tv[: tr.n_int], warm.time_s, warm.brake_N)
    n_seg = tr.n_segments
    return tr.guess(states, volts, brake, np.full(n_seg, duration_s / tr.t_points[-1]))


# ---------------------------------------------------------------------- solving
@dataclass
class EcoResult:
    """The optimum, its round trip and its summary; ``columns``: the ``eco.csv`` table of
    the round trip (:func:`trajectory_columns`), ``frame``: the same as a DataFrame (pandas
    is imported only when it is asked for)."""

    nlp: Solution
    roundtrip: Solution
    summary: dict[str, Any]
    columns: dict[str, np.ndarray]

    @functools.cached_property
    def frame(self) -> Any:
        """The ``eco.csv`` table as a pandas DataFrame."""
        import pandas as pd

        return pd.DataFrame(self.columns)


@dataclass(frozen=True)
class MinimumTime:
    """The minimum-time optimum an eco run with a time reserve starts from: the NLP's
    trajectory at every state column (as :func:`_nlp_solution` gives it) and its figures.

    :func:`solve_minimum_time` computes it, and :func:`solve_eco` takes it (``minimum``),
    so that the runs at several reserves share one minimum-time solve; it holds plain
    arrays, so it pickles (a Dask task's result) and is kept as ``.npz``
    (:meth:`arrays`)."""

    time_s: np.ndarray
    states: np.ndarray
    voltage_V: np.ndarray
    brake_N: np.ndarray | None
    minimum_time_s: float
    ipopt_iterations: int
    build_time_s: float
    solve_time_s: float

    @classmethod
    def of(cls, model: TrainModel, tr: Any, res: NlpResult) -> MinimumTime:
        """The record of a solved minimum-time transcription."""
        nlp = _nlp_solution(model, tr, res)
        return cls(
            np.asarray(nlp.time_s),
            np.asarray(nlp.states),
            np.asarray(nlp.voltage_V),
            None if nlp.brake_N is None else np.asarray(nlp.brake_N),
            float(res.time_s[-1]),
            int(res.iterations),
            float(tr.build_time_s),
            float(tr.solve_time_s),
        )

    def solution(self, model: TrainModel) -> Solution:
        """The optimum's trajectory on ``model``, the eco problem's first guess."""
        if self.states.shape[0] != model.nx:
            raise SettingsError(
                f"the minimum-time optimum has {self.states.shape[0]} states, "
                f"the model of {model.train.name!r} {model.nx}"
            )
        return Solution(
            model, "eco", self.time_s, self.states, self.voltage_V, model.p0, None, None, {}, self.brake_N
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """Every field as an array (``numpy.savez``'s keywords; :meth:`from_arrays` reads them)."""
        out = {k: np.asarray(getattr(self, k)) for k in self.__dataclass_fields__ if k != "brake_N"}
        if self.brake_N is not None:
            out["brake_N"] = self.brake_N
        return out

    @classmethod
    def from_arrays(cls, arrays: Any) -> MinimumTime:
        """The record :meth:`arrays` wrote (a mapping of name to array, as ``numpy.load`` gives)."""
        return cls(
            np.asarray(arrays["time_s"]),
            np.asarray(arrays["states"]),
            np.asarray(arrays["voltage_V"]),
            np.asarray(arrays["brake_N"]) if "brake_N" in arrays else None,
            float(arrays["minimum_time_s"]),
            int(arrays["ipopt_iterations"]),
            float(arrays["build_time_s"]),
            float(arrays["solve_time_s"]),
        )


def solve_minimum_time(model: TrainModel, settings: EcoSettings) -> MinimumTime:
    """The minimum-time optimum as :func:`solve_eco` solves it before an eco run with a
    time reserve: from the quasi-static flat-out run, on its grid, without refinement."""
    flat = flat_out_run(model, settings.limit_width_m)
    tr, res = _minimum_time(model, settings, quasi_static(model, flat))
    return MinimumTime.of(model, tr, res)


def _minimum_time(model: TrainModel, settings: EcoSettings, warm: Solution) -> tuple[Any, NlpResult]:
    """The minimum-time NLP on the grid of ``warm`` (the quasi-static flat-out run), solved
    from it: its transcription and optimum."""
    t_guess = float(warm.time_s[-1])
    return _solve(minimum_time_problem(model, settings, t_guess), warm, t_guess, settings)


def graded_lengths(
    length_m: float, interval_m: float, levels: int, start: bool = True, end: bool = True
) -> np.ndarray:
    """Interval lengths over ``length_m``: about ``interval_m``, halved ``levels`` times
    towards the start and the end (two intervals of each length), where the run starts
    from and stops at rest and the speed bends fastest along sigma."""
    half = np.repeat(interval_m / 2.0 ** np.arange(levels, 0, -1), 2)
    head = half if start else half[:0]
    tail = half[::-1] if end else half[:0]
    middle_m = length_m - head.sum() - tail.sum()
    if middle_m <= 0.0:  # too short to grade
        n = max(int(np.ceil(length_m / interval_m)), 1)
        return np.full(n, length_m / n)
    n = max(int(np.ceil(middle_m / interval_m)), 1)
    return np.concatenate([head, np.full(n, middle_m / n), tail])


TRACK_NODE_GAP = 0.05
"""Nodes at gradient and curvature changes are pinned no closer than this fraction of the
nominal interval to another node (closer changes share the interval)."""


def _track_changes_m(ocp: TrainOcp) -> list[float]:
    """Chainages where the gradient or the curvature's law changes (the steps of the
    route's piecewise profiles, each smoothed over ``Route.smoothing_length_m`` around
    it), for a train of one body (where they are felt); none for a longer model."""
    model = ocp.model
    if len(model.train.bodies) != 1:
        return []
    route = model.route
    points = {p for p, _ in route.gradients} | {c[0] for c in route.curvatures}
    return sorted(points - {0.0})


def _grid_at_limits(
    ocp: TrainOcp,
    front_m: np.ndarray,
    sigma_m: np.ndarray,
    interval_m: float,
    levels: int,
    passing_m: Sequence[float] = (),
) -> tuple[np.ndarray, list[int], list[float]]:
    """A grid along sigma with a node where the front reaches each change of the speed
    limit (a lower limit's start; a higher limit's start plus the train's length) and
    where the train reaches each change of gradient or curvature, placed by the warm
    start's sigma there and pinned by an event (each segment has its own length factor):
    the limit and the track's profile are then smooth within every interval (collocation
    across a step of the gradient integrates it at the Radau points only: on
    ``CH_Stadelhofen_Altstetten``, whose gradient changes every 10 m in places, that cost
    up to 8e-4 of the energy per 97 m interval), and the constraint at a limit's node
    holds at the very chainage. The front's timing points (``passing_m``) get a node
    each, first, whatever their distance to the others. Limit changes within ``2 interval_m`` of the ends or of
    the previous limit node are left to the smoothed limit; track changes within the
    graded stretches at the ends, or within :data:`TRACK_NODE_GAP` ``interval_m`` of
    another node, are left inside an interval. The intervals' lengths, the nodes (in
    intervals from the start) and their chainages."""
    train, route = ocp.model.train, ocp.model.route
    length = float(sum(v.length_m for v in train.vehicles))
    pieces = sorted(route.speed_limits_mps)
    changes = [
        start if after < before else start + length
        for (_, before), (start, after) in itertools.pairwise(pieces)
        if after != before
    ]
    total = float(sigma_m[-1])
    gap = TRACK_NODE_GAP * interval_m
    cuts = [(float(np.interp(c, front_m, sigma_m)), float(c)) for c in passing_m]
    last = 0.0
    for c in sorted(changes):
        at = float(np.interp(c, front_m, sigma_m))
        clear = all(abs(at - other) >= gap for other, _ in cuts)
        if clear and at - last >= 2.0 * interval_m and total - at >= 2.0 * interval_m:
            cuts.append((at, c))
            last = at
    graded_m = 2.0 * interval_m * (1.0 - 0.5**levels)  # the halved intervals at each end
    for c in _track_changes_m(ocp):
        at = float(np.interp(c, front_m, sigma_m))
        if not graded_m + gap <= at <= total - graded_m - gap:
            continue
        if all(abs(at - other) >= gap for other, _ in cuts):
            cuts.append((at, c))
    cuts.sort()
    bounds = [0.0, *(at for at, _ in cuts), total]
    # the ends graded towards the stops, every stretch between two nodes in equal intervals
    parts, nodes = [], []
    for n, (a, b) in enumerate(itertools.pairwise(bounds)):
        parts.append(graded_lengths(b - a, interval_m, levels, start=n == 0, end=n == len(bounds) - 2))
        nodes.append(sum(len(p) for p in parts))
    return np.concatenate(parts), nodes[:-1], [c for _, c in cuts]


def _pin_passing(
    ocp: TrainOcp, passing: Sequence[PassingPoint], nodes: np.ndarray, warm_nodes: np.ndarray, warm: Solution
) -> TrainOcp:
    """``ocp`` with an event at each passing point, pinned to the grid node nearest to where
    the warm start passes it (``nodes``: the grid's node coordinates, ``warm_nodes``: the
    same coordinate along the warm start, time or sigma)."""
    if not passing:
        return ocp
    ocp = ocp.copy()
    front = ocp.model.train.front_index
    front_m = np.asarray(warm.positions_m[front])
    taken: set[int] = set()
    for point in passing:
        at = float(np.interp(point.position_m, front_m, warm_nodes))
        k = int(np.clip(np.argmin(np.abs(nodes - at)), 1, len(nodes) - 2))
        while k in taken and k < len(nodes) - 2:
            k += 1
        if k in taken:
            raise SettingsError(f"the grid is too coarse for a timing point at {point.position_m:.6g} m")
        taken.add(k)
        ocp.at_position(
            point.position_m,
            after_intervals=k,
            time_s=point.time_window_s,
            speed_mps=point.speed_mps,
            body=front,
        )
    return ocp


COARSE_GRID_SHARE = 0.5
"""The coarse first grid (:attr:`EcoSettings.refine_from_m`) is used where it plans at most
this share of the intervals that ``interval_m`` plans: on long plain lines, where the
uniform intervals make the grid. Where the nodes pinned at track changes make it, the
coarse grid keeps most of them, and the refinement adds back what it dropped in more
iterations (seven TTOBench pairs at a 10 % reserve, CPU from 1000 m against 200 m: the
48.5 km `00_reference` and `00_var_gradient_minusplus_6`, 77-78 against 262-264 intervals
planned, 0.45 and 0.38 times; `CH_Fribourg_Bern`, `CN_Songjiazhuang_Yizhuang`,
`SE_Vasteras_Kolback`, `00_var_speed_limit_wind` and `CH_StGallen_Wil`, 0.62-0.76 times
the intervals, 1.31, 1.15, 1.23, 0.89 and 1.04 times; `docs/performance.md`, "The eco run
from a coarse grid")."""
WARM_IPOPT: dict[str, Any] = {"mu_init": 1e-9, "warm_start_init_point": True}
"""Ipopt's settings for a refinement round, started from the previous round's optimum
(:meth:`~rail_ocp.ocp.transcription.Transcription.start_from`), with
:data:`WARM_IPOPT_OPTIONS`. Iterations of the three rounds (one process, the same machine),
on ``00_var_speed_limit_100`` with the VIRM6 at 1541 s, and on ``00_var_speed_limit_wind``
with the FLIRT at a 10 % reserve: from scratch (``mu_init`` 0.1) 43, 45, 47 and 32, 36, 40;
warm, ``mu_init`` 1e-9 and every push 1e-9: 16, 10, 9 and 30, 29, 24; with the slacks
pushed to 1e-4: 10, 10, 9 and 25, 22, 20 (1e-5: 14, 10, 9 and 26, 25, 20; everything at
1e-3: 11, 12, 10 and 24, 25, 23; ``mu_init`` 1e-7: 14, 15, 18 and 26, 22, 18; 1e-6 on
the first line: 23, 26, 20). The energies agree to 1e-7 (373.99125, 72.34529 kWh)."""
WARM_IPOPT_OPTIONS: dict[str, Any] = {
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-4,
    "warm_start_slack_bound_frac": 1e-4,
    "warm_start_mult_bound_push": 1e-9,
}
"""Ipopt's raw options for it: the variables are pushed inside their bounds by little, the
inequalities' slacks by more (the refined intervals' constraints start violated, and slacks
at 1e-9 cut the first steps to 1e-3 of their length)."""


def _ipopt_settings(model: TrainModel, settings: EcoSettings, warm: bool) -> IpoptSettings:
    """Ipopt's settings for a solve of ``model``: from scratch, or started from an optimum's
    primal-dual point (``warm``, :data:`WARM_IPOPT`)."""
    from rail_ocp.ocp.defaults import resolve_ipopt

    ipopt = resolve_ipopt(settings.ipopt, model)
    if model.train.links:
        pivtol = {"mumps_pivtol": settings.coupled_mumps_pivtol}
        ipopt = replace(ipopt, mu_init=settings.coupled_mu_init, options=pivtol | ipopt.options)
    if warm:
        ipopt = replace(ipopt, **WARM_IPOPT, options=WARM_IPOPT_OPTIONS | ipopt.options)
    return ipopt


def _solve(
    ocp: TrainOcp,
    warm: Solution,
    nominal_s: float,
    settings: EcoSettings,
    passing: Sequence[PassingPoint] = (),
    grid: tuple[np.ndarray, list[int], list[float]] | None = None,
    start: tuple[Any, NlpResult] | None = None,
    coarse_m: float | None = None,
) -> tuple[Any, NlpResult]:
    """Transcribe ``ocp`` on its grid and solve it from ``warm``. In distance mode
    ``grid`` (the intervals' lengths, the pinned nodes and their chainages, as
    :func:`_grid_at_limits` returns them) replaces the grid planned from ``warm``;
    ``start`` (a transcription on a coarser grid and its optimum) replaces ``warm`` as
    the starting point by its primal-dual point, and Ipopt starts from it
    (:data:`WARM_IPOPT`). ``coarse_m``: a nominal interval for the planned grid instead,
    where that grid has at most :data:`COARSE_GRID_SHARE` of the intervals."""
    ocp.scale_states_like(warm)
    ipopt = _ipopt_settings(ocp.model, settings, warm=start is not None)
    if ocp.in_distance:
        sigma = _sigma_m(warm, settings.rest_speed_mps)
        length_m = float(sigma[-1])
        interval_m = min(settings.interval_m, length_m / settings.min_intervals)
        front = np.asarray(warm.positions_m[ocp.model.train.front_index])
        planned = grid is None
        if planned:
            passing_m = [p.position_m for p in passing]
            grid = _grid_at_limits(ocp, front, sigma, interval_m, settings.end_refinement, passing_m)
            if coarse_m is not None:
                coarse_m = min(coarse_m, length_m / settings.min_intervals)
                coarse = _grid_at_limits(ocp, front, sigma, coarse_m, settings.end_refinement, passing_m)
                if len(coarse[0]) <= COARSE_GRID_SHARE * len(grid[0]):
                    grid, interval_m = coarse, coarse_m
        lengths, nodes, chainages = grid
        tr_grid = grid
        # the timing points' nodes carry their windows
        windows = {float(p.position_m): (p.time_window_s, p.speed_mps) for p in passing}
        front_index = ocp.model.train.front_index
        for node, chainage in zip(nodes, chainages, strict=True):
            time_s, speed_mps = windows.get(chainage, (None, None))
            ocp.at_position(
                chainage, after_intervals=node, time_s=time_s, speed_mps=speed_mps, body=front_index
            )
        n = len(lengths)
        tr = transcribe(
            ocp, n, length_m / n, settings.degree, ipopt, settings.controls, interval_lengths=lengths
        )
        tr.grid = tr_grid
        tr.nominal_interval_m = interval_m if planned else None  # the planned grid's, before its halvings
        if start is None:
            w0 = _guess_along(tr, warm, settings.rest_speed_mps)
        else:
            w0, lam_w0, lam_g0 = tr.start_from(*start)
    else:
        n = max(int(np.ceil(nominal_s / settings.interval_s)), 4)
        nodes = np.arange(n + 1) * warm.time_s[-1] / n
        ocp = _pin_passing(ocp, passing, nodes, np.asarray(warm.time_s), warm)
        tr = transcribe(ocp, n, nominal_s / n, settings.degree, ipopt)
        w0 = _guess_on_grid(tr, warm, warm.time_s[-1])
    t0 = time.perf_counter()
    if start is None:
        res = tr.solve(w0, tr.bounds(), where=f" on {ocp.model.route.name}")
    else:
        res = tr.solve(w0, tr.bounds(), where=f" on {ocp.model.route.name}", lam_w0=lam_w0, lam_g0=lam_g0)
    tr.solve_time_s = time.perf_counter() - t0
    return tr, res


def _column_controls(tr: Any, values: np.ndarray | None) -> np.ndarray | None:
    """A control at every state column (the first column takes the first point's)."""
    if values is None:
        return None
    per_point = values if tr.pointwise else np.repeat(values[: tr.n_int], tr.d)
    return np.concatenate([per_point[:1], per_point])


def _nlp_solution(model: TrainModel, tr: Any, res: NlpResult) -> Solution:
    """The NLP's trajectory at every state column (interval starts and Radau points)."""
    volts = res.column_voltage_V
    brake = _column_controls(tr, res.brake_N)
    return Solution(model, "eco", res.column_time_s, res.states, volts, model.p0, None, None, {}, brake)


def _quadrature_weights_s(tr: Any, res: NlpResult, problem: TrainOcp) -> np.ndarray:
    """The NLP's own quadrature in time at every state column: ``integral(y dt)`` is
    ``weights @ y`` (Radau weights times each interval's length, over ``w(v)`` in
    distance mode; 0 at the first column)."""
    _, _, b_vec = _collocation(tr.d)
    h_k = tr.h_k * res.time_factors[tr.interval_factor_index]
    weights = (h_k[:, None] * b_vec[None, :]).ravel()
    if tr.distance:
        v = res.states[problem.speed_index, 1:]
        weights = weights / np.sqrt(v * v + problem.rest_speed_mps**2)
    return np.concatenate([[0.0], weights])


def _stretched(sol: Solution, duration_s: float) -> Solution:
    """``sol`` slowed uniformly to take ``duration_s``: the same path, speeds and currents
    scaled down (a guess below every speed limit if ``sol`` is)."""
    model = sol.model
    sl = model.slices()
    k = duration_s / sol.time_s[-1]
    x = sol.states.copy()
    x[sl["v"]] /= k
    x[sl["i"]] /= k
    brake = None if sol.brake_N is None else sol.brake_N / k**2
    return Solution(model, "eco", sol.time_s * k, x, sol.voltage_V / k, sol.p, None, None, {}, brake)


def _flows(model: TrainModel, settings: EcoSettings) -> ca.Function:
    """Power flows, the electric force and the speed limit as a function of (x, V, B), built
    once per model, mode and limit width (an eco run reads it twice per refinement round)."""
    key = ("eco_flows", settings.independent, settings.limit_width_m)
    return per_model_cache(model, key, lambda: _build_flows(model, settings))


def _build_flows(model: TrainModel, settings: EcoSettings) -> ca.Function:
    ocp = TrainOcp(model)
    terms = energy_terms(ocp, SMOOTH_MIN_W if settings.independent == "time" else 0.0)
    length = float(sum(v.length_m for v in model.train.vehicles))
    limit = speed_limit_expr(model.route.speed_limits_mps, length, ocp.front_m, settings.limit_width_m)
    force = ca.SX(0)
    for m_i, motor in enumerate(model.train.motors):
        radius_m = 0.5 * motor.wheel_diameter_m
        force += 2.0 * motor.torque_Nm_per_A * motor.count / radius_m * ocp.x[ocp.current_rows[m_i]]
    names = ["drawn_W", "regen_W", "terminal_W", "brake_W", "regen_brake_W"]
    outs = [terms[n] for n in names] + [force, limit, ocp.speed_mps, ocp.front_m]
    return ca.Function("flows", [ocp.x, ocp.voltage_V, ocp.brake_N], [ca.vertcat(*outs)])


def trajectory_table(model: TrainModel, sol: Solution, settings: EcoSettings) -> Any:
    """The ``eco.csv`` table of a trajectory (one row per sample of ``sol``), a DataFrame."""
    import pandas as pd

    return pd.DataFrame(trajectory_columns(model, sol, settings))


def trajectory_columns(model: TrainModel, sol: Solution, settings: EcoSettings) -> dict[str, np.ndarray]:
    """The columns of :func:`trajectory_table`, as NumPy arrays."""
    brake = np.zeros_like(sol.time_s) if sol.brake_N is None else np.asarray(sol.brake_N)
    f = np.array(_flows(model, settings).map(len(sol.time_s))(sol.states[: model.nx], sol.voltage_V, brake))
    drawn, regen, _, _, _, force, limit, speed, front = f
    net_W = drawn - regen
    lim = model.train.limits
    if lim is not None and lim.regen_force_max_N > 0:
        regen_N = np.minimum(
            brake, np.minimum(lim.regen_force_max_N, lim.regen_power_max_W / np.maximum(speed, 1e-6))
        )
    else:
        regen_N = np.zeros_like(brake)
    energy_J = np.concatenate([[0.0], np.cumsum(0.5 * (net_W[1:] + net_W[:-1]) * np.diff(sol.time_s))])
    return {
        "time_s": np.asarray(sol.time_s, dtype=float),
        "position_m": front,
        "speed_mps": speed,
        "speed_limit_mps": limit,
        "electric_force_N": force - regen_N,
        "friction_brake_force_N": brake - regen_N,
        "power_W": net_W,
        "energy_kWh": energy_J / J_PER_KWH,
    } | {
        f"coupler_{name}_N": row
        for name, row in zip(model.coupler_names, _coupler_rows(model, sol), strict=True)
    }


def _coupler_rows(model: TrainModel, sol: Solution) -> np.ndarray:
    return coupler_forces_N(model, sol) if model.coupler_names else np.zeros((0, len(sol.time_s)))


def energy_balance(
    model: TrainModel, sol: Solution, settings: EcoSettings, weights_s: np.ndarray | None = None
) -> dict[str, float]:
    """Energies along a trajectory, in kWh: drawn from the supply for traction, regenerated,
    the net, at the rim, lost in the motors and the drive, dissipated by the friction
    brake, and the change of kinetic energy. ``weights_s``: the quadrature in time at the
    samples (the NLP's own); default the trapezoidal rule."""
    brake = np.zeros_like(sol.time_s) if sol.brake_N is None else np.asarray(sol.brake_N)
    f = np.array(_flows(model, settings).map(len(sol.time_s))(sol.states[: model.nx], sol.voltage_V, brake))
    drawn, regen, _, brake_W, regen_brake_W, force, _, speed, _ = f
    t = sol.time_s

    def _integral(_: np.ndarray, y: np.ndarray) -> float:
        return float(np.trapezoid(y, t) if weights_s is None else weights_s @ y)

    wheel = _integral(t, force * speed)
    kinetic = 0.5 * model.train.mass_kg * (speed[-1] ** 2 - speed[0] ** 2)
    out = {
        "drawn_kWh": _integral(t, drawn),
        "regenerated_kWh": _integral(t, regen),
        "net_kWh": _integral(t, drawn - regen),
        "traction_at_wheel_kWh": wheel,
        "traction_losses_kWh": _integral(t, drawn) - wheel,
        "regenerative_braking_at_wheel_kWh": _integral(t, regen_brake_W),
        "friction_braked_kWh": _integral(t, brake_W - regen_brake_W),
        "kinetic_change_kWh": kinetic,
    }
    return {k: v / J_PER_KWH for k, v in out.items()}


ROUNDTRIP_SHORT_M = 1.0
"""The round trip is compared with the NLP up to this distance before the finish, plus
:data:`ROUNDTRIP_SHORT_FRACTION` of the run: the NLP stops at the finish, and the replay,
which stops within a few 1e-5 of the run's length of it, may stop short (0.3 m short of
48.5 km on ``00_var_speed_limit_100``)."""

ROUNDTRIP_SHORT_FRACTION = 1e-4

SAMPLES_PER_CELL = 4
"""Output samples of the replay in each control cell (between the NLP's nodes)."""


def _control_cells_s(tr: Any, res: NlpResult) -> np.ndarray:
    """The times that bound the NLP's controls, read as piecewise constant: in each
    interval, one cell per collocation point, of the length of its quadrature weight (the
    point lies in its cell), timed by the collocation polynomial of the time."""
    tau, _, b_vec = _collocation(tr.d)
    edges = np.cumsum(b_vec)
    lagrange = np.ones((tr.d + 1, tr.d))
    for r in range(tr.d + 1):
        for q in range(tr.d + 1):
            if q != r:
                lagrange[r] *= (edges - tau[q]) / (tau[r] - tau[q])
    cols = res.column_time_s
    idx = tr.d * np.arange(tr.n_int)[:, None] + np.arange(tr.d + 1)[None, :]
    return np.concatenate([[0.0], (cols[idx] @ lagrange).ravel()])


def _replay_cells(
    model: TrainModel, tr: Any, res: NlpResult, nlp: Solution, output: IntegratorSettings | None
) -> tuple[ca.Function, np.ndarray, np.ndarray, Any]:
    """The replay's pieces: a function ``step(x0, p)`` that integrates one control cell
    (:data:`SAMPLES_PER_CELL` samples of ``[x, net energy J(, time s)]``), the parameters of
    every cell (columns), the cells' bounds (time, or sigma in distance mode) and the
    voltage offset (a function of the state, or None)."""
    from rail_ocp.simulate.integrate import resolved

    settings = resolved(output or IntegratorSettings(), model)
    ocp = TrainOcp(model)
    terms = energy_terms(ocp, 0.0 if tr.distance else SMOOTH_MIN_W)  # as the NLP credits it
    nx = model.nx
    # one cell in its own time tau in [0, 1] (the cell's length a parameter), the net energy
    # drawn a last state; CVODES starts afresh in every cell, at the controls' jumps
    along = tr.distance
    xe, h_s = ca.SX.sym("xe", nx + 1 + along), ca.SX.sym("h_s")
    flows = ca.Function(
        "flows",
        [ocp.x, ocp.voltage_V, ocp.brake_N, ocp.p],
        [
            ca.vertcat(
                model.ode_with_brake(ocp.x, ocp.voltage_V, ocp.brake_N, ocp.p),
                terms["drawn_W"] - terms["regen_W"],
            )
        ],
    )
    u_sym = ca.vertcat(ocp.voltage_V, ocp.brake_N)
    # with a drive voltage, the control is u and the voltage u + offset(x), as in the NLP
    offset = tr.problem.voltage_offset_V
    offset_fn = None if offset is None else ca.Function("offset", [tr.problem.x], [offset])
    voltage_V = ocp.voltage_V if offset_fn is None else ocp.voltage_V + offset_fn(xe[:nx])
    rates = flows(xe[:nx], voltage_V, ocp.brake_N, ocp.p)
    if along:  # [x, energy, time] along sigma
        per_w = 1.0 / ca.sqrt(xe[tr.problem.speed_index] ** 2 + tr.problem.rest_speed_mps**2)
        rates = ca.vertcat(rates, 1.0) * per_w
    dae = {"x": xe, "p": ca.vertcat(ocp.p, u_sym, h_s), "ode": h_s * rates}
    # BDF: the motor's current is stiff (L / R of a TTOBench train: 0.05 s)
    opts = {
        "abstol": max(settings.atol, 1e-8),
        "reltol": min(settings.rtol, 1e-6),
        "max_num_steps": 500000,
        "linear_multistep_method": "bdf",
    }
    frac = np.arange(1, SAMPLES_PER_CELL + 1) / SAMPLES_PER_CELL
    cell = ca.integrator("replay_cell", "cvodes", dae, 0.0, frac, opts)
    x0, pu = ca.MX.sym("x0", nx + 1 + along), ca.MX.sym("pu", ocp.p.numel() + 3)
    xs = cell(x0=x0, p=pu)["xf"]
    step = ca.Function("replay_step", [x0, pu], [xs[:, -1], ca.vec(xs)])
    if along:
        _, _, b_vec = _collocation(tr.d)
        h_k = tr.h_k * res.time_factors[tr.interval_factor_index]
        cells = np.concatenate([[0.0], np.cumsum((h_k[:, None] * b_vec[None, :]).ravel())])
    else:
        cells = _control_cells_s(tr, res)
    n_cells = len(cells) - 1
    volts = _column_controls(tr, res.voltage_V)[1:]
    brake = np.zeros(n_cells) if nlp.brake_N is None else nlp.brake_N[1:]
    params = np.vstack([np.repeat(model.p0[:, None], n_cells, axis=1), volts, brake, np.diff(cells)])
    return step, params, cells, offset_fn


def _replay(
    model: TrainModel, tr: Any, res: NlpResult, nlp: Solution, output: IntegratorSettings | None
) -> tuple[Solution, np.ndarray]:
    """The NLP's controls, piecewise constant on their cells, replayed by CVODES in one
    call, with the net energy drawn as a quadrature: the trajectory,
    :data:`SAMPLES_PER_CELL` samples a cell, and the cumulative net energy (J) at each
    sample. In time mode the cells are times (:func:`_control_cells_s`); in distance mode
    they are stretches of sigma (each collocation point's quadrature weight times its
    interval's length), and the replay integrates the train's equations along sigma
    (``dx/dsigma = f / w``, ``dt/dsigma = 1 / w``, exactly the equations in time), so that
    every control acts where the NLP put it along the track, not when: a replay in time
    drifts from the NLP's positions by the collocation error and holds a control a few
    metres too long or short."""
    step, params, cells, offset_fn = _replay_cells(model, tr, res, nlp, output)
    nx, along, n_cells = model.nx, tr.distance, params.shape[1]
    try:
        _, samples = step.mapaccum(n_cells)(np.append(model.initial_state(), [0.0] * (1 + along)), params)
    except RuntimeError as exc:
        raise SimulationError(f"CVODES failed in the round trip: {str(exc).splitlines()[-1]}") from None
    samples = np.array(samples).reshape(nx + 1 + along, -1, order="F")
    frac = np.arange(1, SAMPLES_PER_CELL + 1) / SAMPLES_PER_CELL
    grid = samples[-1] if along else (cells[:-1, None] + np.diff(cells)[:, None] * frac[None, :]).ravel()
    volts = np.repeat(params[-3], SAMPLES_PER_CELL)
    brake = np.repeat(params[-2], SAMPLES_PER_CELL)
    if offset_fn is not None:
        volts = volts + np.array(offset_fn.map(volts.size)(samples[:nx])).ravel()
    x = np.hstack([model.initial_state()[:, None], samples[:nx]])
    energy_J = np.concatenate([[0.0], samples[nx]])
    sol = Solution(
        model,
        "forward",
        np.concatenate([[0.0], grid]),
        x,
        np.concatenate([volts[:1], volts]),
        model.p0,
        None,
        float(grid[-1]),
        {},
        None if nlp.brake_N is None else np.concatenate([brake[:1], brake]),
    )
    return sol, energy_J


def interval_defects(
    model: TrainModel,
    tr: Any,
    res: NlpResult,
    nlp: Solution,
    weights_s: np.ndarray,
    net_W: np.ndarray,
    output: IntegratorSettings | None = None,
) -> dict[str, np.ndarray]:
    """The NLP's own error per interval: each interval integrated by CVODES from the
    NLP's state at its start with the NLP's controls (as the round trip holds them), less
    the NLP's state, time and net energy (its quadrature) at the interval's end. Keys
    ``time_s``, ``energy_J``, ``speed_mps``, ``position_m`` (the reference body), one
    value per interval. In distance mode only."""
    step, params, _, _ = _replay_cells(model, tr, res, nlp, output)
    d, nx, n = tr.d, model.nx, tr.n_int
    x0 = ca.MX.sym("x0", step.size1_in(0))
    pk = ca.MX.sym("pk", params.shape[0], d)
    x = x0
    for j in range(d):
        x = step(x, pk[:, j])[0]
    interval = ca.Function("interval", [x0, pk], [x])
    energy_J = np.concatenate([[0.0], np.cumsum(weights_s[1:] * net_W[1:])])
    starts = np.arange(n) * d
    begin = np.vstack([res.states[:nx, starts], energy_J[starts], nlp.time_s[starts]])
    try:  # the cells of interval k are the columns k d ... k d + d - 1 of params
        end = np.array(interval.map(n)(begin, params))
    except RuntimeError as exc:
        raise SimulationError(f"CVODES failed in the defect check: {str(exc).splitlines()[-1]}") from None
    ends = starts + d
    return {
        "time_s": end[-1] - nlp.time_s[ends],
        "energy_J": end[nx] - energy_J[ends],
        "speed_mps": end[tr.problem.speed_index] - res.states[tr.problem.speed_index, ends],
        "position_m": end[0] - res.states[0, ends],
    }


def _at_position(sol: Solution, values: np.ndarray, position_m: float) -> tuple[float, float]:
    """Time and ``values`` where the finish body first reaches ``position_m`` (linear)."""
    body, _ = finish_point(sol.model)
    pos = np.asarray(sol.positions_m[body])
    k = int(np.argmax(pos >= position_m))
    if pos[k] < position_m or k == 0:
        raise SimulationError(
            f"the round trip did not reach {position_m:.1f} m (it stopped at {pos[-1]:.1f} m)"
        )
    w = (position_m - pos[k - 1]) / (pos[k] - pos[k - 1])
    return (
        float(sol.time_s[k - 1] + w * (sol.time_s[k] - sol.time_s[k - 1])),
        float(values[k - 1] + w * (values[k] - values[k - 1])),
    )


def _round_trip(
    model: TrainModel,
    tr: Any,
    res: NlpResult,
    nlp: Solution,
    weights_s: np.ndarray,
    net_W: np.ndarray,
    output: IntegratorSettings | None,
) -> tuple[Solution, dict[str, Any], np.ndarray]:
    """The replay (:func:`_replay`) compared with the NLP at the last node of the NLP's
    grid at least :data:`ROUNDTRIP_SHORT_M` before the finish: arrival times, and net
    energies (the replay's quadrature, the NLP's own quadrature up to that node).

    Only at a node is the NLP's cumulative quadrature the energy up to a known point: its
    sum up to a Radau point inside an interval counts that point's whole weight (the
    cell of the replay, which ends beyond the point). Interpolated between the columns it
    was off by up to a cell's energy: 0.2 % of the net on ``CH_Stadelhofen_Altstetten``
    with the KISS, braking at 5 MW into the finish."""
    rt, energy_J = _replay(model, tr, res, nlp, output)
    body, finish_m = finish_point(model)
    pos_nlp = np.asarray(nlp.positions_m[body])
    short_m = ROUNDTRIP_SHORT_M + ROUNDTRIP_SHORT_FRACTION * abs(finish_m - float(pos_nlp[0]))
    reached_m = float(np.max(rt.positions_m[body]))
    # a replay that stops short of that point is compared where it stopped, and says so
    at = min(finish_m - short_m, reached_m - 1e-6)
    node = np.arange(tr.d, pos_nlp.size, tr.d)
    node = node[pos_nlp[node] <= at]
    if node.size == 0:
        raise SimulationError(
            f"the round trip did not reach the NLP's first node (it stopped at {reached_m:.1f} m)"
        )
    col = int(node[-1])
    short_m = finish_m - float(pos_nlp[col])
    t_rt, e_rt = _at_position(rt, energy_J, float(pos_nlp[col]))
    t_nlp, e_nlp = float(nlp.time_s[col]), float(np.sum(weights_s[: col + 1] * net_W[: col + 1]))
    return (
        rt,
        {
            "compared_up_to_m": short_m,
            "arrival_time_s": t_rt,
            "nlp_arrival_time_s": t_nlp,
            "energy_kWh": e_rt / J_PER_KWH,
            "nlp_energy_kWh": e_nlp / J_PER_KWH,
            "arrival_time_difference": t_rt / t_nlp - 1.0,
            "energy_difference": e_rt / e_nlp - 1.0 if e_nlp else None,
            "final_position_m": float(rt.positions_m[finish_point(model)[0]][-1]),
        },
        energy_J,
    )


def _refine(
    model: TrainModel,
    tr: Any,
    res: NlpResult,
    declare: Any,
    settings: EcoSettings,
    passing: Sequence[PassingPoint],
    output: IntegratorSettings | None,
) -> tuple[Any, NlpResult, list[dict[str, Any]], tuple[Solution, np.ndarray, np.ndarray]]:
    """Mesh refinement by the NLP's own error: the intervals whose defect
    (:func:`interval_defects`) exceeds :attr:`EcoSettings.defect_tolerance` are halved
    (the pinned nodes stay where they are), and ``declare()`` is solved again on the new
    grid from the optimum, at most :attr:`EcoSettings.refinement_rounds` times. Where a
    control switches inside an interval (the brake coming on, the acceleration limit
    taking over from the power limit) the collocation polynomial cannot follow the kink,
    and those intervals carried most of the round trip's error. The last solution, one
    record per round (intervals, how many were halved, the largest defects, iterations) and
    the last solution's trajectory, quadrature weights and net power at every column."""
    rounds: list[dict[str, Any]] = []
    v_unit = max(lim for _, lim in model.route.speed_limits_mps)
    for _ in range(settings.refinement_rounds + 1):
        nlp = _nlp_solution(model, tr, res)
        weights_s = _quadrature_weights_s(tr, res, tr.problem)
        brake = np.zeros_like(nlp.time_s) if nlp.brake_N is None else nlp.brake_N
        f = np.array(_flows(model, settings).map(len(nlp.time_s))(nlp.states, nlp.voltage_V, brake))
        net_W = f[0] - f[1]
        defect = interval_defects(model, tr, res, nlp, weights_s, net_W, output)
        energy_J = max(abs(float(weights_s @ net_W)), 1.0)
        rel = np.max(
            np.abs(
                [
                    defect["energy_J"] / energy_J,
                    defect["time_s"] / float(nlp.time_s[-1]),
                    defect["speed_mps"] / v_unit,
                ]
            ),
            axis=0,
        )
        bad = rel > settings.defect_tolerance
        record = {
            "intervals": tr.n_int,
            "ipopt_iterations": res.iterations,
            "build_time_s": tr.build_time_s if rounds else 0.0,
            "solve_time_s": tr.solve_time_s if rounds else 0.0,
            "largest_defect": float(rel.max()),
            "energy_defect_sum": float(defect["energy_J"].sum() / energy_J),
            "halved": int(bad.sum()),
        }
        rounds.append(record)
        if not bad.any() or len(rounds) > settings.refinement_rounds:
            record["halved"] = 0
            break
        # an interval's defect falls at least with its length squared where the solution is
        # smooth, with its length across a switch of the controls: split by the square root
        # of the excess, at least in two, at most in eight
        excess = np.maximum(rel / settings.defect_tolerance, 1.0)
        factor = np.where(bad, np.clip(2 ** np.ceil(0.5 * np.log2(excess)), 2, 8), 1).astype(int)
        _, nodes, chainages = tr.grid
        actual = tr.h_k * res.time_factors[tr.interval_factor_index]
        first = np.concatenate([[0], np.cumsum(factor)])
        grid = (np.repeat(actual / factor, factor), [int(first[k]) for k in nodes], chainages)
        nominal_s = float(res.time_s[-1])
        start = (tr, res) if tr.pointwise else None
        tr, res = _solve(declare(), nlp, nominal_s, settings, passing, grid, start)
    return tr, res, rounds, (nlp, weights_s, net_W)


def solve_eco(
    model: TrainModel,
    settings: EcoSettings,
    trip_time_s: float | None = None,
    time_reserve: float | None = None,
    minimum_time: bool = False,
    output: IntegratorSettings | None = None,
    passing: Sequence[PassingPoint] = (),
    earliest_arrival_s: float | None = None,
    minimum: MinimumTime | None = None,
) -> EcoResult:
    """The minimum running time and/or the energy-optimal run, with its round trip.

    Parameters
    ----------
    model
        The train on its route, without yaw states.
    settings
        The grid and the solver.
    trip_time_s
        Arrive no later than this (s).
    time_reserve
        Or: arrive within ``(1 + time_reserve)`` times the minimum running time.
    minimum_time
        Or: only the minimum running time.
    output
        The round trip's integrator settings.
    passing
        Timing points on the way (:class:`~rail_ocp.ocp.timetable.PassingPoint`: the
        front passes within a time window and speed bounds), for the energy-optimal run.
    earliest_arrival_s
        Arrive no earlier than this (s), for the energy-optimal run.
    minimum
        With ``time_reserve``: the minimum-time optimum of this model and these settings
        (:func:`solve_minimum_time`), used instead of solving it again; the summary's
        ``minimum_time_*``, ``build_time_s`` and ``solve_time_s`` count its solve as if it
        had been solved here, ``wall_time_s`` does not.
    """
    if minimum is not None and time_reserve is None:
        raise SettingsError("a precomputed minimum-time optimum goes with a time reserve")
    if sum(x is not None and x is not False for x in (trip_time_s, time_reserve, minimum_time or None)) != 1:
        raise SettingsError("give exactly one of a trip time, a time reserve or minimum time")
    t_start = time.perf_counter()
    flat = flat_out_run(model, settings.limit_width_m)
    summary: dict[str, Any] = {"flat_out_time_s": float(flat.time_s[-1])}
    build_s = solve_s = 0.0
    warm = quasi_static(model, flat)
    if minimum_time or time_reserve is not None:
        t_guess = float(flat.time_s[-1])
        if minimum is None:
            tr, res = _minimum_time(model, settings, warm)
            minimum = MinimumTime.of(model, tr, res)
        build_s, solve_s = minimum.build_time_s, minimum.solve_time_s
        summary["minimum_time_s"] = minimum.minimum_time_s
        summary["minimum_time_ipopt_iterations"] = minimum.ipopt_iterations
        if len(model.train.bodies) > 1:
            # from the minimum-time optimum with its deflections: 28 eco iterations with 10
            # wagons on 4 km, 36 from the slowed flat-out run's quasi-static ones
            warm = minimum.solution(model)
        # a train of one body starts from the slowed flat-out run, as with a trip time
        # (`--pareto`, `railocp eco-table`): the class 232 with 20 wagons on
        # SE_Vasteras_Kolback at 20 % found 238.81 kWh from it (round trip 5e-6, 57 s of
        # CPU) and 255.70 kWh from the minimum-time optimum (1.0 % off, 252 s)
        trip_time_s = minimum.minimum_time_s * (1.0 + (time_reserve or 0.0))
    if not minimum_time:
        assert trip_time_s is not None
        if trip_time_s < flat.time_s[-1] * 0.98:
            log.warning("trip time %.1f s is below the flat-out run's %.1f s", trip_time_s, flat.time_s[-1])
        # the kinetic energy at the top speed of the flat-out run: the energy's order
        scale_J = max(0.5 * model.train.mass_kg * float(flat.speed_mps.max()) ** 2, 1.0)
        ocp = eco_problem(model, trip_time_s, settings, scale_J, earliest_arrival_s)
        # from the slowed flat-out run or the minimum-time optimum, at a lower barrier
        first = settings
        if ocp.in_distance:
            first = replace(settings, ipopt=replace(settings.ipopt, mu_init=settings.eco_mu_init))
        # a coarse first grid where the refinement by the defect follows (_refine)
        refined = ocp.in_distance and len(model.train.bodies) == 1 and settings.refinement_rounds > 0
        coarse_m = settings.refine_from_m if refined else None
        tr, res = _solve(ocp, _stretched(warm, trip_time_s), trip_time_s, first, passing, coarse_m=coarse_m)
        if ocp.in_distance:
            summary["first_interval_m"] = tr.nominal_interval_m
        build_s, solve_s = build_s + tr.build_time_s, solve_s + tr.solve_time_s
        summary["trip_time_limit_s"] = trip_time_s

        def declare() -> TrainOcp:
            return eco_problem(model, trip_time_s, settings, scale_J, earliest_arrival_s)
    else:

        def declare() -> TrainOcp:
            return minimum_time_problem(model, settings, t_guess)

    refined: tuple[Solution, np.ndarray, np.ndarray] | None = None
    if tr.distance and len(model.train.bodies) == 1:
        tr, res, rounds, refined = _refine(model, tr, res, declare, settings, passing, output)
        build_s += sum(r["build_time_s"] for r in rounds)
        solve_s += sum(r["solve_time_s"] for r in rounds)
        summary["refinement"] = rounds

    def replayed(
        res: NlpResult, known: tuple[Solution, np.ndarray, np.ndarray] | None = None
    ) -> tuple[Solution, Any]:
        """The round trip of ``res`` (``known``: its trajectory, weights and net power)."""
        if known is None:
            nlp = _nlp_solution(model, tr, res)
            weights_s = _quadrature_weights_s(tr, res, tr.problem)
            brake = np.zeros_like(nlp.time_s) if nlp.brake_N is None else nlp.brake_N
            flows = np.array(_flows(model, settings).map(len(nlp.time_s))(nlp.states, nlp.voltage_V, brake))
            known = (nlp, weights_s, flows[0] - flows[1])
        nlp, weights_s, net_W = known
        rt, roundtrip, energy_J = _round_trip(model, tr, res, nlp, weights_s, net_W, output)
        return rt, (nlp, weights_s, roundtrip, energy_J)

    replay = replayed(res, refined)
    limit_N = applied_limits(model, settings)["max_coupler_force_N"]
    backoff = None
    if limit_N is not None:  # the replay keeps the limit, or the NLP's is tightened where it did not
        warm_ipopt = _ipopt_settings(model, settings, warm=True)
        res, replay, backoff = hold_coupler_limit(
            model, tr, res, limit_N, replay, replayed, settings.coupler_backoff_rounds, warm_ipopt
        )
        build_s += backoff["build_time_s"]
        solve_s += sum(r["solve_time_s"] or 0.0 for r in backoff["replays"])
    rt, (nlp, weights_s, roundtrip, energy_J) = replay
    nlp_bal = energy_balance(model, nlp, settings, weights_s)
    summary |= {
        "route": model.route.name,
        "train": model.train.name,
        "independent": settings.independent,
        "energy_kWh": nlp_bal["net_kWh"],
        "trip_time_s": float(res.time_s[-1]),
        "regenerated_kWh": nlp_bal["regenerated_kWh"],
        "max_coupler_force_N": peak_coupler_force_N(model, nlp),
        "limits": applied_limits(model, settings),
        "ipopt_status": res.status,
        "ipopt_iterations": res.iterations,
        "nlp_intervals": tr.n_int,
        "build_time_s": build_s,
        "solve_time_s": solve_s,
        "energy_balance_kWh": nlp_bal,
        "roundtrip": roundtrip,
        "wall_time_s": time.perf_counter() - t_start,
    }
    binds = backoff is not None and (
        backoff["rounds"] > 0
        or not backoff["held"]
        or summary["max_coupler_force_N"] >= COUPLER_BINDS * summary["limits"]["max_coupler_force_N"]
    )
    if not minimum_time and binds:
        free = solve_eco(
            model,
            replace(settings, couplers_limited=False),
            trip_time_s=summary["trip_time_limit_s"],
            output=output,
            passing=passing,
            earliest_arrival_s=earliest_arrival_s,
        ).summary
        summary["coupler_limit"] = {
            "binds": True,
            "energy_without_limit_kWh": free["energy_kWh"],
            "max_coupler_force_without_limit_N": free["max_coupler_force_N"],
            "energy_rise_kWh": summary["energy_kWh"] - free["energy_kWh"],
            "energy_rise": summary["energy_kWh"] / free["energy_kWh"] - 1.0,
        }
        summary["wall_time_s"] = time.perf_counter() - t_start
    elif backoff is not None:
        summary["coupler_limit"] = {"binds": binds}
    if binds:
        assert backoff is not None
        summary["coupler_limit"] |= {
            "replay_held": backoff["held"],
            "nlp_limit_N": backoff["nlp_limit_N"],
            "backoff_rounds": backoff["rounds"],
            "replay_peak_N": backoff["replay_peak_N"],
            "backoff": backoff["replays"],
        }
        if not backoff["held"]:
            summary["coupler_limit"]["warning"] = backoff["warning"]
    columns = trajectory_columns(model, rt, settings)
    columns["energy_kWh"] = energy_J / J_PER_KWH  # the replay's quadrature, not the samples' trapezoid
    # between its collocation points the NLP does not see the couplers oscillate (about
    # 1.5 Hz for the class 232's wagons, against intervals of seconds): the replay's peak
    couplers = [columns[f"coupler_{name}_N"] for name in model.coupler_names]
    summary["roundtrip"]["max_coupler_force_N"] = float(np.abs(couplers).max()) if couplers else None
    return EcoResult(nlp, rt, summary, columns)


COUPLER_BINDS = 0.999
"""A coupler limit binds where the optimum's peak coupler force reaches this share of it."""


def peak_coupler_force_N(model: TrainModel, sol: Solution) -> float | None:
    """The largest coupler force in magnitude along ``sol`` (``None``: no couplers)."""
    if not model.coupler_names:
        return None
    return float(np.abs(coupler_forces_N(model, sol)).max())


def applied_limits(model: TrainModel, settings: EcoSettings) -> dict[str, Any]:
    """The adhesion and coupler limits an eco run of ``model`` applies (for its summary)."""
    train = model.train
    coupler_N = None
    override_N = settings.max_coupler_force_N
    if settings.couplers_limited and model.coupler_names and (override_N or train.max_coupler_force_N):
        coupler_N = max_coupler_force_N(train, override_N)  # the value train_limits applied
    return {
        "adhesion": model.options.adhesion if model.adhesion_factor is not None else None,
        "adhesion_factor": model.adhesion_factor,
        "max_coupler_force_N": coupler_N,
        "max_coupler_force_source": None
        if coupler_N is None
        else ("--max-coupler-force" if override_N else f"{train.name}: [coupler] max_force_N"),
    }
