"""A train's optimal-control problem, declared as data.

In the spirit of rockit, smaller and specific to trains::

    ocp = TrainOcp(model)                        # states and controls from the model
    ocp.minimize(ocp.integral(1.0))              # minimum time
    ocp.bound("voltage_V", 0.0, 12.0)            # the controller's limits (the default)
    ocp.subject_to(ocp.power_W, upper=p_max_W)   # a path inequality
    ocp.pass_position(finish_m)                  # an event: the finish, at the end
    ocp.free_final_time()

The states are the model's (yaw-free: nothing longitudinal depends on yaw); the controls are
the track voltage and, where the train has brakes, the friction brake force. Expressions are
CasADi SX in the declaration's symbols (``x``, ``voltage_V``, ``brake_N``, ``t_s``, ``p``)
and the helpers built from them (``speed_mps``, ``front_m``, ``power_W``, ...).
:mod:`rail_ocp.ocp.transcription` turns a declaration into one NLP.

The independent variable is time (``TrainOcp(model)``) or a pseudo-distance ``sigma``
along the track (``TrainOcp(model, independent="distance")``), in metres, with

    dt / dsigma = 1 / w(v),    w(v) = sqrt(v^2 + v_eps^2)

(``v`` the reference body's speed, ``v_eps`` = ``rest_speed_mps``). It is an exact change
of the independent variable: the states obey ``dx/dsigma = f(x, u) / w``, a cost
``integral(L dt)`` is ``integral(L / w dsigma)``, path constraints are unchanged. Where the
train runs (``v >> v_eps``), sigma is the distance run, so the grid's nodes sit at nearly
fixed chainages (speed limits, gradients and the optimum's switches fall where the grid
is); at rest sigma advances as ``v_eps t``, so starting from and stopping at rest are
regular (a pure distance formulation has ``dt/ds = 1/v``, singular at both ends). Time
becomes one more state, ``t_s`` in the stage functions is that state, and the events'
time windows constrain it at their node.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel

__all__ = ["AuxControl", "CostTerm", "PathConstraint", "PositionEvent", "TrainOcp", "state_scales"]

CONTROLS = ("voltage_V", "brake_N")
BOUNDED = (*CONTROLS, "current_A")


@dataclass(frozen=True)
class CostTerm:
    """``integral(integrand dt) / scale`` over the horizon."""

    integrand: ca.SX
    scale: float


@dataclass(frozen=True)
class AuxControl:
    """A control that enters costs and path constraints but not the model's equations (an
    epigraph variable: a bound on a minimum of expressions, smooth where the minimum is
    not), within ``[lower, upper]``, in units of ``scale`` in the NLP."""

    name: str
    symbol: ca.SX
    lower: float
    upper: float
    scale: float


@dataclass(frozen=True)
class PathConstraint:
    """``lower <= expression <= upper`` at every collocation point, in units of ``scale``;
    ``name`` tells the constraint apart (``""``: anonymous)."""

    expression: ca.SX
    lower: float
    upper: float
    scale: float
    name: str = ""


@dataclass(frozen=True)
class PositionEvent:
    """A condition where a body reaches a chainage.

    Attributes
    ----------
    position_m
        The chainage.
    passed
        ``True``: the body is at or beyond it (``>=``); ``False``: exactly there.
    after_intervals
        The grid node the event is pinned to, in intervals from the start; ``None``: the
        horizon's end. An event before the end cuts the grid there: each part has its own
        time factor, so the body can reach the chainage at any time.
    time_s
        The time window in which the node must lie (``(-inf, T)``: no later than ``T``).
    speed_mps
        The reference body's speed bounds at the node.
    body
        The body's index; ``None``: the body whose chainage ends the run.
    """

    position_m: float
    passed: bool = False
    after_intervals: int | None = None
    time_s: tuple[float, float] | None = None
    speed_mps: tuple[float, float] | None = None
    body: int | None = None


class TrainOcp:
    """The optimal-control problem of one train on its route.

    Parameters
    ----------
    model
        The train on its route, without yaw states (``ModelOptions(yaw=False)``).
    independent
        ``"time"``, or ``"distance"``: the pseudo-distance ``sigma`` of the module
        docstring (the grid's intervals are then metres of sigma, the horizon's factor a
        length factor, and the problem's time a state).
    rest_speed_mps
        ``v_eps`` of ``w(v) = sqrt(v^2 + v_eps^2)`` in distance mode: below this speed
        sigma advances with time rather than with distance.
    """

    def __init__(self, model: TrainModel, independent: str = "time", rest_speed_mps: float = 1.0) -> None:
        if not (rest_speed_mps > 0 and np.isfinite(rest_speed_mps)):
            raise SettingsError(f"rest_speed_mps must be a positive number, got {rest_speed_mps}")
        if independent not in ("time", "distance"):
            raise SettingsError(f"independent variable must be 'time' or 'distance', got {independent!r}")
        if model.options.yaw:
            raise SettingsError("an optimal-control problem is declared on the model without yaw states")
        self.model = model
        self.independent = independent
        self.rest_speed_mps = float(rest_speed_mps)
        train = model.train
        sl = model.slices()
        self.x = ca.SX.sym("x", model.nx)
        self.voltage_V = ca.SX.sym("voltage_V")
        self.brake_N = ca.SX.sym("brake_N")
        self.t_s = ca.SX.sym("t_s")
        self.p = ca.SX.sym("p", model.p.numel())
        self.braked = train.brake_max_force_N > 0
        self.speed_index = sl["v"].start + model.ref
        self.current_rows = np.arange(sl["i"].start, sl["i"].stop)
        #: speed of the reference body
        self.speed_mps = self.x[self.speed_index]
        #: chainage of every body
        self.positions_m = model.body_positions_expr(self.x)
        #: chainage of the front body
        self.front_m = self.positions_m[train.front_index]
        #: the motors' currents together
        self.current_A = ca.dot(ca.DM(model.motor_counts), self.x[sl["i"]])
        #: electrical power drawn from the track
        self.power_W = self.voltage_V * self.current_A
        self.costs: list[CostTerm] = []
        self.aux_controls: list[AuxControl] = []
        self.control_change_weight = 0.0
        self.constraints: list[PathConstraint] = []
        self.events: list[PositionEvent] = []
        self.bounds: dict[str, tuple[float, float]] = {
            "voltage_V": (train.voltage_min_V, train.voltage_max_V)
        }
        if self.braked:
            self.bounds["brake_N"] = (0.0, train.brake_max_force_N)
        self.initial_state = np.asarray(model.initial_state(), dtype=float)
        self.final_time_factor: tuple[float, float] = (1.0, 1.0)
        self.state_scale = np.ones(model.nx)
        #: the time state's unit in distance mode
        self.time_scale_s = 10.0
        #: with a drive voltage (:meth:`drive_voltage`): the voltage is this plus the control
        self.voltage_offset_V: ca.SX | None = None
        self.drive_scale_V = 1.0

    # ------------------------------------------------------------ objective
    def integral(self, integrand: ca.SX | float, scale: float = 1.0) -> CostTerm:
        """The integral of ``integrand`` over the horizon, in units of ``scale``."""
        if not (scale > 0 and np.isfinite(scale)):
            raise SettingsError(f"a cost's scale must be a positive number, got {scale}")
        return CostTerm(ca.SX(integrand), float(scale))

    def minimize(self, term: CostTerm) -> None:
        """Add a stage cost (an :meth:`integral`) to the objective."""
        self.costs.append(term)

    def minimize_time(self, scale: float = 1.0) -> None:
        """Add the duration, ``integral(1 dt)``, to the objective."""
        self.minimize(self.integral(1.0, scale))

    def penalise_control_changes(self, weight: float) -> None:
        """Add ``weight * sum((dV / (V_max - V_min))^2)`` over the voltage's steps."""
        if not (weight >= 0 and np.isfinite(weight)):
            raise SettingsError(f"a control-change weight must be a number >= 0, got {weight}")
        self.control_change_weight = float(weight)

    # ------------------------------------------------------------ constraints
    def control(self, name: str, lower: float, upper: float, scale: float = 1.0) -> ca.SX:
        """A new auxiliary control (:class:`AuxControl`), for costs and path constraints."""
        if name in BOUNDED or any(a.name == name for a in self.aux_controls):
            raise SettingsError(f"the problem has a control named {name!r} already")
        if not (np.isfinite(lower) and np.isfinite(upper) and lower <= upper):
            raise SettingsError(f"bounds of {name} must be finite with lower <= upper, got {lower}, {upper}")
        if not (scale > 0 and np.isfinite(scale)):
            raise SettingsError(f"a control's scale must be a positive number, got {scale}")
        symbol = ca.SX.sym(name)
        self.aux_controls.append(AuxControl(name, symbol, float(lower), float(upper), float(scale)))
        return symbol

    @property
    def aux_vector(self) -> ca.SX:
        """The auxiliary controls' symbols, stacked."""
        return ca.vertcat(*(a.symbol for a in self.aux_controls)) if self.aux_controls else ca.SX(0, 1)

    def bound(self, name: str, lower: float, upper: float) -> None:
        """Bounds on a control (``voltage_V``, ``brake_N``) or on every motor current
        (``current_A``, after the initial point)."""
        if name not in BOUNDED or (name == "brake_N" and not self.braked):
            raise SettingsError(f"cannot bound {name!r}: the problem bounds {', '.join(self.bounds_known())}")
        if not lower <= upper:
            raise SettingsError(f"bounds of {name} must satisfy lower <= upper, got {lower} > {upper}")
        self.bounds[name] = (float(lower), float(upper))

    def bounds_known(self) -> tuple[str, ...]:
        """The names :meth:`bound` accepts."""
        return tuple(n for n in BOUNDED if n != "brake_N" or self.braked)

    def subject_to(
        self,
        expression: ca.SX,
        lower: float = -np.inf,
        upper: float = np.inf,
        scale: float = 1.0,
        name: str = "",
    ) -> None:
        """A path inequality ``lower <= expression <= upper`` at every collocation point;
        ``scale`` makes it of order one (for example the power limit itself); ``name``
        finds its rows again (:meth:`~rail_ocp.ocp.transcription.Transcription.path_rows`)."""
        if not (np.isfinite(lower) or np.isfinite(upper)):
            raise SettingsError("a path constraint needs a finite lower or upper bound")
        if not (scale > 0 and np.isfinite(scale)):
            raise SettingsError(f"a constraint's scale must be a positive number, got {scale}")
        self.constraints.append(
            PathConstraint(ca.SX(expression), float(lower), float(upper), float(scale), name)
        )

    def at_position(
        self,
        position_m: float,
        *,
        passed: bool = False,
        after_intervals: int | None = None,
        time_s: tuple[float, float] | None = None,
        speed_mps: tuple[float, float] | None = None,
        body: int | None = None,
    ) -> None:
        """An event where a body reaches a chainage (see :class:`PositionEvent`)."""
        if after_intervals is not None and after_intervals < 1:
            raise SettingsError(f"an event's node must lie after the first interval, got {after_intervals}")
        if after_intervals is None and any(e.after_intervals is None for e in self.events):
            raise SettingsError("the horizon's end has an event already")
        self.events.append(PositionEvent(float(position_m), passed, after_intervals, time_s, speed_mps, body))

    def pass_position(self, position_m: float, no_later_than_s: float | None = None) -> None:
        """At the horizon's end the finish body has passed ``position_m`` (by time
        ``no_later_than_s``, if given)."""
        window = None if no_later_than_s is None else (-np.inf, float(no_later_than_s))
        self.at_position(position_m, passed=True, time_s=window)

    def drive_voltage(self, offset_V: ca.SX, scale_V: float) -> None:
        """Make the control the *drive voltage* ``u``: the track voltage is
        ``voltage_V = u + offset_V(x)``, with ``offset_V`` an expression of the states (a
        motor's back-emf: then ``u`` sets the current, and the force, independently of the
        speed, as a force-controlled train). The voltage's bounds become path constraints;
        ``scale_V`` is ``u``'s unit (for the back-emf: the resistance times the current
        limit)."""
        if not (scale_V > 0 and np.isfinite(scale_V)):
            raise SettingsError(f"a drive voltage's scale must be a positive number, got {scale_V}")
        if ca.depends_on(ca.SX(offset_V), ca.vertcat(self.voltage_V, self.brake_N, self.t_s)):
            raise SettingsError("a drive voltage's offset is a function of the states only")
        self.voltage_offset_V = ca.SX(offset_V)
        self.drive_scale_V = float(scale_V)

    def start_at(self, state: np.ndarray) -> None:
        """The initial state (default: the model's, at rest at the start)."""
        self.initial_state = np.asarray(state, dtype=float).copy()

    # ------------------------------------------------------------ time and scaling
    @property
    def in_distance(self) -> bool:
        """Whether the independent variable is the pseudo-distance sigma."""
        return self.independent == "distance"

    def free_final_time(self, factor_bounds: tuple[float, float] = (0.05, 20.0)) -> None:
        """Let the horizon's duration (in distance mode: its length in sigma) vary between
        the given multiples of its nominal length (the intervals' count times their
        length)."""
        lo, hi = factor_bounds
        if not 0 < lo <= hi:
            raise SettingsError(f"time factor bounds must satisfy 0 < lower <= upper, got {factor_bounds}")
        self.final_time_factor = (float(lo), float(hi))

    def fix_final_time(self) -> None:
        """The horizon lasts its nominal length (the default)."""
        self.final_time_factor = (1.0, 1.0)

    @property
    def free_time(self) -> bool:
        """Whether the horizon's duration is a decision variable."""
        return self.final_time_factor != (1.0, 1.0)

    def scale_states(self, scale: np.ndarray) -> None:
        """The states' scales: the NLP's state variables are the states divided by them."""
        scale = np.asarray(scale, dtype=float)
        if scale.shape != (self.model.nx,) or not np.all((scale > 0) & np.isfinite(scale)):
            raise SettingsError(f"state scales must be {self.model.nx} positive numbers")
        self.state_scale = scale.copy()

    def scale_states_like(self, solution: Solution) -> None:
        """Scale every state by its largest magnitude along a trajectory (a warm start), with
        floors, so that deflections (1e-4 m on the G-scale train, 1e-2 m full scale),
        currents and chainages are all of order one in the NLP. The time state (distance
        mode) is scaled like the chainage, in units of at most 100 s."""
        self.scale_states(state_scales(self.model, solution))
        self.time_scale_s = min(max(1.0, float(solution.time_s[-1])), 100.0)

    def copy(self) -> TrainOcp:
        """An independent copy (events, costs and bounds its own)."""
        twin = copy.copy(self)
        twin.costs, twin.constraints, twin.events, twin.aux_controls = (
            list(self.costs),
            list(self.constraints),
            list(self.events),
            list(self.aux_controls),
        )
        twin.bounds = dict(self.bounds)
        return twin

    @property
    def voltage_scale_V(self) -> float:
        """The voltage variable's unit: the width of its bounds (with a drive voltage: the
        drive voltage's scale)."""
        if self.voltage_offset_V is not None:
            return self.drive_scale_V
        lo, hi = self.bounds["voltage_V"]
        return hi - lo if hi > lo else max(abs(hi), 1.0)

    @property
    def brake_scale_N(self) -> float:
        """The brake variable's unit: its upper bound (the brake's limit)."""
        return self.bounds["brake_N"][1] if self.braked else 1.0


def state_scales(model: TrainModel, warm: Solution) -> np.ndarray:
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
