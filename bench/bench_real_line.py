"""Feedback IS and the exact inverse on a real line: time, and how it grows (issue #4).

Usage::

    python bench/bench_real_line.py [--runs 5] [--out bench/results] [--inverse-timeout 1800]
                                    [--skip-inverse] [--skip-multibody] [--inverse-cases ...]

What is measured
----------------
Feedback IS (``simulate_feedback``, K = 1000 V/(m/s) as in
``results/CH_StGallen_Wil/report.md``, the ``"auto"`` speed-limit reference, the default
integrator settings: 1 s output, Adams, rtol 1e-5) of the class 232 with loaded Eanos wagons at
``vehicle`` fidelity (no yaw states, as ``railocp feedback --fidelity vehicle``) on
TTOBench's CH_StGallen_Wil (29.6 km):

* "build": ``load_consist`` + ``load_route`` (and the repetition below) + ``TrainModel``;
* "simulation": ``simulate_feedback`` alone (reference, integrator set-up, CVODES, outputs);
* "total": both.

Configurations: the line once, twice and four times over with 40 wagons (growth with the
route's length) and the line once with 1, 10 and 40 wagons (growth with the train). The
longer routes are built in memory as :class:`rail_ocp.scenario.Route`: the track's
gradients, curvatures and speed limits repeated, each copy shifted by the track length,
one section per copy, no stop between the copies, the finish when the front reaches the
end of the last copy. One untimed warm-up, then a first run of every configuration with
an empty cache of compiled models (``rail_ocp.compiled``, with ``RAIL_OCP_COMPILE=wait``:
the compilation included, where by default it would run in the background), then
``--runs`` rounds with every configuration twice per round, from the cache and interpreted (``IntegratorSettings(compile=False)``), alternately and in
swapped order, so that all see the same machine load; medians, and the median ratio of
the two runs of a round.

Then the exact inverse, ``solve_inverse(model)`` with its defaults on a full-scale line
(Radau intervals of about 1 s and degree 2 in windows by position: each the stretch the
warm start covers in 50 s, of free duration, overlapping by 15 s; Ipopt with AMD
ordering, mu_init 1e-6, tol 1e-5, up to 500 iterations per window; warm start: feedback
IS at K = 2000), each case in a subprocess with a wall-clock cap (``--inverse-timeout``,
1800 s): success or failure, Ipopt status, windows and iterations (parsed from the log if
the cap is hit), time. Cases: 1, 10 and 40 loaded wagons at ``vehicle`` fidelity on the
line (growth with the train), 1 and 40 wagons on the line twice and 1 wagon four times
over (growth with the route), the 40-wagon ``point`` train (which rolls back on the first
gradient), 10 wagons in 200 s windows (not the default: what the longer horizon
buys in tracking, and what it costs), and the 40-wagon train at ``multibody`` fidelity
(its defaults: 20 s windows overlapping by 5 s, Ipopt's acceptable tolerance 1e-4).
``--inverse-cases`` picks a subset; ``--rerun-inverse CASE ...`` reruns cases and
replaces them in an existing report. Before the inverse, the 40-wagon train at
``multibody`` fidelity (129 bodies, with yaw states; ``--skip-multibody``): compiling
included, from the cache, and interpreted. The inverse cases share the cache, so they
compile only models the feedback runs did not (the 1-wagon train on the longer lines).

Writes ``<out>/real_line.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import casadi
from _common import cpu_model, git_state

from rail_ocp.model.compiled import compiler
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reference.profiles import ReferenceSettings
from rail_ocp.reports.line_report import DEFAULT_GAIN_V_PER_MPS
from rail_ocp.scenario import Route, load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    SimulationError,
    simulate_feedback,
)

HERE = Path(__file__).resolve().parent
LINE = "ttobench:CH_StGallen_Wil"
TRAIN = "class232_freight"
GAIN = DEFAULT_GAIN_V_PER_MPS
CONFIGS = {  # name -> (copies of the line, wagons)
    "x1, 40 wagons": (1, 40),
    "x2, 40 wagons": (2, 40),
    "x4, 40 wagons": (4, 40),
    "x1, 1 wagon": (1, 1),
    "x1, 10 wagons": (1, 10),
}
WORKAROUND = IntegratorSettings(chunk_s=200.0)
INVERSE_CASES = {  # name -> (wagons, fidelity, route copies, IpoptSettings / CollocationSettings overrides)
    "vehicle, 1 wagon": (1, "vehicle", 1, {}, {}),
    "vehicle, 10 wagons": (10, "vehicle", 1, {}, {}),
    "vehicle, 1 wagon, line x2": (1, "vehicle", 2, {}, {}),
    "vehicle, 1 wagon, line x4": (1, "vehicle", 4, {}, {}),
    # the 40-wagon point train rolls back on the line's first gradient (reported as such)
    "point, 40 wagons": (40, "point", 1, {}, {}),
    "vehicle, 40 wagons": (40, "vehicle", 1, {}, {}),  # minutes
    "vehicle, 40 wagons, line x2": (40, "vehicle", 2, {}, {}),
    # the 40-wagon windows in one process (the default shares them between two)
    "vehicle, 40 wagons, one process": (40, "vehicle", 1, {}, {"parallel": False}),
    # every wheelset, bogie and carbody a body (264 states per time point): 20 s windows,
    # in two processes
    "multibody, 40 wagons": (40, "multibody", 1, {}, {}),  # tens of minutes
    # not the default: a longer horizon (200 s windows overlapping by 30 s)
    "vehicle, 10 wagons, 200 s windows": (10, "vehicle", 1, {}, {"window_s": 200.0, "overlap_s": 30.0}),
}  # fmt: skip


def repeated_route(route: Route, copies: int) -> Route:
    """The route ``copies`` times over, every profile shifted by the route's length per copy."""
    length = route.length_m

    def shifted(rows: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        return tuple((pos + k * length, *rest) for k in range(copies) for pos, *rest in rows)

    if copies == 1:
        return route
    return replace(
        route,
        name=f"{route.name}_x{copies}",
        length_m=copies * length,
        gradients=shifted(route.gradients),
        curvatures=shifted(route.curvatures),
        speed_limits_mps=shifted(route.speed_limits_mps),
        sections=tuple((f"copy{k + 1}", k * length, (k + 1) * length) for k in range(copies)),
        stops_m=(0.0, copies * length),
        finish_position_m=copies * length,
        finish_body="front",
        source=f"{route.source} repeated {copies} times (bench/bench_real_line.py)",
    )


def run_feedback(
    copies: int, wagons: int, fidelity: str = "vehicle", compile: bool | None = None
) -> dict[str, Any]:
    """One timed model build and feedback IS. If CVODES fails with the default settings
    (it does for short trains at this gain, see the JSON), the failure is recorded and the
    run is timed again with 200 s integration chunks, which avoid it. ``multibody`` carries
    yaw states, as ``railocp feedback --fidelity multibody`` does. ``compile``: as
    ``IntegratorSettings.compile`` (``None``, the default, compiles on this line)."""
    t0 = time.perf_counter()
    train = load_consist(TRAIN, wagons=wagons, load="loaded", fidelity=fidelity)
    route = repeated_route(load_route(LINE), copies)
    model = TrainModel(train, route, ModelOptions(yaw=fidelity == "multibody"))
    t1 = time.perf_counter()
    build = t1 - t0
    fb = FeedbackSettings(gain_V_per_mps=GAIN, reference=ReferenceSettings(profile="auto"))
    failure = None
    settings = IntegratorSettings(compile=compile)
    try:
        sol = simulate_feedback(model, fb, settings=settings)
    except SimulationError as exc:
        failure = {"error": " ".join(str(exc).split()), "failed_after_s": time.perf_counter() - t1}
        t1 = time.perf_counter()
        settings = replace(WORKAROUND, compile=compile)
        sol = simulate_feedback(model, fb, settings=settings)
    t2 = time.perf_counter()
    return {
        "default_settings_failure": failure,
        "settings": repr(settings),
        "compiled": "ode_for_cvodes_compiled" in model.__dict__
        and model.ode_for_cvodes_compiled.loaded is not None,
        "build_s": build,
        "simulation_s": t2 - t1,
        "total_s": build + (t2 - t1),
        "journey_time_s": sol.journey_time_s,
        "output_samples": int(sol.time_s.size),
        "states": model.nx,
        "route_length_m": route.length_m,
        "train_mass_kg": train.mass_kg,
    }


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out = {
        f"median_{k}": statistics.median(r[k] for r in runs) for k in ("build_s", "simulation_s", "total_s")
    }
    out |= {f"min_{k}": min(r[k] for r in runs) for k in ("simulation_s", "total_s")}
    for key in ("journey_time_s", "output_samples", "states", "route_length_m", "train_mass_kg", "settings"):
        out[key] = runs[-1][key]
    failures = [r["default_settings_failure"] for r in runs if r["default_settings_failure"]]
    out["default_settings_failed_runs"] = len(failures)
    out["default_settings_failure"] = failures[0]["error"] if failures else None
    out["runs"] = runs
    return out


# --------------------------------------------------------------------------- inverse


def inverse_child(case: str) -> None:
    """Run one exact inverse and print its facts as one JSON line (in a subprocess)."""
    from rail_ocp.ocp.inverse import CollocationSettings, InverseError, IpoptSettings, solve_inverse

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    wagons, fidelity, copies, overrides, col_overrides = INVERSE_CASES[case]
    ipopt = IpoptSettings(**overrides)
    t0 = time.perf_counter()
    train = load_consist(TRAIN, wagons=wagons, load="loaded", fidelity=fidelity)
    model = TrainModel(train, repeated_route(load_route(LINE), copies), ModelOptions(yaw=False))
    t1 = time.perf_counter()
    out: dict[str, Any] = {
        "model_build_s": t1 - t0,
        "states": model.nx,
        "route_length_m": model.route.length_m,
    }
    try:
        res = solve_inverse(model, collocation=CollocationSettings(**col_overrides), ipopt=ipopt)
    except (InverseError, SimulationError) as exc:  # Ipopt, or the warm start's feedback IS
        out |= {
            "success": False,
            "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}",
            "solve_inverse_s": time.perf_counter() - t1,
        }
    else:
        s = res.stats
        out |= {
            "success": True,  # a failed solve raises InverseError (above)
            "solve_inverse_s": time.perf_counter() - t1,
            "roundtrip_journey_time_s": res.roundtrip.journey_time_s,
            "warm_start_journey_time_s": res.warm_start.journey_time_s,
        }
        out |= {
            k: s[k]
            for k in (
                "ipopt_status", "ipopt_iterations", "windows", "intervals", "nlp_variables", "build_time_s",
                "solve_time_s", "warm_start_time_s", "total_time_s", "tracking_rms_mps", "tracking_max_after_1s_mps",
                "roundtrip_tracking_rms_mps", "roundtrip_speed_difference_max_mps", "split_window",
                "joined_after_window", "join_difference",
            )
            if k in s
        }  # fmt: skip
    print(json.dumps(out))


def _progress(log_text: str, ipopt_text: str = "") -> dict[str, Any]:
    """What the child's log says it got through: windows done, iterations."""
    windows = re.findall(r"window (\d+): (\S+) in (\d+) iterations", log_text)
    header = re.search(r"inverse NLP: windows of (\d+) intervals", log_text)
    iters = re.findall(r"ipopt iter\s+(\d+)\s+objective (\S+)\s+max\|g\| (\S+)", log_text)
    num = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"
    table = re.findall(rf"^\s*(\d+)r?\s+({num})\s+({num})\s+({num})\s+", ipopt_text, re.MULTILINE)
    return {
        "intervals_per_window": int(header.group(1)) if header else None,
        "windows_done": [{"window": int(a), "status": c, "iterations": int(d)} for a, c, d in windows],
        "iterations_done_windows": sum(int(d) for *_, d in windows),
        # the progress callback counts across windows
        "iterations_logged": (int(iters[-1][0]) + 1) if iters else 0,
        # max|g| of this log includes inactive inequality constraints: it is not the infeasibility
        "last_iteration": {"objective": float(iters[-1][1]), "max_abs_g": float(iters[-1][2])}
        if iters
        else None,
        "objective_every_10th_iteration": [float(o) for _, o, _ in iters[::10]],
        # Ipopt's own table, where its log was switched on: primal and dual infeasibility
        "ipopt_table_every_100th": [
            {"iter": int(i), "objective": float(o), "inf_pr": float(p), "inf_du": float(d)}
            for i, o, p, d in table[::100] + table[-1:]
        ],
    }


def run_inverse(case: str, timeout_s: float) -> dict[str, Any]:
    """The exact inverse in a subprocess with a wall-clock cap."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--inverse-child", case]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        return {
            "case": case,
            "success": False,
            "outcome": f"timeout: killed after {timeout_s:g} s",
            "wall_s": time.perf_counter() - t0,
            "progress": _progress(
                err, exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            ),
            "log_tail": err.splitlines()[-5:],
        }
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        return {
            "case": case,
            "success": False,
            "outcome": f"crashed (exit code {proc.returncode})",
            "wall_s": wall,
            "progress": _progress(proc.stderr, proc.stdout),
            "log_tail": proc.stderr.splitlines()[-8:],
        }
    data = json.loads(lines[-1])
    outcome = "converged" if data.get("success") else f"failed: {data.get('error', '?')}"
    return {
        "case": case,
        "outcome": outcome,
        "wall_s": wall,
        "progress": _progress(proc.stderr, proc.stdout),
    } | data


def rerun_inverse(path: Path, cases: list[str], timeout_s: float) -> None:
    """Run some inverse cases again and replace them in an earlier report, noting the commit."""
    report = json.loads(path.read_text())
    for case in cases:
        print(f"inverse, {case} (cap {timeout_s:g} s) ...", file=sys.stderr)
        report["inverse"][case] = run_inverse(case, timeout_s) | {"rerun_git": git_state()}
        print(
            f"  {report['inverse'][case]['outcome']} in {report['inverse'][case]['wall_s']:.1f} s",
            file=sys.stderr,
        )
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"updated {path}")


# --------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="timed rounds of the feedback configurations")
    parser.add_argument("--out", type=Path, default=HERE / "results", help="directory for the JSON")
    parser.add_argument(
        "--inverse-timeout", type=float, default=1800.0, help="wall-clock cap per inverse [s]"
    )
    parser.add_argument("--skip-inverse", action="store_true", help="feedback timings only")
    parser.add_argument("--skip-multibody", action="store_true", help="no multibody feedback run")
    parser.add_argument(
        "--inverse-cases", nargs="*", choices=list(INVERSE_CASES), help="a subset of the inverse cases"
    )
    parser.add_argument("--inverse-child", choices=list(INVERSE_CASES), help=argparse.SUPPRESS)
    parser.add_argument(
        "--rerun-inverse", nargs="+", choices=list(INVERSE_CASES),
        help="rerun these inverse cases only and replace them in the existing <out>/real_line.json",
    )  # fmt: skip
    args = parser.parse_args()
    if args.inverse_child:
        inverse_child(args.inverse_child)
        return
    if args.rerun_inverse:
        rerun_inverse(args.out / "real_line.json", args.rerun_inverse, args.inverse_timeout)
        return

    load_before = os.getloadavg()
    # A cache of compiled models of this run only, so that the first runs below pay the
    # compilation as on a fresh machine (rail_ocp.compiled).
    os.environ.setdefault("RAIL_OCP_CACHE_DIR", tempfile.mkdtemp(prefix="rail_ocp_bench_"))
    os.environ["RAIL_OCP_COMPILE"] = "wait"  # the first runs wait for the compiler: its cost
    run_feedback(1, 1, compile=False)  # warm-up: plugin loading, first integrator
    first = {}  # cold cache: the compilation included
    for name, (copies, wagons) in CONFIGS.items():
        first[name] = run_feedback(copies, wagons)
        print(f"first run {name}: simulation {first[name]['simulation_s']:.2f} s (compiling included)",
              file=sys.stderr)  # fmt: skip
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in CONFIGS}
    interpreted: dict[str, list[dict[str, Any]]] = {name: [] for name in CONFIGS}
    for i in range(args.runs):
        for name, (copies, wagons) in CONFIGS.items():
            # compiled (from the cache) and interpreted alternately, the order swapped each round
            for mode in (None, False) if i % 2 == 0 else (False, None):
                (runs if mode is None else interpreted)[name].append(
                    run_feedback(copies, wagons, compile=mode)
                )
            r, q = runs[name][-1], interpreted[name][-1]
            print(f"round {i + 1}/{args.runs} {name}: build {r['build_s']:.2f} s, simulation {r['simulation_s']:.2f} s"
                  f" (interpreted {q['simulation_s']:.2f} s)", file=sys.stderr)  # fmt: skip
    # The multibody fidelity on the line (tens of seconds): compiling included, from the
    # cache, and interpreted.
    multibody = {}
    if not args.skip_multibody:
        print("feedback, multibody, 40 wagons ...", file=sys.stderr)
        for key, mode in (("first_run", None), ("cached", None), ("interpreted", False)):
            multibody[key] = run_feedback(1, 40, "multibody", compile=mode)
            print(f"  {key}: simulation {multibody[key]['simulation_s']:.1f} s, {multibody[key]['states']} states",
                  file=sys.stderr)  # fmt: skip
    load_mid = os.getloadavg()
    feedback = {name: summarise(rs) for name, rs in runs.items()}
    feedback_interpreted = {name: summarise(rs) for name, rs in interpreted.items()}
    for name, res in feedback.items():
        res["first_run_simulation_s"] = first[name]["simulation_s"]
        res["interpreted_median_simulation_s"] = feedback_interpreted[name]["median_simulation_s"]
        res["ratio_simulation_compiled_to_interpreted"] = statistics.median(
            r["simulation_s"] / q["simulation_s"] for r, q in zip(runs[name], interpreted[name], strict=True)
        )
    base = feedback["x1, 40 wagons"]
    for res in feedback.values():
        res["ratio_simulation_to_x1_40"] = res["median_simulation_s"] / base["median_simulation_s"]
        res["ratio_total_to_x1_40"] = res["median_total_s"] / base["median_total_s"]
        res["simulation_s_per_km"] = res["median_simulation_s"] / (res["route_length_m"] / 1e3)
        res["simulation_s_per_journey_hour"] = res["median_simulation_s"] / (res["journey_time_s"] / 3600.0)

    inverse = {}
    if not args.skip_inverse:
        for case in args.inverse_cases or INVERSE_CASES:
            print(f"inverse, {case} (cap {args.inverse_timeout:g} s) ...", file=sys.stderr)
            inverse[case] = run_inverse(case, args.inverse_timeout)
            print(f"  {inverse[case]['outcome']} in {inverse[case]['wall_s']:.1f} s", file=sys.stderr)
    load_after = os.getloadavg()

    report = {
        "benchmark": "feedback IS and the exact inverse on TTOBench CH_StGallen_Wil (bench/bench_real_line.py)",
        "settings": {
            "line": LINE,
            "train": TRAIN,
            "load": "loaded",
            "feedback_fidelity": "vehicle (no yaw states)",
            "gain_V_per_mps": GAIN,
            "reference": "auto (90 % of the speed limit, acceleration and braking curves)",
            "integrator": "IntegratorSettings() defaults: 1 s output, Adams-Moulton, rtol 1e-5 and atol 1e-4 of the softest link's deflection under 1 % of the weight, the model as compiled C code, on full-scale lines",
            "inverse_collocation": "CollocationSettings() defaults: about 1 s intervals, degree 2, windows by position (the warm start's 50 s, free duration) overlapping by 15 s",
            "inverse_ipopt": "IpoptSettings() defaults on full-scale lines: AMD ordering, mu_init 1e-6, tol 1e-5, 500 iterations per window; warm start feedback IS at K = 2000",
            "inverse_timeout_s": args.inverse_timeout,
        },
        "runs": args.runs,
        "feedback": feedback,
        "feedback_interpreted": feedback_interpreted,
        "feedback_multibody_40_wagons": multibody,
        "compiler": compiler(),
        "inverse": inverse,
        "load_average_1_5_15min": {
            "before": load_before,
            "after_feedback": load_mid,
            "after": load_after,
            "cpus": os.cpu_count(),
        },
        "python": sys.version.split()[0],
        "casadi": casadi.__version__,
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "git": git_state(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "real_line.json"
    path.write_text(json.dumps(report, indent=2) + "\n")

    print(f"\nfeedback IS, K = {GAIN:g}, vehicle fidelity; medians of {args.runs} runs")
    head = f"{'configuration':<16}{'km':>7}{'states':>8}{'journey [s]':>13}{'build [s]':>11}{'sim [s]':>9}{'total [s]':>11}{'sim ratio':>11}{'sim s/km':>10}{'first [s]':>11}{'interp [s]':>12}{'c/i':>6}"
    print(head)
    for name, r in feedback.items():
        print(
            f"{name:<16}{r['route_length_m'] / 1e3:7.1f}{r['states']:8d}{r['journey_time_s']:13.0f}"
            f"{r['median_build_s']:11.3f}{r['median_simulation_s']:9.3f}{r['median_total_s']:11.3f}"
            f"{r['ratio_simulation_to_x1_40']:11.2f}{r['simulation_s_per_km']:10.4f}"
            f"{r['first_run_simulation_s']:11.2f}{r['interpreted_median_simulation_s']:12.3f}"
            f"{r['ratio_simulation_compiled_to_interpreted']:6.2f}"
            + ("  (*)" if r["default_settings_failed_runs"] else "")
        )
    for name, r in feedback.items():
        if r["default_settings_failed_runs"]:
            print(f"(*) {name}: CVODES failed with the default settings in {r['default_settings_failed_runs']} of "
                  f"{args.runs} runs ({r['default_settings_failure'][:160]}); timed with {r['settings']}")  # fmt: skip
    for case, r in inverse.items():
        prog = r.get("progress", {})
        iters = r.get("ipopt_iterations")
        if iters is None:
            iters = f"{prog.get('iterations_done_windows', 0)} in {len(prog.get('windows_done', []))} finished windows"
            running = prog.get("iterations_logged", 0) - prog.get("iterations_done_windows", 0)
            if running > 0:  # the progress callback logs at DEBUG level only
                iters += f", + {running} in the window running"
        print(f"inverse, {case}: {r['outcome']}; wall {r['wall_s']:.1f} s; iterations {iters}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
