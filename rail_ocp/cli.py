"""The ``railocp`` command line: a thin layer over the Python API."""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
import typer.core
from rich.markup import escape

from rail_ocp.errors import RailOcpError, SettingsError

RUN_OUT = Path("out")
"""Where the run commands write by default: ``out/`` is in ``.gitignore``, so running them in a
checkout leaves ``git status`` clean; ``results/`` holds only what ``railocp reproduce`` writes."""


def _one_line(exc: BaseException) -> None:
    """Print an error a user caused as one line on stderr and exit with code 1."""
    err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
    raise typer.Exit(1) from None


class _Group(typer.core.TyperGroup):
    """The command group: errors raised while a command's options are parsed (the range
    checks of :func:`_number`) end in one line and exit code 1, as the commands' own do.
    The ``rail_ocp`` logger's propagation, which a command turns off, is restored after it."""

    def invoke(self, ctx: Any) -> Any:
        log = logging.getLogger("rail_ocp")
        propagate = log.propagate
        try:
            return super().invoke(ctx)
        except (RailOcpError, OSError) as exc:
            _one_line(exc)
        finally:
            log.propagate = propagate


app = typer.Typer(
    cls=_Group,
    help="Drive a train over a route: forward simulation, feedback inverse simulation and the exact inverse.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


class _LazyConsole:
    """A rich ``Console`` made on first use: ``rich.console`` is a fifth of the command
    line's own imports, and a quiet run prints nothing."""

    def __init__(self, **options: Any) -> None:
        self._options = options

    @functools.cached_property
    def console(self) -> Any:
        """The rich ``Console`` itself."""
        from rich.console import Console

        return Console(**self._options)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.console, name)


def _rich_console(console: Any) -> Any:
    """The rich ``Console`` behind ``console`` (a :class:`_LazyConsole`, or a console itself)."""
    return console.console if isinstance(console, _LazyConsole) else console


console = _LazyConsole(soft_wrap=True)
err_console = _LazyConsole(stderr=True, soft_wrap=True)


def _h(text: str) -> str:
    """Help text with its brackets escaped, so that rich markup keeps units such as [m/s]."""
    return escape(text)


def _checked(*names: str, help: str, lo: float, hi: float, above: bool = False) -> Any:
    """A numeric option with escaped help, range-checked where it is parsed by :func:`_number`."""
    return typer.Option(*names, help=_h(help), callback=_number(lo, hi, above=above))


def _number(
    lo: float | None = None, hi: float | None = None, *, above: bool = False
) -> Callable[[typer.CallbackParam, Any], Any]:
    """A typer callback that refuses a non-finite number or one outside ``[lo, hi]``
    (``(lo, hi]`` when ``above``), naming the option."""
    low = "" if lo is None else (f"> {lo:g}" if above else f">= {lo:g}")
    high = "" if hi is None else f"<= {hi:g}"
    expected = " and ".join(t for t in (low, high) if t)

    def check(param: typer.CallbackParam, value: Any) -> Any:
        if value is None:
            return value
        ok = math.isfinite(value)
        ok = ok and (lo is None or (value > lo if above else value >= lo)) and (hi is None or value <= hi)
        if not ok:
            raise SettingsError(
                f"{param.opts[0]} {value:g}: expected a finite number" + (f" {expected}" if expected else "")
            )
        return value

    return check


RouteOpt = Annotated[
    str,
    typer.Option(
        "--route",
        "-r",
        help=_h("Route name (see 'railocp list'), ttobench:<ID>, or a path to a .toml/.json file."),
    ),
]
TrainOpt = Annotated[
    str,
    typer.Option(
        "--train",
        "-t",
        help=_h("Train name (see 'railocp list'), ttobench:<ID>, or a path to a .toml/.json file."),
    ),
]
OutOpt = Annotated[
    Path,
    typer.Option(
        "--out",
        "-o",
        help=_h("Directory for the CSV, JSON and PNG files (made if missing; out/ is git-ignored)."),
    ),
]
PlotOpt = Annotated[bool, typer.Option("--plot/--no-plot", help=_h("Also write PNG figures."))]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help=_h("Print nothing but errors."))]
CompileOpt = Annotated[
    bool | None,
    typer.Option(
        "--compile/--no-compile",
        help=_h(
            "Integrate the model as compiled C code (cached on disk; needs a C compiler, CC); "
            "--compile waits for the compiler. Default: from the cache, the first "
            "run compiling in the background (RAIL_OCP_COMPILE=wait|off changes that)."
        ),
    ),
]
DtOpt = Annotated[
    float | None,
    _checked(
        "--dt",
        help="Output interval [s]; default 0.01 s (G-scale), 1 s (full-scale lines).",
        lo=0,
        hi=60,
        above=True,
    ),
]
GainOpt = Annotated[
    float,
    _checked("--gain", "-K", help="Feedback gain K [V/(m/s)], Eq. (17).", lo=0, hi=1e7, above=True),
]
SigmaOpt = Annotated[
    float,
    _checked(
        "--sigma", help="Rate sigma of the exponential reference, Eq. (18) [1/s].", lo=0, hi=1e3, above=True
    ),
]
VdesOpt = Annotated[
    float | None,
    _checked(
        "--v-des", help="Desired speed [m/s]; default 0.9 x the speed restriction.", lo=0, hi=200, above=True
    ),
]
ProfileOpt = Annotated[
    str,
    typer.Option(
        "--profile",
        help=_h(
            "Reference profile: auto (speed_limits on a route with several speed limits, "
            "exponential otherwise), exponential (Eq. 18), step, ramp (Fig. 3) or speed_limits."
        ),
    ),
]
TrackingOpt = Annotated[
    str,
    typer.Option(
        "--tracking", help=_h("Follow the speed (Eq. 17) or the distance-time profile: speed or distance.")
    ),
]


def _fail_cleanly(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn the errors a user can cause into one line on stderr and exit code 1, and
    Ctrl-C into "interrupted" and exit code 130 (commands write last: nothing is written)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (RailOcpError, OSError) as exc:
            _one_line(exc)
        except KeyboardInterrupt:
            err_console.print("interrupted", highlight=False)
            raise typer.Exit(130) from None
        except SystemError as exc:
            # Ctrl-C that lands inside a call into CasADi's C++ comes back as a SystemError
            # ("returned a result with an exception set") whose context is the interrupt
            if not _interrupted(exc):
                raise
            err_console.print("interrupted", highlight=False)
            raise typer.Exit(130) from None

    return wrapper


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a KeyboardInterrupt, directly or down its chain."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a record is emitted, so that the handler
    never outlives the stream it was created with (CliRunner swaps it per call)."""

    @property
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


def _setup_logging(quiet: bool) -> None:
    """Log rail_ocp's progress to stderr; called by every command, idempotent."""
    log = logging.getLogger("rail_ocp")
    for handler in [h for h in log.handlers if isinstance(h, _StderrHandler)]:
        log.removeHandler(handler)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.addHandler(handler)
    log.propagate = False  # a root handler (basicConfig, a host application) would print each line twice
    log.setLevel(logging.WARNING if quiet else logging.INFO)


_GiB = 1024**3
_BYTES_PER_NLP_VARIABLE = 4096
"""Peak memory per NLP variable: 428 MB resident for the 81,630 variables of the test route's
inverse (Jacobian, Hessian and MUMPS's factors), rounded up."""


def _machine_memory_B() -> int:
    """Physical memory of the machine, from ``os.sysconf``."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _journey_estimate_s(model: Any, v_des: float | None = None) -> float:
    """The journey time at 90 % of each speed limit (or ``v_des`` where lower), from the route alone."""
    route = model.route
    limits = list(route.speed_limits_mps)
    ends = [pos for pos, _ in limits[1:]] + [route.length_m]
    total = 0.0
    for (start, limit), end in zip(limits, ends, strict=True):
        speed = 0.9 * limit if v_des is None else min(v_des, limit)
        total += max(0.0, min(end, route.length_m) - max(start, 0.0)) / max(speed, 1e-3)
    return total


def _check_size(
    model: Any,
    dt: float | None,
    v_des: float | None = None,
    nlp: tuple[float | None, int | None, float | None] | None = None,
) -> None:
    """Refuse a problem larger than the machine before it is allocated.

    The output holds one sample per ``dt`` of the estimated journey (states, outputs and the
    table, 8 bytes a number); the NLP (``nlp = (interval, degree, window)``) one variable per
    state, collocation point and interval of its horizon: the window, or the journey where
    it is one NLP. Either larger than half the machine's memory is an error naming both sizes.
    """
    from rail_ocp.simulate.integrate import IntegratorSettings, full_scale, resolved

    journey = _journey_estimate_s(model, v_des)
    dt_s = resolved(IntegratorSettings(dt_s=dt), model).dt_s
    nb, nm, nl = model.nb, model.nm, len(model.train.links)
    per_sample = 8 * 3 * (model.nx + 5 * nb + nm + nl + 16)
    needs = [(f"--dt {dt_s:g}", "the output", max(journey, 20.0) / dt_s * per_sample)]
    if nlp is not None:
        interval, degree, window = nlp
        short = not full_scale(model)
        h = interval if interval is not None else (0.05 if short else 1.0)
        d = degree if degree is not None else (3 if short else 2)
        horizon = window if window is not None else (journey if short else 50.0)
        variables = min(horizon, journey) / h * (d + 1) * (model.nx + 1)
        needs.append((f"--interval {h:g}", "the NLP", variables * _BYTES_PER_NLP_VARIABLE))
    have = _machine_memory_B()
    for option, what, need in needs:
        if need > 0.5 * have:
            raise SettingsError(
                f"{option} would need {need / _GiB:.3g} GiB for {what} (a journey of about "
                f"{journey:.0f} s); this machine has {have / _GiB:.0f} GiB"
            )


@contextlib.contextmanager
def _progress(quiet: bool) -> Iterator[None]:
    """Render the library's progress reports as rich bars on stderr: count, elapsed time, ETA."""
    from rich.progress import Progress

    from rail_ocp.io import progress

    if quiet:
        yield
        return
    bars = Progress(
        *progress.bar_columns("{task.description}"), console=_rich_console(err_console), transient=True
    )
    tasks: dict[str, Any] = {}
    last: dict[str, float] = {}

    def sink(done: float, total: float, label: str, detail: str) -> None:
        if not tasks:
            bars.start()  # only once there is something to show: a run that fails early prints one line
        if label not in tasks:
            tasks[label] = bars.add_task(label, total=total)
        elif done < last[label]:
            bars.reset(tasks[label], total=total)
        last[label] = done
        bars.update(tasks[label], completed=done, total=total, description=f"{label} {detail}".strip())

    try:
        with progress.reporting(sink):
            yield
    finally:
        if tasks:
            bars.stop()


def _reference(sigma: float, v_des: float | None, profile: str, tracking: str) -> Any:
    from rail_ocp.reference.profiles import ReferenceSettings

    return ReferenceSettings(profile=profile, sigma_per_s=sigma, desired_speed_mps=v_des, tracking=tracking)


WagonsOpt = Annotated[
    int | None,
    _checked("--wagons", help="Number of wagons, 0-300 (default: as in the train file).", lo=0, hi=300),
]
LoadOpt = Annotated[
    str | None, typer.Option("--load", help=_h("Wagon load: loaded or empty (train files with [loads])."))
]
FidelityOpt = Annotated[
    str,
    typer.Option("--fidelity", help=_h("multibody (every body), vehicle (one body per vehicle) or point.")),
]


AdhesionOpt = Annotated[
    str,
    typer.Option(
        "--adhesion",
        help=_h(
            "Wheel-rail adhesion: dry (Curtius-Kniffler, where the train file has [adhesion]), "
            "wet (times its wet_rail_factor) or off."
        ),
    ),
]


def _model(
    route: str,
    train: str,
    wagons: int | None = None,
    load: str | None = None,
    fidelity: str = "multibody",
    adhesion: str = "dry",
) -> Any:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.consist import load_consist

    # Yaw states only where bodies turn relative to each other; otherwise yaw = track heading.
    options = ModelOptions(yaw=fidelity == "multibody", adhesion=adhesion)
    return TrainModel(
        load_consist(train, wagons=wagons, load=load, fidelity=fidelity), load_route(route), options
    )


def _print_summary(summary: dict[str, Any], title: str) -> None:
    if summary.get("segments"):
        _print_line_summary(summary, title)
        return
    from rich.table import Table

    table = Table(title=escape(title))
    for col in ("section", "steady speed [m/s]", "steady voltage [V]", "steady tractive force [N]"):
        table.add_column(escape(col), justify="right")
    for row in summary["sections"]:
        cells = [row.get(k) for k in ("steady_speed_mps", "steady_voltage_V", "steady_tractive_force_N")]
        table.add_row(row["section"], *("-" if c is None else f"{c:.4f}" for c in cells))
    console.print(table)
    facts = [f"journey time {summary['journey_time_s']:.2f} s", f"energy {summary['energy_J']:.2f} J"]
    if summary.get("curve_min_speed_mps") is not None:
        facts.append(f"minimum speed in the curve {summary['curve_min_speed_mps']:.4f} m/s")
    if summary.get("max_coupler_force_N") is not None:
        facts.append(f"max coupler force {summary['max_coupler_force_N']:.3f} N")
    console.print(", ".join(facts))


def _print_line_summary(summary: dict[str, Any], title: str) -> None:
    """A real line's summary in the units of the railway: per speed-limit segment, km/h, kN, kWh."""
    from rich.table import Table

    table = Table(title=escape(f"{title}, by speed limit (speeds in km/h, forces the largest in kN)"))
    for col in ("km", "limit", "mean", "top", "time [s]", "energy [kWh]", "traction", "brake"):
        table.add_column(escape(col), justify="right", no_wrap=col == "km")
    for seg in summary["segments"]:
        cells = [f"{seg['start_km']:.2f}-{seg['end_km']:.2f}", f"{seg['speed_limit_kmh']:.0f}",
                 f"{seg['mean_speed_kmh']:.1f}", f"{seg['max_speed_kmh']:.1f}", f"{seg['time_s']:.0f}",
                 f"{seg['energy_kWh']:.1f}", f"{seg['max_tractive_force_kN']:.0f}",
                 "-" if seg["max_brake_force_kN"] is None else f"{seg['max_brake_force_kN']:.0f}"]  # fmt: skip
        table.add_row(*cells)
    console.print(table)
    minutes, seconds = divmod(summary["journey_time_s"], 60.0)
    energy = summary["energy_J"]
    facts = [
        f"journey time {minutes:.0f} min {seconds:.0f} s",
        f"energy {energy / 3.6e6:.1f} kWh ({energy / 1e6:.0f} MJ)",
        f"top speed {summary['max_speed_mps'] * 3.6:.1f} km/h",
    ]
    if summary.get("max_coupler_force_N") is not None:
        facts.append(f"max coupler force {summary['max_coupler_force_N'] / 1e3:.0f} kN")
    console.print(", ".join(facts))


def _write(
    sol: Any, rs: Any, name: str, plot: bool, quiet: bool, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Put a solution's table, figures and summary into the result set ``rs``; print the summary."""
    from rail_ocp.io.files import write_csv
    from rail_ocp.reports.export import solution_frame, summary

    frame = solution_frame(sol)
    summ = summary(sol) | (extra or {})
    if summ.get("limit_cycle"):
        for row in summ["sections"]:
            for key in ("steady_speed_mps", "steady_voltage_V", "steady_tractive_force_N"):
                row.pop(key, None)
    if plot:
        from rail_ocp.reports.plots import plot_solution

        plot_solution(sol, rs.staging, name)
    write_csv(frame, rs.path(f"{name}.csv"))
    rs.summary = summ
    if not quiet:
        _print_summary(summ, f"{name}: {summ['route']} / {summ['train']}")
    return summ


def _wrote(rs: Any, quiet: bool) -> None:
    """Say where a committed result set is."""
    if not quiet:
        console.print(
            f"wrote {len(rs.written)} files into {rs.out}: "
            + ", ".join(str(p.relative_to(rs.out)) for p in rs.written)
        )


@contextlib.contextmanager
def _results(out: Path, summary_name: str, quiet: bool) -> Iterator[Any]:
    """The result set of a command (``--out`` checked writable first) with progress bars on."""
    from rail_ocp.io.results import ResultSet

    rs = ResultSet(out, summary_name)
    with rs, _progress(quiet):
        yield rs
    _wrote(rs, quiet)


@app.command()
@_fail_cleanly
def forward(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    adhesion: AdhesionOpt = "dry",
    voltage: Annotated[
        float,
        _checked("--voltage", "-V", help="Constant track voltage [V].", lo=-1e6, hi=1e6),
    ] = 5.6,
    out: OutOpt = RUN_OUT,
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Forward simulation at a constant track voltage (paper Figs. 4-6)."""
    from rail_ocp.simulate.integrate import IntegratorSettings, simulate_forward

    _setup_logging(quiet)
    with _results(out, "forward_summary.json", quiet) as rs:
        model = _model(route, train, wagons, load, fidelity, adhesion)
        lo, hi = model.train.voltage_min_V, model.train.voltage_max_V
        if not lo <= voltage <= hi:
            raise SettingsError(f"--voltage {voltage} V lies outside the controller limits [{lo}, {hi}] V")
        _check_size(model, dt)
        sol = simulate_forward(model, voltage, settings=IntegratorSettings(dt_s=dt, compile=compile))
        _write(sol, rs, "forward", plot, quiet)


@app.command()
@_fail_cleanly
def feedback(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    adhesion: AdhesionOpt = "dry",
    gain: GainOpt = 500.0,
    sigma: SigmaOpt = 8.0,
    v_des: VdesOpt = None,
    profile: ProfileOpt = "auto",
    tracking: TrackingOpt = "speed",
    clip: Annotated[
        bool, typer.Option("--clip/--no-clip", help=_h("Apply the controller's voltage limits."))
    ] = True,
    out: OutOpt = RUN_OUT,
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Feedback inverse simulation, V = K (v_ref - v) (paper Eq. 17, Figs. 7-10)."""
    from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings, simulate_feedback

    _setup_logging(quiet)
    fb = FeedbackSettings(
        gain_V_per_mps=gain, clip=clip, reference=_reference(sigma, v_des, profile, tracking)
    )
    with _results(out, "feedback_summary.json", quiet) as rs:
        model = _model(route, train, wagons, load, fidelity, adhesion)
        _check_size(model, dt, v_des)
        sol = simulate_feedback(model, fb, settings=IntegratorSettings(dt_s=dt, compile=compile))
        extra = _loop_checks(model, sol, gain)
        summ = _write(sol, rs, "feedback", plot, quiet, extra)
    _print_reach(summ, quiet)


def _print_reach(summ: dict[str, Any], quiet: bool, key: str = "reach") -> None:
    """The command's last line: where the reference was out of the train's reach."""
    if not quiet and summ.get(key) is not None:
        console.print(escape(summ[key]["line"]), highlight=False)


def _loop_checks(model: Any, sol: Any, gain: float) -> dict[str, Any]:
    """Critical gain of the linearised loop, and a saturated limit cycle in the run."""
    from rail_ocp.simulate.stability import critical_gain, detect_limit_cycle

    log = logging.getLogger("rail_ocp.cli")
    section = model.route.sections[0][0]
    try:
        k_crit = critical_gain(model, sol.info["desired_speed_mps"], section)
    except RuntimeError as exc:  # no steady state found to linearise about
        log.warning("warning: no stability check on %s: %s", section, str(exc).splitlines()[-1])
        k_crit = None
    cycle = detect_limit_cycle(sol)
    if k_crit is not None and gain >= k_crit:
        log.warning(
            "warning: K = %g is past the critical gain %.0f V/(m/s) of the linearised loop on %s: the loop is unstable",
            gain, k_crit, section,
        )  # fmt: skip
    extra: dict[str, Any] = {
        "critical_gain_V_per_mps": k_crit,
        "limit_cycle": cycle.detected,
        "voltage_saturated_fraction": cycle.saturated_fraction,
        "voltage_limit_switches": cycle.limit_switches,
        "voltage_swings": cycle.swings,
    }
    if cycle.detected:
        log.warning(
            "warning: limit cycle: the voltage switches %d times between its limits and swings %d times "
            "about its mean, at a limit %.0f %% of the time; no steady values are reported",
            cycle.limit_switches, cycle.swings, 100 * cycle.saturated_fraction,
        )  # fmt: skip
    return extra


IntervalOpt = Annotated[
    float | None,
    _checked(
        "--interval",
        help="Collocation interval h [s]; default 0.05 s (G-scale), 1 s (full scale).",
        lo=0,
        hi=60,
        above=True,
    ),
]
WindowOpt = Annotated[
    float | None,
    _checked(
        "--window",
        help="Solve in overlapping windows of this length [s] (default: one NLP on short routes; on "
        "full-scale lines 50 s, 12 s for a train of more than 50 states such as 40 wagons, 20 s for "
        "a multibody train).",
        lo=0,
        hi=7200,
        above=True,
    ),
]
ParallelOpt = Annotated[
    bool | None,
    typer.Option(
        "--parallel/--serial",
        help=_h(
            "Share the windows between two processes (default: on a full-scale line, for a train of "
            "more than 50 states such as 40 wagons, and for a multibody train)."
        ),
    ),
]
DegreeOpt = Annotated[
    int | None,
    _checked(
        "--degree",
        help="Radau collocation points per interval, 1-9 (default: 3; 2 on lines of 1 km or more).",
        lo=1,
        hi=9,
    ),
]
VoltProfileOpt = Annotated[
    str, typer.Option("--voltage-profile", help=_h("piecewise_constant or continuous voltage in the NLP."))
]
RegOpt = Annotated[
    float,
    _checked("--regularisation", help="Weight of the voltage-change penalty.", lo=0, hi=1e6),
]
LinsolOpt = Annotated[str, typer.Option("--linear-solver", help=_h("Ipopt linear solver."))]
TolOpt = Annotated[
    float | None,
    _checked(
        "--tol",
        help="Ipopt tolerance, 1e-12 to 1 (default: 1e-8; 1e-5 on lines of 1 km or more).",
        lo=1e-12,
        hi=1,
    ),
]
IterOpt = Annotated[
    int | None,
    _checked(
        "--max-iter",
        help="Ipopt iteration cap per window (default: 100; 500 on lines of 1 km or more).",
        lo=1,
        hi=1e6,
    ),
]


def _nlp_settings(interval: float | None, degree: int | None, voltage_profile: str, regularisation: float,
                  linear_solver: str, tol: float | None, max_iter: int | None, window: float | None = None,
                  parallel: bool | None = None) -> tuple[Any, Any]:  # fmt: skip
    from rail_ocp.ocp.inverse import CollocationSettings, IpoptSettings

    col = CollocationSettings(interval_s=interval, degree=degree, voltage_profile=voltage_profile,
                              regularisation=regularisation, window_s="auto" if window is None else window,
                              parallel=parallel)  # fmt: skip
    return col, IpoptSettings(linear_solver=linear_solver, tol=tol, max_iter=max_iter)


@app.command()
@_fail_cleanly
def inverse(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    sigma: SigmaOpt = 8.0,
    v_des: VdesOpt = None,
    profile: ProfileOpt = "auto",
    tracking: TrackingOpt = "speed",
    interval: IntervalOpt = None,
    window: WindowOpt = None,
    parallel: ParallelOpt = None,
    degree: DegreeOpt = None,
    voltage_profile: VoltProfileOpt = "piecewise_constant",
    regularisation: RegOpt = 1e-4,
    linear_solver: LinsolOpt = "mumps",
    tol: TolOpt = None,
    max_iter: IterOpt = None,
    out: OutOpt = RUN_OUT,
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """The exact inverse: direct collocation of the model, solved with Ipopt."""
    from rail_ocp.ocp.inverse import solve_inverse
    from rail_ocp.simulate.integrate import IntegratorSettings

    _setup_logging(quiet)
    col, ipopt = _nlp_settings(
        interval, degree, voltage_profile, regularisation, linear_solver, tol, max_iter, window, parallel
    )
    from rail_ocp.io.files import write_csv
    from rail_ocp.reports.export import solution_frame
    from rail_ocp.simulate.reach import reach

    with _results(out, "inverse_summary.json", quiet) as rs:
        model = _model(route, train, wagons, load, fidelity)
        _check_size(model, dt, v_des, (interval, degree, window))
        result = solve_inverse(
            model,
            _reference(sigma, v_des, profile, tracking),
            col,
            ipopt,
            output=IntegratorSettings(dt_s=dt, compile=compile),
        )
        nlp_reach = reach(result.nlp)
        summ = _write(
            result.roundtrip, rs, "inverse", plot, quiet, {"reach_nlp": nlp_reach and nlp_reach.as_dict()}
        )
        write_csv(solution_frame(result.nlp), rs.path("inverse_nlp.csv"))  # the NLP's own trajectory
    if not quiet:
        s = result.stats
        console.print(
            f"Ipopt {s['ipopt_status']} in {s['ipopt_iterations']} iterations: build {s['build_time_s']:.2f} s, "
            f"solve {s['solve_time_s']:.2f} s; {s['nlp_variables']} variables; tracking error after 1 s "
            f"{s['tracking_max_after_1s_mps']:.2e} m/s (NLP), {s['roundtrip_tracking_max_after_1s_mps']:.2e} m/s "
            f"(round trip); NLP vs round trip {s['roundtrip_speed_difference_max_mps']:.2e} m/s"
        )
    _print_reach(summ, quiet, "reach_nlp" if summ.get("reach_nlp") else "reach")


TripTimeOpt = Annotated[
    float | None, _checked("--trip-time", help="Arrive no later than this [s].", lo=0, hi=1e7, above=True)
]


def _percent(param: typer.CallbackParam, value: str | None) -> float | None:
    """``--time-reserve`` as ``10%`` or ``10``: the number of percent, range-checked."""
    if value is None:
        return None
    try:
        number = float(value.strip().removesuffix("%"))
    except ValueError:
        raise SettingsError(f"{param.opts[0]} {value}: expected a number of percent, such as 10%") from None
    return _number(0, 1000)(param, number)


ReserveOpt = Annotated[
    str | None,
    typer.Option(
        "--time-reserve",
        help=_h("Arrive within this many percent over the minimum running time (10% or 10), 0-1000."),
        callback=_percent,
    ),
]


def _eco_settings(interval: float | None, max_coupler_force: float | None = None) -> Any:
    """The eco runs' settings from ``--interval`` and ``--max-coupler-force`` (``None``: the
    defaults), for ``eco`` and ``eco --pareto`` alike (``eco-table`` builds the same from its
    ``--interval``, in :func:`rail_ocp.sweep.eco_table.reference_study`)."""
    from rail_ocp.ocp.eco import settings_with_interval

    limit = {} if max_coupler_force is None else {"max_coupler_force_N": max_coupler_force}
    return settings_with_interval(interval, **limit)


JourneyOpt = Annotated[
    str | None,
    typer.Option(
        "--journey",
        help=_h(
            "A timetable: ttobench:<ID> or a TTOBench journey .json (timing points, stops); "
            "the track is the journey's."
        ),
    ),
]
DwellOpt = Annotated[
    float,
    _checked(
        "--min-dwell", help="Shortest stand at an intermediate station [s] (with --journey).", lo=0, hi=1e5
    ),
]


def _eco_journey(
    spec: str,
    train: str,
    wagons: int | None,
    load: str | None,
    fidelity: str,
    adhesion: str,
    settings: Any,
    min_dwell_s: float,
    out: Path,
    dt: float | None,
    quiet: bool,
) -> None:
    """``railocp eco --journey``: every leg of a timetable, energy-optimal."""
    from rail_ocp.io.files import write_csv
    from rail_ocp.model.train_model import ModelOptions
    from rail_ocp.ocp.eco_journey import solve_journey
    from rail_ocp.scenario.consist import load_consist
    from rail_ocp.scenario.journey import load_journey
    from rail_ocp.simulate.integrate import IntegratorSettings

    with _results(out, "eco_summary.json", quiet) as rs:
        timetable = load_journey(spec)
        consist = load_consist(train, wagons=wagons, load=load, fidelity=fidelity)
        result = solve_journey(
            consist,
            timetable,
            settings,
            ModelOptions(yaw=fidelity == "multibody", adhesion=adhesion),
            min_dwell_s,
            IntegratorSettings(dt_s=dt),
        )
        write_csv(result.frame, rs.path("eco.csv"))
        rs.summary = result.summary
    if not quiet:
        s = result.summary
        legs = "; ".join(
            f"leg {r['leg']}: {r['departure_s']:.0f}-{r['arrival_s']:.0f} s, {r['energy_kWh']:.2f} kWh"
            for r in s["legs"]
        )
        console.print(f"{s['journey']}: {s['energy_kWh']:.2f} kWh, arrival {s['trip_time_s']:.1f} s ({legs})")


@app.command()
@_fail_cleanly
def eco(
    route: RouteOpt = "ttobench:00_var_speed_limit_100",
    train: TrainOpt = "ttobench:NL_Intercity_VIRM6",
    trip_time: TripTimeOpt = None,
    time_reserve: ReserveOpt = None,
    minimum_time: Annotated[
        bool, typer.Option("--minimum-time", help=_h("Only the minimum running time."))
    ] = False,
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "point",
    adhesion: AdhesionOpt = "dry",
    interval: Annotated[
        float | None,
        _checked(
            "--interval",
            help="Collocation interval along the track [m] (default 200 m, at most 1/60 of the run).",
            lo=1,
            hi=10000,
        ),
    ] = None,
    pareto: Annotated[
        str | None,
        typer.Option(
            "--pareto",
            help=_h(
                "Time reserves in percent, e.g. 0,5,10,20: the energy-optimal run at each over the "
                "minimum running time (solved once); writes pareto.csv and pareto.png."
            ),
        ),
    ] = None,
    max_coupler_force: Annotated[
        float | None,
        _checked(
            "--max-coupler-force",
            help="Coupler-force limit [N] (default: the train file's [coupler] max_force_N).",
            lo=0,
            hi=1e8,
            above=True,
        ),
    ] = None,
    journey: JourneyOpt = None,
    min_dwell: DwellOpt = 0.0,
    out: OutOpt = RUN_OUT,
    dt: DtOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Energy-optimal driving under a trip time (or the minimum running time), with its round trip."""
    from rail_ocp.io.files import write_csv
    from rail_ocp.ocp.eco import solve_eco
    from rail_ocp.simulate.integrate import IntegratorSettings

    _setup_logging(quiet)
    settings = _eco_settings(interval, max_coupler_force)
    if journey is not None:
        if trip_time is not None or time_reserve is not None or minimum_time or pareto is not None:
            raise SettingsError(
                "--journey sets the times: give no --trip-time, --time-reserve, --minimum-time or --pareto"
            )
        _eco_journey(journey, train, wagons, load, fidelity, adhesion, settings, min_dwell, out, dt, quiet)
        return
    if sum((trip_time is not None, time_reserve is not None, minimum_time, pareto is not None)) != 1:
        raise SettingsError(
            "give exactly one of --trip-time, --time-reserve, --minimum-time, --pareto or --journey"
        )
    if pareto is not None:
        from rail_ocp.reports.eco_table import parse_reserves

        reserves = parse_reserves(pareto)
        model_args = (route, train, wagons, load, fidelity, adhesion)
        _eco_pareto(model_args, settings, reserves, out, dt, plot, quiet)
        return
    with _results(out, "eco_summary.json", quiet) as rs:
        model = _model(route, train, wagons, load, fidelity, adhesion)
        result = solve_eco(
            model,
            settings,
            trip_time_s=trip_time,
            time_reserve=None if time_reserve is None else time_reserve / 100.0,
            minimum_time=minimum_time,
            output=IntegratorSettings(dt_s=dt),
        )
        write_csv(result.columns, rs.path("eco.csv"))
        if plot:
            from rail_ocp.reports.eco_plots import plot_eco

            plot_eco(result.frame, rs.staging, "eco", f"{model.route.name} / {model.train.name}")
        rs.summary = result.summary
    if not quiet:
        s = result.summary
        rt = s["roundtrip"]
        console.print(
            f"{s['energy_kWh']:.2f} kWh (regenerated {s['regenerated_kWh']:.2f} kWh) in {s['trip_time_s']:.1f} s; "
            f"Ipopt {s['ipopt_status']} in {s['ipopt_iterations']} iterations, build {s['build_time_s']:.2f} s, "
            f"solve {s['solve_time_s']:.2f} s; round trip: arrival {rt['arrival_time_difference']:+.2%}, "
            f"energy {rt['energy_difference']:+.2%}"
        )
        if s.get("max_coupler_force_N") is not None:
            limit_N = s["limits"]["max_coupler_force_N"]
            text = f"peak coupler force {s['max_coupler_force_N'] / 1e3:.1f} kN"
            if limit_N is not None:
                text += f" (limit {limit_N / 1e3:.0f} kN, {s['limits']['max_coupler_force_source']})"
            cost = s.get("coupler_limit", {})
            if "energy_rise_kWh" in cost:  # a binding limit (not with --minimum-time)
                text += f"; the limit binds and costs {cost['energy_rise_kWh']:.2f} kWh ({cost['energy_rise']:+.2%})"
            if "backoff_rounds" in cost:
                text += (
                    f"; replayed peak {cost['replay_peak_N'] / 1e3:.1f} kN after {cost['backoff_rounds']} "
                    f"tightened solve(s) (NLP limit down to {cost['nlp_limit_N'] / 1e3:.1f} kN)"
                )
            console.print(text)  # a replay over the limit is logged as a warning


def _eco_pareto(
    model_args: tuple[Any, ...], settings: Any, reserves: tuple[float, ...], out: Path, dt: float | None,
    plot: bool, quiet: bool,
) -> None:  # fmt: skip
    """``railocp eco --pareto``: the front's table, figure and runs as one result set; exit
    code 1 naming the reserves that failed (after writing the others)."""
    from rail_ocp.io.files import write_csv
    from rail_ocp.reports.eco_plots import plot_eco, plot_pareto
    from rail_ocp.reports.eco_table import pareto_front
    from rail_ocp.simulate.integrate import IntegratorSettings

    with _results(out, "eco_summary.json", quiet) as rs:
        model = _model(*model_args)
        front = pareto_front(model, settings, reserves, output=IntegratorSettings(dt_s=dt))
        title = f"{model.route.name} / {model.train.name}"
        write_csv(front.table, rs.path("pareto.csv"))
        plot_pareto(front.table, rs.path("pareto.png"), title)
        for reserve, run in front.runs.items():
            name = f"eco_reserve_{reserve:g}"
            write_csv(run.frame, rs.path(f"{name}.csv"))
            if plot:
                plot_eco(run.frame, rs.staging, name, f"{title}, reserve {reserve:g} %")
        rs.summary = {
            "route": model.route.name,
            "train": model.train.name,
            "minimum_time_s": front.minimum.summary["minimum_time_s"],
            "minimum_time": front.minimum.summary,
            "pareto": front.table.to_dict("records"),
            "failed_reserves_percent": front.failed,
        }
    if not quiet:
        from rich.table import Table

        table = Table(title=escape(f"Pareto front: {title}"))
        for col in ("reserve", "trip time [s]", "energy [kWh]", "regenerated [kWh]", "iterations", "status"):
            table.add_column(escape(col), justify="right")
        for r in front.table.itertuples(index=False):
            ok = r.status == "ok"
            cells = [f"{r.trip_time_s:.1f}", f"{r.energy_kWh:.2f}", f"{r.regenerated_kWh:.2f}",
                     f"{r.ipopt_iterations}"] if ok else ["-"] * 4  # fmt: skip
            table.add_row(f"{r.reserve_percent:g} %", *cells, "ok" if ok else escape(r.message))
        console.print(table)
    if front.failed:
        raise SettingsError(
            "the Pareto front is incomplete: time reserve(s) "
            + ", ".join(f"{r:g} %" for r in front.failed)
            + " failed (see pareto.csv)"
        )


@app.command("eco-table")
@_fail_cleanly
def eco_table(
    out: OutOpt = Path("results/eco"),
    reserves: Annotated[
        str, typer.Option("--reserves", help=_h("Time reserves in percent over the minimum running time."))
    ] = "5,10,20",
    tracks: Annotated[
        str | None,
        typer.Option("--tracks", help=_h("Routes, comma-separated (default: every TTOBench track).")),
    ] = None,
    trains: Annotated[
        str | None,
        typer.Option(
            "--trains",
            help=_h(
                "Trains, comma-separated, NAME, NAME:WAGONS or NAME:WAGONS:LOAD (default: the four "
                "TTOBench trains and class232_freight:20:loaded)."
            ),
        ),
    ] = None,
    interval: Annotated[
        float | None,
        _checked(
            "--interval", help="Collocation interval along the track [m] (default: eco's).", lo=1, hi=10000
        ),
    ] = None,
    workers: Annotated[
        int | None,
        _checked("--workers", help="Local Dask worker processes (default: one per core).", lo=1, hi=256),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="An existing Dask scheduler, tcp://host:8786.")
    ] = None,
    work: Annotated[
        Path,
        typer.Option(
            "--work",
            help=_h(
                "The runs' folder (git-ignored by default): a rerun skips the runs finished there; "
                "remove it to run everything afresh."
            ),
        ),
    ] = RUN_OUT / "eco-table",
    quiet: QuietOpt = False,
) -> None:
    """The TTOBench reference table: every track with each train that can run it, at each reserve, on Dask."""
    try:
        from rail_ocp.reports.eco_table import parse_reserves, parse_trains, write_reference
        from rail_ocp.sweep.eco_table import reference_study
    except ModuleNotFoundError as exc:
        raise SettingsError(
            f"eco-table runs on Dask and needs {exc.name}: pip install 'rail_ocp[sweep]'"
        ) from None

    _setup_logging(quiet)
    chosen = parse_reserves(reserves, "--reserves")
    track_list = None if tracks is None else [t.strip() for t in tracks.split(",") if t.strip()]
    if track_list == []:
        raise SettingsError(f"--tracks {tracks!r}: no track given")
    train_list = None if trains is None else parse_trains(trains)
    with _results(out, "ttobench_reference.json", quiet) as rs:
        try:
            table = reference_study(
                track_list, train_list, chosen, interval, work,
                scheduler=scheduler, workers=workers, progress=not quiet,
            )  # fmt: skip
        except KeyboardInterrupt:
            err_console.print(f"interrupted: the finished runs are kept in {work}; rerun to resume")
            raise typer.Exit(130) from None
        given = {"--tracks": tracks, "--trains": trains, "--interval": interval, "--workers": workers,
                 "--scheduler": scheduler, "--work": None if work == RUN_OUT / "eco-table" else work}  # fmt: skip
        command = f"railocp eco-table --out {out} --reserves {reserves}" + "".join(
            f" {k} {v}" for k, v in given.items() if v is not None
        )
        write_reference(table, rs.staging, command)
        frame = table.frame
        rs.summary = {
            "machines": sorted(set(frame["machine"].dropna())),
            "reserves_percent": list(table.reserves_percent),
            "wall_time_s": table.wall_time_s,
            "started_utc": table.started_utc,
            "workers": table.workers,
            "work": table.work,
            "resumed_runs": table.resumed,
            "load_average": table.load_average,
            "runs": int((frame["status"] != "excluded").sum()),
            "failed": int((frame["status"] == "failed").sum()),
            "excluded_pairs": int((frame["status"] == "excluded").sum()),
        }
    if not quiet:
        s = rs.summary
        console.print(f"{s['runs']} runs ({s['failed']} failed, {s['resumed_runs']} taken as done from {work}), "
                      f"{s['excluded_pairs']} pairs excluded, in {s['wall_time_s']:.0f} s")  # fmt: skip


@app.command()
@_fail_cleanly
def compare(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    gain: GainOpt = 500.0,
    sigma: SigmaOpt = 8.0,
    v_des: VdesOpt = None,
    interval: IntervalOpt = None,
    window: WindowOpt = None,
    parallel: ParallelOpt = None,
    degree: DegreeOpt = None,
    voltage_profile: VoltProfileOpt = "piecewise_constant",
    regularisation: RegOpt = 1e-4,
    linear_solver: LinsolOpt = "mumps",
    tol: TolOpt = None,
    max_iter: IterOpt = None,
    out: OutOpt = RUN_OUT,
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Feedback IS and the exact inverse on one scenario, side by side."""
    from rail_ocp.io.files import write_csv
    from rail_ocp.ocp.compare import compare as run_compare
    from rail_ocp.ocp.compare import compare_frame
    from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings

    _setup_logging(quiet)
    col, ipopt = _nlp_settings(
        interval, degree, voltage_profile, regularisation, linear_solver, tol, max_iter, window, parallel
    )
    fb = FeedbackSettings(gain_V_per_mps=gain, reference=_reference(sigma, v_des, "auto", "speed"))
    with _results(out, "compare_summary.json", quiet) as rs:
        model = _model(route, train, wagons, load, fidelity)
        _check_size(model, dt, v_des, (interval, degree, window))
        cmp = run_compare(model, fb, col, ipopt, IntegratorSettings(dt_s=dt, compile=compile))
        frame = compare_frame(cmp)
        if plot:
            from rail_ocp.reports.plots import plot_overlay

            labels = [f"feedback IS, K = {gain:g}", "exact inverse"]
            plot_overlay([cmp.feedback, cmp.inverse.roundtrip], rs.staging, "compare", labels)
        write_csv(frame, rs.path("compare.csv"))
        rs.summary = cmp.summary
    if quiet:
        return
    from rich.table import Table

    table = Table(title=escape(f"feedback IS (K = {gain:g}) vs exact inverse: {cmp.summary['route']}"))
    cols = (
        "section",
        "V feedback [V]",
        "V inverse [V]",
        "dV [V]",
        "V paper [V]",
        "v feedback [m/s]",
        "v inverse [m/s]",
    )
    for c in cols:
        table.add_column(escape(c), justify="right")
    keys = ("feedback_voltage_V", "inverse_voltage_V", "voltage_difference_V", "paper_voltage_V",
            "feedback_speed_mps", "inverse_speed_mps")  # fmt: skip
    for row in cmp.sections:
        table.add_row(row["section"], *("-" if row.get(k) is None else f"{row[k]:.4f}" for k in keys))
    console.print(table)
    s = cmp.summary
    console.print(
        f"after {s['transient_s']:g} s: voltage difference RMS {s['voltage_difference_rms_V']:.4f} V, "
        f"max {s['voltage_difference_max_V']:.4f} V; tracking RMS feedback {s['feedback_tracking']['rms_mps']:.2e}, "
        f"inverse {s['inverse_tracking']['rms_mps']:.2e} m/s\n"
        f"energy feedback {s['feedback_energy_J']:.2f} J, inverse {s['inverse_energy_J']:.2f} J; journey time "
        f"feedback {s['feedback_journey_time_s']:.2f} s, inverse {s['inverse_journey_time_s']:.2f} s "
        f"(difference {s['journey_time_difference_s']:.2f} s; paper: about {s['paper_journey_time_difference_s']:g} s)"
    )


@app.command("sweep-gain")
@_fail_cleanly
def sweep_gain(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    gains: Annotated[
        str, typer.Option("--gains", help=_h("Comma-separated gains K [V/(m/s)]."))
    ] = "50,100,200,500,1000,2000,5000",
    sigma: SigmaOpt = 8.0,
    v_des: VdesOpt = None,
    out: OutOpt = RUN_OUT,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Feedback IS converging to the exact inverse as the gain grows (error ~ 1/K)."""
    from rail_ocp.io.files import write_csv
    from rail_ocp.ocp.compare import sweep_gain as run_sweep

    _setup_logging(quiet)
    try:
        values = [float(g) for g in gains.split(",") if g.strip()]
    except ValueError:
        raise SettingsError(f"--gains must be comma-separated numbers, got {gains!r}") from None
    if not values or any(not (0 < g <= 1e7) for g in values):  # NaN and inf fail too
        raise SettingsError(f"--gains must be finite positive numbers up to 1e7, got {gains!r}")
    with _results(out, "sweep_gain_summary.json", quiet) as rs:
        model = _model(route, train, wagons, load, fidelity)
        _check_size(model, None, v_des)
        frame, summ = run_sweep(model, sorted(values), _reference(sigma, v_des, "auto", "speed"))
        if plot:
            from rail_ocp.reports.plots import plot_sweep

            plot_sweep(frame, summ, rs.staging)
        write_csv(frame, rs.path("sweep_gain.csv"))
        rs.summary = summ
    if quiet:
        return
    sec = frame[frame["section"] == summ["section"]]
    from rich.table import Table

    table = Table(
        title=escape(
            f"steady voltage on {summ['section']}: feedback IS vs exact ({sec['exact_voltage_V'].iloc[0]:.4f} V)"
        )
    )
    for c in ("K [V/(m/s)]", "stable", "V feedback [V]", "error [V]", "speed error [m/s]"):
        table.add_column(escape(c), justify="right")
    for _, r in sec.iterrows():
        status = "limit cycle" if r["limit_cycle"] else ("yes" if r["stable"] else "no")
        cells = [
            f"{r['feedback_voltage_V']:.4f}",
            f"{r['voltage_error_V']:.4g}",
            f"{r['speed_error_mps']:.4g}",
        ]
        table.add_row(f"{r['gain_V_per_mps']:g}", status, *(c if r["stable"] else "-" for c in cells))
    console.print(table)
    kc, kq = summ["critical_gain_V_per_mps"], summ["critical_gain_quasi_steady_current_V_per_mps"]
    console.print(
        f"fitted slope {summ['fitted_slope']:.3f} (expect about -1); critical gain "
        f"{'none' if kc is None else f'{kc:.0f}'} V/(m/s) with current dynamics, "
        f"{'none' if kq is None else f'{kq:.0f}'} V/(m/s) with quasi-steady current"
    )


@app.command("sweep")
@_fail_cleanly
def sweep_command(
    spec: Annotated[Path, typer.Argument(help="The sweep's spec, a TOML file (see README: Sweeps).")],
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="An existing Dask scheduler, tcp://host:8786.")
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", "-n", min=1, help="Local worker processes (default: one per core)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Results directory (default: out/sweeps/<name>, git-ignored)."),
    ] = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Run a study of many scenarios on Dask; rerun to resume (finished runs are kept)."""
    try:
        from rail_ocp.io.results import check_out
        from rail_ocp.sweep import load_spec, run
        from rail_ocp.sweep.plot import plot_results
    except ModuleNotFoundError as exc:
        raise SettingsError(f"the sweep needs {exc.name}: pip install 'rail_ocp[sweep]'") from None

    _setup_logging(quiet)
    study = load_spec(spec)
    out = out if out is not None else RUN_OUT / "sweeps" / study.name
    check_out(out)
    try:
        frame = run(study, out=out, scheduler=scheduler, workers=workers, progress=not quiet)
    except KeyboardInterrupt:
        err_console.print(f"interrupted: the finished runs are kept in {out}/runs; rerun to resume")
        raise typer.Exit(130) from None
    figures = plot_results(frame, study, out) if plot else []
    if not quiet:
        failed = frame[frame["status"] != "ok"]
        console.print(
            f"{len(frame) - len(failed)} ok, {len(failed)} failed; wrote {out / 'results.parquet'}, "
            f"{out / 'results.csv'}" + (f" and {len(figures)} figures" if figures else "")
        )
        for _, row in failed.head(5).iterrows():
            console.print(f"failed {row['id']}: {escape(str(row['error']))}", highlight=False)


@app.command()
@_fail_cleanly
def reproduce(
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help=_h(
                "Directory for the reports and figures (default out/reproduction; "
                "--out results regenerates the committed reproduction)."
            ),
        ),
    ] = RUN_OUT / "reproduction",
    quiet: QuietOpt = False,
) -> None:
    """The paper's figures beside ours (results/paper_reproduction.md with --out results)."""
    from rail_ocp.reports.reproduce import write_reproduction

    _setup_logging(quiet)
    with _results(out, "paper_reproduction.json", quiet) as rs:
        write_reproduction(rs.staging)


@app.command("line-report")
@_fail_cleanly
def line_report(
    route: RouteOpt = "ttobench:CH_StGallen_Wil",
    train: TrainOpt = "class232_freight",
    wagons: WagonsOpt = 40,
    load: LoadOpt = "loaded",
    fidelity: FidelityOpt = "vehicle",
    gain: GainOpt = 1000.0,
    out: OutOpt = RUN_OUT / "line_report",
    quiet: QuietOpt = False,
) -> None:
    """Feedback IS of a full-scale train on a real line, and its report (report.md, figures, CSV, JSON)."""
    from rail_ocp.reports.line_report import write_line_report

    _setup_logging(quiet)
    with _results(out, "summary.json", quiet) as rs:
        write_line_report(route, train, wagons, load, fidelity, rs.staging, gain_V_per_mps=gain)


@app.command("route")
@_fail_cleanly
def route_command(
    route: RouteOpt = "test",
    out: OutOpt = RUN_OUT,
    plot: PlotOpt = False,
    export_json: Annotated[
        Path | None, typer.Option("--export-json", help=_h("Also write the route in TTOBench JSON format."))
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Describe a route: length, speed limits, gradients, curves; plot it with --plot."""
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.names import safe_name

    _setup_logging(quiet)
    r = load_route(route)
    paths = []
    if plot:
        from rail_ocp.reports.route_plot import plot_route

        name = f"route_{safe_name(r.name, r.source, 'route.name')}"
        with _results(out, f"{name}_summary.json", quiet) as rs:
            plot_route(r, rs.staging, name)
            rs.summary = {"route": r.name, "length_m": r.length_m}
    if export_json is not None:
        from rail_ocp.scenario.ttobench import write_ttobench

        paths.append(write_ttobench(r, export_json))
    if quiet:
        return
    radii = [abs(1 / k) for _, k0, k1 in r.curvatures for k in (k0, k1) if k]
    console.print(
        f"route {r.name}: {r.length_m:.1f} m, {len(r.sections)} sections, "
        f"speed limits {min(v for _, v in r.speed_limits_mps):.3g}-{max(v for _, v in r.speed_limits_mps):.3g} m/s, "
        f"gradients {min(g for _, g in r.gradients) * 1000:.1f} to {max(g for _, g in r.gradients) * 1000:.1f} permil, "
        f"{len([1 for _, k0, k1 in r.curvatures if k0 or k1])} curved segments"
        + (f" (smallest radius {min(radii):.4g} m)" if radii else "")
    )
    if paths:
        console.print("wrote " + ", ".join(str(p) for p in paths))


@app.command("list")
def list_scenarios() -> None:
    """List the shipped routes and trains."""
    from rail_ocp.scenario import known_routes, known_trains
    from rail_ocp.scenario.journey import known_journeys
    from rail_ocp.scenario.ttobench import known_ttobench
    from rail_ocp.scenario.ttobench_train import known_ttobench_trains

    console.print("routes: " + ", ".join(known_routes()))
    console.print("TTOBench tracks (--route ttobench:<ID>): " + ", ".join(known_ttobench()))
    console.print("trains: " + ", ".join(known_trains()))
    console.print("TTOBench trains (--train ttobench:<ID>): " + ", ".join(known_ttobench_trains()))
    console.print("TTOBench journeys (ttobench:<ID>): " + ", ".join(known_journeys()))


def main() -> None:  # pragma: no cover - console-script entry point
    """Entry point of the ``railocp`` console script."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
