"""Forward simulation and feedback inverse simulation with CVODES.

Pipeline position: TrainModel -> **simulate** -> Solution.

Forward simulation holds the track voltage constant (or follows a given voltage history).
Feedback inverse simulation (paper §2.5) closes the loop ``V = K (v_ref - v)``, Eq. (17),
around the same model, with the controller's limits applied.
"""

from __future__ import annotations

import logging
import math
import os
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal, TypeVar

import casadi as ca
import numpy as np

from rail_ocp.errors import RailOcpError, SettingsError
from rail_ocp.interrupt import interruptible
from rail_ocp.io.progress import report as report_progress
from rail_ocp.model.compiled import Compiled
from rail_ocp.model.numeric import call, call_along
from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.reference.profiles import Reference, ReferenceSettings
from rail_ocp.settings_validation import PositiveFloat, settings_dataclass

__all__ = [
    "DivergedError",
    "FeedbackSettings",
    "IntegratorSettings",
    "SimulationError",
    "closed_form_yaw",
    "per_model_cache",
    "simulate_feedback",
    "simulate_forward",
    "simulate_voltage_history",
]

log = logging.getLogger(__name__)
T = TypeVar("T")


class SimulationError(RailOcpError, RuntimeError):
    """The integrator failed, or the train never reached the finish."""


class DivergedError(SimulationError):
    """The run left physics (a speed, voltage or current no train reaches, or a non-finite
    state): it was stopped there and has no result."""


# A state beyond these multiples of the model's own limits is divergence, not a journey.
_DIVERGED_SPEED_FACTOR = 3.0  # of the route's highest speed limit, forwards
_DIVERGED_BACKWARD_FACTOR = 1.0  # of it, backwards
_DIVERGED_ELECTRIC_FACTOR = 10.0  # of the voltage limits, and of the largest motor current


@settings_dataclass
class IntegratorSettings:
    """CVODES settings and the output grid.

    Attributes
    ----------
    dt_s
        Output interval; ``None`` takes 0.01 s on routes shorter than 1 km (the G-scale
        test route) and 1 s on full-scale lines.
    t_max_s
        Give up if the finish is not reached by then.
    chunk_s
        The integration runs in chunks of this length, so it can stop at the finish;
        ``None`` takes 2000 output intervals, at least 20 s.
    rtol, atol
        CVODES tolerances. ``rtol``: ``None`` takes 1e-5 on full-scale lines and on
        G-scale routes where the guided bodies' yaw is in closed form (forward and feedback
        runs on routes with curves, :func:`closed_form_yaw`), else 1e-6. The yaw is what a
        tighter ``rtol`` buys on the test route (feedback IS, K = 500,
        ``bench/bench_feedback_speed.py``): the sections' steady speeds and voltages are
        within 1.31e-7 m/s and 6.54e-5 V of the closed forms at every ``rtol`` from 1e-10
        to 1e-5 (the rest of the transient, not the integrator). With the guided yaw in
        closed form, 1e-5 takes 2,742 steps and keeps the speed within 7.3e-7 m/s, the
        voltage within 3.7e-4 V, the yaw within 1.2e-5 rad and the journey time within
        3e-7 s of a run at ``rtol`` 1e-10 (1e-6: 4,241 steps, 4.8e-8 m/s, 2.4e-5 V,
        1.3e-6 rad). Where the guided yaw is integrated (the voltage histories of a round
        trip), 1e-6 keeps the yaw within 1.9e-4 rad, and 1e-5 no longer turns the train
        through a quarter circle to 1e-3 rad. ``atol`` must resolve spring deflections: ``None`` takes
        a fraction of the deflection of the softest link under 1 % of the train's weight,
        1e-6 of it on the G-scale test route (2e-10 m) and 1e-4 on full-scale lines (5e-6 m
        for a freight train of 40 wagons, a coupler force of about 35 N). On
        CH_StGallen_Wil with 40 wagons (Adams, ``bench/bench_tolerances.py``) the
        full-scale pair takes 2.3-2.6 s against 4.3-4.4 s for ``atol`` 1e-6 of the
        deflection and ``rtol`` 1e-6; the speeds differ by at most 0.25 mm/s, the coupler
        forces by at most 1.2 kN of 438 kN, the journey time by 0.5 ms. (With BDF,
        ``rtol`` 1e-5 failed on CN_Songjiazhuang_Yizhuang, its error test at steps of
        1e-7 s; with Adams it passes there, with 1 and 10 wagons at K = 500, 1000, 2000.)
    method
        CVODES's linear multistep method, ``"bdf"`` or ``"adams"`` (both with Newton
        iterations on the exact Jacobian); ``None``: BDF on routes shorter than 1 km, where
        the G-scale wheelset suspensions are stiff (Adams: 2,931 steps instead of 799 on
        the test route), and Adams-Moulton on full-scale lines, where the step is held by
        accuracy (lightly damped coupler modes, every body crossing every smoothed
        transition), not by stability, and Adams's higher orders take longer steps. On CH_StGallen_Wil at K = 1000 with 40 wagons: 23,547 steps instead of
        29,972, 27,514 right-hand sides instead of 34,269 and 2,305 Jacobians instead of
        2,733, speeds within 0.5 mm/s and coupler forces within 0.7 kN of BDF's.
    compile
        Hand CVODES the model as compiled C code (:attr:`TrainModel.ode_for_cvodes_compiled`, built
        once per model and cached on disk; the same values to rounding). ``True``: always,
        waiting for the compiler if the library is not in the cache, and an error if it
        cannot be compiled; ``False``: never. ``None``: on every route, as
        ``$RAIL_OCP_COMPILE`` says: ``background`` (the default)
        uses the library if it is in the cache and otherwise compiles it in a detached
        process for later runs while this one interprets the model; ``wait`` compiles it
        first; ``off`` never. Without a C compiler, or if it fails, the interpreted model.
        On CH_StGallen_Wil with 40 wagons the feedback IS takes 1.1 s instead of 1.7 s
        (right-hand side 12-20 instead of 45-50 us, Jacobian 38-67 instead of 135 us);
        compiling takes 5-7 s. On the G-scale test route (42 states, no tables) CVODES's
        part of the feedback IS takes a third of the time interpreted (4.5 instead of 27 us
        per right-hand side with the control law around it); compiling takes 2-6 s.
    """

    dt_s: PositiveFloat | None = None
    t_max_s: PositiveFloat = 7200.0
    chunk_s: PositiveFloat | None = None
    rtol: PositiveFloat | None = None
    atol: PositiveFloat | None = None
    method: Literal["bdf", "adams"] | None = None
    compile: bool | None = None


@settings_dataclass
class FeedbackSettings:
    """Settings of the feedback inverse simulation, Eq. (17).

    Attributes
    ----------
    gain_V_per_mps
        The gain K; the paper tunes it to 500.
    clip
        Apply the controller limits (``Train.voltage_min_V``/``voltage_max_V``).
    reference
        The reference to follow (Eq. 18 by default).
    """

    gain_V_per_mps: PositiveFloat = 500.0
    clip: bool = True
    reference: ReferenceSettings = field(default_factory=ReferenceSettings)


def softest_link_deflection_m(model: TrainModel) -> float | None:
    """Deflection of the softest link (coupler or suspension spring) under 1 % of the
    train's weight, the scale of the default ``atol``; ``None`` for a train of one body."""
    train = model.train
    weight = 0.01 * train.mass_kg * train.gravity_mps2
    return min((weight / link.k_N_per_m for link in train.links), default=None)


def resolved(
    settings: IntegratorSettings, model: TrainModel, closed_form_yaw: bool = False
) -> IntegratorSettings:
    """The settings with every ``None`` replaced by its value for this model; with
    ``closed_form_yaw``, for a run that has the guided bodies' yaw in closed form
    (:func:`closed_form_yaw`), which takes the looser default ``rtol``."""
    full = full_scale(model)
    dt = settings.dt_s if settings.dt_s is not None else (1.0 if full else 0.01)
    chunk = settings.chunk_s if settings.chunk_s is not None else max(20.0, 2000 * dt)
    atol = settings.atol
    if atol is None:
        deflection = softest_link_deflection_m(model)
        atol = (1e-4 if full else 1e-6) * deflection if deflection is not None else 1e-9
    rtol = settings.rtol if settings.rtol is not None else (1e-5 if full or closed_form_yaw else 1e-6)
    method = settings.method if settings.method is not None else ("adams" if full else "bdf")
    return replace(settings, dt_s=dt, chunk_s=chunk, atol=atol, rtol=rtol, method=method)


def _cvodes_options(
    model: TrainModel, settings: IntegratorSettings, guided_yaw_integrated: bool = True
) -> dict[str, float | str]:
    """CVODES options. Where the guided bodies' yaw is integrated (``guided_yaw_integrated``), the step
    is capped so that no curve transition is stepped over: their yaw is driven only while
    a body crosses the smoothed curvature step (width w), which takes w / v seconds; without
    a cap, and with nothing longitudinal happening there, CVODES can jump across it and
    miss the curve entirely. With their yaw in closed form (:class:`_GuidedYaw`) nothing is
    a pulse: the unguided bodies follow a heading that changes for good in a curve, and
    the cap is only that no stretch between two breakpoints is stepped over whole."""
    opts: dict[str, float | str] = {
        "abstol": settings.atol,
        "reltol": settings.rtol,
        "max_num_steps": 500000,
        "linear_multistep_method": settings.method,
    }
    if full_scale(model):
        # No step longer than an output interval (or 1 s): on a long level stretch the steps grow
        # until one spans a change of the reference (measured: with atol 1e-4 of the
        # deflection, 10 wagons on TTOBench's 00_var_speed_limit_100 held 33.4 m/s for
        # 10 s under full brake, 5.7 m/s over a lower limit).
        opts["max_step_size"] = min(settings.dt_s, 1.0)
    v_max = 1.2 * max(v for _, v in model.route.speed_limits_mps)
    if not guided_yaw_integrated:
        # no step longer than half the time the train takes over the shortest stretch
        # between two breakpoints of the profiles, so that none is stepped over whole
        # (scipy's BDF without a cap stepped into the test route's gradient changes and
        # missed a steady speed by 1 mm/s; CVODES did not, and this costs it nothing there)
        route = model.route
        marks = {0.0, route.length_m, *(b for b, _ in route.gradients), *(b for b, _, _ in route.curvatures)}
        cap = float(np.diff(sorted(marks)).min(initial=route.length_m)) / (2.0 * v_max)
        opts["max_step_size"] = min(opts.get("max_step_size", np.inf), cap)
    elif model.options.yaw and any(k0 or k1 for _, k0, k1 in model.route.curvatures):
        cap = model.route.smoothing_length_m / (2.0 * v_max)
        opts["max_step_size"] = min(opts.get("max_step_size", np.inf), cap)
    return opts


FULL_SCALE_ROUTE_M = 1000.0  # routes from this length on take the full-scale defaults


def full_scale(model: TrainModel) -> bool:
    """Whether the route is a full-scale line (1 km or more), not a G-scale test track:
    the integrator and NLP defaults switch there (output and intervals of 1 s)."""
    return model.route.length_m >= FULL_SCALE_ROUTE_M


def finish_point(model: TrainModel) -> tuple[int, float]:
    """Index of the body whose chainage ends the run, and the chainage."""
    route, train = model.route, model.train
    body = train.rear_index if route.finish_body == "rear" else train.front_index
    finish = route.finish_position_m
    if finish is None:
        finish = route.length_m
        body = train.front_index
    return body, finish


@dataclass(frozen=True)
class _GuidedYaw:
    """The guided bodies' yaw in closed form, so that CVODES integrates the other states
    only. Eq. (10) as completed (docs/model.md) makes a guided body's yaw rate
    ``kappa(s_j) v_j`` exactly and its yaw the track heading at its chainage (from a start
    at rest): the smoothed heading :meth:`RouteGeometry.heading_expr`, plus the start's
    value. Integrated instead, these rows are driven by a pulse ``kappa'(s_j) v_j**2`` at
    every curvature transition, which CVODES must resolve body by body, with its step
    capped so as not to step over one; nothing else in the model depends on them except
    the unguided bodies' yaw (Eq. 15), which reads them as given.

    ``ode`` is the model's right-hand side on the other rows, ``full`` the whole state and
    ``yaw_rows`` the closed-form rows alone, all functions of those rows (``y``), the
    voltage, the brake force and ``p`` (``full`` and ``yaw_rows`` read ``y`` only);
    ``ode`` and ``yaw_rows`` are compiled into a library of their own (``compiled``;
    ``yaw_rows`` is its extra function)."""

    keep: np.ndarray  # the state rows CVODES integrates
    rows: np.ndarray  # ... and those that follow in closed form
    ode: ca.Function
    full: ca.Function
    yaw_rows: ca.Function  # the state's ``rows`` alone, as ``full`` gives them
    compiled: Compiled

    def integrated(self, x: np.ndarray) -> np.ndarray:
        """The rows of the model's state ``x`` (a vector) that CVODES integrates."""
        return x[self.keep]


def _guided_yaw(model: TrainModel) -> _GuidedYaw | None:
    """The closed form of :class:`_GuidedYaw` for runs from ``model.initial_state()``, or
    ``None``: no yaw states, no guided body, a full-scale line or a straight route (where
    it is not measured: on TTOBench's straight 00_reference with the class 232 and its
    wagons, building and compiling it took minutes), a route read through tables (no
    heading expression), or a start whose guided yaw rates are not ``kappa(s_j) v_j``
    (never at rest)."""
    if not model.options.yaw or model.ode_for_cvodes is not model.ode_with_brake or full_scale(model):
        return None
    if not any(k0 or k1 for _, k0, k1 in model.route.curvatures):
        return None
    guided = [j for j, b in enumerate(model.train.bodies) if b.guided]
    if not guided:
        return None
    x0 = model.initial_state()
    sl = model.slices()
    psi_rows = [sl["psi"].start + j for j in guided]
    r_rows = [sl["r"].start + j for j in guided]
    closed = sorted(psi_rows + r_rows)  # the rows that follow in closed form
    keep = np.setdiff1d(np.arange(model.nx), closed)
    y = ca.SX.sym("y", keep.size)
    x = ca.SX(model.nx, 1)
    for k, i in enumerate(keep):
        x[int(i)] = y[k]
    s_guided = model.body_positions_expr(x)[guided]  # chainages and speeds are kept rows
    s0 = ca.evalf(ca.substitute(s_guided, y, ca.DM(x0[keep])))
    geometry = model.geometry
    rate0 = np.array(ca.evalf(geometry.curvature_expr(s0))).ravel() * x0[sl["v"]][guided]
    if not np.allclose(x0[r_rows], rate0, rtol=0.0, atol=1e-12):
        return None
    heading = x0[psi_rows] + geometry.heading_expr(s_guided) - ca.evalf(geometry.heading_expr(s0))
    rate = geometry.curvature_expr(s_guided) * x[sl["v"]][guided]
    for k in range(len(guided)):
        x[psi_rows[k]] = heading[k]
        x[r_rows[k]] = rate[k]
    u, brake, p = model.u, model.brake, model.p
    names = ["y", "voltage_V", "brake_N", "p"]
    rhs = model.ode_with_brake(x, u, brake, p)[keep.tolist()]
    ode = ca.Function("ode_guided_yaw", [y, u, brake, p], [rhs], names, ["ydot"])
    full = ca.Function("state_guided_yaw", [y, u, brake, p], [x], names, ["x"])
    # what a run evaluates at every sample it keeps: the closed-form rows alone, with
    # their common subexpressions (the bodies' chainages) shared, 0.7x the whole state
    rows = ca.Function("guided_yaw_rows", [y, u, brake, p], [ca.cse(x[closed])], names, ["yaw_rows"])
    # the check point of TrainModel.ode_for_cvodes_compiled, away from rest
    y_check = x0[keep] + 0.01
    u_check = 0.5 * (model.train.voltage_min_V + model.train.voltage_max_V)
    check = [y_check, np.array(u_check), np.array(0.1 * model.train.brake_max_force_N), model.p0]
    return _GuidedYaw(
        keep=keep,
        rows=np.array(closed),
        ode=ode,
        full=full,
        yaw_rows=rows,
        compiled=Compiled(ode, check, extra=[rows]),
    )


@dataclass
class _Loop:
    """What CVODES needs for one control law around one model, built once and kept for
    every later run of the same model, law and settings (:func:`per_model_cache`): the DAE and its
    options, the law as functions, and the integrators by chunk length. Building them
    costs 5-10 ms on the test route, a tenth of the run; a study runs the same model many
    times with other parameter values, and ``p`` and the law's own symbols (the gain, a
    voltage) are parameters of the DAE, not part of it."""

    dae: dict
    opts: dict
    control: ca.Function  # (x, t in the chunk, p with the law's symbols and t0) -> voltage, brake
    along: ca.Function  # (x, t, the law's symbols) -> voltage, brake
    finish_fun: ca.Function  # the finish body's chainage
    finish_row: np.ndarray | None  # ... is finish_row @ x + finish_offset, where it is linear
    finish_offset: float
    guided_yaw: _GuidedYaw | None = None  # where CVODES integrates the other states only
    yaw_rows: ca.Function | None = None  # ... the other rows from those (_GuidedYaw.yaw_rows)
    integrators: dict[int, ca.Function] = field(default_factory=dict)

    def integrator(self, n: int, dt_s: float) -> ca.Function:
        """The integrator over ``n`` output intervals of ``dt_s``."""
        if n not in self.integrators:
            grid = dt_s * np.arange(1, n + 1)
            self.integrators[n] = ca.integrator("train", "cvodes", self.dae, 0.0, grid, self.opts)
        return self.integrators[n]

    def integrate(self, integ: ca.Function, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The model's states on the output grid of ``integ`` (an integrator of
        :attr:`dae`) from the model's state ``x``, with the guided bodies' yaw rows left
        at zero where they follow in closed form: :meth:`complete` fills them in. A run
        needs them only at the samples it keeps (a chunk runs past the finish), and they
        cost 1 us a sample compiled, a quarter of the feedback IS on the test route if
        filled in chunk by chunk; nothing the run checks on the way reads them."""
        if self.guided_yaw is None:
            return _integrate(integ, x, p)
        y = _integrate(integ, self.guided_yaw.integrated(x), p)
        out = np.zeros((x.size, y.shape[1]))
        out[self.guided_yaw.keep] = y
        return out

    def complete(self, x: np.ndarray) -> np.ndarray:
        """States from :meth:`integrate` (columns) with the guided bodies' yaw filled in."""
        if self.guided_yaw is None:
            return x
        unused = [np.zeros(1), np.zeros(1), np.zeros(self.yaw_rows.nnz_in(3))]  # voltage, brake, p
        out = x.copy()
        out[self.guided_yaw.rows] = call_along(self.yaw_rows, [x[self.guided_yaw.keep]], unused)[0]
        return out

    def finish_position(self, x: np.ndarray) -> np.ndarray:
        """The finish body's chainage at each column of ``x`` (a state, or states, from
        :meth:`integrate`)."""
        if self.finish_row is not None:
            return self.finish_row @ x + self.finish_offset
        if x.ndim == 1:
            return call(self.finish_fun, [self.complete(x.reshape(-1, 1))[:, 0]])[0][0, 0]
        return call_along(self.finish_fun, [self.complete(x)])[0]


# The objects a run builds from its model and settings only, by model (weakly: they go
# with it) and by a key that names everything else they are built from.
_CACHE: weakref.WeakKeyDictionary[TrainModel, dict[tuple, object]] = weakref.WeakKeyDictionary()


def per_model_cache(model: TrainModel, key: tuple | None, build: Callable[[], T]) -> T:
    """``build()``, once per ``model`` and ``key`` (every time where ``key`` is ``None``)."""
    if key is None:
        return build()
    per_model = _CACHE.setdefault(model, {})
    if key not in per_model:
        per_model[key] = build()
    return per_model[key]  # type: ignore[return-value]


# A control law: the voltage and brake force (None: no brakes) as expressions of the state
# model.x, the time t and the law's own symbols ``extra``, and a signal the run reports
# along with them (None: none; the feedback's reference speed, evaluated in the same call
# at every sample): (voltage, brake, extra, t, reported).
Law = tuple[ca.SX, ca.SX | None, ca.SX, ca.SX, ca.SX | None]


def _build_loop(
    model: TrainModel,
    law: Law,
    ode_fn: ca.Function,
    settings: IntegratorSettings,
    guided: tuple[_GuidedYaw, ca.Function, ca.Function] | None = None,
) -> _Loop:
    """The :class:`_Loop` of ``law`` around ``ode_fn``, or where ``guided`` is given
    (:func:`_guided_yaw_functions`), around its right-hand side without the guided bodies'
    yaw, which its state function gives."""
    voltage, brake, extra, t, reported = law
    body, _ = finish_point(model)
    t0 = ca.SX.sym("t0")
    pall = ca.vertcat(model.p, extra, t0)
    brake = ca.SX(0) if brake is None else brake
    control = ca.Function("control", [model.x, t, pall], ca.substitute([voltage, brake], [t], [t + t0]))
    guided_yaw, closed_rows = (None, None) if guided is None else (guided[0], guided[2])
    if guided is None:
        sym = _symbol_type(model, ode_fn)
        x_s, t_s, p_s = sym.sym("x", model.nx), sym.sym("t"), sym.sym("p", pall.numel())
        volt_s, brake_s = control(x_s, t_s, p_s)
        ode = ode_fn(x_s, volt_s, brake_s, p_s[: model.p.numel()])
    else:
        ode_fn = guided[1]
        sym = ca.SX if ode_fn is guided[0].ode else ca.MX
        x_s, t_s, p_s = sym.sym("x", guided[0].keep.size), sym.sym("t"), sym.sym("p", pall.numel())
        # the law as a function of the integrated rows: one SX call in the DAE's graph
        y = ca.SX.sym("y", guided[0].keep.size)
        x_law = ca.SX(model.nx, 1)
        for k, i in enumerate(guided[0].keep):
            x_law[int(i)] = y[k]
        yaw_rows = ca.vertcat(*[model.x[int(i)] for i in guided[0].rows])
        if ca.depends_on(ca.vertcat(voltage, brake), yaw_rows):  # else they can stay zero
            x_law = guided[0].full(y, 0, 0, ca.DM.zeros(model.p.numel()))
        law_y = ca.substitute([voltage, brake], [model.x, t], [ca.densify(x_law), t + t0])
        control_y = ca.Function("control_y", [y, t, pall], law_y)
        volt_s, brake_s = control_y(x_s, t_s, p_s)
        ode = ode_fn(x_s, volt_s, brake_s, p_s[: model.p.numel()])
    dae = {"x": x_s, "p": p_s, "t": t_s, "ode": ode}
    # A body's chainage is linear in the state (the reference body's plus lengths and
    # deflections, docs/model.md), so the finish check needs no CasADi call per sample.
    position = model.body_positions_expr(model.x)[body]
    row, offset = None, 0.0
    if ca.is_linear(position, model.x) and not ca.depends_on(position, model.p):
        row = np.array(ca.evalf(ca.jacobian(position, model.x))).ravel()
        offset = float(ca.evalf(ca.substitute(position, model.x, ca.DM.zeros(model.nx))))
    return _Loop(
        dae=dae,
        opts=_cvodes_options(model, settings, guided_yaw_integrated=guided_yaw is None),
        control=control,
        along=ca.Function(
            "u", [model.x, t, extra], [voltage, brake, ca.SX(0) if reported is None else reported]
        ),
        finish_fun=ca.Function("finish_pos", [model.x], [position]),
        finish_row=row,
        finish_offset=offset,
        guided_yaw=guided_yaw,
        yaw_rows=closed_rows,
    )


# The chunk in which the train will reach the finish is cut to what it needs: the time to
# the finish at the speed it has, times this factor, plus FINISH_MARGIN_S. A factor of 2
# covers a uniform braking to a stop at the finish (the mean speed is half the present
# one), so that a cut chunk rarely ends before the finish and adds a restart of CVODES.
FINISH_FACTOR = 2.0
FINISH_MARGIN_S = 1.0


def _chunk_to_finish(n_plan: int, remaining_m: float, speed_mps: float, dt_s: float) -> int:
    """Output intervals of the next chunk: ``n_plan``, or where the finish lies well inside
    it at the present speed, ``n_plan`` halved as often as the finish stays inside (a few
    lengths only, so that the integrators of a study are built once)."""
    if speed_mps <= 0.0:
        return n_plan
    need = (FINISH_FACTOR * remaining_m / speed_mps + FINISH_MARGIN_S) / dt_s
    n = n_plan
    while n % 2 == 0 and n // 2 >= need:
        n //= 2
    return n


def _run(
    model: TrainModel,
    law: Callable[[], Law],
    extra_values: np.ndarray,
    p: np.ndarray,
    settings: IntegratorSettings,
    key: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Integrate chunk by chunk until the finish body passes the finish chainage: the
    times, states, voltages, brake forces and the law's reported signal at the samples,
    and the finish time.

    ``law()`` builds the control law (:data:`Law`), with ``extra_values`` for its symbols;
    the integrator works on chunks of equal length, so absolute time enters as a
    parameter ``t0`` and one integrator serves every chunk. ``key`` names the law for the
    cache of :func:`per_model_cache` (everything it is built from besides the model; ``None``:
    built for this run only), where the integrators are kept for the next run.
    """
    _, finish = finish_point(model)
    n_full = max(1, round(settings.chunk_s / settings.dt_s))
    ode_fn = _ode_function(model, settings)
    guided = _guided_yaw_functions(model, settings)
    loop = per_model_cache(
        model,
        None if key is None else ("loop", key, settings, ode_fn, guided and guided[1]),
        lambda: _build_loop(model, law(), ode_fn, settings, guided),
    )
    speed_row = model.slices()["v"].start + model.ref

    x = model.initial_state()
    xs, ts = [x.reshape(-1, 1)], [np.array([0.0])]
    t_start = 0.0
    # The first chunk is a 32nd of the others: a run that diverges from the start (a loop
    # past its critical gain, unclipped) is stopped after it. The second ends where the
    # first would have ended, so the chunks (where CVODES restarts) lie where they would
    # without the check. A chunk cut short before the finish (_chunk_to_finish) is
    # followed by the rest of it, for the same reason.
    n_chunk = max(1, -(-n_full // 32))
    n_next = n_full - n_chunk if n_full > n_chunk else n_full
    while True:
        grid = settings.dt_s * np.arange(1, n_chunk + 1)
        integ = loop.integrator(n_chunk, settings.dt_s)
        if t_start >= settings.t_max_s:
            v_now = x[model.slices()["v"]][model.ref]
            raise SimulationError(
                f"the train did not reach the finish within t_max = {settings.t_max_s} s: it is at "
                f"{float(loop.finish_position(x)):.1f} m of {finish:.1f} m, at {v_now:.3f} m/s"
                + (" (it rolls back: the traction cannot overcome the gradient)" if v_now < -0.01 else "")
                + (" (it stalled: the traction cannot hold it there)" if abs(v_now) <= 0.01 else "")
            )
        try:
            with interruptible():
                xf = loop.integrate(integ, x, np.concatenate([p, extra_values, [t_start]]))
        except RuntimeError:
            # A long chunk can fail where the controller switches (traction to brakes): the
            # same chunk in ten restarted pieces lets CVODES start afresh at each.
            xf = _in_pieces(loop, settings, n_chunk, x, p, extra_values, t_start)
        _check_physical(model, xf, t_start + grid)
        pos = loop.finish_position(xf)
        report_progress(min(float(pos[-1]), finish), finish, "simulation", "m of route")
        crossed = _crossing(
            np.concatenate([[t_start], t_start + grid]),
            np.concatenate([[loop.finish_position(x)], pos]),
            finish,
        )
        if crossed is not None:
            k, finish_time = crossed  # k counts the chunk's start sample
            xs.append(xf[:, :k])
            ts.append(t_start + grid[:k])
            break
        xs.append(xf)
        ts.append(t_start + grid)
        if t_start > 1.0 and np.all(np.abs(xf[model.slices()["v"], -1]) < 1e-4):
            pall_now = np.concatenate([p, extra_values, [t_start]])
            volt_now = float(loop.control(loop.complete(xf[:, -1:])[:, 0], grid[-1], pall_now)[0])
            raise SimulationError(
                f"the train stalled at t = {t_start + grid[-1]:.1f} s at {xf[0, -1]:.2f} m, before the finish: "
                + _stall_cause(model, float(xf[0, -1]), volt_now)
            )
        x = xf[:, -1]
        t_start += grid[-1]
        n_chunk = _chunk_to_finish(n_next, finish - float(pos[-1]), float(x[speed_row]), settings.dt_s)
        n_next = n_next - n_chunk if n_chunk < n_next else n_full
    t_all = np.concatenate(ts)
    x_all = loop.complete(np.hstack(xs))
    u_all, b_all, r_all = call_along(loop.along, [x_all, t_all], [extra_values])
    # The states were checked chunk by chunk: the whole check again only for a voltage out of bounds.
    if not np.all(np.abs(u_all) <= physical_bounds(model)["voltage_abs_max_V"]):
        _check_physical(model, x_all, t_all, u_all)
    return t_all, x_all, u_all, b_all, r_all, float(finish_time)


def _integrate(integ: ca.Function, x0: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The states on the integrator's output grid (nx by its length), from ``x0``."""
    return call(integ, {integ.index_in("x0"): x0, integ.index_in("p"): p})[integ.index_out("xf")]


def _stall_cause(model: TrainModel, position_m: float, voltage_V: float) -> str:
    """Why a train stands: the voltage against its limit, and the gradient there."""
    train = model.train
    gradient = float(model.geometry.gradient_at([position_m])[0])
    at_limit = voltage_V >= train.voltage_max_V * (1 - 1e-3)
    volts = f"at its voltage limit {train.voltage_max_V:g} V" if at_limit else f"at {voltage_V:.3g} V"
    return f"{volts} on a gradient of {1000 * gradient:.1f} permil"


def physical_bounds(model: TrainModel) -> dict[str, float]:
    """Bounds no run of this model crosses unless it diverged: the fastest forward and
    backward speed (multiples of the route's top speed limit, or forwards of the motors'
    no-load speed at the top voltage where that is higher: a forward run at the voltage
    limit is not bound by the speed limits), the largest voltage (a
    multiple of the controller's limits) and motor current (a multiple of the largest a
    motor can draw: the top voltage plus the back-EMF at the speed bound, over its
    resistance; a forward run applies no current limit, so a start at a fixed voltage may
    exceed ``current_max_A`` many times)."""
    train = model.train
    v_top = max(v for _, v in model.route.speed_limits_mps)
    volt = max(abs(train.voltage_min_V), abs(train.voltage_max_V))
    no_load = max(
        (
            volt * 0.5 * m.wheel_diameter_m / (m.back_emf_V_per_rad_per_s * m.gear_ratio)
            for m in train.motors
            if m.back_emf_V_per_rad_per_s > 0
        ),
        default=0.0,
    )
    speed_max = _DIVERGED_SPEED_FACTOR * max(v_top, no_load)
    current = max(
        (
            (volt + m.back_emf_V_per_rad_per_s * m.gear_ratio * speed_max / (0.5 * m.wheel_diameter_m))
            / m.resistance_ohm
            for m in train.motors
            if m.resistance_ohm > 0
        ),
        default=math.inf,
    )
    return {
        "speed_max_mps": speed_max,
        "speed_min_mps": -_DIVERGED_BACKWARD_FACTOR * v_top,
        "voltage_abs_max_V": _DIVERGED_ELECTRIC_FACTOR * volt,
        "current_abs_max_A": _DIVERGED_ELECTRIC_FACTOR * current,
    }


def _check_physical(
    model: TrainModel, xf: np.ndarray, t_s: np.ndarray, voltage_V: np.ndarray | None = None
) -> None:
    """Raise :class:`DivergedError` at the first output sample that leaves
    :func:`physical_bounds`. During the run the states are checked after every chunk (a
    voltage far out of bounds drives the current out of bounds at once); the voltage itself,
    once the run is over."""
    bounds = physical_bounds(model)
    sl = model.slices()
    volt = np.zeros(xf.shape[1]) if voltage_V is None else voltage_V
    speeds, currents = xf[sl["v"]], xf[sl["i"]]
    checks = [
        (~np.all(np.isfinite(xf), axis=0), "a state is not a finite number"),
        (speeds.max(axis=0, initial=-np.inf) > bounds["speed_max_mps"], "a speed of {v:.4g} m/s"),
        (speeds.min(axis=0, initial=np.inf) < bounds["speed_min_mps"], "a speed of {v:.4g} m/s"),
        (~(np.abs(volt) <= bounds["voltage_abs_max_V"]), "a voltage of {u:.4g} V"),
        (
            np.abs(currents).max(axis=0, initial=0.0) > bounds["current_abs_max_A"],
            "a motor current of {i:.4g} A",
        ),
    ]
    found = [(int(np.argmax(bad)), what) for bad, what in checks if bad.any()]
    if not found:
        return
    k, what = min(found)
    v = speeds[:, k][np.argmax(np.abs(speeds[:, k]))] if speeds.size else math.nan
    i = currents[:, k][np.argmax(np.abs(currents[:, k]))] if currents.size else math.nan
    raise DivergedError(
        f"the run diverged at t = {t_s[k]:.2f} s, at {xf[0, k]:.4g} m: "
        + what.format(v=v, u=volt[k], i=i)
        + f" (bounds: speed {bounds['speed_min_mps']:.3g} to {bounds['speed_max_mps']:.3g} m/s, "
        f"|voltage| {bounds['voltage_abs_max_V']:.3g} V, |current| {bounds['current_abs_max_A']:.3g} A)"
    )


def _ode_function(model: TrainModel, settings: IntegratorSettings) -> ca.Function:
    """The right-hand side CVODES gets: compiled (on every route, by default), or
    :attr:`TrainModel.ode_for_cvodes` (which is :attr:`TrainModel.ode_with_brake` itself on
    a route without tables) while the library is not built yet or cannot be."""
    return _compiled_or_not(model.ode_for_cvodes_compiled, model.ode_for_cvodes, settings)


def _guided_yaw_functions(
    model: TrainModel, settings: IntegratorSettings
) -> tuple[_GuidedYaw, ca.Function, ca.Function] | None:
    """:func:`_guided_yaw` of the model (built once per model), with its right-hand side
    and closed-form rows (:attr:`_GuidedYaw.yaw_rows`) compiled or interpreted as
    :func:`_compiled_or_not` decides."""
    guided = _model_guided_yaw(model)
    if guided is None:
        return None
    ode = _compiled_or_not(guided.compiled, guided.ode, settings)
    rows = guided.compiled.extra(guided.yaw_rows.name()) if ode is not guided.ode else None
    return guided, ode, rows or guided.yaw_rows


def _compiled_or_not(
    compiled: Compiled, interpreted: ca.Function, settings: IntegratorSettings
) -> ca.Function:
    """The compiled function of ``compiled`` or ``interpreted``, as
    :attr:`IntegratorSettings.compile` and ``$RAIL_OCP_COMPILE`` say."""
    mode = os.environ.get("RAIL_OCP_COMPILE", "background")
    if mode not in ("background", "wait", "off"):
        raise SettingsError(f"RAIL_OCP_COMPILE must be 'background', 'wait' or 'off', got {mode!r}")
    if settings.compile is None:
        if mode == "off":
            return interpreted
        return compiled.get(background=mode == "background") or interpreted
    if not settings.compile:
        return interpreted
    fast = compiled.get()
    if fast is None:
        raise SimulationError(
            "compile=True, but the model could not be compiled (no C compiler, or it failed: "
            "see the log); set CC to a C compiler, or leave compile at None"
        )
    return fast


def _symbol_type(model: TrainModel, ode_fn: ca.Function) -> type:
    """SX for :attr:`TrainModel.ode_with_brake` (inlined: CasADi's AD gives CVODES the
    Jacobian), else MX: a graph around the call, so that CVODES's Jacobian is the one the
    function brings (custom or compiled; 40 wagons on CH_StGallen_Wil: 1.99-2.15 s
    instead of 2.30-2.37 s in one process, before compiling)."""
    return ca.SX if ode_fn is model.ode_with_brake else ca.MX


def _in_pieces(
    loop: _Loop, settings: IntegratorSettings, n_chunk: int, x: np.ndarray,
    p: np.ndarray, extra_values: np.ndarray, t_start: float, pieces: int = 10,
) -> np.ndarray:  # fmt: skip
    """One chunk integrated as ``pieces`` restarted sub-chunks (same output grid)."""
    n_sub = max(1, n_chunk // pieces)
    grid = settings.dt_s * np.arange(1, n_sub + 1)
    sub = ca.integrator("train_piece", "cvodes", loop.dae, 0.0, grid, loop.opts)
    blocks, xk, t_k = [], x, t_start
    for _ in range(int(np.ceil(n_chunk / n_sub))):
        try:
            with interruptible():
                xb = loop.integrate(sub, xk, np.concatenate([p, extra_values, [t_k]]))
        except RuntimeError as exc:
            lines = str(exc).splitlines()
            detail = next((ln for ln in lines if "CV_" in ln or "At t" in ln), lines[-1])
            raise SimulationError(
                f"CVODES failed between t = {t_k:.2f} s and {t_k + n_sub * settings.dt_s:.2f} s: {detail.strip()}"
            ) from None
        blocks.append(xb)
        xk, t_k = xb[:, -1], t_k + n_sub * settings.dt_s
    return np.hstack(blocks)[:, :n_chunk]


def _model_guided_yaw(model: TrainModel) -> _GuidedYaw | None:
    """:func:`_guided_yaw` of ``model``, built once per model."""
    return per_model_cache(model, ("guided_yaw",), lambda: _guided_yaw(model))


def closed_form_yaw(model: TrainModel) -> bool:
    """Whether the forward and feedback runs of this model have the guided bodies' yaw in
    closed form (:class:`_GuidedYaw`): on G-scale routes with curves."""
    return _model_guided_yaw(model) is not None


def simulate_forward(
    model: TrainModel,
    voltage_V: float = 5.6,
    p: np.ndarray | None = None,
    settings: IntegratorSettings | None = None,
) -> Solution:
    """Forward simulation at a constant track voltage, from rest to the finish."""
    settings = resolved(settings or IntegratorSettings(), model, closed_form_yaw(model))
    p = model.p0 if p is None else p

    def law() -> Law:
        v_sym = ca.SX.sym("V")
        return v_sym, None, v_sym, ca.SX.sym("t"), None

    t_all, x_all, u_all, _, _, t_fin = _run(model, law, np.array([voltage_V]), p, settings, key=("forward",))
    log.info("forward simulation at %.3f V reached the finish at t = %.2f s", voltage_V, t_fin)
    return Solution(model, "forward", t_all, x_all, u_all, p, None, t_fin, {"voltage_V": voltage_V})


def voltage_limits(model: TrainModel, speed: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Lowest and highest voltage the controller may apply at a given speed.

    Besides the fixed limits: a rectified generator (``Train.rectifier``) cannot drive
    current back, so the voltage stays at or above the back-EMF ``E(v)``; a current limit
    caps it at ``R i_max + E(v)``, a power limit at the root of ``V (V - E) / R = P / n``
    for ``n`` motors. The motors are taken as identical (the first one's constants).
    """
    train = model.train
    lo, hi = ca.SX(train.voltage_min_V), ca.SX(train.voltage_max_V)
    if not train.motors:
        return lo, hi
    m = train.motors[0]
    r_w = 0.5 * m.wheel_diameter_m
    emf = m.back_emf_V_per_rad_per_s * m.gear_ratio * speed / r_w  # Eqs. (4)-(6) in steady state
    if train.rectifier:
        lo = ca.fmax(lo, emf)
    if train.current_max_A is not None:
        hi = ca.fmin(hi, m.resistance_ohm * train.current_max_A + emf)
    if train.power_max_W is not None:
        per_motor = train.power_max_W / train.motor_count
        hi = ca.fmin(hi, 0.5 * (emf + ca.sqrt(emf**2 + 4.0 * m.resistance_ohm * per_motor)))
    return lo, hi


def feedback_control(
    model: TrainModel, reference: Reference, fb: FeedbackSettings, t: ca.SX, gain: ca.SX
) -> tuple[ca.SX, ca.SX | None]:
    """The controller of Eq. (17), ``V = K (v_ref - v)``, within the controller's limits,
    and the friction brake force where the train has brakes.

    The demand ``D = K (v_ref - v)`` drives the motors while it lies above the lowest
    voltage ``V_lo``; below it, the brakes take the rest, ``A (V_lo - D)`` newtons with
    ``A`` the steady traction per volt, so the demand passes from traction to braking
    without a jump or a dead band.
    """
    from rail_ocp.model.steady import traction_coefficients

    speed = model.x[model.slices()["v"]][model.ref]
    front = model.body_positions_expr(model.x)[model.train.front_index]
    err = reference.speed_expr(t, front) - speed
    if reference.settings.tracking == "distance":
        _, d_ref = reference.expressions(t)
        s_start = model.initial_state()[0]
        err += reference.settings.position_gain_per_s * (s_start + d_ref - model.x[0])
    demand = gain * err  # Eq. (17)
    if not fb.clip:
        return demand, None
    lo, hi = voltage_limits(model, speed)
    # The lower limit wins: above the speed where the back-EMF exceeds the top voltage a
    # rectifier blocks (zero current) rather than letting the motors drive current back.
    voltage = ca.fmax(ca.fmin(demand, hi), lo)
    if model.train.brake_max_force_N <= 0:
        return voltage, None
    per_volt, _ = traction_coefficients(model.train)
    brake = ca.fmin(ca.fmax(per_volt * (lo - demand), 0.0), model.train.brake_max_force_N)
    return voltage, brake


def simulate_feedback(
    model: TrainModel,
    feedback: FeedbackSettings | None = None,
    p: np.ndarray | None = None,
    settings: IntegratorSettings | None = None,
) -> Solution:
    """Feedback inverse simulation (paper §2.5): the loop of Eq. (17) around the model."""
    feedback = feedback or FeedbackSettings()
    settings = resolved(settings or IntegratorSettings(), model, closed_form_yaw(model))
    p = model.p0 if p is None else p
    reference = per_model_cache(
        model,
        ("reference", feedback.reference),
        lambda: Reference(
            feedback.reference,
            model.route,
            model.train.length_m,
            brake_deceleration_mps2=model.train.brake_deceleration_mps2,
        ),
    )
    has_brake = model.train.brake_max_force_N > 0 and feedback.clip

    def law() -> Law:
        t, gain = ca.SX.sym("t"), ca.SX.sym("K")
        front = model.body_positions_expr(model.x)[model.train.front_index]
        speed_ref = reference.speed_expr(t, front)  # as feedback_control reads it
        return (*feedback_control(model, reference, feedback, t, gain), gain, t, speed_ref)

    try:
        t_all, x_all, u_all, b_all, ref_all, t_fin = _run(
            model, law, np.array([feedback.gain_V_per_mps]), p, settings,
            key=("feedback", feedback.reference, feedback.clip),
        )  # fmt: skip
    except DivergedError as exc:
        raise DivergedError(f"{exc}; {_loop_verdict(model, feedback, reference, p)}") from None
    log.info("feedback IS with K = %g reached the finish at t = %.2f s", feedback.gain_V_per_mps, t_fin)
    return Solution(
        model,
        "feedback",
        t_all,
        x_all,
        u_all,
        p,
        ref_all,
        t_fin,
        {
            "gain_V_per_mps": feedback.gain_V_per_mps,
            "desired_speed_mps": reference.desired_speed_mps,
            "reference_profile": reference.settings.profile,
        },
        brake_N=b_all if has_brake else None,
    )


def _loop_verdict(model: TrainModel, feedback: FeedbackSettings, reference: Reference, p: np.ndarray) -> str:
    """Why a feedback run diverged, as far as the linearised loop on the first section tells."""
    from rail_ocp.simulate.stability import critical_gain

    section = model.route.sections[0][0]
    gain = feedback.gain_V_per_mps
    try:
        k_crit = critical_gain(model, reference.desired_speed_mps, section, p=p)
    except RuntimeError as exc:  # no steady state to linearise about
        return f"K = {gain:g} V/(m/s); no critical gain on {section} ({str(exc).splitlines()[-1]})"
    clip = "" if feedback.clip else ", and the voltage is not clipped (--no-clip)"
    if k_crit is None:
        return f"the linearised loop on {section} is stable at every gain: K = {gain:g} V/(m/s){clip}"
    if gain >= k_crit:
        return (
            f"the loop is past its critical gain: K = {gain:g} V/(m/s) >= {k_crit:.0f} V/(m/s), "
            f"the linearised loop on {section} is unstable{clip}"
        )
    return f"K = {gain:g} V/(m/s) is below the critical gain {k_crit:.0f} V/(m/s) on {section}{clip}"


def _positions(model: TrainModel, x_all: np.ndarray, body: int) -> np.ndarray:
    """Chainage of one body along a trajectory."""
    fun = ca.Function("body_position", [model.x], [model.body_positions_expr(model.x)[body]])
    return call_along(fun, [x_all])[0]


def _crossing(t_s: np.ndarray, pos_m: np.ndarray, finish_m: float) -> tuple[int, float] | None:
    """First sample at or past ``finish_m`` (never the first), and the interpolated time
    at which the body passed it; ``None`` if it never does."""
    passed = np.nonzero(pos_m[1:] >= finish_m)[0]
    if not passed.size:
        return None
    k = int(passed[0]) + 1
    frac = (finish_m - pos_m[k - 1]) / (pos_m[k] - pos_m[k - 1])
    return k, float(t_s[k - 1] + frac * (t_s[k] - t_s[k - 1]))


def simulate_voltage_history(
    model: TrainModel,
    time_s: np.ndarray,
    voltage_V: np.ndarray,
    profile: str = "piecewise_constant",
    p: np.ndarray | None = None,
    settings: IntegratorSettings | None = None,
    brake_N: np.ndarray | None = None,
) -> Solution:
    """Forward simulation under a given voltage history (the round trip of an NLP).

    Parameters
    ----------
    time_s
        Interval ends ``t_0 = 0 < t_1 < ... < t_N`` (the inverse's windows by position
        have intervals of their own length each).
    voltage_V
        ``N`` values held over each interval (``"piecewise_constant"``), or ``N + 1``
        values at the interval ends, linear in between (``"continuous"``).
    """
    settings = resolved(settings or IntegratorSettings(), model)
    p = model.p0 if p is None else p
    time_s = np.asarray(time_s, dtype=float)
    voltage_V = np.asarray(voltage_V, dtype=float)
    lengths = np.diff(time_s)
    n_int = len(time_s) - 1
    b_int = np.zeros(n_int) if brake_N is None else np.asarray(brake_N, dtype=float)[:n_int]
    continuous = profile == "continuous"
    ode_fn = _ode_function(model, settings)
    sym = _symbol_type(model, ode_fn)
    u, bk, p_sym = sym.sym("u"), sym.sym("brake"), sym.sym("p", model.p.numel())
    x = sym.sym("x", model.nx + continuous)
    if continuous:
        # The voltage becomes a state with a piecewise-constant slope: exactly linear.
        ode = ca.vertcat(ode_fn(x[: model.nx], x[model.nx], bk, p_sym), u)
        u_int = np.diff(voltage_V) / lengths
        x0 = np.append(model.initial_state(), voltage_V[0])
    else:
        ode = ode_fn(x, u, bk, p_sym)
        u_int = voltage_V[:n_int]
        x0 = model.initial_state()
    # One integrator call per interval: CVODES restarts at every jump of the input.
    dae = {"x": x, "p": ca.vertcat(p_sym, u, bk), "ode": ode}
    opts = _cvodes_options(model, settings)
    integrators: dict[float, tuple[ca.Function, np.ndarray]] = {}  # one per interval length
    blocks = [x0.reshape(-1, 1)]
    times = [np.zeros(1)]
    subs = []
    xk = x0
    try:
        for k in range(n_int):
            h = float(f"{lengths[k]:.9g}")  # a uniform grid's diff differs in its last bits
            if h not in integrators:
                n_sub = max(1, round(h / settings.dt_s))
                grid = (h / n_sub) * np.arange(1, n_sub + 1)
                integrators[h] = (ca.integrator("history", "cvodes", dae, 0.0, grid, opts), grid)
            integ, grid = integrators[h]
            with interruptible():
                xf = _integrate(integ, xk, np.concatenate([p, [u_int[k], b_int[k]]]))
            blocks.append(xf)
            times.append(time_s[k] + grid)
            subs.append(len(grid))
            xk = xf[:, -1]
    except RuntimeError as exc:
        raise SimulationError(
            f"CVODES failed in the voltage-history simulation at t = {time_s[k]:.2f} s: {exc}"
        ) from None
    t_all = np.concatenate(times)
    x_all = np.hstack(blocks)
    if profile == "continuous":
        u_all, x_all = x_all[-1], x_all[:-1]
    else:
        u_all = np.append(np.repeat(u_int, subs), u_int[-1])
    body, finish = finish_point(model)
    crossed = _crossing(t_all, _positions(model, x_all, body), finish)
    if crossed is None:
        raise SimulationError(
            f"the train did not reach the finish within the voltage history ({time_s[-1]:.2f} s)"
        )
    k, finish_time = crossed
    keep = k + 1
    b_all = np.append(np.repeat(b_int, subs), b_int[-1])[:keep] if brake_N is not None else None
    return Solution(
        model, "forward", t_all[:keep], x_all[:, :keep], u_all[:keep], p, None, float(finish_time), {}, b_all
    )
