"""The ``railocp`` command line: a thin layer over the Python API."""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from rail_ocp.errors import RailOcpError, SettingsError

app = typer.Typer(
    help="Drive a train over a route: forward simulation, feedback inverse simulation and the exact inverse.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

RouteOpt = Annotated[
    str,
    typer.Option(
        "--route",
        "-r",
        help="Route name (see 'railocp list'), ttobench:<ID>, or a path to a .toml/.json file.",
    ),
]
TrainOpt = Annotated[str, typer.Option("--train", "-t", help="Train name or path to a TOML file.")]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Directory for the CSV, JSON and PNG files.")]
PlotOpt = Annotated[bool, typer.Option("--plot/--no-plot", help="Also write PNG figures.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")]
CompileOpt = Annotated[
    bool | None,
    typer.Option(
        "--compile/--no-compile",
        help="Integrate the model as compiled C code (cached on disk; needs a C compiler, CC); "
        "--compile waits for the compiler. Default: on real lines, from the cache, the first "
        "run compiling in the background (RAIL_OCP_COMPILE=wait|off changes that).",
    ),
]
DtOpt = Annotated[
    float | None,
    typer.Option("--dt", help="Output interval [s]; default 0.01 s (G-scale), 1 s (full-scale lines)."),
]
GainOpt = Annotated[float, typer.Option("--gain", "-K", help="Feedback gain K [V/(m/s)], Eq. (17).")]
SigmaOpt = Annotated[
    float, typer.Option("--sigma", help="Rate sigma of the exponential reference, Eq. (18) [1/s].")
]
VdesOpt = Annotated[
    float | None, typer.Option("--v-des", help="Desired speed [m/s]; default 0.9 x the speed restriction.")
]
ProfileOpt = Annotated[
    str, typer.Option("--profile", help="Reference profile: exponential, step or ramp (Fig. 3).")
]
TrackingOpt = Annotated[
    str, typer.Option("--tracking", help="Follow the speed (Eq. 17) or the distance-time profile.")
]


def _fail_cleanly(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn the errors a user can cause into one line on stderr and exit code 1, and
    Ctrl-C into "interrupted" and exit code 130 (commands write last: nothing is written)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (RailOcpError, OSError) as exc:
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            err_console.print("interrupted", highlight=False)
            raise typer.Exit(130) from None

    return wrapper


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
    log.setLevel(logging.WARNING if quiet else logging.INFO)


def _reference(sigma: float, v_des: float | None, profile: str, tracking: str) -> Any:
    from rail_ocp.reference.profiles import ReferenceSettings

    return ReferenceSettings(profile=profile, sigma_per_s=sigma, desired_speed_mps=v_des, tracking=tracking)


WagonsOpt = Annotated[
    int | None, typer.Option("--wagons", help="Number of wagons (default: as in the train file).")
]
LoadOpt = Annotated[
    str | None, typer.Option("--load", help="Wagon load: loaded or empty (train files with [loads]).")
]
FidelityOpt = Annotated[
    str, typer.Option("--fidelity", help="multibody (every body), vehicle (one body per vehicle) or point.")
]


def _model(
    route: str, train: str, wagons: int | None = None, load: str | None = None, fidelity: str = "multibody"
) -> Any:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.consist import load_consist

    # Yaw states only where bodies turn relative to each other; otherwise yaw = track heading.
    options = ModelOptions(yaw=fidelity == "multibody")
    return TrainModel(
        load_consist(train, wagons=wagons, load=load, fidelity=fidelity), load_route(route), options
    )


def _print_summary(summary: dict[str, Any], title: str) -> None:
    table = Table(title=title)
    for col in ("section", "steady speed [m/s]", "steady voltage [V]", "steady tractive force [N]"):
        table.add_column(col, justify="right")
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


def _write(
    sol: Any, out: Path, name: str, plot: bool, quiet: bool, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    from rail_ocp.io.files import write_csv, write_json
    from rail_ocp.reports.export import solution_frame, summary

    frame = solution_frame(sol)
    summ = summary(sol) | (extra or {})
    if summ.get("limit_cycle"):
        for row in summ["sections"]:
            for key in ("steady_speed_mps", "steady_voltage_V", "steady_tractive_force_N"):
                row.pop(key, None)
    figures = []
    if plot:
        from rail_ocp.reports.plots import plot_solution

        figures = plot_solution(sol, out, name)
    write_csv(frame, out / f"{name}.csv")
    write_json(summ, out / f"{name}_summary.json")
    if not quiet:
        _print_summary(summ, f"{name}: {summ['route']} / {summ['train']}")
        console.print(
            f"wrote {out / f'{name}.csv'}, {out / f'{name}_summary.json'}"
            + (f" and {len(figures)} figures" if figures else "")
        )
    return summ


@app.command()
@_fail_cleanly
def forward(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    voltage: Annotated[float, typer.Option("--voltage", "-V", help="Constant track voltage [V].")] = 5.6,
    out: OutOpt = Path("results"),
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Forward simulation at a constant track voltage (paper Figs. 4-6)."""
    from rail_ocp.simulate.integrate import IntegratorSettings, simulate_forward

    _setup_logging(quiet)
    model = _model(route, train, wagons, load, fidelity)
    _check_out(out)
    lo, hi = model.train.voltage_min_V, model.train.voltage_max_V
    if not lo <= voltage <= hi:
        raise SettingsError(f"--voltage {voltage} V lies outside the controller limits [{lo}, {hi}] V")
    sol = simulate_forward(model, voltage, settings=IntegratorSettings(dt_s=dt, compile=compile))
    _write(sol, out, "forward", plot, quiet)


@app.command()
@_fail_cleanly
def feedback(
    route: RouteOpt = "test",
    train: TrainOpt = "br232_gondola",
    wagons: WagonsOpt = None,
    load: LoadOpt = None,
    fidelity: FidelityOpt = "multibody",
    gain: GainOpt = 500.0,
    sigma: SigmaOpt = 8.0,
    v_des: VdesOpt = None,
    profile: ProfileOpt = "auto",
    tracking: TrackingOpt = "speed",
    clip: Annotated[
        bool, typer.Option("--clip/--no-clip", help="Apply the controller's voltage limits.")
    ] = True,
    out: OutOpt = Path("results"),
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
    _check_out(out)
    model = _model(route, train, wagons, load, fidelity)
    sol = simulate_feedback(model, fb, settings=IntegratorSettings(dt_s=dt, compile=compile))
    extra = _loop_checks(model, sol, gain)
    _print_reach(_write(sol, out, "feedback", plot, quiet, extra), quiet)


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


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise SettingsError(f"--out {out} exists and is not a directory")


IntervalOpt = Annotated[
    float | None,
    typer.Option(
        "--interval", help="Collocation interval h [s]; default 0.05 s (G-scale), 1 s (full scale)."
    ),
]
WindowOpt = Annotated[
    float | None,
    typer.Option(
        "--window",
        help="Solve in overlapping windows of this length [s] (default: one NLP on short routes; on full-scale lines 50 s, 12 s for a train of more than 50 states such as 40 wagons, 20 s for a multibody train).",
    ),
]
ParallelOpt = Annotated[
    bool | None,
    typer.Option(
        "--parallel/--serial",
        help="Share the windows between two processes (default: on a full-scale line, for a train of more than 50 states such as 40 wagons, and for a multibody train).",
    ),
]
DegreeOpt = Annotated[
    int | None,
    typer.Option(
        "--degree", help="Radau collocation points per interval (default: 3; 2 on lines of 1 km or more)."
    ),
]
VoltProfileOpt = Annotated[
    str, typer.Option("--voltage-profile", help="piecewise_constant or continuous voltage in the NLP.")
]
RegOpt = Annotated[float, typer.Option("--regularisation", help="Weight of the voltage-change penalty.")]
LinsolOpt = Annotated[str, typer.Option("--linear-solver", help="Ipopt linear solver.")]
TolOpt = Annotated[
    float | None,
    typer.Option("--tol", help="Ipopt tolerance (default: 1e-8; 1e-5 on lines of 1 km or more)."),
]
IterOpt = Annotated[
    int | None,
    typer.Option(
        "--max-iter", help="Ipopt iteration cap per window (default: 100; 500 on lines of 1 km or more)."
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
    out: OutOpt = Path("results"),
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """The exact inverse: direct collocation of the model, solved with Ipopt."""
    from rail_ocp.ocp.inverse import solve_inverse
    from rail_ocp.simulate.integrate import IntegratorSettings

    _setup_logging(quiet)
    _check_out(out)
    col, ipopt = _nlp_settings(
        interval, degree, voltage_profile, regularisation, linear_solver, tol, max_iter, window, parallel
    )
    model = _model(route, train, wagons, load, fidelity)
    result = solve_inverse(
        model,
        _reference(sigma, v_des, profile, tracking),
        col,
        ipopt,
        output=IntegratorSettings(dt_s=dt, compile=compile),
    )
    from rail_ocp.simulate.reach import reach

    nlp_reach = reach(result.nlp)
    summ = _write(
        result.roundtrip, out, "inverse", plot, quiet, {"reach_nlp": nlp_reach and nlp_reach.as_dict()}
    )
    if not quiet:
        s = result.stats
        console.print(
            f"Ipopt {s['ipopt_status']} in {s['ipopt_iterations']} iterations: build {s['build_time_s']:.2f} s, "
            f"solve {s['solve_time_s']:.2f} s; {s['nlp_variables']} variables; tracking error after 1 s "
            f"{s['tracking_max_after_1s_mps']:.2e} m/s (NLP), {s['roundtrip_tracking_max_after_1s_mps']:.2e} m/s "
            f"(round trip); NLP vs round trip {s['roundtrip_speed_difference_max_mps']:.2e} m/s"
        )
    _print_reach(summ, quiet, "reach_nlp" if summ.get("reach_nlp") else "reach")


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
    out: OutOpt = Path("results"),
    dt: DtOpt = None,
    compile: CompileOpt = None,
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Feedback IS and the exact inverse on one scenario, side by side."""
    from rail_ocp.io.files import write_csv, write_json
    from rail_ocp.ocp.compare import compare as run_compare
    from rail_ocp.ocp.compare import compare_frame
    from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings

    _setup_logging(quiet)
    _check_out(out)
    col, ipopt = _nlp_settings(
        interval, degree, voltage_profile, regularisation, linear_solver, tol, max_iter, window, parallel
    )
    fb = FeedbackSettings(gain_V_per_mps=gain, reference=_reference(sigma, v_des, "auto", "speed"))
    cmp = run_compare(
        _model(route, train, wagons, load, fidelity),
        fb,
        col,
        ipopt,
        IntegratorSettings(dt_s=dt, compile=compile),
    )
    frame = compare_frame(cmp)
    if plot:
        from rail_ocp.reports.plots import plot_overlay

        plot_overlay(
            [cmp.feedback, cmp.inverse.roundtrip],
            out,
            "compare",
            [f"feedback IS, K = {gain:g}", "exact inverse"],
        )
    write_csv(frame, out / "compare.csv")
    write_json(cmp.summary, out / "compare_summary.json")
    if quiet:
        return
    table = Table(title=f"feedback IS (K = {gain:g}) vs exact inverse: {cmp.summary['route']}")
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
        table.add_column(c, justify="right")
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
        str, typer.Option("--gains", help="Comma-separated gains K [V/(m/s)].")
    ] = "50,100,200,500,1000,2000,5000",
    sigma: SigmaOpt = 8.0,
    v_des: VdesOpt = None,
    out: OutOpt = Path("results"),
    plot: PlotOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Feedback IS converging to the exact inverse as the gain grows (error ~ 1/K)."""
    from rail_ocp.io.files import write_csv, write_json
    from rail_ocp.ocp.compare import sweep_gain as run_sweep

    _setup_logging(quiet)
    _check_out(out)
    try:
        values = [float(g) for g in gains.split(",") if g.strip()]
    except ValueError:
        raise SettingsError(f"--gains must be comma-separated numbers, got {gains!r}") from None
    if not values or any(not (g > 0) for g in values):
        raise SettingsError(f"--gains must be positive numbers, got {gains!r}")
    frame, summ = run_sweep(
        _model(route, train, wagons, load, fidelity),
        sorted(values),
        _reference(sigma, v_des, "auto", "speed"),
    )
    if plot:
        from rail_ocp.reports.plots import plot_sweep

        plot_sweep(frame, summ, out)
    write_csv(frame, out / "sweep_gain.csv")
    write_json(summ, out / "sweep_gain_summary.json")
    if quiet:
        return
    sec = frame[frame["section"] == summ["section"]]
    table = Table(
        title=f"steady voltage on {summ['section']}: feedback IS vs exact ({sec['exact_voltage_V'].iloc[0]:.4f} V)"
    )
    for c in ("K [V/(m/s)]", "stable", "V feedback [V]", "error [V]", "speed error [m/s]"):
        table.add_column(c, justify="right")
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


@app.command()
@_fail_cleanly
def reproduce(
    out: OutOpt = Path("results"),
    quiet: QuietOpt = False,
) -> None:
    """Regenerate results/paper_reproduction.md: every figure of the paper beside ours."""
    from rail_ocp.reports.reproduce import write_reproduction

    _setup_logging(quiet)
    _check_out(out)
    paths = write_reproduction(out)
    if not quiet:
        console.print("wrote " + ", ".join(str(p) for p in paths))


@app.command("route")
@_fail_cleanly
def route_command(
    route: RouteOpt = "test",
    out: OutOpt = Path("results"),
    plot: PlotOpt = False,
    export_json: Annotated[
        Path | None, typer.Option("--export-json", help="Also write the route in TTOBench JSON format.")
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Describe a route: length, speed limits, gradients, curves; plot it with --plot."""
    from rail_ocp.scenario import load_route

    _setup_logging(quiet)
    _check_out(out)
    r = load_route(route)
    paths = []
    if plot:
        from rail_ocp.reports.route_plot import plot_route

        paths += plot_route(r, out, f"route_{r.name}")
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
    from rail_ocp.scenario.ttobench import known_ttobench

    console.print("routes: " + ", ".join(known_routes()))
    console.print("TTOBench tracks (--route ttobench:<ID>): " + ", ".join(known_ttobench()))
    console.print("trains: " + ", ".join(known_trains()))


def main() -> None:  # pragma: no cover - console-script entry point
    """Entry point of the ``railocp`` console script."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
