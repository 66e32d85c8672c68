"""The exact inverse: direct collocation of the train model, solved with Ipopt.

Pipeline position: TrainModel -> **inverse** (NLP) -> Solution -> round trip (simulate).

The feedback IS of the paper approximates the inverse model: Eq. (16) gives
F/P = 1 / (1/K + G), so a finite gain leaves an error of order 1/K. Here the voltage
history is the decision variable of a nonlinear program whose constraints are the same
symbolic ODE the integrator uses, discretised by Radau collocation, and whose objective is
the carbody-speed tracking error. Where the voltage limits do not bind the error is driven
to the physical floor, zero.

The problem is declared on the optimal-control layer (:class:`~rail_ocp.ocp.problem.TrainOcp`):
the stage cost is the tracking error, the voltage and brake are bounded, the power is a
path inequality. It is transcribed once (:mod:`rail_ocp.ocp.transcription`: Radau
collocation, the interval function mapped) and solved in windows
(:mod:`rail_ocp.ocp.windows`); the round trip (:mod:`rail_ocp.ocp.roundtrip`) re-simulates
the optimal controls. The defaults that depend on the line's and the train's scale are
decided once (:mod:`rail_ocp.ocp.defaults`) and recorded in ``stats["settings"]``.

* Every state, the voltage, the constraints and the objective are scaled to order one:
  deflections by 1e-4 m, speeds by the desired speed, currents by the stall current of a
  steady state, chainage by 10 m; the tracking term is divided by the warm start's.
* On full-scale lines the journey is solved in overlapping windows, one after the other
  (``CollocationSettings.window_s``): with a reference by position each is a stretch of
  route on a schedule fixed in advance, and a heavy train's windows are shared between
  two processes that join where they agree (``CollocationSettings.parallel``).
* The yaw states are left out: nothing longitudinal depends on yaw (see model.py), so
  solving without them and re-simulating them under the optimal voltage is exact, and it
  keeps the undamped saddle block of the wheelset yaws out of the KKT matrix.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.defaults import ScaleDefaults, resolve_defaults
from rail_ocp.ocp.defaults import resolve_collocation as _auto  # noqa: F401 (tests/test_real_lines.py)
from rail_ocp.ocp.defaults import resolve_ipopt as _auto_ipopt  # noqa: F401 (tests/test_real_lines.py)
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.roundtrip import nlp_tracking_norms, round_trip, roundtrip_tracking_norms
from rail_ocp.ocp.settings import CollocationSettings, InverseError, IpoptSettings
from rail_ocp.ocp.transcription import Transcription, transcribe
from rail_ocp.ocp.windows import (
    WarmTrack,
    Window,
    WindowSchedule,
    join_difference,
    plan_windows,
    run_windows,
    split_allowed,
    split_point,
    window_problem,
)
from rail_ocp.ocp.windows import Window as _Window  # noqa: F401 (tests/test_real_lines.py)
from rail_ocp.ocp.windows import solve_split as _solve_split  # noqa: F401 (tests/test_real_lines.py)
from rail_ocp.ocp.windows import split_point as _split_point  # noqa: F401 (tests/test_real_lines.py)
from rail_ocp.reference.profiles import Reference, ReferenceSettings
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    SimulationError,
    finish_point,
    simulate_feedback,
)

__all__ = [
    "CollocationSettings",
    "InverseError",
    "InverseResult",
    "IpoptSettings",
    "solve_inverse",
    "tracking_problem",
]

log = logging.getLogger(__name__)


@dataclass
class InverseResult:
    """The NLP's trajectory, its round trip through the integrator (``None`` if it was not
    asked for), the warm start, and Ipopt's facts."""

    nlp: Solution
    roundtrip: Solution | None
    warm_start: Solution
    stats: dict[str, Any]


def _without_yaw(model: TrainModel) -> TrainModel:
    """The model without its yaw states: nothing longitudinal depends on yaw, so solving
    without them and re-simulating them under the optimal voltage is exact."""
    if not model.options.yaw:
        return model
    return TrainModel(model.train, model.route, replace(model.options, yaw=False))


def _feedback_warm_start(
    model: TrainModel, reference: ReferenceSettings, p: np.ndarray, defaults: ScaleDefaults
) -> Solution:
    """A feedback IS run at the first of the default gains that CVODES integrates."""
    gains = defaults.warm_start_gains_V_per_mps
    for k, gain in enumerate(gains):
        try:
            return simulate_feedback(
                model,
                FeedbackSettings(gain_V_per_mps=gain, reference=reference),
                p=p,
                settings=defaults.warm_start_integrator,
            )
        except SimulationError as exc:
            # The stiffer loop can defeat CVODES where traction and brakes switch.
            if k == len(gains) - 1:
                raise
            log.info("warm start at K = %g failed (%s); K = %g instead", gain, exc, gains[k + 1])
    raise AssertionError("unreachable: no warm-start gain")


def tracking_problem(
    model: TrainModel, ref: Reference, warm_start: Solution, col: CollocationSettings, horizon_s: float
) -> TrainOcp:
    """The exact inverse as a declared problem: track the reference speed (Eq. 18) with the
    reference body, at a small price on braking and on voltage steps, under the
    controller's voltage limits and the train's power limit."""
    ocp = TrainOcp(model)
    ocp.scale_states_like(warm_start)
    train = model.train
    v_norm = ref.desired_speed_mps
    err = ((ocp.speed_mps - ref.speed_expr(ocp.t_s, ocp.front_m)) / v_norm) ** 2
    if ref.settings.tracking == "distance":
        # Follow the distance-time profile (the integral of Eq. 18) as well: the position
        # error, weighted as in feedback IS, in units of speed.
        _, distance_m = ref.expressions(ocp.t_s)
        s_begin = float(model.initial_state()[0])
        pos_err = ref.settings.position_gain_per_s * (s_begin + distance_m - ocp.x[0])
        err = err + (pos_err / v_norm) ** 2
    # the warm start's tracking error over one window counts as 1
    err_ws = np.trapezoid(
        ((warm_start.speed_mps - warm_start.reference_speed_mps) / v_norm) ** 2, warm_start.time_s
    )
    ocp.minimize(
        ocp.integral(err, max(float(err_ws) * horizon_s / warm_start.journey_time_s, 1e-6 * horizon_s))
    )
    if ocp.braked:  # a small price on braking, so traction and brakes do not fight
        ocp.minimize(ocp.integral(col.brake_weight * ocp.brake_N / train.brake_max_force_N, horizon_s))
    ocp.penalise_control_changes(col.regularisation)
    if train.power_max_W is not None:
        ocp.subject_to(ocp.power_W, upper=train.power_max_W, scale=train.power_max_W)
    return ocp


def _schedule(
    model: TrainModel, ref: Reference, warm_start: Solution, col: CollocationSettings
) -> WindowSchedule:
    """The windows of the journey. With a reference by position, a window of fixed duration
    has a degenerate optimum: a train that stands still meets the reference's creep speed at
    the start, and a heavy train that cannot accelerate as the reference does is "closer"
    to it the slower it goes (measured: 10 wagons in 50 s windows never left the start; 40
    wagons in 200 s windows crawled). So each window is then a stretch of route instead,
    of free duration: the train must reach its end, and the tracking error is integrated
    over the time it takes. Where the reference can be followed, zero error is still the
    optimum."""
    by_position = ref.profile is not None and ref.settings.tracking == "speed"
    fraction = float(col.horizon_margin_fraction or 0.0)
    horizon_s = warm_start.journey_time_s * (1 + fraction) + col.horizon_margin_s
    return plan_windows(col, horizon_s, by_position, finish_point(model)[1])


def _nlp_trajectory(
    model: TrainModel, kept: list[Window], degree: int, continuous: bool, p: np.ndarray, ref: Reference
) -> tuple[Solution, np.ndarray, np.ndarray | None]:
    """The kept windows joined on their interval ends (each window's end is the next one's
    start), with the controls per interval: the NLP's trajectory and its controls."""
    states = np.hstack([win.states[:, ::degree][:, : None if win.last else -1] for win in kept])
    t_ends = np.concatenate([win.time_s[: None if win.last else -1] for win in kept])
    voltage = np.concatenate([win.voltage_V for win in kept])
    brake = np.concatenate([win.brake_N for win in kept]) if kept[0].brake_N is not None else None
    v_ends = np.append(voltage, voltage[-1]) if not continuous else voltage
    b_ends = np.append(brake, brake[-1]) if brake is not None else None
    sol = Solution(model, "inverse", t_ends, states, v_ends, p, None, None, {}, b_ends)
    sol.reference_speed_mps = ref.speed_along(t_ends, sol.positions_m[model.train.front_index])
    return sol, voltage, brake


def _finish_time(sol: Solution) -> float | None:
    """When the finish body reaches the finish, interpolated between the samples."""
    body, finish_m = finish_point(sol.model)
    pos = sol.positions_m[body]
    after = np.flatnonzero(pos >= finish_m)
    if not after.size:
        return None
    k = int(after[0])
    if k == 0:
        return float(sol.time_s[0])
    return float(np.interp(finish_m, pos[k - 1 : k + 1], sol.time_s[k - 1 : k + 1]))


def _window_stats(
    kept: list[Window], split_info: dict[str, Any], tr: Transcription, schedule: WindowSchedule
) -> dict[str, Any]:
    """Ipopt's facts over the kept windows (with two processes, every iteration of both,
    the windows solved twice included)."""
    statuses = [win.status for win in kept]
    split_info = dict(split_info)
    n_voltages = sum(len(win.voltage_V) for win in kept)
    return {
        "ipopt_status": statuses[-1]
        if len(set(statuses)) == 1
        else ", ".join(f"{name} ({statuses.count(name)} windows)" for name in dict.fromkeys(statuses)),
        "ipopt_iterations": split_info.pop("iterations", sum(win.iterations for win in kept)),
        "nlp_variables": tr.n_variables,
        "nlp_constraints": tr.n_constraints,
        "windows": len(kept),
        "intervals": n_voltages - (1 if tr.continuous else 0),
        "interval_s": tr.h,
        "windows_by": "position" if schedule.by_position else "time",
        "degree": tr.d,
        "objective": sum(win.objective for win in kept),
        **split_info,
    }


def solve_inverse(
    model: TrainModel,
    reference: ReferenceSettings | None = None,
    collocation: CollocationSettings | None = None,
    ipopt: IpoptSettings | None = None,
    warm_start: Solution | None = None,
    p: np.ndarray | None = None,
    output: IntegratorSettings | None = None,
    roundtrip: bool = True,
) -> InverseResult:
    """Solve the exact inverse problem on the model's route.

    Parameters
    ----------
    model
        The train on its route (with or without yaw: the NLP uses a yaw-free copy, and the
        round trip re-simulates with ``model`` itself).
    reference
        The reference of Eq. (18) to track.
    collocation, ipopt
        Transcription and solver settings.
    warm_start
        A feedback IS solution to start from; if not given, computed with K = 500 on
        routes shorter than 1 km and K = 2000 on full-scale lines (closer to the optimum:
        with 10 wagons on CH_StGallen_Wil, 380 Ipopt iterations instead of 811 at K = 500),
        falling back to K = 500 where CVODES fails on the stiffer loop.
    p
        Parameter vector (defaults to the model's).
    output
        Output grid of the round-trip simulation.
    roundtrip
        Re-simulate the optimal controls (``result.roundtrip``, and the round trip's
        figures in ``stats``); ``False``: ``result.roundtrip`` is ``None``.

    Raises
    ------
    InverseError
        If Ipopt does not report success.
    """
    reference = reference or ReferenceSettings()
    defaults = resolve_defaults(model, collocation, ipopt, output)
    col = defaults.collocation
    p = model.p0 if p is None else np.asarray(p, dtype=float)
    t_start = time.perf_counter()
    model_no_yaw = _without_yaw(model)
    ref = Reference(
        reference,
        model.route,
        model.train.length_m,
        brake_deceleration_mps2=model.train.brake_deceleration_mps2,
    )
    if warm_start is None:
        warm_start = _feedback_warm_start(model_no_yaw, reference, p, defaults)
    t_warm = time.perf_counter()

    schedule = _schedule(model_no_yaw, ref, warm_start, col)
    problem = tracking_problem(model_no_yaw, ref, warm_start, col, schedule.horizon_s)
    tr = transcribe(
        window_problem(problem, schedule),
        schedule.n_intervals,
        float(col.interval_s),  # type: ignore[arg-type]
        int(col.degree),  # type: ignore[arg-type]
        defaults.ipopt,
        col.voltage_profile,
        p,
    )
    t_build, cpu_build = time.perf_counter(), time.process_time()
    log.info(
        "inverse NLP: windows of %d intervals of %s%.3g s (%s), degree %d, %d variables, %d constraints",
        tr.n_int, "about " if schedule.by_position else "", tr.h,
        "by position, duration free" if schedule.by_position else f"{len(schedule.starts)} by time",
        tr.d, tr.n_variables, tr.n_constraints,
    )  # fmt: skip

    warm = WarmTrack.of(warm_start, model_no_yaw, tr.finish_body, retime=not schedule.windowed)
    split = split_point(warm_start, schedule.horizon_s) if split_allowed(col, schedule) else None
    difference = join_difference(model_no_yaw, warm_start, tr.scale, p) if split is not None else None
    kept, split_info = run_windows(tr, schedule, warm, model_no_yaw.initial_state(), split, difference)
    t_solve, cpu_solve = time.perf_counter(), time.process_time()

    stats = _window_stats(kept, split_info, tr, schedule)
    stats |= {
        "solve_time_s": t_solve - t_build,
        # this process's CPU time in the windows (with two processes, this one's alone)
        "solve_cpu_time_s": cpu_solve - cpu_build,
        "build_time_s": t_build - t_warm,
        "warm_start_time_s": t_warm - t_start,
        "voltage_profile": col.voltage_profile,
    }
    continuous = tr.continuous
    nlp_sol, voltage, brake = _nlp_trajectory(model_no_yaw, kept, tr.d, continuous, p, ref)
    rt = None
    if roundtrip:
        profile = "continuous" if continuous else "piecewise_constant"
        rt = round_trip(model, nlp_sol, voltage, brake, profile, ref, defaults.integrator)
        nlp_sol.finish_time_s = rt.finish_time_s
    else:
        nlp_sol.finish_time_s = _finish_time(nlp_sol)
    stats["total_time_s"] = time.perf_counter() - t_start
    stats |= nlp_tracking_norms(nlp_sol, nlp_sol.journey_time_s if rt is None else rt.journey_time_s)
    if rt is not None:
        stats |= roundtrip_tracking_norms(nlp_sol, rt)
    stats["settings"] = defaults.summary()
    if rt is not None:
        rt.info |= stats | {"desired_speed_mps": ref.desired_speed_mps}
    nlp_sol.info |= stats | {"desired_speed_mps": ref.desired_speed_mps}
    log.info(
        "inverse: %s in %d iterations, %.2f s solve, %.2f s build", stats["ipopt_status"],
        stats["ipopt_iterations"], stats["solve_time_s"], stats["build_time_s"],
    )  # fmt: skip
    return InverseResult(nlp_sol, rt, warm_start, stats)
