"""Windows are a runner: a transcription solved over overlapping windows on a schedule fixed
in advance, one after the other, or shared between two processes that join where they agree.

On full-scale lines the journey is solved in overlapping windows
(``CollocationSettings.window_s``): each keeps all but its last ``overlap_s`` and the next
starts from where the kept part ends, so the cost grows linearly with the route's length.
With a reference by position each window is a stretch of *route*, the distance the warm
start covers in ``window_s``, of free duration (two segments, each with its time factor:
the kept part and the overlap); by time it is a stretch of time. A heavy train's windows
by position are shared between two processes (:func:`solve_split`).

Every function here takes a :class:`~rail_ocp.ocp.transcription.Transcription` and a
:class:`WindowSchedule` (or the windows as a callable) and returns results; none mutates
them.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import casadi as ca
import numpy as np

from rail_ocp.io.progress import report as report_progress
from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.settings import CollocationSettings, InverseError
from rail_ocp.ocp.transcription import Transcription

__all__ = [
    "WarmTrack",
    "Window",
    "WindowSchedule",
    "join_difference",
    "plan_windows",
    "solve_split",
    "solve_windows",
    "split_allowed",
    "split_point",
    "window_problem",
]

log = logging.getLogger(__name__)

_MAX_WINDOWS_FACTOR = 2  # windows beyond the planned ones, in units of the planned count
_TIME_FACTOR_BOUNDS = (0.05, 20.0)  # of a window by position: its intervals' length over h
_FINISH_MARGIN_M = 1.0  # the last window by position ends this far beyond the finish
_REST_SPEED_MPS = 0.5  # a window by position starting slower than this has a fixed duration
# Two processes (see CollocationSettings.parallel): a line of at least this many windows,
# split where the warm start tracks within this speed for this many windows either side;
# the halves join where the speeds agree to the first fraction of their scale (0.03 m/s on
# CH_StGallen_Wil, below the round trip's agreement with the NLP), the currents and link
# forces to the second (a speed 0.23 m/s off at a join put 0.2 m/s between the NLP and its
# round trip on the line twice over).
_SPLIT_MIN_WINDOWS = 20
_SPLIT_TRACKING_MPS = 0.5
_SPLIT_SPAN_WINDOWS = 2.0
_JOIN_SPEED_TOLERANCE = 1e-3
_JOIN_TOLERANCE = 1e-2
# Above this many states per time point, full-scale windows are 12 s long: an iteration's
# One NLP over the journey reads its guess on the warm start re-timed where it tracks its
# reference within this fraction of the reference speed (see tracking_clock).
_CLOCK_TRACKING = 0.05


@dataclass(frozen=True)
class Window:
    """The kept part of one window's optimum: ``states`` at every collocation point of its
    intervals and at its end, the interval ends' times, the controls per interval."""

    states: np.ndarray
    time_s: np.ndarray
    voltage_V: np.ndarray
    brake_N: np.ndarray | None
    iterations: int
    status: str
    objective: float
    last: bool


@dataclass(frozen=True)
class WarmTrack:
    """The warm start as the windows read it: its times, states (without yaw), controls
    and the finish body's chainage, made monotone to invert it (it can roll back by
    millimetres at the start)."""

    time_s: np.ndarray
    states: np.ndarray
    voltage_V: np.ndarray
    brake_N: np.ndarray | None
    finish_position_m: np.ndarray
    guess_time_s: np.ndarray | None = None  # the clock the guess is read on; None: time_s

    @classmethod
    def of(cls, warm_start: Solution, model: TrainModel, finish_body: int, retime: bool = False) -> WarmTrack:
        """Read a warm start (a solution of ``model`` or of its yaw-free copy); ``retime``:
        read the guess on :func:`tracking_clock` (for one NLP over the whole journey)."""
        states = warm_start.states[: model.nx]
        position = ca.Function(
            "finish_position", [model.x], [model.body_positions_expr(model.x)[finish_body]]
        )
        pos = np.maximum.accumulate(np.array(position.map(states.shape[1])(states)).ravel())
        clock = tracking_clock(warm_start) if retime else None
        return cls(warm_start.time_s, states, warm_start.voltage_V, warm_start.brake_N, pos, clock)

    @property
    def guess_clock_s(self) -> np.ndarray:
        """The times the guess is read at."""
        return self.time_s if self.guess_time_s is None else self.guess_time_s


def tracking_clock(warm_start: Solution) -> np.ndarray:
    """The warm start's sample times, re-timed to a train that follows the reference.

    A feedback warm start lags its reference by order 1/K in speed (0.011 m/s at K = 500
    on the test route), so its position falls behind the optimum's by a distance that
    grows with the journey (0.6 m after 55 s, 2.5 m after 260 s), and a guess read at the
    same time puts every gradient and curvature step, smoothed over centimetres, seconds
    away from where the optimum meets it: on the test route four times over Ipopt needed
    9-10 iterations instead of 4. Where the warm start is within ``_CLOCK_TRACKING`` of
    its reference speed, the optimum is taken to follow the reference exactly, so the
    guess covers the warm start's path at the reference's speed: the clock runs at
    ``v / v_ref`` of the warm start's (with a reference by time this takes the reference
    at the warm start's time, not the optimum's, which differ only while the reference
    changes). Elsewhere (at rest, at a power limit) it runs at the warm start's rate.
    """
    speed, ref_speed = warm_start.speed_mps, warm_start.reference_speed_mps
    rate = speed / np.maximum(ref_speed, 1e-9)
    rate = np.where((ref_speed > 0) & (np.abs(rate - 1.0) < _CLOCK_TRACKING), rate, 1.0)
    t = warm_start.time_s
    return t[0] + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])


@dataclass(frozen=True)
class WindowSchedule:
    """The windows of one journey, fixed in advance.

    Attributes
    ----------
    by_position
        Windows are stretches of route, of free duration (else stretches of time).
    windowed
        Several windows (else one NLP over the whole journey).
    n_total, n_intervals, overlap_intervals, interval_s
        Intervals of the whole horizon and of a window, the overlap, their nominal length.
    starts
        By time: the windows' first intervals.
    finish_m
        The finish body's chainage at the finish.
    max_windows
        How many windows may be solved before the finish must have been reached.
    """

    by_position: bool
    windowed: bool
    n_total: int
    n_intervals: int
    overlap_intervals: int
    interval_s: float
    starts: tuple[int, ...]
    finish_m: float
    max_windows: int

    @property
    def keep_intervals(self) -> int:
        """Intervals each window but the last keeps."""
        return self.n_intervals - self.overlap_intervals

    @property
    def keep_s(self) -> float:
        """Nominal duration of a window's kept part."""
        return self.keep_intervals * self.interval_s

    @property
    def horizon_s(self) -> float:
        """Nominal duration of a window."""
        return self.n_intervals * self.interval_s


def plan_windows(
    col: CollocationSettings, horizon_s: float, by_position: bool, finish_m: float
) -> WindowSchedule:
    """The schedule of a journey of nominal duration ``horizon_s`` under resolved settings."""
    h = float(col.interval_s)  # type: ignore[arg-type]
    n_total = int(np.ceil(horizon_s / h))
    window_n = n_total if col.window_s is None else min(n_total, max(1, round(float(col.window_s) / h)))
    overlap_n = (
        0 if window_n == n_total else min(window_n - 1, max(1, round(float(col.overlap_s or 0.0) / h)))
    )
    starts = [0]
    while starts[-1] + window_n < n_total:
        starts.append(min(starts[-1] + window_n - overlap_n, n_total - window_n))
    keep_s = (window_n - overlap_n) * h
    return WindowSchedule(
        by_position=by_position,
        windowed=col.window_s is not None,
        n_total=n_total,
        n_intervals=window_n,
        overlap_intervals=overlap_n,
        interval_s=h,
        starts=tuple(starts),
        finish_m=finish_m,
        max_windows=_MAX_WINDOWS_FACTOR * (1 + int(np.ceil(horizon_s / keep_s))),
    )


def window_problem(problem: TrainOcp, schedule: WindowSchedule) -> TrainOcp:
    """The declaration one window solves: by position, of free duration, at the window's end
    at a chainage and, if windows overlap, at another at the kept part's end (both set per
    window); by time, the problem itself."""
    if not schedule.by_position:
        return problem
    out = problem.copy()
    out.events = [e for e in out.events if e.after_intervals is not None]
    out.free_final_time(_TIME_FACTOR_BOUNDS)
    out.at_position(schedule.finish_m + _FINISH_MARGIN_M)
    if schedule.keep_intervals < schedule.n_intervals:
        out.at_position(schedule.finish_m, after_intervals=schedule.keep_intervals)
    return out


def solve_windows(
    tr: Transcription,
    schedule: WindowSchedule,
    warm: WarmTrack,
    x_start: np.ndarray,
    t0: float,
    i: int,
    name: str = "window",
) -> Iterator[Window]:
    """Solve the windows one after the other from ``x_start`` at time ``t0``, window ``i``
    first, to the finish.

    One NLP of ``n_intervals`` intervals (``tr``) serves every window: the window's start
    time (and, by position, its chainages) is a parameter and its initial state a bound.
    Each window keeps its first ``n_intervals - overlap_intervals`` intervals (the last
    keeps all).
    """
    h, d, n_int = tr.h, tr.d, tr.n_int
    by_position = schedule.by_position
    keep_time, horizon = schedule.keep_s, schedule.horizon_s
    overlap_n = schedule.overlap_intervals
    starts = list(schedule.starts)  # by time, extended if the optimum arrives late
    finish_m = schedule.finish_m
    position = ca.Function("finish_position", [tr.problem.x], [tr.problem.positions_m[tr.finish_body]])
    ivel = tr.problem.speed_index
    two_segments = tr.n_segments == 2
    while True:
        pos_here = float(position(x_start))
        tf0, tf1, goals = 1.0, 1.0, None
        bounds_args: dict[str, Any] = {}
        if by_position:
            # Window i starts where the warm start was at i keep_time, keeps the part up to
            # where it was keep_time later and looks ahead to where it was after the
            # window's length: a schedule of positions fixed in advance, so that window i
            # is the same problem from whichever state it starts (see solve_split). The
            # guess is the warm start from that time on.
            t_ws = i * keep_time
            goal = float(np.interp(t_ws + horizon, warm.time_s, warm.finish_position_m))
            goal_keep = float(np.interp(t_ws + keep_time, warm.time_s, warm.finish_position_m))
            # the last window runs to the finish once it lies within 1.25 windows (its
            # intervals then stay near h: longer ones would cost accuracy)
            last = not schedule.windowed or goal + 0.25 * (goal - pos_here) >= finish_m
            if last:
                goal = finish_m + _FINISH_MARGIN_M
                t_goal = (
                    float(np.interp(goal, warm.finish_position_m, warm.time_s))
                    if goal <= warm.finish_position_m[-1]
                    else warm.time_s[-1]
                )
                tf0 = tf1 = float(np.clip((t_goal - t_ws) / horizon, *_TIME_FACTOR_BOUNDS))
            goals = np.array([goal, goal_keep] if two_segments else [goal])
            # From rest, the duration is the warm start's too: free, the train would wait
            # where the reference is a creep speed, at almost no cost (measured: 80 s with
            # 10 wagons, a local optimum Ipopt reached through the free duration).
            at_rest = abs(float(x_start[ivel])) < _REST_SPEED_MPS
            factors = [(tf0, tf0) if at_rest else _TIME_FACTOR_BOUNDS]
            if two_segments:
                factors.append(_TIME_FACTOR_BOUNDS)
            bounds_args = {"time_factors": factors, "free_events": (1,) if (last and two_segments) else ()}
        else:
            t0 = starts[i] * h
            t_ws = t0
            last = i == len(starts) - 1

        times = (t_ws, keep_time, tf0, tf1)
        guess_z = np.vstack(
            [np.interp(_warm_time(tr.t_points, *times), warm.guess_clock_s, row) for row in warm.states]
        )
        guess_z[:, 0] = x_start
        guess_v = np.interp(_warm_time(tr.t_voltage, *times), warm.guess_clock_s, warm.voltage_V)
        guess_b = None
        if tr.braked and warm.brake_N is not None:
            guess_b = np.interp(_warm_time(tr.t_grid + 0.5 * h, *times), warm.guess_clock_s, warm.brake_N)
        w0 = tr.guess(guess_z, guess_v, guess_b, np.array([tf0, tf1][: tr.n_segments]))
        n_win = i + 1 if by_position else len(starts)
        where = f" in window {i + 1} (t = {t0:.1f} s, at {pos_here:.0f} m)" if n_win > 1 else ""
        res = tr.solve(w0, tr.bounds(x_start, **bounds_args), t0, goals, where)
        z_w = res.states
        h_k = np.diff(res.time_s)
        if not by_position and last and len(starts) > 1 and float(position(z_w[:, -1])) < finish_m:
            # The optimum arrives later than the warm start: one more window, until the
            # finish is passed.
            starts.append(starts[i] + n_int - overlap_n)
            last = False
        keep = n_int if last else (n_int - overlap_n if by_position else starts[i + 1] - starts[i])
        if n_win > 1 or not last:
            log.info(
                "%s %d: %s in %d iterations, t = %.1f s, %.0f m%s", name, i + 1, res.status, res.iterations,
                t0, pos_here, f", intervals of {h_k[0]:.3g} s" if by_position else "",
            )  # fmt: skip
        report_progress(pos_here, finish_m, "inverse", f"window {i + 1}")
        yield Window(
            states=z_w[:, : keep * d + 1],
            time_s=t0 + res.time_s[: keep + 1],
            voltage_V=res.voltage_V[: keep + (1 if (tr.continuous and last) else 0)],
            brake_N=res.brake_N[:keep] if res.brake_N is not None else None,
            iterations=res.iterations,
            status=res.status,
            objective=res.objective,
            last=last,
        )
        x_start = z_w[:, keep * d]
        t0 += float(np.sum(h_k[:keep]))
        i += 1
        if last:
            return
        if i >= schedule.max_windows:
            raise InverseError(
                f"the optimal trajectory has not reached the finish ({finish_m:.1f} m) after {i} windows, "
                f"t = {t0:.1f} s: it is at {float(position(x_start)):.1f} m"
            )


def run_windows(
    tr: Transcription,
    schedule: WindowSchedule,
    warm: WarmTrack,
    x_initial: np.ndarray,
    split_at_s: float | None = None,
    difference: Callable[[np.ndarray, np.ndarray], float] | None = None,
) -> tuple[list[Window], dict[str, Any]]:
    """Every window of the journey from ``x_initial``: in this process, or, with a split
    time on the warm start (:func:`split_point`) and a ``difference``
    (:func:`join_difference`), in two (:func:`solve_split`)."""
    windows = partial(solve_windows, tr, schedule, warm)
    if split_at_s is None or difference is None:
        return list(windows(x_initial, 0.0, 0)), {}
    m = max(1, round(split_at_s / schedule.keep_s))
    return solve_split(windows, x_initial, m, schedule.keep_s, warm, difference)


def _warm_time(t_local: np.ndarray, t_ws: float, keep_s: float, tf_keep: float, tf_over: float) -> np.ndarray:
    """The warm start's times of a window's local times (at time factor 1): the kept part
    at one time factor, the overlap after it at the other."""
    return t_ws + tf_keep * np.minimum(t_local, keep_s) + tf_over * np.maximum(t_local - keep_s, 0.0)


def split_allowed(col: CollocationSettings, schedule: WindowSchedule) -> bool:
    """Whether the windows may be shared between two processes (see ``parallel``)."""
    too_few = schedule.n_total < _SPLIT_MIN_WINDOWS * schedule.keep_intervals
    if not col.parallel or not schedule.by_position or not schedule.windowed or too_few:
        return False
    if not sys.platform.startswith("linux") or threading.active_count() > 1:
        return False  # fork is safe only in a single-threaded process (and tried on Linux only)
    return len(os.sched_getaffinity(0)) >= 2


def join_difference(
    model: TrainModel, warm_start: Solution, scale: np.ndarray, p: np.ndarray
) -> Callable[[np.ndarray, np.ndarray], float]:
    """How far apart two states are for joining, in units of the tolerances (at most 1:
    they agree): every speed and current against its scale, every link force against the
    largest in the warm start. (The deflections' own scales would not do: they are the
    bodies' offsets from the front, 1.7 m at the rear of 40 wagons, which leave a
    coupler's deflection, some centimetres, unseen.)"""
    sl = model.slices()
    rows = np.r_[sl["v"].start : sl["v"].stop, sl["i"].start : sl["i"].stop]
    tolerance = np.r_[
        np.full(sl["v"].stop - sl["v"].start, _JOIN_SPEED_TOLERANCE),
        np.full(sl["i"].stop - sl["i"].start, _JOIN_TOLERANCE),
    ]
    k_forces = model.output_names.index("link_forces_N")
    forces_ws = warm_start.outputs["link_forces_N"]
    force_scale = max(float(np.abs(forces_ws).max(initial=0.0)), 1.0)

    def forces(x: np.ndarray) -> np.ndarray:
        return np.array(model.outputs(x, 0.0, 0.0, p)[k_forces]).ravel()

    def difference(a: np.ndarray, b: np.ndarray) -> float:
        states = np.abs(a[rows] - b[rows]) / (scale[rows] * tolerance)
        links = np.abs(forces(a) - forces(b)) / (force_scale * _JOIN_TOLERANCE)
        return float(max(states.max(initial=0.0), links.max(initial=0.0)))

    return difference


def split_point(warm_start: Solution, horizon_s: float) -> float | None:
    """Where the second process starts: a time on the warm start.

    A window's optimum forgets the state it starts from only where the train can follow
    the reference: at its power limit, a speed it has stays with it (session 6 split the
    line in its middle, where 40 wagons run at the limit, and the two halves never
    agreed). So the split lies where the warm start has tracked the reference within
    ``_SPLIT_TRACKING_MPS`` for ``_SPLIT_SPAN_WINDOWS`` windows either side, as near the
    journey's middle as that allows (the first process also solves the windows after it
    until the two agree).
    """
    t = warm_start.time_s
    err = np.abs(warm_start.speed_mps - warm_start.reference_speed_mps)
    span = _SPLIT_SPAN_WINDOWS * horizon_s
    # the largest error within +-span of every sample, by a running maximum over the grid
    dt = float(np.median(np.diff(t)))
    k = max(1, round(span / dt))
    padded = np.pad(err, k, constant_values=np.inf)
    worst = np.lib.stride_tricks.sliding_window_view(padded, 2 * k + 1).max(axis=1)
    journey = warm_start.journey_time_s
    ok = (worst < _SPLIT_TRACKING_MPS) & (t > 0.3 * journey) & (t < 0.7 * journey)
    if not ok.any():
        return None
    j = int(np.flatnonzero(ok)[np.argmin(np.abs(t[ok] - 0.5 * journey))])
    return float(t[j])


def solve_split(
    windows: Callable[..., Iterator[Window]],
    x_initial: np.ndarray,
    m: int,
    keep_time_s: float,
    warm_start: Solution | WarmTrack,
    difference: Callable[[np.ndarray, np.ndarray], float],
) -> tuple[list[Window], dict[str, Any]]:
    """Solve the line's windows in two processes, and join them where they agree.

    A forked process solves windows ``m, m + 1, ...`` to the finish, starting from the warm
    start's state at the start of window ``m``; this one solves them from the start, and
    from window ``m`` on compares the state at each of its window ends with the second
    process's at the same end. The windows' positions are fixed in advance, so window
    ``j`` is the same problem in both processes but for its initial state; where the two
    agree (``difference`` at most 1), the second's windows take over. If they never do,
    this process's own windows are the answer, as without the split.
    """
    t_split = m * keep_time_s
    x_split = np.array(
        [np.interp(t_split, warm_start.time_s, row) for row in warm_start.states[: len(x_initial)]]
    )
    ctx = multiprocessing.get_context("fork")
    receiver, sender = ctx.Pipe(duplex=False)

    def second_half() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the first's: it ends this one
        try:
            message: tuple[str, Any] = ("ok", list(windows(x_split, t_split, m, "second process, window")))
        except Exception as exc:  # reported to the first process, which solves on alone
            message = ("error", f"{type(exc).__name__}: {exc}")
        sender.send(message)

    log.info(
        "inverse: a second process solves from window %d on (t = %.1f s on the warm start)", m + 1, t_split
    )
    worker = ctx.Process(target=second_half, name="rail_ocp inverse, second half", daemon=True)
    worker.start()
    sender.close()
    first: list[Window] = []
    second: list[Window] | None = None
    checked = m
    try:
        for win in windows(x_initial, 0.0, 0):
            first.append(win)
            if len(first) <= m:
                continue
            if second is None and receiver.poll():
                status, payload = receiver.recv()
                if status != "ok":
                    log.info("inverse: the second process failed (%s); solving on in this one", payload)
                second = payload if status == "ok" else []
            if not second:
                continue
            for j in range(checked, min(len(first), m + len(second))):
                ours, theirs = first[j], second[j - m]
                gap = difference(ours.states[:, -1], theirs.states[:, -1])
                log.debug("window %d: the second process's end differs by %.2g", j + 1, gap)
                if gap <= 1.0 and not ours.last:
                    shift = float(ours.time_s[-1] - theirs.time_s[-1])
                    after = [replace(w, time_s=w.time_s + shift) for w in second[j - m + 1 :]]
                    info = {
                        "iterations": sum(w.iterations for w in first) + sum(w.iterations for w in second),
                        "split_window": m + 1,
                        "joined_after_window": j + 1,
                        "join_difference": gap,
                    }
                    log.info(
                        "inverse: the second process's windows from %d on joined (%d windows solved twice)",
                        j + 2, j + 1 - m,
                    )  # fmt: skip
                    return first[: j + 1] + after, info
            checked = len(first)
    finally:
        if worker.is_alive():
            worker.terminate()
        worker.join()
        receiver.close()
    log.info("inverse: the two processes did not agree before the finish; this one's windows are kept")
    return first, {"split_window": m + 1, "joined_after_window": None}
