"""MUMPS's pivot tolerance on the multibody minimum-time NLP (issue #17, "Speed"): the class
232 with N loaded wagons at vehicle fidelity on the first 4 km of CH_StGallen_Wil.

Usage::

    python bench/bench_mumps_pivtol.py [--wagons 10] [--pivtol 1e-6,1e-3] [--reps 1]

Per variant, alternating in one process: ``solve_eco(minimum_time=True)`` with Ipopt's log
at ``file_print_level`` 6 (``/tmp/ipopt_<N>w_<variant>.log``), and from it the CPU of the
search direction and of the backsolves (``print_timing_statistics``), the number of linear
solves (one ``residual_ratio`` line each), of failed iterative refinements and of pivot
tolerance raises. Rows are printed and written to ``<out>/mumps_pivtol.json``.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from dataclasses import replace
from pathlib import Path

from _common import cpu_model, git_state  # bench/ is on sys.path when run as a script

HERE = Path(__file__).resolve().parent


def _run(model, pivtol: float, log_path: str) -> dict:
    from rail_ocp.ocp import eco

    base = eco.EcoSettings(coupled_mumps_pivtol=pivtol)
    opts = dict(base.ipopt.options) | {
        "print_timing_statistics": "yes",
        "output_file": log_path,
        "file_print_level": 6,
    }
    settings = replace(base, ipopt=replace(base.ipopt, options=opts))
    c0 = time.process_time()
    result = eco.solve_eco(model, settings, minimum_time=True)
    cpu = time.process_time() - c0
    text = Path(log_path).read_text()

    def timing(name: str) -> float:
        return float(re.search(rf"{name}\.+:\s+([\d.]+)", text).group(1))

    return {
        "mumps_pivtol": pivtol,
        "cpu_time_s": cpu,
        "iterations": result.summary["minimum_time_ipopt_iterations"],
        "minimum_time_s": result.summary["minimum_time_s"],
        "search_direction_cpu_s": timing("ComputeSearchDirection"),
        "backsolve_cpu_s": timing("LinearSystemBackSolve"),
        "solves": text.count("residual_ratio ="),
        "refinement_failed": text.count("Iterative refinement failed"),
        "pivtol_raised": text.count("Increasing pivot tolerance"),
    }


def main() -> None:
    from bench_eco_wagons import _route

    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario.consist import load_consist

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wagons", type=int, default=10)
    ap.add_argument("--km", type=float, default=4.0)
    ap.add_argument("--pivtol", default="1e-6,1e-3")
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    train = load_consist("class232_freight", wagons=args.wagons, load="loaded", fidelity="vehicle")
    model = TrainModel(train, _route(args.km), ModelOptions(yaw=False))
    out: dict = {"cpu": cpu_model(), **git_state(), "wagons": args.wagons, "km": args.km, "runs": []}
    args.out.mkdir(parents=True, exist_ok=True)
    for rep in range(args.reps):
        for pivtol in (float(x) for x in args.pivtol.split(",")):
            row = {"rep": rep} | _run(model, pivtol, f"/tmp/ipopt_{args.wagons}w_{pivtol:g}.log")
            print(json.dumps(row), flush=True)
            out["runs"].append(row)
            (args.out / "mumps_pivtol.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
