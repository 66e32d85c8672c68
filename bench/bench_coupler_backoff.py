"""A binding coupler limit kept by the replay (issue #17, "Constraints"): the back-off of
:mod:`rail_ocp.ocp.coupler_backoff` against none, in the same process.

Usage::

    python bench/bench_coupler_backoff.py [--case level|line|both] [--reps 3] [--wagons 10]
        [--km 4] [--out bench/results]

The cases
---------
* ``level``: ``tests/test_eco_limits.py``'s: the class 232 with 3 loaded wagons at vehicle
  fidelity on a 3 km level line (15 m/s) in 330 s, the limit at 70 % of the free run's peak
  (the NLP's);
* ``line``: the first ``--km`` km of ``ttobench:CH_StGallen_Wil`` with ``--wagons`` loaded
  wagons at a 10 % time reserve, the limit at 80 % of the free run's replayed peak.

Each rep runs the whole :func:`~rail_ocp.ocp.eco.solve_eco` with the limit twice, with the
back-off (``coupler_backoff_rounds`` 5) and without it (0: the NLP's limit only, as
before), alternating; both include the run without the limit that gives the energy rise.
Printed: CPU and wall time (medians), energies, the NLP's and the replay's peaks, the
rounds; written to ``<out>/coupler_backoff_<case>.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

from _common import cpu_model, git_state  # bench/ is on sys.path when run as a script

HERE = Path(__file__).resolve().parent

LEVEL = (
    '[route]\nname = "level"\nsmoothing_length_m = 10.0\n'
    '[[sections]]\nname = "only"\nlength_m = 3000.0\n'
    "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 15.0\n"
)


def _model(case: str, wagons: int, km: float, tmp: Path):
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.consist import load_consist

    if case == "level":
        path = tmp / "level.toml"
        path.write_text(LEVEL)
        return TrainModel(
            load_consist("class232_freight", wagons=3, fidelity="vehicle"),
            load_route(path),
            ModelOptions(yaw=False),
        )
    from bench_eco_wagons import _route

    train = load_consist("class232_freight", wagons=wagons, load="loaded", fidelity="vehicle")
    return TrainModel(train, _route(km), ModelOptions(yaw=False))


def _run(model, settings, timing: dict) -> dict:
    from rail_ocp.ocp.eco import solve_eco

    t0, c0 = time.perf_counter(), time.process_time()
    s = solve_eco(model, settings, **timing).summary
    return {
        "wall_time_s": time.perf_counter() - t0,
        "cpu_time_s": time.process_time() - c0,
        "energy_kWh": s["energy_kWh"],
        "trip_time_s": s["trip_time_s"],
        "trip_time_limit_s": s["trip_time_limit_s"],
        "nlp_peak_N": s["max_coupler_force_N"],
        "replay_peak_N": s["roundtrip"]["max_coupler_force_N"],
        "roundtrip_arrival": s["roundtrip"]["arrival_time_difference"],
        "roundtrip_energy": s["roundtrip"]["energy_difference"],
        "ipopt_iterations": s["ipopt_iterations"],
        "nlp_intervals": s["nlp_intervals"],
        "coupler_limit": s.get("coupler_limit"),
    }


def _case(case: str, reps: int, wagons: int, km: float, tmp: Path) -> dict:
    from rail_ocp.ocp.eco import EcoSettings

    model = _model(case, wagons, km, tmp)
    timing = {"trip_time_s": 330.0} if case == "level" else {"time_reserve": 0.10}
    free = _run(model, EcoSettings(), timing)
    limit_N = 0.7 * free["nlp_peak_N"] if case == "level" else 0.8 * free["replay_peak_N"]
    if case != "level":  # the limited runs at the free run's trip time (not their own minimum's)
        timing = {"trip_time_s": free["trip_time_limit_s"]}
    runs: dict[str, list[dict]] = {"backoff": [], "none": []}
    for _ in range(reps):
        for name, rounds in (("backoff", 5), ("none", 0)):
            settings = replace(EcoSettings(), max_coupler_force_N=limit_N, coupler_backoff_rounds=rounds)
            runs[name].append(_run(model, settings, timing))
            print(case, name, json.dumps(runs[name][-1]["coupler_limit"], default=str)[:300], flush=True)
    med = {
        k: {m: statistics.median(r[m] for r in v) for m in ("cpu_time_s", "wall_time_s")}
        for k, v in runs.items()
    }
    return {
        "case": case,
        "route": model.route.name,
        "wagons": len(model.coupler_names),
        "limit_N": limit_N,
        "free": free,
        "runs": runs,
        "median": med,
        "cpu_ratio_backoff_over_none": med["backoff"]["cpu_time_s"] / med["none"]["cpu_time_s"],
    }


def main() -> None:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=("level", "line", "both"), default="both")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--wagons", type=int, default=10)
    ap.add_argument("--km", type=float, default=4.0)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    out: dict = {"cpu": cpu_model(), **git_state(), "cases": []}
    args.out.mkdir(parents=True, exist_ok=True)
    cases = ("level", "line") if args.case == "both" else (args.case,)
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            reps = args.reps if case == "level" else 1
            row = _case(case, reps, args.wagons, args.km, Path(tmp))
            print(
                json.dumps({k: row[k] for k in ("case", "limit_N", "median", "cpu_ratio_backoff_over_none")})
            )
            out["cases"].append(row)
            (args.out / f"coupler_backoff_{args.case}.json").write_text(
                json.dumps(out, indent=2, default=str) + "\n"
            )


if __name__ == "__main__":
    main()
