"""CVODES tolerances for the feedback IS on a full-scale line: time against accuracy.

What is measured
----------------
Feedback IS (K = 1000 V/(m/s), the ``"auto"`` speed-limit reference) of the class 232 with
40 loaded wagons at ``vehicle`` fidelity on TTOBench's CH_StGallen_Wil, once per
(``atol``, ``rtol``) pair and ``--runs`` times each, all in one process. The first pair is
the reference: every other run is compared with it on the 1 s output grid (the largest
difference of the locomotive's speed and of any coupler force), and by journey time and
energy. The defaults of ``IntegratorSettings`` on full-scale lines were chosen from this
table (``docs/performance.md``).

Run it as ``python bench/bench_tolerances.py [--runs 2] [--out DIR]``; it writes
``bench/results/tolerances.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

from _common import cpu_model, git_state

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reference.profiles import ReferenceSettings
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    simulate_feedback,
    softest_link_deflection_m,
)

log = logging.getLogger("bench_tolerances")

#: (atol as a fraction of the softest link's deflection under 1 % of the weight, rtol)
PAIRS = [(1e-6, 1e-6), (1e-5, 1e-6), (1e-4, 1e-6), (1e-4, 1e-5), (1e-3, 1e-5)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--wagons", type=int, default=40)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results", help="directory for the JSON"
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    route = load_route("ttobench:CH_StGallen_Wil")
    consist = load_consist("class232_freight", fidelity="vehicle", wagons=args.wagons, load="loaded")
    model = TrainModel(consist, route, ModelOptions(yaw=False))
    fb = FeedbackSettings(gain_V_per_mps=1000.0, reference=ReferenceSettings(profile="auto"))
    unit = softest_link_deflection_m(model)

    rows, reference = [], None
    for atol_frac, rtol in PAIRS:
        settings = IntegratorSettings(atol=atol_frac * unit, rtol=rtol)
        times = []
        for _ in range(args.runs):
            start = time.perf_counter()
            sol = simulate_feedback(model, fb, settings=settings)
            times.append(time.perf_counter() - start)
        forces = sol.outputs["link_forces_N"]
        if reference is None:
            reference = (sol.speed_mps, forces)
        n = min(sol.speed_mps.size, reference[0].size)
        row = {
            "atol_m": atol_frac * unit,
            "atol_fraction_of_deflection": atol_frac,
            "rtol": rtol,
            "times_s": [round(t, 3) for t in times],
            "median_s": round(statistics.median(times), 3),
            "journey_time_s": round(sol.journey_time_s, 4),
            "energy_MJ": round(sol.energy_J / 1e6, 4),
            "peak_coupler_force_kN": round(float(np.abs(forces).max()) / 1e3, 3),
            "speed_difference_max_mps": float(np.abs(sol.speed_mps[:n] - reference[0][:n]).max()),
            "coupler_force_difference_max_kN": float(np.abs(forces[:, :n] - reference[1][:, :n]).max()) / 1e3,
        }
        log.info("%s", row)
        rows.append(row)

    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "tolerances.json"
    payload = {"cpu": cpu_model(), **git_state(), "wagons": args.wagons, "runs": args.runs, "rows": rows}
    out.write_text(json.dumps(payload, indent=2) + "\n")
    log.info("wrote %s", out)


if __name__ == "__main__":
    main()
