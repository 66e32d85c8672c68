"""The exact inverse: direct collocation of the train model, solved with Ipopt.

Pipeline position: TrainModel -> **inverse** (NLP) -> Solution -> round trip (simulate).

The feedback IS of the paper approximates the inverse model: Eq. (16) gives
F/P = 1 / (1/K + G), so a finite gain leaves an error of order 1/K. Here the voltage
history is the decision variable of a nonlinear program whose constraints are the same
symbolic ODE the integrator uses, discretised by Radau collocation, and whose objective is
the carbody-speed tracking error. Where the voltage limits do not bind the error is driven
to the physical floor, zero.

Transcription
-------------
* ``N`` intervals of length ``h``; in each, ``d`` Radau points (the last is the interval's
  end, so continuity is built in: the state matrix has ``N d + 1`` columns).
* One SX function holds the residuals and the objective of one interval; it is mapped over
  the intervals (``Function.map``), so the NLP graph has a handful of nodes, not one per
  interval.
* Every state, the voltage, the constraints and the objective are scaled to order one:
  deflections by 1e-4 m, speeds by the desired speed, currents by the stall current of a
  steady state, chainage by 10 m; the tracking term is divided by the warm start's.
* The guess is the warm start; one NLP over the whole journey reads it on a clock re-timed
  to follow the reference (``_tracking_clock``), so that a feedback warm start's lag does
  not accumulate into a position error that grows with the journey.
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
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from rail_ocp.errors import RailOcpError, SettingsError
from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.reference.profiles import Reference, ReferenceSettings
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    SimulationError,
    finish_point,
    full_scale,
    resolved,
    simulate_feedback,
    simulate_voltage_history,
)

__all__ = ["CollocationSettings", "InverseError", "InverseResult", "IpoptSettings", "solve_inverse"]

log = logging.getLogger(__name__)


class InverseError(RailOcpError):
    """Ipopt failed or did not converge."""


@dataclass(frozen=True)
class CollocationSettings:
    """Transcription of the inverse problem.

    Attributes
    ----------
    interval_s
        Length ``h`` of a collocation interval; ``None``: 0.05 s on routes shorter than
        1 km (the G-scale test route), 1 s on full-scale lines. With a reference by
        position, each window scales its intervals by one free factor (see ``window_s``).
    degree
        Number of Radau points per interval; ``None``: 3 on routes shorter than 1 km, 2 on
        full-scale lines (half the time per window with 40 wagons; on CH_StGallen_Wil the
        round trip still agrees with the NLP to 0.02-0.05 m/s with 1-40 wagons).
    voltage_profile
        ``"piecewise_constant"`` (one voltage per interval) or ``"continuous"``
        (piecewise linear between the interval ends).
    regularisation
        Weight of the voltage-change penalty ``sum((dV / (V_max - V_min))^2)`` against
        the normalised tracking error. Small: it only selects the smoothest of the
        voltage histories that track equally well, damping interval-to-interval chatter.
    brake_weight
        Weight of the mean brake force (as a fraction of its limit) in the objective: a
        small price on braking, so that traction and brakes never act together.
    window_s, overlap_s
        ``None``: one NLP over the whole journey; ``"auto"``: that on routes shorter than
        1 km, on full-scale lines 50 s windows overlapping by 15 s; 12 s windows
        overlapping by 3 s for a train of more than 50 states per time point (40 wagons
        at ``vehicle`` fidelity, in one process: the whole of CH_StGallen_Wil in 54-73 s
        instead of 138 s, tracking rms 1.8 % higher, largest coupler force 707 instead
        of 469 kN; see ``parallel``);
        20 s windows overlapping by 5 s for a multibody train (with 40 wagons, 264
        states per time point instead of 88: a 50 s window had not converged after 14
        minutes, 20 s windows took 5-37 iterations, median 6, on CH_StGallen_Wil).
        Otherwise overlapping windows of this length, solved one after the other, each
        from where the previous one's kept part ends (it keeps all but its last
        ``overlap_s``; ``None``: with ``"auto"`` windows theirs, with windows of a given
        length 15 s): the cost grows linearly with the route's length. With a reference
        by position (``speed_limits``) a window is a stretch of *route*, the distance the
        warm start covers in ``window_s``, and its duration is free: see
        :func:`solve_inverse`.
    horizon_margin_s, horizon_margin_fraction
        With a reference by time: extra time beyond the warm start's finish (seconds, plus
        a fraction of its journey; ``None``: 0 on routes shorter than 1 km, 5 % on
        full-scale lines), so the finish falls inside the horizon.
    parallel
        Share windows by position between two processes: a forked one solves from a point
        near the journey's middle, where the warm start tracks the reference, and its
        windows take over where the speeds agree with this process's to 1e-3 of their
        scale, the currents and link forces to 1 % (see ``_solve_split``; needs Linux,
        two cores, a single-threaded process to fork, and at least 20 windows).
        ``None``: for the trains that get 12 s windows (40 wagons on CH_StGallen_Wil:
        about 0.6x the time of one process, the same tracking rms to 0.05 %) and for
        multibody trains on full-scale lines (40 wagons: 552 s against 984 s). With 10
        wagons it gained 10 % in one run, and with one wagon lost in one and gained in
        another: their windows are cheap, and the second process costs about as much as
        it saves.
    """

    interval_s: float | None = None
    degree: int | None = None
    voltage_profile: str = "piecewise_constant"
    regularisation: float = 1e-4
    brake_weight: float = 1e-3
    window_s: float | str | None = "auto"
    overlap_s: float | None = None
    horizon_margin_s: float = 0.5
    horizon_margin_fraction: float | None = None
    parallel: bool | None = None

    def __post_init__(self) -> None:
        if self.interval_s is not None and not (self.interval_s > 0 and np.isfinite(self.interval_s)):
            raise SettingsError(
                f"collocation interval must be a positive number of seconds, got {self.interval_s}"
            )
        if self.degree is not None and not 1 <= self.degree <= 9:
            raise SettingsError(f"collocation degree must lie in 1..9, got {self.degree}")
        if self.voltage_profile not in ("piecewise_constant", "continuous"):
            raise SettingsError(
                f"voltage profile must be 'piecewise_constant' or 'continuous', got {self.voltage_profile!r}"
            )
        if self.window_s not in (None, "auto") and not (
            isinstance(self.window_s, int | float) and self.window_s > 0 and np.isfinite(self.window_s)
        ):
            raise SettingsError(f"window must be a positive length of time, got {self.window_s}")
        if self.overlap_s is not None and not (self.overlap_s >= 0 and np.isfinite(self.overlap_s)):
            raise SettingsError(f"window overlap must be >= 0, got {self.overlap_s}")
        if not (self.regularisation >= 0 and np.isfinite(self.regularisation)):
            raise SettingsError(f"regularisation must be a number >= 0, got {self.regularisation}")
        if not (self.brake_weight >= 0 and np.isfinite(self.brake_weight)):
            raise SettingsError(f"brake weight must be a number >= 0, got {self.brake_weight}")


_WARM_START_GAIN_FULL_SCALE = 2000.0  # V/(m/s); CVODES fails on some lines at 5000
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
# cost (MUMPS) grows faster than the window's length, and the more so the more states.
# CH_StGallen_Wil, 40 wagons (88 states), one process: 53.6 / 73.4 s against 137.6 s with
# 50 s windows, tracking rms 4.529 against 4.450 m/s, largest coupler force 707 against
# 469 kN (the short look-ahead pulls away harder); 10 wagons (28 states) gain less and
# track worse (rms 1.602 against 1.484 m/s), so they keep 50 s windows.
_MANY_STATES = 50
# One NLP over the journey reads its guess on the warm start re-timed where it tracks its
# reference within this fraction of the reference speed (see _tracking_clock).
_CLOCK_TRACKING = 0.05
_LINEAR_SOLVERS = ("mumps", "ma27", "ma57", "ma77", "ma86", "ma97", "pardiso", "pardisomkl", "spral", "wsmp")


@dataclass(frozen=True)
class IpoptSettings:
    """Options passed to Ipopt.

    Attributes
    ----------
    linear_solver
        Ipopt's linear solver (``mumps`` ships with CasADi).
    tol
        Ipopt's convergence tolerance; ``None``: 1e-8 on routes shorter than 1 km, 1e-5 on
        full-scale lines (with a heavy train the last barrier stages cost many iterations
        and barely move the optimum: on CH_StGallen_Wil 1e-5 instead of 1e-6 took 369
        instead of 469-499 iterations with 40 wagons, 375 instead of 445 with 10 and 449
        instead of 563 with one; the tracking rms moved by +0.002 m/s (of 4.45), -0.0005
        m/s (of 1.48) and not at all).
    max_iter
        Iteration cap (per window); ``None``: 100 on routes shorter than 1 km, 500 on
        full-scale lines, where a heavy train's window takes 60-140 iterations.
    mumps_scaling
        MUMPS scaling; ``None`` keeps Ipopt's default (77). The default 77 makes MUMPS
        delay pivots and re-factor on this KKT matrix (measured: 13 s instead of 2.6 s on
        the test route), 8 (iterative row/column scaling) does not.
    mumps_pivot_order
        MUMPS fill-reducing ordering: 0 (AMD). On full-scale lines METIS (5) costs the same
        per iteration of a 50 s window and was less robust: with 40 wagons on
        CH_StGallen_Wil three windows took 140-190 iterations under METIS, none more than
        32 under AMD (1177 against 570 iterations in all); on a 1.2 km test the same window
        took 375 iterations under SCOTCH and 16 under AMD.
    mu_init, warm_start_init_point
        Ipopt's initial barrier parameter and whether it starts from the given point as a
        warm start; ``None``: 1e-9 with the warm start on routes shorter than 1 km (the
        feedback warm start is then close to the optimum, and no voltage bound is active
        at it, so the barrier's stages are not needed: on the test route four times over
        as one NLP 3 iterations instead of 5 at 1e-6, the test route itself 3 either
        way, the same optimum), and 1e-6 without the warm start on
        full-scale lines (where it is not: warm_start_init_point took 1.8x more
        iterations on CH_StGallen_Wil with one wagon). On CH_StGallen_Wil at tol 1e-6,
        mu_init 1e-5 instead of 1e-3 took 469 instead of 590 iterations with 40 wagons
        (103 instead of 193 on the first 6 km; 1e-4: 147, 1e-6: 110); at tol 1e-5, 1e-6
        instead of 1e-5 took 317 instead of 369 with 40 wagons (first 6 km: 76 against 93;
        1e-4: 111, 1e-7: 97), 343 instead of 375 with 10 and 394 instead of 449 with one,
        the tracking rms within 0.001 m/s.
    mu_strategy
        Ipopt's barrier update, ``"monotone"`` (Fiacco-McCormick) or ``"adaptive"``. With
        40 wagons, adaptive took 101 instead of 193 iterations on the first 6 km of
        CH_StGallen_Wil (8-9 per window instead of 13), but 34-70 per window instead of
        13-25 on the descents after km 15: monotone is the default.
    acceptable_tol
        Ipopt's "acceptable" tolerance: a window also ends when its error has stayed below
        this for 5 iterations. ``None``: Ipopt's own (1e-6), and 1e-4 for a multibody
        train on a full-scale line, whose windows can otherwise spend hundreds of
        iterations at a dual infeasibility of 3e-5 (measured on CH_StGallen_Wil with 40
        wagons; the round trip checks every result).
    options
        Any further Ipopt options, by name.
    """

    linear_solver: str = "mumps"
    tol: float | None = None
    max_iter: int | None = None
    mumps_scaling: int | None = 8
    mumps_pivot_order: int = 0
    mu_init: float | None = None
    warm_start_init_point: bool | None = None
    mu_strategy: str = "monotone"
    acceptable_tol: float | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.tol is not None and not (self.tol > 0 and np.isfinite(self.tol)):
            raise SettingsError(f"Ipopt tolerance must be a positive number, got {self.tol}")
        if self.linear_solver not in _LINEAR_SOLVERS:
            raise SettingsError(
                f"unknown Ipopt linear solver {self.linear_solver!r}; Ipopt knows {', '.join(_LINEAR_SOLVERS)} "
                "(CasADi's wheels ship mumps)"
            )
        if self.max_iter is not None and self.max_iter < 1:
            raise SettingsError(f"Ipopt iteration cap must be >= 1, got {self.max_iter}")
        if self.mu_strategy not in ("monotone", "adaptive"):
            raise SettingsError(
                f"Ipopt's mu_strategy must be 'monotone' or 'adaptive', got {self.mu_strategy!r}"
            )
        if self.acceptable_tol is not None and not (
            self.acceptable_tol > 0 and np.isfinite(self.acceptable_tol)
        ):
            raise SettingsError(f"Ipopt's acceptable tolerance must be positive, got {self.acceptable_tol}")
        if self.mu_init is not None and not (self.mu_init > 0 and np.isfinite(self.mu_init)):
            raise SettingsError(f"Ipopt's initial barrier parameter must be positive, got {self.mu_init}")


@dataclass
class InverseResult:
    """The NLP's trajectory, its round trip through the integrator, and Ipopt's facts."""

    nlp: Solution
    roundtrip: Solution
    warm_start: Solution
    stats: dict[str, Any]


def _collocation(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radau points, derivative matrix C (d+1 x d) and quadrature weights B (d)."""
    tau = np.append(0.0, ca.collocation_points(degree, "radau"))
    c_mat = np.zeros((degree + 1, degree))
    b_vec = np.zeros(degree)
    for r in range(degree + 1):
        basis = np.poly1d([1.0])
        for q in range(degree + 1):
            if q != r:
                basis *= np.poly1d([1.0, -tau[q]]) / (tau[r] - tau[q])
        deriv = np.polyder(basis)
        for j in range(1, degree + 1):
            c_mat[r, j - 1] = deriv(tau[j])
        if r > 0:
            b_vec[r - 1] = np.polyint(basis)(1.0)
    return tau, c_mat, b_vec


def _multibody_on_line(model: TrainModel) -> bool:
    """Whether some vehicle of the train is several bodies (wheelsets, bogies, carbody)
    and it runs on a full-scale line (where its windows and Ipopt defaults differ)."""
    bodies = model.train.bodies
    return full_scale(model) and len(bodies) > len({body.vehicle for body in bodies})


def _auto(col: CollocationSettings, model: TrainModel) -> CollocationSettings:
    """Fill the route-dependent defaults: on the G-scale routes (shorter than 1 km) one NLP
    of 0.05 s intervals of degree 3; on full-scale lines 1 s intervals of degree 2 in 50 s
    windows overlapping by 15 s, 12 s by 3 s for a train of more than 50 longitudinal
    states, 20 s by 5 s for a multibody train (these two in two processes)."""
    short = not full_scale(model)
    multibody = _multibody_on_line(model)
    many = model.n_longitudinal > _MANY_STATES and not short and not multibody
    interval = col.interval_s if col.interval_s is not None else (0.05 if short else 1.0)
    degree = col.degree if col.degree is not None else (3 if short else 2)
    window_auto, overlap_auto = (20.0, 5.0) if multibody else ((12.0, 3.0) if many else (50.0, 15.0))
    window = col.window_s if col.window_s != "auto" else (None if short else window_auto)
    overlap = (
        col.overlap_s if col.overlap_s is not None else (overlap_auto if col.window_s == "auto" else 15.0)
    )
    parallel = col.parallel if col.parallel is not None else (many or multibody)
    return replace(
        col, interval_s=interval, degree=degree, window_s=window, overlap_s=overlap, parallel=parallel
    )


def _auto_ipopt(ipopt: IpoptSettings, model: TrainModel) -> IpoptSettings:
    """Fill the route-dependent Ipopt defaults (see :class:`IpoptSettings`)."""
    short = not full_scale(model)
    return replace(
        ipopt,
        tol=ipopt.tol if ipopt.tol is not None else (1e-8 if short else 1e-5),
        mu_init=ipopt.mu_init if ipopt.mu_init is not None else (1e-9 if short else 1e-6),
        max_iter=ipopt.max_iter if ipopt.max_iter is not None else (100 if short else 500),
        warm_start_init_point=(
            ipopt.warm_start_init_point if ipopt.warm_start_init_point is not None else short
        ),
        acceptable_tol=(
            ipopt.acceptable_tol
            if ipopt.acceptable_tol is not None
            else (1e-4 if _multibody_on_line(model) else None)
        ),
    )


class _Progress(ca.Callback):
    """Logs Ipopt's iterations (number, objective, constraint violation)."""

    def __init__(self, nx: int, ng: int, every: int = 1) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.every, self.iteration = nx, ng, every, 0
        self.construct("progress", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        if self.iteration % self.every == 0:
            g = np.abs(np.array(arg[ca.nlpsol_out().index("g")])).max() if self.ng else 0.0
            log.info("ipopt iter %3d  objective %.6e  max|g| %.2e", self.iteration, float(arg[1]), g)
        self.iteration += 1
        return [0]


def _scales(model: TrainModel, warm: Solution) -> np.ndarray:
    """Scale of every state: its largest magnitude in the warm start, with floors, so that
    deflections (1e-4 m on the G-scale train, 1e-2 m full scale), currents and chainages
    are all of order one in the NLP."""
    sl = model.slices()
    peak = np.abs(warm.states[: model.nx]).max(axis=1)
    scale = np.maximum(peak, 1e-12)
    # Chainage in units of at most 100 m, not of the route: the gradient and curvature
    # vary over metres, and a route-long unit puts (length / 10 m)^2 into the Hessian.
    scale[sl["s"]] = min(max(10.0, float(peak[0])), 100.0)
    scale[sl["e"]] = np.maximum(peak[sl["e"]], 1e-3 * max(float(peak[sl["e"]].max(initial=0.0)), 1e-9))
    scale[sl["v"]] = max(float(peak[sl["v"]].max()), 1e-3)
    scale[sl["i"]] = max(float(peak[sl["i"]].max()), 1e-3)
    return scale


def solve_inverse(
    model: TrainModel,
    reference: ReferenceSettings | None = None,
    collocation: CollocationSettings | None = None,
    ipopt: IpoptSettings | None = None,
    warm_start: Solution | None = None,
    p: np.ndarray | None = None,
    output: IntegratorSettings | None = None,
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

    Raises
    ------
    InverseError
        If Ipopt does not report success.
    """
    reference = reference or ReferenceSettings()
    col = _auto(collocation or CollocationSettings(), model)
    ipopt = _auto_ipopt(ipopt or IpoptSettings(), model)
    output = output or IntegratorSettings()
    p = model.p0 if p is None else np.asarray(p, dtype=float)
    t_start = time.perf_counter()
    long_model = (
        model
        if not model.options.yaw
        else TrainModel(model.train, model.route, replace(model.options, yaw=False))
    )
    ref = Reference(
        reference,
        model.route,
        model.train.length_m,
        brake_deceleration_mps2=model.train.brake_deceleration_mps2,
    )
    if warm_start is None:
        # A warm start on a grid finer than the collocation points, so that interpolating
        # it into them does not itself violate the collocation equations.
        fine = resolved(output, long_model)
        fine = replace(fine, dt_s=min(fine.dt_s, col.interval_s / (col.degree + 1)))
        gains = [FeedbackSettings().gain_V_per_mps]
        if full_scale(model):
            gains.insert(0, _WARM_START_GAIN_FULL_SCALE)
        for k, gain in enumerate(gains):
            try:
                warm_start = simulate_feedback(
                    long_model, FeedbackSettings(gain_V_per_mps=gain, reference=reference), p=p, settings=fine
                )
                break
            except SimulationError as exc:
                # The stiffer loop can defeat CVODES where traction and brakes switch.
                if k == len(gains) - 1:
                    raise
                log.info("warm start at K = %g failed (%s); K = %g instead", gain, exc, gains[k + 1])
    t_warm = time.perf_counter()

    nx, d, h = long_model.nx, col.degree, col.interval_s
    # With a reference by position, a window of fixed duration has a degenerate optimum: a
    # train that stands still meets the reference's creep speed at the start, and a heavy
    # train that cannot accelerate as the reference does is "closer" to it the slower it
    # goes (measured: 10 wagons in 50 s windows never left the start; 40 wagons in 200 s
    # windows crawled). So each window is a stretch of route instead, of free duration:
    # the train must reach its end, and the tracking error is integrated over the time
    # it takes. Where the reference can be followed, zero error is still the optimum.
    by_position = ref.profile is not None and ref.settings.tracking == "speed"
    finish_body, finish_m = finish_point(long_model)
    finish_position = ca.Function(
        "finish_position", [long_model.x], [long_model.body_positions_expr(long_model.x)[finish_body]]
    )
    ws_states = warm_start.states[: long_model.nx]
    ws_time = warm_start.time_s
    # the warm start's finish-body position, made monotone to invert it (it can roll back
    # by millimetres at the start)
    ws_pos = np.maximum.accumulate(np.array(finish_position.map(ws_states.shape[1])(ws_states)).ravel())
    # The clock the guess is read on: with one NLP over the journey, the warm start re-timed
    # to follow its reference (see _tracking_clock); with windows its own.
    ws_clock = _tracking_clock(warm_start) if col.window_s is None else ws_time
    fraction = col.horizon_margin_fraction
    if fraction is None:  # on a full-scale line the optimum can arrive well after the warm start
        fraction = 0.05 if full_scale(model) else 0.0
    horizon_total = warm_start.journey_time_s * (1 + fraction) + col.horizon_margin_s
    n_total = int(np.ceil(horizon_total / h))
    window_n = n_total if col.window_s is None else min(n_total, max(1, round(col.window_s / h)))
    overlap_n = 0 if window_n == n_total else min(window_n - 1, max(1, round(col.overlap_s / h)))
    n_int = window_n
    horizon = n_int * h
    tau, c_mat, b_vec = _collocation(d)
    scale = _scales(long_model, warm_start)
    v_lo, v_hi = model.train.voltage_min_V, model.train.voltage_max_V
    v_scale = v_hi - v_lo
    continuous = col.voltage_profile == "continuous"
    ivel = long_model.slices()["v"].start + long_model.ref
    v_norm = ref.desired_speed_mps
    err_ws = np.trapezoid(((warm_start.speed_mps - warm_start.reference_speed_mps) / v_norm) ** 2, ws_time)
    # The warm start's tracking error over one window counts as 1.
    track_norm = max(float(err_ws) * horizon / warm_start.journey_time_s, 1e-6 * horizon)
    # ---------------------------------------------------------------- one interval (SX)
    train = model.train
    braked = train.brake_max_force_N > 0
    nvk = 2 if continuous else 1
    nbk = 1 if braked else 0
    nzk = nx * (d + 1)
    nloc = nzk + nvk + nbk + 1
    # [scaled start state; scaled Radau states; voltage(s); brake; time factor of the window]
    wk = ca.SX.sym("wk", nloc)
    k_h = ca.SX.sym("k_h")  # start of the interval at time factor 1, from the window's start
    t_w = ca.SX.sym("t_w")  # start time of the window
    ps = ca.SX.sym("p", long_model.p.numel())
    zk = ca.reshape(wk[:nzk], nx, d + 1)
    vk = wk[nzk : nzk + nvk]
    brake_k = train.brake_max_force_N * wk[nzk + nvk] if braked else ca.SX(0)
    hk = h * wk[-1]  # the interval's length
    cols = [zk[:, j] * scale for j in range(d + 1)]
    counts = ca.DM(long_model.motor_counts)
    s_begin = float(long_model.initial_state()[0])
    isl = long_model.slices()["i"]
    front = long_model.train.front_index
    residuals, inequalities, track, penalty = [], [], 0, 0
    taylor_residuals, taylor_syms, taylor_values = [], [], []
    for j in range(1, d + 1):
        t_j = t_w + wk[-1] * k_h + tau[j] * hk
        volt = v_scale * (vk[0] + tau[j] * (vk[1] - vk[0]) if continuous else vk[0])
        slope = sum(c_mat[r, j - 1] * cols[r] for r in range(d + 1))
        f_j = long_model.ode_brake(cols[j], volt, brake_k, ps)
        residuals.append((slope - hk * f_j) / scale)
        # the same residual for the derivatives, one table call per body (see profiles_taylor)
        s_body_j = long_model.body_positions_expr(cols[j])
        prof_j, syms_j, values_j = long_model.geometry.profiles_taylor(s_body_j)
        f_j_taylor = long_model.ode_core(cols[j], volt, brake_k, ps, prof_j)
        taylor_residuals.append((slope - hk * f_j_taylor) / scale)
        taylor_syms.append(syms_j)
        taylor_values.append(values_j)
        front_j = s_body_j[front]
        v_ref_j = ref.speed_expr(t_j, front_j)
        track += b_vec[j - 1] * hk * ((cols[j][ivel] - v_ref_j) / v_norm) ** 2
        if ref.settings.tracking == "distance":
            # Follow the distance-time profile (the integral of Eq. 18) as well: the position
            # error, weighted as in feedback IS, in units of speed.
            _, d_ref_j = ref.expressions(t_j)
            pos_err = ref.settings.position_gain_per_s * (s_begin + d_ref_j - cols[j][0])
            track += b_vec[j - 1] * hk * (pos_err / v_norm) ** 2
        if braked:  # a small price on braking, so traction and brakes do not fight
            penalty += col.brake_weight * b_vec[j - 1] * hk * wk[nzk + nvk] / horizon
        if train.power_max_W is not None:
            inequalities.append(volt * ca.dot(counts, cols[j][isl]) / train.power_max_W - 1.0)
    n_eq = nx * d
    res_k = ca.vertcat(*residuals, *inequalities)
    nres = res_k.numel()
    track_k = track / track_norm + penalty
    lam_f, lam_k = ca.SX.sym("lam_f"), ca.SX.sym("lam_k", nres)
    res_taylor = ca.vertcat(*taylor_residuals, *inequalities)
    jac_k, hess_k = ca.substitute(
        [
            ca.jacobian(res_taylor, wk),
            ca.triu(ca.hessian(lam_f * track_k + ca.dot(lam_k, res_taylor), wk)[0]),
        ],
        [ca.vertcat(*taylor_syms)],
        [ca.vertcat(*taylor_values)],
    )
    mode = ("serial",)
    ins = [wk, k_h, t_w, ps]
    interval = ca.Function("interval", ins, [res_k, track_k]).map(n_int, *mode)
    jac_fn = ca.Function("interval_jac", ins, [jac_k]).map(n_int, *mode)
    grad_fn = ca.Function("interval_grad", ins, [track_k, ca.gradient(track_k, wk)]).map(n_int, *mode)
    hess_fn = ca.Function("interval_hess", [*ins, lam_f, lam_k], [hess_k]).map(n_int, *mode)

    # ---------------------------------------------------------------- the NLP
    # Local variables of interval k in the global vector w = [vec(Z); V; B; time factor]:
    # its nx (d+1) consecutive state entries, its voltage(s), its brake, and the factor.
    nz = nx * (n_int * d + 1)
    nv = n_int + 1 if continuous else n_int
    nb_ctrl = n_int if braked else 0
    # by position, the kept intervals and the overlap have a time factor each (see the
    # windows below); by time both are 1
    nw = nz + nv + nb_ctrl + 2
    i_tf, i_tf2 = nw - 2, nw - 1
    keep_n = n_int - overlap_n
    local = np.empty((nloc, n_int), dtype=np.int64)
    for k in range(n_int):
        local[:nzk, k] = nx * k * d + np.arange(nzk)
        local[nzk : nzk + nvk, k] = nz + k + np.arange(nvk)
        if braked:
            local[nzk + nvk, k] = nz + nv + k
        local[-1, k] = i_tf if k < keep_n else i_tf2
    t_grid = h * np.arange(n_int)
    w = ca.MX.sym("w", nw)
    pm = ca.MX.sym("p", long_model.p.numel())
    t_off = ca.MX.sym("t0")  # start time of the window
    target = ca.MX.sym("target")  # by position: where the finish body must be at the window's end
    target_keep = ca.MX.sym("target_keep")  # ... and at the end of its kept part
    lam_f_mx = ca.MX.sym("lam_f")
    n_term = 2 if by_position else 0
    lam_g_mx = ca.MX.sym("lam_g", nres * n_int + n_term)
    w_loc = ca.reshape(w[local.ravel(order="F").tolist()], nloc, n_int)
    p_rep = ca.repmat(pm, 1, n_int)
    args = [w_loc, ca.DM(t_grid.reshape(1, -1)), ca.repmat(t_off, 1, n_int), p_rep]
    res, trk = interval(*args)
    vv = w[nz : nz + nv]
    diff = _difference_matrix(nv)
    reg_hess = 2.0 * col.regularisation * ca.mtimes(diff.T, diff)  # constant, sparse
    objective = ca.sum2(trk) + col.regularisation * ca.sumsqr(ca.mtimes(diff, vv))
    g = ca.vec(res)

    # Jacobian: interval k owns rows k*nres..; each block entry lands on one global entry.
    jac_blocks = jac_fn(*args)
    trk_only, grad_blocks = grad_fn(*args)
    jsp = jac_fn.sparsity_out(0)
    jr, jc = (np.array(a) for a in ca.Sparsity(jsp).get_triplet())
    k_of = jc // nloc
    rows = jr + nres * k_of
    cols_g = local[jc % nloc, k_of]
    jac_sp, jac_sel = _assemble(rows, cols_g, nres * n_int, nw)
    jac_g = ca.MX(jac_sp, ca.mtimes(jac_sel, jac_blocks.nz[:]) if jac_blocks.nnz() else 0)
    if by_position:
        # the end of the window: linear in the last state, so no Hessian term
        g_term = (
            ca.vertcat(
                finish_position(w[nz - nx : nz] * scale) - target,
                finish_position(w[nx * keep_n * d : nx * (keep_n * d + 1)] * scale) - target_keep,
            )
            / scale[0]
        )
        g = ca.vertcat(g, g_term)
        jac_g = ca.vertcat(jac_g, ca.jacobian(g_term, w))
    grad_sel = _scatter(local.ravel(order="F"), nw)
    grad_f = ca.mtimes(grad_sel, ca.vec(grad_blocks))
    grad_f[nz : nz + nv] += ca.mtimes(reg_hess, vv)
    objective_f = ca.sum2(trk_only) + col.regularisation * ca.sumsqr(ca.mtimes(diff, vv))

    # Hessian of the Lagrangian, upper triangle: blocks overlap at shared states (and all
    # share the time factor), so sum.
    hess_blocks = hess_fn(*args, lam_f_mx, ca.reshape(lam_g_mx[: nres * n_int], nres, n_int))
    hsp = hess_fn.sparsity_out(0)
    hr, hc = (np.array(a) for a in ca.Sparsity(hsp).get_triplet())
    k_of = hc // nloc
    gr, gc = local[hr, k_of], local[hc % nloc, k_of]
    reg_upper = ca.triu(reg_hess)
    reg_r, reg_c = (np.array(a, dtype=np.int64) for a in reg_upper.sparsity().get_triplet())
    all_r = np.concatenate([np.minimum(gr, gc), nz + reg_r])
    all_c = np.concatenate([np.maximum(gr, gc), nz + reg_c])
    hess_sp, hess_sel = _assemble(all_r, all_c, nw, nw)
    entries = ca.vertcat(hess_blocks.nz[:], lam_f_mx * ca.DM(reg_upper.nonzeros()))
    hess_l = ca.MX(hess_sp, ca.mtimes(hess_sel, entries))

    fun_opts = {"always_inline": False}
    pn = ca.vertcat(pm, t_off, target, target_keep)
    custom = {
        "grad_f": ca.Function(
            "nlp_grad_f", [w, pn], [objective_f, grad_f], ["x", "p"], ["f", "grad_f_x"], fun_opts
        ),
        "jac_g": ca.Function("nlp_jac_g", [w, pn], [g, jac_g], ["x", "p"], ["g", "jac_g_x"], fun_opts),
        "hess_lag": ca.Function(
            "nlp_hess_l",
            [w, pn, lam_f_mx, lam_g_mx],
            [hess_l],
            ["x", "p", "lam_f", "lam_g"],
            ["hess_gamma_x_x"],
        ),
    }

    # ---------------------------------------------------------------- bounds
    lbw = np.full(nw, -np.inf)
    ubw = np.full(nw, np.inf)
    lbw[nz : nz + nv], ubw[nz : nz + nv] = v_lo / v_scale, v_hi / v_scale
    if braked:
        lbw[nz + nv : i_tf], ubw[nz + nv : i_tf] = 0.0, 1.0
    # by time the windows' intervals are h long; by position their length is free
    lbw[i_tf], ubw[i_tf] = _TIME_FACTOR_BOUNDS if by_position else (1.0, 1.0)
    lbw[i_tf2], ubw[i_tf2] = _TIME_FACTOR_BOUNDS if by_position and keep_n < n_int else (1.0, 1.0)
    cur_rows = np.arange(isl.start, isl.stop)
    z_lb = lbw[:nz].reshape(nx, -1, order="F")
    z_ub = ubw[:nz].reshape(nx, -1, order="F")
    if train.rectifier:
        z_lb[cur_rows, 1:] = 0.0  # a rectified generator drives no current back
    if train.current_max_A is not None:
        z_ub[cur_rows, 1:] = train.current_max_A / scale[cur_rows, None]
    lbw[:nz], ubw[:nz] = z_lb.ravel(order="F"), z_ub.ravel(order="F")
    t_col = (t_grid[:, None] + h * tau[None, 1:]).ravel()
    t_loc = np.concatenate([[0.0], t_col])
    t_v = h * np.arange(nv) if continuous else t_grid + 0.5 * h
    lbg = np.concatenate(
        [np.tile(np.concatenate([np.zeros(n_eq), np.full(nres - n_eq, -np.inf)]), n_int), np.zeros(n_term)]
    )
    ubg = np.zeros(nres * n_int + n_term)

    opts: dict[str, Any] = {
        "ipopt.linear_solver": ipopt.linear_solver,
        "ipopt.tol": ipopt.tol,
        "ipopt.max_iter": ipopt.max_iter,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.mu_init": ipopt.mu_init,
        "ipopt.mu_strategy": ipopt.mu_strategy,
        "ipopt.warm_start_init_point": "yes" if ipopt.warm_start_init_point else "no",
        "ipopt.nlp_scaling_method": "none",
    }
    opts |= custom
    if ipopt.mumps_scaling is not None:
        opts["ipopt.mumps_scaling"] = ipopt.mumps_scaling
    if ipopt.acceptable_tol is not None:
        opts["ipopt.acceptable_tol"] = ipopt.acceptable_tol
        opts["ipopt.acceptable_iter"] = 5
    opts["ipopt.mumps_pivot_order"] = ipopt.mumps_pivot_order
    opts |= {f"ipopt.{k}": v for k, v in ipopt.options.items()}
    progress = _Progress(nw, g.numel()) if log.isEnabledFor(logging.DEBUG) else None
    if progress is not None:
        opts["iteration_callback"] = progress
    try:
        solver = ca.nlpsol("inverse", "ipopt", {"x": w, "p": pn, "f": objective, "g": g}, opts)
    except RuntimeError as exc:
        raise InverseError(f"cannot set up Ipopt: {str(exc).splitlines()[-1]}") from None
    t_build = time.perf_counter()
    cpu_build = time.process_time()

    # ---------------------------------------------------------------- the windows
    # One NLP of n_int intervals serves every window: the window's start time (and, by
    # position, its end) is a parameter and its initial state a bound. Windows overlap by
    # overlap_n intervals; each keeps its first n_int - overlap_n (the last keeps all), so
    # the cost grows linearly with the route's length.
    starts = [0]  # by time: the windows' first intervals
    while starts[-1] + n_int < n_total:
        starts.append(min(starts[-1] + n_int - overlap_n, n_total - n_int))
    keep_time = (n_int - overlap_n) * h
    max_windows = _MAX_WINDOWS_FACTOR * (1 + int(np.ceil(horizon_total / keep_time)))
    log.info(
        "inverse NLP: windows of %d intervals of %s%.3g s (%s), degree %d, %d variables, %d constraints",
        n_int, "about " if by_position else "", h,
        "by position, duration free" if by_position else f"{len(starts)} by time", d, nw, g.numel(),
    )  # fmt: skip

    def windows(x_start: np.ndarray, t0: float, i: int, name: str = "window") -> Iterator[_Window]:
        """Solve the windows one after the other from ``x_start`` at time ``t0``."""
        while True:
            pos_here = float(finish_position(x_start))
            tf0, tf1, goal, goal_keep = 1.0, 1.0, np.nan, np.nan
            if by_position:
                # Window i starts where the warm start was at i keep_time, keeps the part up
                # to where it was keep_time later and looks ahead to where it was after
                # the window's length: a schedule of positions fixed in advance, so that
                # window i is the same problem from whichever state it starts (see
                # _solve_split). The guess is the warm start from that time on.
                t_ws = i * keep_time
                goal = float(np.interp(t_ws + horizon, ws_time, ws_pos))
                goal_keep = float(np.interp(t_ws + keep_time, ws_time, ws_pos))
                # the last window runs to the finish once it lies within 1.25 windows (its
                # intervals then stay near h: longer ones would cost accuracy)
                last = col.window_s is None or goal + 0.25 * (goal - pos_here) >= finish_m
                if last:
                    goal = finish_m + _FINISH_MARGIN_M
                    t_goal = float(np.interp(goal, ws_pos, ws_time)) if goal <= ws_pos[-1] else ws_time[-1]
                    tf0 = tf1 = float(np.clip((t_goal - t_ws) / horizon, *_TIME_FACTOR_BOUNDS))
                lbg[-1], ubg[-1] = (-np.inf, np.inf) if last else (0.0, 0.0)
                # From rest, the duration is the warm start's too: free, the train would
                # wait where the reference is a creep speed, at almost no cost (measured:
                # 80 s with 10 wagons, a local optimum Ipopt reached through the free
                # duration).
                at_rest = abs(float(x_start[ivel])) < _REST_SPEED_MPS
                lbw[i_tf], ubw[i_tf] = (tf0, tf0) if at_rest else _TIME_FACTOR_BOUNDS
            else:
                t0 = starts[i] * h
                t_ws = t0
                last = i == len(starts) - 1

            times = (t_ws, keep_time, tf0, tf1)
            guess_z = (
                np.vstack([np.interp(_warm_time(t_loc, *times), ws_clock, row) for row in ws_states])
                / scale[:, None]
            )
            guess_z[:, 0] = x_start / scale
            guess_v = np.interp(_warm_time(t_v, *times), ws_clock, warm_start.voltage_V) / v_scale
            guess_b = np.zeros(nb_ctrl)
            if braked and warm_start.brake_N is not None:
                guess_b = (
                    np.interp(_warm_time(t_grid + 0.5 * h, *times), ws_clock, warm_start.brake_N)
                    / train.brake_max_force_N
                )
            lbw[:nx] = ubw[:nx] = x_start / scale
            w0 = np.clip(np.concatenate([guess_z.ravel(order="F"), guess_v, guess_b, [tf0, tf1]]), lbw, ubw)
            sol = solver(
                x0=w0, p=np.concatenate([p, [t0, goal, goal_keep]]), lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg
            )
            st = solver.stats()
            n_win = i + 1 if by_position else len(starts)
            if not st["success"]:
                where = f" in window {i + 1} (t = {t0:.1f} s, at {pos_here:.0f} m)" if n_win > 1 else ""
                raise InverseError(
                    f"Ipopt did not converge{where}: status {st['return_status']} after {st['iter_count']} iterations"
                )
            wopt = np.array(sol["x"]).ravel()
            z_w = wopt[:nz].reshape(nx, n_int * d + 1, order="F") * scale[:, None]
            # Ipopt relaxes bounds by a relative 1e-8 (bound_relax_factor): the controls are
            # put back inside theirs, so that no sample of a brake force is negative.
            wopt[nz:] = np.clip(wopt[nz:], lbw[nz:], ubw[nz:])
            v_w = wopt[nz : nz + nv] * v_scale
            h_k = h * wopt[local[-1]]  # each interval's length
            h_w = float(h_k[0])
            if not by_position and last and len(starts) > 1 and float(finish_position(z_w[:, -1])) < finish_m:
                # The optimum arrives later than the warm start: one more window, until the
                # finish is passed.
                starts.append(starts[i] + n_int - overlap_n)
                last = False
            keep = n_int if last else (n_int - overlap_n if by_position else starts[i + 1] - starts[i])
            if n_win > 1 or not last:
                log.info(
                    "%s %d: %s in %d iterations, t = %.1f s, %.0f m%s", name, i + 1, st["return_status"],
                    st["iter_count"], t0, pos_here, f", intervals of {h_w:.3g} s" if by_position else "",
                )  # fmt: skip
            yield _Window(
                states=z_w[:, : keep * d + 1],
                time_s=t0 + np.concatenate([[0.0], np.cumsum(h_k[:keep])]),
                voltage_V=v_w[: keep + (1 if (continuous and last) else 0)],
                brake_N=wopt[nz + nv : i_tf][:keep] * train.brake_max_force_N if braked else None,
                iterations=int(st["iter_count"]),
                status=st["return_status"],
                objective=float(sol["f"]),
                last=last,
            )
            x_start = z_w[:, keep * d]
            t0 += float(np.sum(h_k[:keep]))
            i += 1
            if last:
                return
            if i >= max_windows:
                raise InverseError(
                    f"the optimal trajectory has not reached the finish ({finish_m:.1f} m) after {i} windows, "
                    f"t = {t0:.1f} s: it is at {float(finish_position(x_start)):.1f} m"
                )

    x_initial = long_model.initial_state()
    split = _split_point(warm_start, horizon) if _split_allowed(col, by_position, n_total, keep_n) else None
    split_info: dict[str, Any] = {}
    if split is None:
        kept = list(windows(x_initial, 0.0, 0))
    else:
        m = max(1, round(split / keep_time))
        kept, split_info = _solve_split(
            windows, x_initial, m, keep_time, warm_start, _join_difference(long_model, warm_start, scale, p)
        )
    t_solve = time.perf_counter()
    cpu_solve = time.process_time()
    # with two processes, every iteration of both (the windows solved twice included)
    iterations = split_info.pop("iterations", sum(win.iterations for win in kept))
    statuses = [win.status for win in kept]
    # the interval ends of the kept parts (each window's end is the next one's start)
    z_opt = np.hstack([win.states[:, ::d][:, : None if win.last else -1] for win in kept])
    t_ends = np.concatenate([win.time_s[: None if win.last else -1] for win in kept])
    v_opt = np.concatenate([win.voltage_V for win in kept])
    b_opt = np.concatenate([win.brake_N for win in kept]) if braked else None
    stats = {
        "ipopt_status": statuses[-1]
        if len(set(statuses)) == 1
        else ", ".join(f"{name} ({statuses.count(name)} windows)" for name in dict.fromkeys(statuses)),
        "ipopt_success": True,
        "ipopt_iterations": iterations,
        "solve_time_s": t_solve - t_build,
        # this process's CPU time in the windows (with two processes, this one's alone)
        "solve_cpu_time_s": cpu_solve - cpu_build,
        "build_time_s": t_build - t_warm,
        "warm_start_time_s": t_warm - t_start,
        "nlp_variables": int(nw),
        "nlp_constraints": int(g.numel()),
        "windows": len(kept),
        "intervals": len(v_opt) - (1 if continuous else 0),
        "interval_s": h,
        "windows_by": "position" if by_position else "time",
        "degree": d,
        "voltage_profile": col.voltage_profile,
        "objective": sum(win.objective for win in kept),
        **split_info,
    }

    # the NLP trajectory on the interval ends, for comparison with the round trip
    v_ends = np.append(v_opt, v_opt[-1]) if not continuous else v_opt
    b_ends = np.append(b_opt, b_opt[-1]) if b_opt is not None else None
    nlp_sol = Solution(long_model, "inverse", t_ends, z_opt, v_ends, p, None, None, {}, b_ends)
    nlp_sol.reference_speed_mps = ref.speed_along(t_ends, nlp_sol.positions_m[long_model.train.front_index])
    roundtrip = simulate_voltage_history(
        model, t_ends, v_opt, "continuous" if continuous else "piecewise_constant", p=p, settings=output,
        brake_N=b_opt,
    )  # fmt: skip
    roundtrip.method = "inverse"
    roundtrip.reference_speed_mps = ref.speed_along(
        roundtrip.time_s, roundtrip.positions_m[train.front_index]
    )
    nlp_sol.finish_time_s = roundtrip.finish_time_s
    stats["total_time_s"] = time.perf_counter() - t_start
    stats |= _tracking_norms(nlp_sol, roundtrip, ref)
    roundtrip.info |= stats | {"desired_speed_mps": ref.desired_speed_mps}
    log.info(
        "inverse: %s in %d iterations, %.2f s solve, %.2f s build", stats["ipopt_status"], iterations,
        stats["solve_time_s"], stats["build_time_s"],
    )  # fmt: skip
    return InverseResult(nlp_sol, roundtrip, warm_start, stats)


@dataclass
class _Window:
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


def _tracking_clock(warm_start: Solution) -> np.ndarray:
    """The warm start's sample times, re-timed to a train that follows the reference.

    A feedback warm start lags its reference by order 1/K in speed (0.011 m/s at K = 500
    on the test route), so its position falls behind the optimum's by a distance that
    grows with the journey (0.6 m after 55 s, 2.5 m after 260 s), and a guess read at the
    same time puts every gradient and curvature step, smoothed over centimetres, seconds
    away from where the optimum meets it: on the test route four times over Ipopt needed
    9-10 iterations instead of 4. Where the warm start is within
    ``_CLOCK_TRACKING`` of its reference speed, the optimum is taken to follow the
    reference exactly, so the guess covers the warm start's path at the reference's
    speed: the clock runs at ``v / v_ref`` of the warm start's (with a reference by time
    this takes the reference at the warm start's time, not the optimum's, which differ
    only while the reference changes). Elsewhere (at rest, at a power limit) it runs at
    the warm start's rate. Same optimum, fewer iterations: 3 instead of 4 on the test
    route, 5 instead of 9-10 on it four times over.
    """
    speed, ref_speed = warm_start.speed_mps, warm_start.reference_speed_mps
    rate = speed / np.maximum(ref_speed, 1e-9)
    rate = np.where((ref_speed > 0) & (np.abs(rate - 1.0) < _CLOCK_TRACKING), rate, 1.0)
    t = warm_start.time_s
    return t[0] + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])


def _warm_time(t_local: np.ndarray, t_ws: float, keep_s: float, tf_keep: float, tf_over: float) -> np.ndarray:
    """The warm start's times of a window's local times (at time factor 1): the kept part
    at one time factor, the overlap after it at the other."""
    return t_ws + tf_keep * np.minimum(t_local, keep_s) + tf_over * np.maximum(t_local - keep_s, 0.0)


def _split_allowed(col: CollocationSettings, by_position: bool, n_total: int, keep_n: int) -> bool:
    """Whether the windows may be shared between two processes (see ``parallel``)."""
    if not col.parallel or not by_position or col.window_s is None or n_total < _SPLIT_MIN_WINDOWS * keep_n:
        return False
    if not sys.platform.startswith("linux") or threading.active_count() > 1:
        return False  # fork is safe only in a single-threaded process (and tried on Linux only)
    return len(os.sched_getaffinity(0)) >= 2


def _join_difference(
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


def _split_point(warm_start: Solution, horizon_s: float) -> float | None:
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


def _solve_split(
    windows: Callable[..., Iterator[_Window]],
    x_initial: np.ndarray,
    m: int,
    keep_time_s: float,
    warm_start: Solution,
    difference: Callable[[np.ndarray, np.ndarray], float],
) -> tuple[list[_Window], dict[str, Any]]:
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
    first: list[_Window] = []
    second: list[_Window] | None = None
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


def _tracking_norms(nlp: Solution, roundtrip: Solution, ref: Reference) -> dict[str, float]:
    """Tracking error of the NLP and of its round trip, and their disagreement."""
    t_fin = roundtrip.journey_time_s
    keep = nlp.time_s <= t_fin
    err_nlp = nlp.speed_mps[keep] - nlp.reference_speed_mps[keep]
    rt_speed = np.interp(nlp.time_s[keep], roundtrip.time_s, roundtrip.speed_mps)
    err_rt = roundtrip.speed_mps - roundtrip.reference_speed_mps
    after = nlp.time_s[keep] > 1.0
    return {
        "tracking_rms_mps": float(np.sqrt(np.mean(err_nlp**2))),
        "tracking_max_mps": float(np.abs(err_nlp).max()),
        "tracking_max_after_1s_mps": float(np.abs(err_nlp[after]).max()),
        "roundtrip_tracking_rms_mps": float(np.sqrt(np.mean(err_rt**2))),
        "roundtrip_tracking_max_after_1s_mps": float(np.abs(err_rt[roundtrip.time_s > 1.0]).max()),
        "roundtrip_speed_difference_max_mps": float(np.abs(rt_speed - nlp.speed_mps[keep]).max()),
    }


def _difference_matrix(n: int) -> ca.DM:
    """Sparse ``D`` with ``(D v)_k = v_{k+1} - v_k``."""
    rows = np.repeat(np.arange(n - 1), 2)
    cols = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1).ravel()
    vals = np.tile([-1.0, 1.0], n - 1)
    return ca.DM.triplet(rows.tolist(), cols.tolist(), ca.DM(vals), n - 1, n)


def _assemble(rows: np.ndarray, cols: np.ndarray, nrow: int, ncol: int) -> tuple[ca.Sparsity, ca.DM]:
    """Sparsity of the global matrix with entries at (rows, cols), and the 0/1 matrix that
    sums the block entries (in the given order) into its nonzeros (column-major)."""
    key = cols.astype(np.int64) * nrow + rows
    uniq, inverse = np.unique(key, return_inverse=True)
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    sel = ca.DM.triplet(inverse.tolist(), list(range(len(key))), ca.DM.ones(len(key)), len(uniq), len(key))
    return sp, sel


def _scatter(targets: np.ndarray, n: int) -> ca.DM:
    """0/1 matrix adding entries into positions ``targets`` of an ``n``-vector."""
    return ca.DM.triplet(
        targets.tolist(), list(range(len(targets))), ca.DM.ones(len(targets)), n, len(targets)
    )
