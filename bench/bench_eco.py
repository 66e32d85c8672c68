"""Wall time of ``railocp eco`` on a 48.5 km line, against the time-mode baseline, and its
growth with the route's length (issue #17, "Speed").

Usage::

    python bench/bench_eco.py [--runs 3] [--skip-baseline] [--compare /work/main] [--interval 400] [--out bench/results]

What is measured
----------------
* ``railocp eco --route ttobench:00_var_speed_limit_100 --train ttobench:NL_Intercity_VIRM6
  --trip-time 1541``: the whole command as a fresh subprocess (start-up, imports, the
  flat-out warm start, building and solving the NLP, the round trip, writing the
  results), median of ``--runs`` after one untimed warm-up, in wall and in CPU time (user +
  system of the subprocess: on a loaded machine the wall time measures the load); the
  energy, Ipopt's iterations and the build and solve times are read from its
  ``eco_summary.json``;
* ``python -c "import casadi, numpy, typer"`` interleaved with it: the floor under any
  command on the same machine load (the command imports no pandas);
* with ``--compare TREE``: the same command with ``PYTHONPATH=TREE`` (another checkout,
  such as main) interleaved run by run, for the ratio on the same load;
* the CPU time of each phase (imports, the train and route, the flat-out run, building
  the NLPs, Ipopt and its iterations, the round trip, the refinement's interval defects,
  the rest), in a subprocess per tree, interleaved, medians of ``--runs``;
* the time-mode baseline, once: the same problem posed in time
  (``EcoSettings(independent="time", interval_s=2)``, the state of issue #17 before the
  distance mode), as a subprocess, for the ratio;
* growth: the same train on the line repeated 1, 2 and 4 times end to end (its speed
  limits repeated, the trip time 1541 s times the repeats), solved in one process: build
  and solve time per kilometre.

Results are printed and written to ``<out>/eco.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import cpu_model, git_state  # bench/ is on sys.path when run as a script

HERE = Path(__file__).resolve().parent
TARGET_S = 1.5
ROUTE, TRAIN, TRIP_S = "ttobench:00_var_speed_limit_100", "ttobench:NL_Intercity_VIRM6", 1541.0

BASELINE = f"""
import json, sys, time
t0 = time.perf_counter()
from rail_ocp.cli import _model
from rail_ocp.ocp.eco import EcoSettings, solve_eco
model = _model({ROUTE!r}, {TRAIN!r}, None, None, "point")
r = solve_eco(model, EcoSettings(independent="time", interval_s=2.0), trip_time_s={TRIP_S})
s = r.summary
print(json.dumps({{"wall_s": time.perf_counter() - t0, "energy_kWh": s["energy_kWh"],
    "ipopt_iterations": s["ipopt_iterations"], "build_time_s": s["build_time_s"],
    "solve_time_s": s["solve_time_s"], "ipopt_status": s["ipopt_status"]}}))
"""


def _railocp() -> str:
    script = Path(sys.executable).with_name("railocp")
    if not script.exists():
        sys.exit(f"no railocp console script next to {sys.executable}: pip install -e . first")
    return str(script)


def _run(cmd: list[str], tree: Path | None = None) -> tuple[float, str, float]:
    """Wall time, standard output and CPU time (user + system) of a subprocess; ``tree``:
    the checkout put first on its ``PYTHONPATH``."""
    env = None if tree is None else os.environ | {"PYTHONPATH": str(tree)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # run outside any checkout: ``python -c`` puts its working directory first on sys.path
    proc = subprocess.run(
        cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL, env=env, cwd=tempfile.gettempdir()
    )
    elapsed = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr}{proc.stdout}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return elapsed, proc.stdout, cpu


def _byte_compile(tree: Path | None) -> str:
    """Byte-compile the rail_ocp that ``tree`` imports: with ``PYTHONDONTWRITEBYTECODE`` set
    (as in this project's sessions) no ``__pycache__`` is ever written, and every run
    compiles the package from source again (0.2 s of CPU under load), which an installed
    package does not. Returns the package's folder."""
    where = _run(
        [sys.executable, "-c", "import rail_ocp, os; print(os.path.dirname(rail_ocp.__file__))"], tree
    )
    folder = where[1].strip().splitlines()[-1]
    _run([sys.executable, "-m", "compileall", "-q", folder], tree)
    return folder


PHASES = f"""
import json, time
c0 = time.process_time()
from rail_ocp.cli import _model
from rail_ocp.ocp import eco
import rail_ocp.ocp.transcription as tr
cpu = {{"imports": time.process_time() - c0}}
def timed(owner, name, key):
    fn = getattr(owner, name)
    def wrapper(*args, **kwargs):
        c = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            cpu[key] = cpu.get(key, 0.0) + time.process_time() - c
    setattr(owner, name, wrapper)
timed(eco, "flat_out_run", "flat_out_run")
timed(tr.Transcription, "__init__", "build")
timed(tr.Transcription, "solve", "ipopt")
timed(eco, "_round_trip", "round_trip")
timed(eco, "interval_defects", "defects")
c = time.process_time()
model = _model({ROUTE!r}, {TRAIN!r}, None, None, "point")
cpu["model"] = time.process_time() - c
c = time.process_time()
s = eco.solve_eco(model, eco.EcoSettings(**SETTINGS), trip_time_s={TRIP_S}).summary
cpu["solve_eco"] = time.process_time() - c
timed_keys = ("flat_out_run", "build", "ipopt", "round_trip", "defects")
cpu["rest_of_solve_eco"] = cpu["solve_eco"] - sum(cpu.get(k, 0.0) for k in timed_keys)
cpu["total"] = time.process_time()
rounds = [r["ipopt_iterations"] for r in s.get("refinement", [])]
print(json.dumps({{"cpu_s": cpu, "ipopt_iterations": s["ipopt_iterations"], "iterations_by_round": rounds,
    "energy_kWh": s["energy_kWh"]}}))
"""


def _phases(trees: list[Path | None], runs: int, settings: dict[str, float]) -> list[dict]:
    """The CPU time of each phase per tree (medians of ``runs``, interleaved), with the
    ``EcoSettings`` keywords ``settings``."""
    script = f"SETTINGS = {settings!r}\n" + PHASES
    samples: list[list[dict]] = [[] for _ in trees]
    for _ in range(runs):
        for n, tree in enumerate(trees):
            samples[n].append(
                json.loads(_run([sys.executable, "-c", script], tree)[1].strip().splitlines()[-1])
            )
    out = []
    for tree, rows in zip(trees, samples, strict=True):
        keys = rows[0]["cpu_s"].keys()
        out.append(
            {
                "tree": "this checkout" if tree is None else str(tree),
                "cpu_median_s": {k: statistics.median(r["cpu_s"][k] for r in rows) for k in keys},
                "ipopt_iterations": rows[0]["ipopt_iterations"],
                "iterations_by_round": rows[0].get("iterations_by_round"),
                "energy_kWh": rows[0]["energy_kWh"],
            }
        )
    return out


def _repeated_line(repeats: int) -> tuple[object, float]:
    """The line's speed limits repeated ``repeats`` times end to end (a level line)."""
    from rail_ocp.cli import _model
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario.loader import parse_route
    from rail_ocp.simulate.integrate import finish_point

    base = _model(ROUTE, TRAIN, None, None, "point")
    route = base.route
    start = float(base.initial_state()[0])
    length = finish_point(base)[1] - start
    limits = [
        {"position_m": k * length + max(p - start, 0.0), "speed_mps": v}
        for k in range(repeats)
        for p, v in route.speed_limits_mps
    ]
    line = parse_route(
        {
            "route": {"name": f"{route.name}_x{repeats}"},
            "sections": [{"length_m": repeats * length}],
            "speed_limits": limits,
            "finish": {"body": "front"},
        }
    )
    return TrainModel(base.train, line, ModelOptions(yaw=False)), repeats * length


def _growth(settings: dict[str, float]) -> list[dict[str, float]]:
    from rail_ocp.ocp.eco import EcoSettings, solve_eco

    rows = []
    for repeats in (1, 2, 4):
        model, length_m = _repeated_line(repeats)
        t0 = time.perf_counter()
        s = solve_eco(model, EcoSettings(**settings), trip_time_s=TRIP_S * repeats).summary
        wall = time.perf_counter() - t0
        km = length_m / 1000.0
        rows.append(
            {
                "repeats": repeats,
                "length_km": km,
                "intervals": s["nlp_intervals"],
                "ipopt_iterations": s["ipopt_iterations"],
                "energy_kWh": s["energy_kWh"],
                "build_time_s": s["build_time_s"],
                "solve_time_s": s["solve_time_s"],
                "wall_s": wall,
                "solve_s_per_km": s["solve_time_s"] / km,
                "wall_s_per_km": wall / km,
            }
        )
        print(
            f"  x{repeats}: {km:6.1f} km, {s['nlp_intervals']:5d} intervals, {s['ipopt_iterations']:3d} iterations, "
            f"build {s['build_time_s']:.2f} s, solve {s['solve_time_s']:.2f} s ({s['solve_time_s'] / km * 1e3:.1f} ms/km), "
            f"whole {wall:.2f} s ({wall / km * 1e3:.1f} ms/km), {s['energy_kWh']:.2f} kWh"
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="timed runs of the command")
    parser.add_argument("--skip-baseline", action="store_true", help="do not run the (slow) time mode")
    parser.add_argument("--out", type=Path, default=HERE / "results", help="directory for the JSON")
    parser.add_argument("--compare", type=Path, default=None, help="another checkout to run interleaved")
    parser.add_argument(
        "--interval",
        type=float,
        default=None,
        help="the command's --interval (EcoSettings.interval_m; default: eco's); writes eco_interval<M>.json",
    )
    args = parser.parse_args()
    settings = {} if args.interval is None else {"interval_m": args.interval}
    trees: list[Path | None] = [None] if args.compare is None else [None, args.compare.resolve()]

    with tempfile.TemporaryDirectory() as tmp:
        eco_cmd = [_railocp(), "eco", "--route", ROUTE, "--train", TRAIN, "--trip-time", f"{TRIP_S:g}"]
        if args.interval is not None:
            eco_cmd += ["--interval", f"{args.interval:g}"]
        eco_cmd += ["--out", tmp, "-q"]
        floor_cmd = [sys.executable, "-c", "import casadi, numpy, typer"]
        for tree in trees:  # byte-compiled, then a warm-up, untimed
            print(f"byte-compiled {_byte_compile(tree)}")
            _run(eco_cmd, tree)
        _run(floor_cmd)
        load_before = os.getloadavg()
        eco_runs: list[list[tuple[float, float]]] = [[] for _ in trees]
        floor_s, floor_cpu = [], []
        for _ in range(args.runs):
            for n, tree in enumerate(trees):
                wall, _, cpu = _run(eco_cmd, tree)
                eco_runs[n].append((wall, cpu))
                if n == 0:  # this checkout's summary: a compared tree writes to the same folder
                    summary = json.loads((Path(tmp) / "eco_summary.json").read_text())
            wall, _, cpu = _run(floor_cmd)
            floor_s.append(wall)
            floor_cpu.append(cpu)
        load_after = os.getloadavg()

    eco_s = [w for w, _ in eco_runs[0]]
    eco_cpu = [c for _, c in eco_runs[0]]
    median = statistics.median(eco_s)
    print(f"railocp eco on {ROUTE} with {TRAIN} at {TRIP_S:g} s ({args.runs} runs):")
    print(
        f"  whole command: median {median:.2f} s wall, {statistics.median(eco_cpu):.2f} s CPU "
        f"(min {min(eco_s):.2f} s; target {TARGET_S} s), import floor {statistics.median(floor_s):.2f} s wall, "
        f"{statistics.median(floor_cpu):.2f} s CPU; load {load_before[0]:.2f} -> {load_after[0]:.2f}"
    )
    compared = None
    if args.compare is not None:
        other_s = [w for w, _ in eco_runs[1]]
        other_cpu = [c for _, c in eco_runs[1]]
        compared = {
            "tree": str(trees[1]),
            "runs_s": other_s,
            "runs_cpu_s": other_cpu,
            "median_s": statistics.median(other_s),
            "median_cpu_s": statistics.median(other_cpu),
            "cpu_ratio": statistics.median(other_cpu) / statistics.median(eco_cpu),
        }
        print(
            f"  {trees[1]}: median {compared['median_s']:.2f} s wall, {compared['median_cpu_s']:.2f} s CPU: "
            f"{compared['cpu_ratio']:.2f} times this checkout's CPU"
        )
    phases = _phases(trees, args.runs, settings)
    for row in phases:
        cpu = row["cpu_median_s"]
        print(
            f"  CPU by phase ({row['tree']}): "
            + ", ".join(f"{k} {v:.3f} s" for k, v in cpu.items())
            + f"; iterations by round {row['iterations_by_round']}, {row['energy_kWh']:.6f} kWh"
        )
    print(
        f"  {summary['energy_kWh']:.2f} kWh, Ipopt {summary['ipopt_status']} in {summary['ipopt_iterations']} "
        f"iterations, build {summary['build_time_s']:.2f} s, solve {summary['solve_time_s']:.2f} s, "
        f"round trip: arrival {summary['roundtrip']['arrival_time_difference']:+.2e}, "
        f"energy {summary['roundtrip']['energy_difference']:+.2e}"
    )
    baseline = None
    if not args.skip_baseline:
        wall, out, _ = _run([sys.executable, "-c", BASELINE])
        baseline = json.loads(out.strip().splitlines()[-1]) | {"subprocess_wall_s": wall}
        print(
            f"  time-mode baseline (interval 2 s), once: {wall:.1f} s, {baseline['energy_kWh']:.2f} kWh, "
            f"{baseline['ipopt_iterations']} iterations: {wall / median:.0f} times the distance mode"
        )
    print("growth with the route's length (the line repeated end to end):")
    growth = _growth(settings)

    args.out.mkdir(parents=True, exist_ok=True)
    record = {
        "command": " ".join(["railocp", *eco_cmd[1:-3]]),
        "eco_settings": settings,
        "runs_s": eco_s,
        "runs_cpu_s": eco_cpu,
        "median_s": median,
        "median_cpu_s": statistics.median(eco_cpu),
        "target_s": TARGET_S,
        "import_floor": "import casadi, numpy, typer",
        "import_floor_median_s": statistics.median(floor_s),
        "import_floor_median_cpu_s": statistics.median(floor_cpu),
        "compared_with": compared,
        "cpu_by_phase": phases,
        "summary": {
            k: summary[k]
            for k in (
                "energy_kWh",
                "trip_time_s",
                "regenerated_kWh",
                "ipopt_status",
                "ipopt_iterations",
                "nlp_intervals",
                "build_time_s",
                "solve_time_s",
                "roundtrip",
            )
        },
        "time_mode_baseline": baseline,
        "ratio_baseline_to_distance": None if baseline is None else baseline["subprocess_wall_s"] / median,
        "growth": growth,
        "load_average_before_after": [load_before[0], load_after[0]],
        "cpu": cpu_model(),
        "cpus": os.cpu_count(),
        **git_state(),
    }
    path = args.out / ("eco.json" if args.interval is None else f"eco_interval{args.interval:g}.json")
    path.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
