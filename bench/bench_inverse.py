"""Time of the exact inverse on the test route, and how it scales with the route's length.

Usage::

    python bench/bench_inverse.py [--runs 5] [--out bench/results]

What is measured (all in one process, after the imports)
--------------------------------------------------------
For the paper's test route (scenarios/routes/test.toml), ``--runs`` times:

1. ``TrainModel`` is built (the symbolic model, with yaw, as the CLI builds it);
2. the feedback IS of the paper, ``simulate_feedback`` with K = 500 ("feedback IS");
3. ``solve_inverse`` at h = 0.05 s, Radau degree 3, Ipopt tol 1e-8, warm-started from
   that feedback run: NLP build, Ipopt, and the round trip through CVODES.

"total" is the wall time from building ``TrainModel`` to the end of ``solve_inverse``
(1 + 2 + 3). The NLP's own split comes from ``InverseResult.stats``: ``build_time_s``
(transcription and derivatives), ``solve_time_s`` (Ipopt) and ``ipopt_iterations``.

Then the same on a doubled route, written to a temporary TOML file: the seven sections
of the test route twice over (names suffixed ``_1`` and ``_2``, the second curve also to
the left), the finish when the rear body leaves the SECOND curve. Twice the journey is
twice the NLP; issue #3 asks that the doubled route take at most 2 x single + 10 %
(ratio <= 2.2). That finish lies 2.19x as far from the start as the single route's (the
first copy's final flat is driven too), and the NLP has 2.19x the intervals, so the
report also gives the time per interval. The two routes alternate run by run, so both
see the same machine load; medians over the runs, printed as a table and written to
``<out>/inverse.json`` with the load average and the commit of the rail_ocp imported.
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
from _common import git_state

from rail_ocp import TrainModel, load_route, load_train, simulate_feedback
from rail_ocp.ocp.inverse import CollocationSettings, IpoptSettings, solve_inverse
from rail_ocp.scenario import scenario_dir

HERE = Path(__file__).resolve().parent
TRAIN = "br232_gondola"
INTERVAL_S, DEGREE, TOL = 0.05, 3, 1e-8
RATIO_LIMIT = 2.0 * 1.1  # doubled <= 2 x single + 10 %


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string is a JSON string
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def _table(name: str, table: dict[str, Any], array: bool = False) -> str:
    head = f"[[{name}]]" if array else f"[{name}]"
    return "\n".join([head, *(f"{k} = {_toml_value(v)}" for k, v in table.items())]) + "\n"


def doubled_route_toml() -> str:
    """The test route's sections twice over, finishing at the end of the second curve."""
    data = tomllib.loads((scenario_dir() / "routes" / "test.toml").read_text())
    sections = data["sections"]
    curves = [s["name"] for s in sections if "radius_m" in s]
    assert curves == ["curve"], curves
    parts = [
        _table(
            "route",
            {
                "name": "test_doubled",
                "description": "The paper's test route twice over (bench/bench_inverse.py)",
                "smoothing_length_m": data["route"]["smoothing_length_m"],
            },
        )
    ]
    for copy in (1, 2):
        for sec in sections:
            sec = dict(sec, name=f"{sec['name']}_{copy}")
            if "radius_m" in sec:
                sec["direction"] = "left"  # both curves turn left
            parts.append(_table("sections", sec, array=True))
    for lim in data["speed_limits"]:
        parts.append(_table("speed_limits", lim, array=True))
    parts.append(_table("start", data["start"]))
    parts.append(_table("finish", {"body": data["finish"]["body"], "section": f"{curves[0]}_2"}))
    return "\n".join(parts)


def run_once(train: Any, route: Any) -> dict[str, Any]:
    """One timed model build + feedback IS + exact inverse."""
    t0 = time.perf_counter()
    model = TrainModel(train, route)
    t1 = time.perf_counter()
    fb = simulate_feedback(model)
    t2 = time.perf_counter()
    res = solve_inverse(
        model,
        collocation=CollocationSettings(interval_s=INTERVAL_S, degree=DEGREE),
        ipopt=IpoptSettings(tol=TOL),
        warm_start=fb,
    )
    t3 = time.perf_counter()
    s = res.stats
    return {
        "model_build_s": t1 - t0,
        "feedback_s": t2 - t1,
        "solve_inverse_s": t3 - t2,
        "total_s": t3 - t0,
        "nlp_build_time_s": s["build_time_s"],
        "ipopt_solve_time_s": s["solve_time_s"],
        "roundtrip_and_rest_s": (t3 - t2) - s["build_time_s"] - s["solve_time_s"] - s["warm_start_time_s"],
        "ipopt_iterations": s["ipopt_iterations"],
        "ipopt_status": s["ipopt_status"],
        "nlp_variables": s["nlp_variables"],
        "intervals": s["intervals"],
        "feedback_journey_time_s": fb.journey_time_s,
        "inverse_journey_time_s": res.roundtrip.journey_time_s,
        "tracking_max_after_1s_mps": s["tracking_max_after_1s_mps"],
        "roundtrip_speed_difference_max_mps": s["roundtrip_speed_difference_max_mps"],
    }


TIMES = (
    "model_build_s",
    "feedback_s",
    "solve_inverse_s",
    "total_s",
    "nlp_build_time_s",
    "ipopt_solve_time_s",
    "roundtrip_and_rest_s",
)


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {f"median_{k}": statistics.median(r[k] for r in runs) for k in TIMES}
    out["min_total_s"] = min(r["total_s"] for r in runs)
    out["ipopt_iterations"] = sorted({r["ipopt_iterations"] for r in runs})
    for key in ("ipopt_status", "nlp_variables", "intervals", "feedback_journey_time_s", "inverse_journey_time_s",
                "tracking_max_after_1s_mps", "roundtrip_speed_difference_max_mps"):  # fmt: skip
        out[key] = runs[-1][key]
    out["runs"] = runs
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="timed runs per route")
    parser.add_argument("--out", type=Path, default=HERE / "results", help="directory for the JSON")
    args = parser.parse_args()

    train = load_train(TRAIN)
    single_route = load_route("test")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "test_doubled.toml"
        path.write_text(doubled_route_toml())
        doubled_route = load_route(path)
    assert len(doubled_route.sections) == 2 * len(single_route.sections)

    # The two routes alternate run by run, so that both see the same machine load.
    routes = {"single": single_route, "doubled": doubled_route}
    load_before = os.getloadavg()
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in routes}
    for i in range(args.runs):
        for name, route in routes.items():
            runs[name].append(run_once(train, route))
            print(f"{name} run {i + 1}/{args.runs}: total {runs[name][-1]['total_s']:.2f} s", file=sys.stderr)
    load_after = os.getloadavg()
    results = {
        name: summarise(runs[name]) | {"route_length_m": route.length_m, "sections": len(route.sections)}
        for name, route in routes.items()
    }

    single, doubled = results["single"], results["doubled"]
    ratio = doubled["median_total_s"] / single["median_total_s"]
    report = {
        "benchmark": "exact inverse (solve_inverse) on the test route and on the doubled route",
        "settings": {
            "interval_s": INTERVAL_S,
            "degree": DEGREE,
            "tol": TOL,
            "warm_start": "feedback K = 500",
        },
        "runs_per_route": args.runs,
        "single": single,
        "doubled": doubled,
        "ratio_doubled_to_single_total": ratio,
        "ratio_doubled_to_single_ipopt_solve": doubled["median_ipopt_solve_time_s"]
        / single["median_ipopt_solve_time_s"],
        "ratio_doubled_to_single_nlp_build": doubled["median_nlp_build_time_s"]
        / single["median_nlp_build_time_s"],
        # The doubled route's finish lies 2.19x as far from the start as the single one's
        # (the first copy's final flat is driven too): so is the NLP. Time per interval
        # shows how the solve scales, separately from how much longer the journey is.
        "ratio_intervals": doubled["intervals"] / single["intervals"],
        "ratio_total_per_interval": ratio / (doubled["intervals"] / single["intervals"]),
        "ratio_limit": RATIO_LIMIT,
        "meets_ratio_limit": ratio <= RATIO_LIMIT,
        "load_average_1_5_15min": {"before": load_before, "after": load_after, "cpus": os.cpu_count()},
        "python": sys.version.split()[0],
        "casadi": casadi.__version__,
        "platform": platform.platform(),
        "git": git_state(),
    }

    rows = [
        ("model build [s]", "median_model_build_s"),
        ("feedback IS [s]", "median_feedback_s"),
        ("solve_inverse [s]", "median_solve_inverse_s"),
        ("  NLP build (stats) [s]", "median_nlp_build_time_s"),
        ("  Ipopt solve (stats) [s]", "median_ipopt_solve_time_s"),
        ("  round trip + rest [s]", "median_roundtrip_and_rest_s"),
        ("total, model -> inverse [s]", "median_total_s"),
        ("min total [s]", "min_total_s"),
    ]
    print(f"\nmedians of {args.runs} runs; h = {INTERVAL_S} s, degree {DEGREE}, tol {TOL:g}")
    print(f"{'':<30}{'single':>12}{'doubled':>12}{'ratio':>8}")
    for label, key in rows:
        a, b = single[key], doubled[key]
        print(f"{label:<30}{a:12.3f}{b:12.3f}{b / a:8.2f}")
    for label, key in (("Ipopt iterations", "ipopt_iterations"), ("NLP variables", "nlp_variables"),
                       ("intervals", "intervals")):  # fmt: skip
        print(f"{label:<30}{single[key]!s:>12}{doubled[key]!s:>12}")
    print(
        f"{'inverse journey time [s]':<30}{single['inverse_journey_time_s']:12.2f}{doubled['inverse_journey_time_s']:12.2f}"
    )
    print(
        f"doubled / single (total) = {ratio:.2f}; limit {RATIO_LIMIT:.1f} (2 x single + 10 %): "
        f"{'met' if report['meets_ratio_limit'] else 'NOT met'}; intervals x{report['ratio_intervals']:.2f}, "
        f"time per interval x{report['ratio_total_per_interval']:.2f}"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "inverse.json"
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
