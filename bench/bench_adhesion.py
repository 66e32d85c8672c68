"""CPU cost of the adhesion term in feedback runs (issue #17).

Usage::

    python bench/bench_adhesion.py [--runs 5] [--out bench/results] [--compile]

What is measured
----------------
``simulate_feedback`` (the ``"auto"`` reference, the default integrator settings) of the
class 232 freight train built twice, ``ModelOptions(adhesion="dry")`` (Curtius-Kniffler on
every driven wheelset and every body's brake share) and ``adhesion="off"``, in the same
process, alternately and in swapped order each round, so that both see the same machine
load. Process CPU time of the simulation alone (the model is built before); medians and
the median of the rounds' ratios dry / off. Cases:

* the paper's test route (``scenarios/routes/test.toml``), the locomotive and one loaded
  wagon at ``vehicle`` fidelity (31.4 m of G-scale track: at ``multibody`` fidelity the
  31.5 m train does not fit; K = 500 V/(m/s));
* TTOBench's CH_StGallen_Wil (29.6 km), 40 loaded wagons at ``vehicle`` fidelity (K = 1000
  V/(m/s), as ``results/CH_StGallen_Wil``).

Interpreted CasADi by default (``IntegratorSettings(compile=False)``): the term's own cost,
without a compiler's; ``--compile`` uses the compiled right-hand side (compiled during the
warm-up run; run it with ``RAIL_OCP_COMPILE=wait`` so that the warm-up waits for the
compiler). Also reported: the journey times with and without the limit, the largest ratio
of a driven axle's motor force to its adhesion limit along the dry run, the load average
before and after, and the Python and CasADi versions.

Writes ``<out>/adhesion.json`` (``adhesion_compiled.json`` with ``--compile``) and prints a
table.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import time
from pathlib import Path
from statistics import median

import casadi as ca
import numpy as np
from _common import cpu_model, git_state

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings, simulate_feedback

HERE = Path(__file__).resolve().parent
CASES = {
    "test route, 1 wagon, vehicle": ("test", 1, "vehicle", 500.0),
    "CH_StGallen_Wil, 40 wagons, vehicle": ("ttobench:CH_StGallen_Wil", 40, "vehicle", 1000.0),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--compile", action="store_true", help="time the compiled right-hand side")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    settings = IntegratorSettings(compile=args.compile)
    report: dict = {
        "machine": cpu_model(),
        "python": platform.python_version(),
        "casadi": ca.__version__,
        **git_state(),
        "runs": args.runs,
        "compile": args.compile,
        "load_average_before": os.getloadavg(),
        "cases": {},
    }
    for name, (route_name, wagons, fidelity, gain) in CASES.items():
        train = load_consist("class232_freight", wagons=wagons, fidelity=fidelity)
        route = load_route(route_name)
        fb = FeedbackSettings(gain_V_per_mps=gain)
        models = {
            c: TrainModel(train, route, ModelOptions(yaw=fidelity == "multibody", adhesion=c))
            for c in ("dry", "off")
        }
        sols = {c: simulate_feedback(m, fb, settings=settings) for c, m in models.items()}  # warm-up
        cpu: dict[str, list[float]] = {"dry": [], "off": []}
        for k in range(args.runs):
            for c in ("dry", "off") if k % 2 == 0 else ("off", "dry"):
                t0 = time.process_time()
                simulate_feedback(models[c], fb, settings=settings)
                cpu[c].append(time.process_time() - t0)
        ratios = [d / o for d, o in zip(cpu["dry"], cpu["off"], strict=True)]
        dry = models["dry"]
        force, limit = (np.array(a) for a in dry.driven_axles(sols["dry"].states, dry.p0))
        entry = {
            "cpu_s_dry": median(cpu["dry"]),
            "cpu_s_off": median(cpu["off"]),
            "ratio_dry_over_off": median(ratios),
            "cpu_s_all": cpu,
            "journey_time_s_dry": float(sols["dry"].journey_time_s),
            "journey_time_s_off": float(sols["off"].journey_time_s),
            "max_motor_force_over_limit": float(np.max(np.abs(force) / limit)),
        }
        report["cases"][name] = entry
        print(
            f"{name:40s} dry {entry['cpu_s_dry']:.3f} s  off {entry['cpu_s_off']:.3f} s  "
            f"ratio {entry['ratio_dry_over_off']:.3f}  journey {entry['journey_time_s_dry']:.1f} / "
            f"{entry['journey_time_s_off']:.1f} s  max F/limit {entry['max_motor_force_over_limit']:.3f}"
        )
    report["load_average_after"] = os.getloadavg()
    args.out.mkdir(parents=True, exist_ok=True)
    name = "adhesion_compiled.json" if args.compile else "adhesion.json"
    (args.out / name).write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
