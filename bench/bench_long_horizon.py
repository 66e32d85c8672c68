"""One NLP over a long horizon: the exact inverse on the test route repeated 1, 2 and 4 times.

Usage::

    python bench/bench_long_horizon.py [--repeats 1 2 4] [--runs 1] [--out bench/results]

What is measured (all in one process, after the imports)
--------------------------------------------------------
For each ``k`` of ``--repeats``, the paper's test route (scenarios/routes/test.toml)
repeated ``k`` times (:func:`repeated_route_toml`: its seven sections ``k`` times over,
one speed limit, the finish moved to the last copy's curve) is solved as *one* NLP
(``CollocationSettings(window_s=None)``, h = 0.05 s, Radau degree 3, Ipopt tol 1e-8),
warm-started from the feedback IS at K = 500. Reported per ``k``: Ipopt's solve time
(wall, and this process's CPU time in Ipopt, which the other processes on a shared
machine disturb less), the iterations, the time per iteration, the time per
second of journey and its ratio to ``k = 1``, and the tracking accuracy (rms and largest
speed error of the NLP after the first second, and the round trip's largest difference
from the NLP). Issue #15 asks that at 4x the time per journey-second be at most 1.25
times that at 1x.

The runs alternate over ``k`` (``--runs`` rounds), so all see the same machine load;
medians over the rounds, printed as a table and written to ``<out>/long_horizon.json``
with the load average, the processor and the commit of the rail_ocp imported.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import casadi
from _common import cpu_model, git_state
from bench_inverse import _table

from rail_ocp import IntegratorSettings, TrainModel, load_route, load_train, simulate_feedback
from rail_ocp.ocp.inverse import CollocationSettings, IpoptSettings, solve_inverse
from rail_ocp.scenario import scenario_dir

HERE = Path(__file__).resolve().parent
TRAIN = "br232_gondola"
INTERVAL_S, DEGREE, TOL = 0.05, 3, 1e-8
RATIO_LIMIT = 1.25  # issue #15: time per journey-second at 4x at most 1.25 x that at 1x
# The model is interpreted in every run: compiling it for CVODES (the default on a route
# with profile tables, which the repeated routes get) would time the compiler too.
INTEGRATOR = IntegratorSettings(compile=False)


def repeated_route_toml(k: int) -> str:
    """The test route's sections ``k`` times over, finishing at the end of the last curve."""
    data = tomllib.loads((scenario_dir() / "routes" / "test.toml").read_text())
    sections = data["sections"]
    curves = [s["name"] for s in sections if "radius_m" in s]
    assert curves == ["curve"], curves
    route = {
        "name": f"test_x{k}",
        "description": f"The paper's test route {k} times over (bench/bench_long_horizon.py)",
        "smoothing_length_m": data["route"]["smoothing_length_m"],
    }
    parts = [_table("route", route)]
    parts += [
        _table("sections", dict(sec, name=f"{sec['name']}_{copy}"), array=True)
        for copy in range(1, k + 1)
        for sec in sections
    ]
    parts += [_table("speed_limits", lim, array=True) for lim in data["speed_limits"]]
    parts.append(_table("start", data["start"]))
    parts.append(_table("finish", {"body": data["finish"]["body"], "section": f"{curves[0]}_{k}"}))
    return "\n".join(parts)


def repeated_route(k: int) -> Any:
    """The :class:`Route` of :func:`repeated_route_toml`."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"test_x{k}.toml"
        path.write_text(repeated_route_toml(k))
        return load_route(path)


def run_once(model: TrainModel, warm_start: Any, ipopt: IpoptSettings) -> dict[str, Any]:
    """One exact inverse as a single NLP, timed."""
    cpu0 = time.process_time()
    res = solve_inverse(
        model,
        collocation=CollocationSettings(interval_s=INTERVAL_S, degree=DEGREE, window_s=None),
        ipopt=ipopt,
        warm_start=warm_start,
        output=INTEGRATOR,
    )
    cpu = time.process_time() - cpu0
    s = res.stats
    journey = res.roundtrip.journey_time_s
    return {
        "ipopt_solve_time_s": s["solve_time_s"],
        "process_cpu_time_s": cpu,  # build, Ipopt and the round trip
        "ipopt_cpu_time_s": s["solve_cpu_time_s"],
        "nlp_build_time_s": s["build_time_s"],
        "ipopt_iterations": s["ipopt_iterations"],
        "ipopt_status": s["ipopt_status"],
        "solve_time_per_iteration_s": s["solve_time_s"] / max(s["ipopt_iterations"], 1),
        "journey_time_s": journey,
        "solve_time_per_journey_second": s["solve_time_s"] / journey,
        "nlp_variables": s["nlp_variables"],
        "intervals": s["intervals"],
        "tracking_rms_mps": s["tracking_rms_mps"],
        "tracking_max_after_1s_mps": s["tracking_max_after_1s_mps"],
        "roundtrip_speed_difference_max_mps": s["roundtrip_speed_difference_max_mps"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, nargs="+", default=[1, 2, 4], help="copies of the test route")
    parser.add_argument("--runs", type=int, default=1, help="rounds over the repeats")
    parser.add_argument("--out", type=Path, default=HERE / "results", help="directory for the JSON")
    parser.add_argument("--ipopt", type=json.loads, default={}, help="further Ipopt options (JSON)")
    args = parser.parse_args()

    train = load_train(TRAIN)
    ipopt = IpoptSettings(tol=TOL, options=args.ipopt)
    cases = {}
    for k in args.repeats:
        model = TrainModel(train, repeated_route(k))
        cases[k] = (model, simulate_feedback(model, settings=INTEGRATOR))
    load_before = os.getloadavg()
    runs: dict[int, list[dict[str, Any]]] = {k: [] for k in args.repeats}
    for i in range(args.runs):
        for k, (model, warm) in cases.items():
            runs[k].append(run_once(model, warm, ipopt))
            r = runs[k][-1]
            print(
                f"x{k} run {i + 1}/{args.runs}: {r['ipopt_solve_time_s']:.2f} s, {r['ipopt_iterations']} iterations",
                file=sys.stderr,
            )
    load_after = os.getloadavg()

    timed = ("ipopt_solve_time_s", "ipopt_cpu_time_s", "process_cpu_time_s", "nlp_build_time_s", "solve_time_per_iteration_s",
             "solve_time_per_journey_second")  # fmt: skip
    results: dict[str, Any] = {}
    for k, rs in runs.items():
        results[f"x{k}"] = {f"median_{key}": statistics.median(r[key] for r in rs) for key in timed} | {
            "median_cpu_time_per_journey_second": statistics.median(
                r["ipopt_cpu_time_s"] / r["journey_time_s"] for r in rs
            ),
            **{key: rs[-1][key] for key in rs[-1] if key not in timed},
            "runs": rs,
        }
    base = results[f"x{args.repeats[0]}"]
    for res in results.values():
        res["ratio_per_journey_second"] = (
            res["median_solve_time_per_journey_second"] / base["median_solve_time_per_journey_second"]
        )
        res["ratio_cpu_per_journey_second"] = (
            res["median_cpu_time_per_journey_second"] / base["median_cpu_time_per_journey_second"]
        )
    last = results[f"x{args.repeats[-1]}"]
    report = {
        "benchmark": "exact inverse as one NLP on the test route repeated k times (issue #15)",
        "settings": {
            "interval_s": INTERVAL_S,
            "degree": DEGREE,
            "tol": TOL,
            "window_s": None,
            "warm_start": "feedback K = 500",
            "ipopt_options": args.ipopt,
        },
        "runs_per_route": args.runs,
        "results": results,
        "ratio_limit": RATIO_LIMIT,
        "meets_ratio_limit": last["ratio_per_journey_second"] <= RATIO_LIMIT,
        "load_average_1_5_15min": {"before": load_before, "after": load_after, "cpus": os.cpu_count()},
        "cpu": cpu_model(),
        "python": sys.version.split()[0],
        "casadi": casadi.__version__,
        "platform": platform.platform(),
        "git": git_state(),
    }

    head = f"{'k':>3}{'journey s':>11}{'iter':>6}{'solve s':>9}{'s/iter':>8}{'s/js':>8}{'ratio':>7}"
    head += f"{'cpu/js':>8}{'ratio':>7}{'rms mm/s':>10}{'max mm/s':>10}{'rt mm/s':>9}"
    print(f"\nmedians of {args.runs} runs; h = {INTERVAL_S} s, degree {DEGREE}, tol {TOL:g}\n{head}")
    for k in args.repeats:
        r = results[f"x{k}"]
        print(
            f"{k:>3}{r['journey_time_s']:11.2f}{r['ipopt_iterations']:6d}{r['median_ipopt_solve_time_s']:9.2f}"
            f"{r['median_solve_time_per_iteration_s']:8.3f}{r['median_solve_time_per_journey_second']:8.4f}"
            f"{r['ratio_per_journey_second']:7.2f}{r['median_cpu_time_per_journey_second']:8.4f}"
            f"{r['ratio_cpu_per_journey_second']:7.2f}{1e3 * r['tracking_rms_mps']:10.3f}"
            f"{1e3 * r['tracking_max_after_1s_mps']:10.3f}{1e3 * r['roundtrip_speed_difference_max_mps']:9.3f}"
        )
    print(
        f"x{args.repeats[-1]} / x{args.repeats[0]} per journey-second: {last['ratio_per_journey_second']:.2f}; "
        f"limit {RATIO_LIMIT}: {'met' if report['meets_ratio_limit'] else 'NOT met'}"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "long_horizon.json"
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
