"""The sweep's commands: what one scenario runs, on a worker or in this process.

A command takes the model (built once per worker and model key, see :func:`model_for`),
the parameter vector with the scenario's changes, and the scenario's settings, and
returns the run's summary (a JSON-ready dictionary, as ``railocp <command>`` writes it)
and optionally tables to keep in the run's directory. :data:`COMMANDS` is the registry:
a new command is one :func:`register` call.

The feedback controller's limits (:func:`rail_ocp.simulate.integrate.voltage_limits`: the
rectifier's lowest voltage, the top voltage of the current and power limits, and the
brake's traction per volt) are computed from the train file's motor constants, and the
reference's braking curves from its brake force over its mass, not from the parameter
vector: :func:`controller_parameters` names the parameters they depend on, and the spec
refuses to sweep them for a command that uses them.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rail_ocp.errors import RailOcpError, SettingsError
from rail_ocp.sweep.keys import MODEL_KEYS, is_parameter

if TYPE_CHECKING:
    import pandas as pd

    from rail_ocp.model.train_model import TrainModel
    from rail_ocp.scenario import Train

__all__ = [
    "COMMANDS",
    "Command",
    "controller_parameters",
    "execute",
    "execute_batch",
    "execute_minimum_time",
    "minimum_time_group",
    "model_for",
    "parameter_pattern",
    "parameter_vector",
    "register",
]

log = logging.getLogger(__name__)

Settings = dict[str, Any]
Runner = Callable[["TrainModel", np.ndarray, Settings], tuple[dict[str, Any], dict[str, "pd.DataFrame"]]]


def _uses_nothing(settings: Settings) -> frozenset[str]:
    return frozenset()


@dataclass(frozen=True)
class Command:
    """A registered sweep command.

    Attributes
    ----------
    name
        Its name in a spec's ``command``.
    run
        ``run(model, p, settings) -> (summary, tables)``.
    settings
        The settings it takes besides the model keys and the model parameters.
    figures
        The summary figures ``--plot`` draws by default.
    yaw
        Build the model with yaw states: ``None`` where the fidelity is multibody (as the
        command line does), ``False`` for a command that never needs them.
    accepts_parameters
        Whether the runner applies model-parameter changes (``eco`` cannot:
        :func:`rail_ocp.ocp.eco.solve_eco` takes no parameter vector).
    uses
        ``uses(settings)``: what of :func:`controller_parameters` a scenario uses,
        ``"limits"`` (the feedback controller's) and ``"braking"`` (the reference's
        braking curves); their parameters cannot be swept.
    model_defaults
        The model keys' defaults where they differ from every other command's.
    one_of
        Settings of which every scenario gives exactly one (a ``false`` flag counts as
        not given).
    batched
        Whether its runs are short enough (simulations: a tenth of a second on the test
        route) that several go to a worker as one Dask task (:func:`execute_batch`).
    """

    name: str
    run: Runner
    settings: frozenset[str]
    figures: tuple[str, ...]
    yaw: bool | None = None
    accepts_parameters: bool = True
    uses: Callable[[Settings], frozenset[str]] = _uses_nothing
    model_defaults: tuple[tuple[str, Any], ...] = ()
    one_of: tuple[str, ...] = ()
    batched: bool = False


COMMANDS: dict[str, Command] = {}

_REFERENCE = ("sigma", "v_des", "profile", "tracking")
_BRAKING = frozenset({"braking"})
_BOTH = frozenset({"limits", "braking"})
_NLP = (
    "interval",
    "window",
    "degree",
    "voltage_profile",
    "regularisation",
    "linear_solver",
    "tol",
    "max_iter",
)


def register(
    name: str,
    settings: tuple[str, ...],
    figures: tuple[str, ...],
    yaw: bool | None = None,
    accepts_parameters: bool = True,
    uses: Callable[[Settings], frozenset[str]] | None = None,
    model_defaults: dict[str, Any] | None = None,
    one_of: tuple[str, ...] = (),
    batched: bool = False,
) -> Callable[[Runner], Runner]:
    """Add a command to :data:`COMMANDS` (a decorator of its runner; the arguments are
    :class:`Command`'s attributes)."""

    def add(func: Runner) -> Runner:
        keys = frozenset(settings) | frozenset(MODEL_KEYS)
        defaults = tuple((model_defaults or {}).items())
        COMMANDS[name] = Command(
            name,
            func,
            keys,
            figures,
            yaw,
            accepts_parameters,
            uses or _uses_nothing,
            defaults,
            one_of,
            batched,
        )
        return func

    return add


# --------------------------------------------------------------------------- models


_MODEL_DEFAULTS: dict[str, Any] = {
    "route": "test",
    "train": "br232_gondola",
    "wagons": None,
    "load": None,
    "fidelity": "multibody",
}


@functools.lru_cache(maxsize=8)
def _cached_model(key: tuple[Any, ...], yaw: bool) -> TrainModel:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.consist import load_consist

    route, train, wagons, load, fidelity = key
    consist = load_consist(train, wagons=wagons, load=load, fidelity=fidelity)
    return TrainModel(consist, load_route(route), ModelOptions(yaw=yaw))


def model_key(settings: Settings, command: Command) -> tuple[Any, ...]:
    """``(route, train, wagons, load, fidelity)`` of a scenario, defaults filled in."""
    defaults = _MODEL_DEFAULTS | dict(command.model_defaults)
    return tuple(settings.get(k, d) for k, d in defaults.items())


def model_for(settings: Settings, command: Command) -> tuple[TrainModel, bool]:
    """The model of a scenario, from this process's cache (one build per model key), and
    whether it came from the cache."""
    key = model_key(settings, command)
    yaw = key[-1] == "multibody" if command.yaw is None else command.yaw
    hits = _cached_model.cache_info().hits
    model = _cached_model(key, yaw)
    return model, _cached_model.cache_info().hits > hits


def parameter_pattern(name: str) -> re.Pattern[str]:
    """The parameter names a spec's name stands for (``*`` matches any text)."""
    return re.compile(re.escape(name).replace(r"\*", ".*"))


def controller_parameters(train: Train) -> dict[str, tuple[str, str]]:
    """The model parameters (by name in the parameter vector) that the feedback
    controller's limits and the reference's braking curves are computed from, with what
    each one sets: ``(use, what)``, ``use`` ``"limits"`` or ``"braking"``.

    :func:`rail_ocp.simulate.integrate.voltage_limits` takes the motors' constants from
    the train (the first motor's, all motors being taken as identical): the back-EMF
    ``E(v) = Ke G v / r_w`` of a rectifier's lowest voltage, ``R i_max + E(v)`` of the
    current limit and the root of ``V (V - E) / R = P / n`` of the power limit;
    :func:`rail_ocp.simulate.integrate.feedback_control` brakes with the steady traction
    per volt, ``sum 2 n Kt / (r_w R)`` (Eq. 7). The reference's braking curves
    (:class:`rail_ocp.reference.speed_limits.SpeedLimitSettings`) decelerate at the brake
    force over the train file's mass (:attr:`rail_ocp.scenario.Train.brake_deceleration_mps2`),
    so a swept body mass does not move them. A train without these limits and brakes (the
    paper's G-scale train: fixed voltage limits) depends on none.
    """
    emf = ("Ke [V s/rad]", "gear ratio [-]", "wheel diameter [m]")
    uses: list[tuple[tuple[str, ...], str]] = []
    if train.rectifier:
        uses.append((emf, "rectifier's lowest voltage E(v)"))
    if train.current_max_A is not None:
        uses.append((("R [ohm]", *emf), "current limit's top voltage R i_max + E(v)"))
    if train.power_max_W is not None:
        uses.append((("R [ohm]", *emf), "power limit's top voltage"))
    if train.brake_max_force_N > 0:
        uses.append((("R [ohm]", "Kt [N m/A]", "wheel diameter [m]"), "brake's traction per volt"))
    out: dict[str, tuple[str, str]] = {}
    for suffixes, limit in uses:
        for motor in train.motors:
            for suffix in suffixes:
                out.setdefault(f"{motor.name} {suffix}", ("limits", f"controller's {limit}"))
    if train.brake_max_force_N > 0:
        for body in train.bodies:
            out[f"{body.name} mass [kg]"] = (
                "braking",
                "reference's braking deceleration, brake force / mass",
            )
    return out


def parameter_vector(model: TrainModel, changes: dict[str, float]) -> np.ndarray:
    """The model's parameter vector with the scenario's changes (``*`` in a name matches
    any text: ``"loco.motor* L [H]"`` is every locomotive motor's inductance).

    Raises
    ------
    SettingsError
        A name that matches no parameter, or a value that is not finite.
    """
    p = model.p0.copy()
    for name, value in changes.items():
        if not math.isfinite(value):
            raise SettingsError(f"model parameter {name!r} must be finite, got {value}")
        pattern = parameter_pattern(name)
        hits = [i for i, n in enumerate(model.parameter_names) if pattern.fullmatch(n)]
        if not hits:
            some = ", ".join(repr(n) for n in model.parameter_names[:4])
            raise SettingsError(
                f"no model parameter {name!r} in train {model.train.name!r} (its names are like {some})"
            )
        p[hits] = value
    return p


# --------------------------------------------------------------------------- settings


def _reference(s: Settings) -> Any:
    from rail_ocp.reference.profiles import ReferenceSettings

    return ReferenceSettings(
        profile=s.get("profile", "auto"),
        sigma_per_s=s.get("sigma", 8.0),
        desired_speed_mps=s.get("v_des"),
        tracking=s.get("tracking", "speed"),
    )


def _integrator(s: Settings) -> Any:
    from rail_ocp.simulate.integrate import IntegratorSettings

    return IntegratorSettings(dt_s=s.get("dt"), compile=s.get("compile"))


def _feedback_settings(s: Settings, gain: float | None = None) -> Any:
    from rail_ocp.simulate.integrate import FeedbackSettings

    return FeedbackSettings(
        gain_V_per_mps=s.get("gain", 500.0) if gain is None else gain,
        clip=s.get("clip", True),
        reference=_reference(s),
    )


def _nlp(s: Settings) -> tuple[Any, Any]:
    from rail_ocp.ocp.inverse import CollocationSettings, IpoptSettings

    window = s.get("window")
    col = CollocationSettings(
        interval_s=s.get("interval"),
        degree=s.get("degree"),
        voltage_profile=s.get("voltage_profile", "piecewise_constant"),
        regularisation=s.get("regularisation", 1e-4),
        window_s="auto" if window is None else window,
    )
    ipopt = IpoptSettings(
        linear_solver=s.get("linear_solver", "mumps"), tol=s.get("tol"), max_iter=s.get("max_iter")
    )
    return col, ipopt


def _tables(sol: Any, s: Settings, save: str) -> dict[str, pd.DataFrame]:
    if save != "solution":
        return {}
    from rail_ocp.reports.export import solution_frame

    return {"solution": solution_frame(sol)}


# --------------------------------------------------------------------------- commands


@register(
    "forward", ("voltage", "dt", "compile"), ("journey_time_s", "energy_J", "max_speed_mps"), batched=True
)
def _forward(model: TrainModel, p: np.ndarray, s: Settings) -> tuple[dict[str, Any], dict[str, Any]]:
    from rail_ocp.reports.export import summary
    from rail_ocp.simulate.integrate import simulate_forward

    voltage = s.get("voltage", 5.6)
    lo, hi = model.train.voltage_min_V, model.train.voltage_max_V
    if not lo <= voltage <= hi:
        raise SettingsError(f"voltage {voltage} V lies outside the controller limits [{lo}, {hi}] V")
    sol = simulate_forward(model, voltage, p=p, settings=_integrator(s))
    return summary(sol), _tables(sol, s, s["_save"])


@register(
    "feedback",
    ("gain", "clip", "dt", "compile", *_REFERENCE),
    ("journey_time_s", "energy_J", "max_coupler_force_N", "critical_gain_V_per_mps"),
    uses=lambda s: _BOTH if s.get("clip", True) else _BRAKING,
    batched=True,
)
def _feedback(model: TrainModel, p: np.ndarray, s: Settings) -> tuple[dict[str, Any], dict[str, Any]]:
    from rail_ocp.reports.export import summary
    from rail_ocp.simulate.integrate import simulate_feedback
    from rail_ocp.simulate.stability import critical_gain, detect_limit_cycle

    fb = _feedback_settings(s)
    sol = simulate_feedback(model, fb, p=p, settings=_integrator(s))
    out = summary(sol)
    section = model.route.sections[0][0]
    try:
        k_crit = critical_gain(model, sol.info["desired_speed_mps"], section, p=p)
    except RuntimeError as exc:  # no steady state to linearise about
        log.warning("no stability check on %s: %s", section, str(exc).splitlines()[-1])
        k_crit = None
    cycle = detect_limit_cycle(sol)
    out |= {
        "critical_gain_V_per_mps": k_crit,
        "limit_cycle": cycle.detected,
        "voltage_saturated_fraction": cycle.saturated_fraction,
        "voltage_limit_switches": cycle.limit_switches,
    }
    if cycle.detected:  # a mean over a limit cycle is no steady value
        for row in out["sections"]:
            for key in ("steady_speed_mps", "steady_voltage_V", "steady_tractive_force_N"):
                row.pop(key, None)
    return out, _tables(sol, s, s["_save"])


@register(
    "inverse",
    ("dt", "compile", *_REFERENCE, *_NLP),
    ("journey_time_s", "energy_J", "solve_time_s", "ipopt_iterations"),
    uses=lambda s: _BRAKING,
)
def _inverse(model: TrainModel, p: np.ndarray, s: Settings) -> tuple[dict[str, Any], dict[str, Any]]:
    from rail_ocp.ocp.inverse import solve_inverse
    from rail_ocp.reports.export import summary

    col, ipopt = _nlp(s)
    result = solve_inverse(model, _reference(s), col, ipopt, p=p, output=_integrator(s))
    stats = {k: v for k, v in result.stats.items() if isinstance(v, bool | int | float | str | None)}
    return summary(result.roundtrip) | stats, _tables(result.roundtrip, s, s["_save"])


@register(
    "compare",
    ("gain", "sigma", "v_des", "dt", "compile", *_NLP),
    ("voltage_difference_rms_V", "feedback_energy_J", "inverse_energy_J", "journey_time_difference_s"),
    uses=lambda s: _BOTH,
)
def _compare(model: TrainModel, p: np.ndarray, s: Settings) -> tuple[dict[str, Any], dict[str, Any]]:
    from rail_ocp.ocp.compare import compare, compare_frame

    col, ipopt = _nlp(s)
    fb = _feedback_settings(s | {"profile": "auto", "tracking": "speed"})
    cmp = compare(model, fb, col, ipopt, _integrator(s), p=p)
    tables = {"compare": compare_frame(cmp)} if s["_save"] == "solution" else {}
    return dict(cmp.summary), tables


def starting_check(model: TrainModel) -> None:
    """Refuse a route whose steepest climb needs more force than the train can start with.

    The starting force is every motor's at standstill, ``2 n Kt / r_w`` per ampere (Eq. 7)
    times the current limit, or times ``V_max / R`` where that is lower (no back-EMF at
    rest, Eqs. 4-6). The
    force needed is the whole weight's component on the steepest gradient the reference
    body meets (which a point-mass model feels; a train of many bodies spreads over
    gentler ones) plus the Davis constant terms. Where it exceeds the starting force, a
    train that stops there cannot go on, and the flat-out run, the eco command's first
    guess, would take an unbounded time.

    Raises
    ------
    SettingsError
        The train cannot climb the route's steepest gradient.
    """
    from rail_ocp.simulate.integrate import finish_point

    train, route = model.train, model.route
    force_N = 0.0
    for m in train.motors:
        amps = train.voltage_max_V / m.resistance_ohm
        if train.current_max_A is not None:
            amps = min(amps, train.current_max_A)
        force_N += m.count * len(m.wheelsets) * 2.0 * m.torque_Nm_per_A / (0.5 * m.wheel_diameter_m) * amps
    start_m = float(model.initial_state()[0])
    chainage = np.linspace(start_m, finish_point(model)[1], 20001)
    gradient = np.asarray(model.geometry.gradient_at(chainage), dtype=float)
    k = int(np.argmax(gradient))
    steepest = float(gradient[k])
    need_N = train.mass_kg * train.gravity_mps2 * steepest / math.hypot(1.0, steepest)
    need_N += sum(v.davis_a_N for v in train.vehicles)
    if need_N > force_N:
        raise SettingsError(
            f"train {train.name!r} ({train.mass_kg / 1e3:.0f} t) cannot climb route {route.name!r}: "
            f"{need_N / 1e3:.0f} kN needed on its steepest gradient, {1e3 * steepest:.1f} permil at "
            f"{chainage[k]:.0f} m, against a starting force of {force_N / 1e3:.0f} kN"
        )


@register(
    "eco",
    ("trip_time", "time_reserve", "minimum_time", "interval", "dt"),
    ("energy_kWh", "regenerated_kWh", "trip_time_s", "minimum_time_s"),
    yaw=False,
    accepts_parameters=False,
    model_defaults={
        "route": "ttobench:00_var_speed_limit_100",
        "train": "ttobench:NL_Intercity_VIRM6",
        "fidelity": "point",
    },
    one_of=("trip_time", "time_reserve", "minimum_time"),
)
def _eco(model: TrainModel, p: np.ndarray, s: Settings) -> tuple[dict[str, Any], dict[str, Any]]:
    """``railocp eco``: the energy-optimal run under ``trip_time`` (s) or ``time_reserve``
    (percent over the minimum running time, as ``--time-reserve``), or with
    ``minimum_time`` the minimum running time alone; ``interval`` is ``--interval``. With
    ``time_reserve``, ``_minimum`` (a :class:`~rail_ocp.ocp.eco.MinimumTime`, see
    :func:`execute_minimum_time`) is the minimum-time optimum to start from."""
    from rail_ocp.ocp.eco import solve_eco

    starting_check(model)
    reserve = s.get("time_reserve")
    result = solve_eco(
        model,
        _eco_settings(s),
        trip_time_s=s.get("trip_time"),
        time_reserve=None if reserve is None else reserve / 100.0,
        minimum_time=bool(s.get("minimum_time", False)),
        output=_integrator(s),
        minimum=None if reserve is None else s.get("_minimum"),
    )
    return result.summary, {"eco": result.frame} if s["_save"] == "solution" else {}


# The simulated check: the voltage oscillation's RMS over [t0, t0 + w] and [t0 + w, t0 + 2w].
CHECK_START_S = 1.0
CHECK_WINDOW_S = 1.0
CHECK_FACTORS = (0.8, 1.25)  # the gains simulated, as fractions of the critical gain
DECAYING_PER_S = -0.1  # a growth rate below this is a decaying oscillation


def oscillation_growth_per_s(time_s: np.ndarray, voltage_V: np.ndarray) -> tuple[float, float]:
    """Growth rate of the voltage's oscillation about its mean, from its RMS over two
    consecutive windows (``ln(rms_2 / rms_1) / w``), and the RMS of the second window."""

    def rms(a: float) -> float:
        keep = (time_s >= a) & (time_s < a + CHECK_WINDOW_S)
        dev = voltage_V[keep] - voltage_V[keep].mean()
        return float(np.sqrt(np.mean(dev**2)))

    first, second = rms(CHECK_START_S), rms(CHECK_START_S + CHECK_WINDOW_S)
    tiny = 1e-300
    return math.log(max(second, tiny) / max(first, tiny)) / CHECK_WINDOW_S, second


def _check_model(model: TrainModel, v_ref_mps: float, sigma_per_s: float) -> TrainModel:
    """The model on its route cut short: the run ends a little after the check's windows
    (past its critical gain the loop chatters between the voltage limits, and CVODES's
    steps through the chattering make a whole route take minutes)."""
    from dataclasses import replace

    from rail_ocp.model.train_model import TrainModel

    t_end = CHECK_START_S + 2 * CHECK_WINDOW_S + 1.0 / sigma_per_s + 0.5
    route = model.route
    finish = route.start_rear_position_m + v_ref_mps * t_end
    short = replace(route, finish_position_m=finish, finish_body="rear")
    return TrainModel(model.train, short, model.options)


@register(
    "stability",
    ("gain", "section", "check", "dt", *_REFERENCE),
    ("critical_gain_V_per_mps", "gain_margin"),
    yaw=False,
    uses=lambda s: _BOTH if s.get("check", False) else frozenset(),  # the check simulates the loop
)
def _stability(model: TrainModel, p: np.ndarray, s: Settings) -> tuple[dict[str, Any], dict[str, Any]]:
    """The critical gain of the linearised loop (:func:`critical_gain`) on a section, with
    and without the current dynamics; with ``check``, the feedback IS simulated at
    :data:`CHECK_FACTORS` times the critical gain, where the oscillation must decay below
    it and not decay above it."""
    from rail_ocp.reference.profiles import Reference
    from rail_ocp.simulate.integrate import simulate_feedback
    from rail_ocp.simulate.stability import critical_gain

    section = s.get("section", model.route.sections[0][0])
    if section not in [name for name, _, _ in model.route.sections]:
        raise SettingsError(f"route {model.route.name!r} has no section {section!r}")
    gain = s.get("gain", 500.0)
    ref = Reference(
        _reference(s),
        model.route,
        model.train.length_m,
        brake_deceleration_mps2=model.train.brake_deceleration_mps2,
    )
    v_ref = ref.desired_speed_mps
    k_crit = critical_gain(model, v_ref, section, p=p)
    k_qs = critical_gain(model, v_ref, section, quasi_steady_current=True, p=p)
    out: dict[str, Any] = {
        "section": section,
        "desired_speed_mps": v_ref,
        "gain_V_per_mps": gain,
        "critical_gain_V_per_mps": k_crit,
        "critical_gain_quasi_steady_current_V_per_mps": k_qs,
        "stable_at_gain": k_crit is None or gain < k_crit,
        "gain_margin": None if k_crit is None else k_crit / gain,
    }
    if s.get("check", False) and k_crit is not None:
        verdicts = []
        short = _check_model(model, v_ref, s.get("sigma", 8.0))
        for label, factor in zip(("below", "above"), CHECK_FACTORS, strict=True):
            fb = _feedback_settings(s, factor * k_crit)
            sol = simulate_feedback(short, fb, p=p, settings=_integrator(s))
            growth, amplitude = oscillation_growth_per_s(sol.time_s, sol.voltage_V)
            out[f"check_{label}_gain_V_per_mps"] = factor * k_crit
            out[f"check_{label}_growth_per_s"] = growth
            out[f"check_{label}_oscillation_V"] = amplitude
            verdicts.append(growth < DECAYING_PER_S)
        out["check_agrees"] = verdicts == [True, False]
    return out, {}


# --------------------------------------------------------------------------- one scenario


def _one_line(exc: BaseException) -> str:
    """The error as one line: a rail_ocp error's message, or another's last line (CasADi
    puts the cause there)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()] or [""]
    text = lines[0] if isinstance(exc, RailOcpError) else lines[-1]
    return f"{type(exc).__name__}: {text}"


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@contextlib.contextmanager
def _collecting() -> Iterator[_Collect]:
    """The warnings ``rail_ocp`` logs within the block, for a run's ``warnings``."""
    collect = _Collect()
    logger = logging.getLogger("rail_ocp")
    logger.addHandler(collect)
    try:
        yield collect
    finally:
        logger.removeHandler(collect)


def _eco_settings(s: Settings) -> Any:
    """The :class:`~rail_ocp.ocp.eco.EcoSettings` of an ``eco`` scenario (or of its
    minimum-time group, :func:`minimum_time_group`): ``interval`` is ``--interval``."""
    from rail_ocp.ocp.eco import settings_with_interval

    return settings_with_interval(s.get("interval"))


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


# The eco settings the minimum-time solve before a time reserve's run depends on, besides
# the model keys (``dt`` sets only the round trip's output).
_MINIMUM_TIME_SETTINGS = ("interval",)


def minimum_time_group(command: str, settings: Settings) -> Settings | None:
    """What the minimum-time solve of an ``eco`` scenario with a ``time_reserve`` depends
    on: the model keys (defaults filled in) and ``interval``; the scenarios of one group
    start from the same minimum-time optimum. ``None`` for any other scenario."""
    if command != "eco" or settings.get("time_reserve") is None:
        return None
    keys = dict(zip(MODEL_KEYS, model_key(settings, COMMANDS[command]), strict=True))
    return keys | {k: settings[k] for k in _MINIMUM_TIME_SETTINGS if k in settings}


def execute_minimum_time(group: Settings) -> dict[str, Any]:
    """Solve a group's minimum-time problem (:func:`minimum_time_group`) once, for
    :func:`execute` to start each of the group's reserves from; never raises for the
    group's own errors (a train that cannot climb the route, an Ipopt failure).

    Returns
    -------
    dict
        ``status``, ``error``, ``minimum`` (the :class:`~rail_ocp.ocp.eco.MinimumTime`, or
        ``None`` where it failed), ``warnings`` (the solve's logged warnings, a list),
        ``run_s``, ``worker``.
    """
    from rail_ocp.ocp.eco import solve_minimum_time

    out: dict[str, Any] = {"status": "ok", "error": None, "minimum": None, "worker": _worker_name()}
    t0 = time.perf_counter()
    with _collecting() as collect:
        try:
            model, _ = model_for(group, COMMANDS["eco"])
            starting_check(model)
            out["minimum"] = solve_minimum_time(model, _eco_settings(group))
        except Exception as exc:  # the group's failure is each of its scenarios' failure
            out["status"], out["error"] = "failed", _one_line(exc)
    out["run_s"] = time.perf_counter() - t0
    out["warnings"] = collect.messages
    return out


def execute(
    command: str, settings: Settings, save: str = "summary", minimum: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Run one scenario; never raises for the scenario's own errors.

    ``minimum``: for an ``eco`` scenario with a ``time_reserve``, its group's
    :func:`execute_minimum_time` result; the scenario starts from that optimum, or fails
    with its error.

    Returns
    -------
    dict
        ``status`` (``"ok"`` or ``"failed"``), ``error`` (one line, or ``None``),
        ``summary`` (the command's summary), ``tables`` (name -> DataFrame), ``warnings``
        (the run's logged warnings), ``model_s`` (time to get the model), ``model_cached``,
        ``run_s`` (the command itself), ``worker`` (its address) and ``machine`` (the
        machine it ran on, :func:`rail_ocp.reports.eco_table.machine_line`).
    """
    from rail_ocp.reports.eco_table import machine_line

    cmd = COMMANDS[command]
    out: dict[str, Any] = {
        "status": "ok",
        "error": None,
        "summary": {},
        "tables": {},
        "worker": _worker_name(),
        "machine": machine_line(),
    }
    if minimum is not None and minimum["status"] != "ok":
        out |= {"error": minimum["error"], "status": "failed", "model_s": 0.0, "run_s": 0.0}
        out["warnings"] = "; ".join(minimum["warnings"]) or None
        return out
    extra = {} if minimum is None else {"_minimum": minimum["minimum"]}
    t0 = time.perf_counter()
    with _collecting() as collect:
        try:
            model, cached = model_for(settings, cmd)
            out["model_cached"] = cached
            t1 = time.perf_counter()
            out["model_s"] = t1 - t0
            changes = {k: float(v) for k, v in settings.items() if is_parameter(k)}
            if changes and not cmd.accepts_parameters:
                raise SettingsError(
                    f"the {command} command takes no model parameters, got {', '.join(changes)}"
                )
            p = parameter_vector(model, changes)
            summ, tables = cmd.run(model, p, settings | {"_save": save} | extra)
            out["summary"], out["tables"] = summ, tables
        except Exception as exc:  # a scenario's failure is recorded, the sweep goes on
            out["status"], out["error"] = "failed", _one_line(exc)
            out.setdefault("model_s", time.perf_counter() - t0)
            t1 = t0 + out["model_s"]
    out["run_s"] = time.perf_counter() - t1
    shared = [] if minimum is None else minimum["warnings"]
    out["warnings"] = "; ".join(shared + collect.messages) or None
    return out


def execute_batch(command: str, settings: list[Settings], save: str = "summary") -> list[dict[str, Any]]:
    """:func:`execute` of each of several scenarios in turn, as one Dask task: for the
    commands whose runs are short (:attr:`Command.batched`), so that the scheduler, the
    client and the workers' event loops handle a message per batch, not per run."""
    return [execute(command, s, save) for s in settings]
