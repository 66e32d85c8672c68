"""A sweep of ``eco`` time reserves (issue #18): one minimum-time solve per group, against
one per scenario.

Run from the repository root::

    python bench/bench_sweep_reserves.py [--repeats 2] [--out bench/results]

The spec: the VIRM6 at point fidelity on two TTOBench tracks, ``CH_Stadelhofen_Altstetten``
and ``SE_Vasteras_Kolback``, at time reserves of 5, 10, 20 and 40 % (8 scenarios, 2
groups), on a local cluster of two workers (one thread each), nothing written. The two
ways alternate in one process, ``--repeats`` times each: ``shared`` (the sweep as it is: a
minimum-time task per group, its optimum the group's reserves' start) and ``per scenario``
(every reserve solving its own minimum time, as ``solve_eco(time_reserve=r)`` alone does:
the sweep with :func:`rail_ocp.sweep.run.minimum_time_groups` returning no groups), after
a warm-up sweep (shared) in which the workers build the models. For
each: the wall time, the CPU seconds of the workers and the driver, the minimum-time
problems the workers declared (counted on the workers), the largest relative
difference of the energies from the first run's, and how many of each track's reserves
each worker ran.

Writes ``results/sweep_reserves.json``, with the load average before and after.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_model, git_state

from rail_ocp.sweep import parse_spec

sweep_run = importlib.import_module("rail_ocp.sweep.run")  # the module: the package's `run` is the function

TRACKS = ["ttobench:CH_Stadelhofen_Altstetten", "ttobench:SE_Vasteras_Kolback"]
RESERVES = [5.0, 10.0, 20.0, 40.0]


def _install_counter() -> None:
    import rail_ocp.ocp.eco as eco

    original = getattr(eco, "_uncounted_minimum_time_problem", eco.minimum_time_problem)
    eco._uncounted_minimum_time_problem = original
    eco._minimum_time_count = 0

    def counted(*args, **kwargs):
        eco._minimum_time_count += 1
        return original(*args, **kwargs)

    eco.minimum_time_problem = counted


def _count() -> int:
    import rail_ocp.ocp.eco as eco

    return eco._minimum_time_count


def _cpu_s() -> float:
    return time.process_time()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = parser.parse_args()
    from distributed import Client, LocalCluster

    spec = parse_spec(
        {
            "sweep": {"command": "eco", "train": "ttobench:NL_Intercity_VIRM6", "fidelity": "point"},
            "grid": {"route": TRACKS, "time_reserve": RESERVES},
        }
    )
    shared_groups = sweep_run.minimum_time_groups
    load_before = list(os.getloadavg())
    runs = []
    reference = None
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster,
        Client(cluster) as client,
    ):
        client.run(_install_counter)
        # a warm-up sweep first (the workers build the models and load Ipopt), then the pairs
        for k in range(-1, 2 * args.repeats):
            way = "warm-up" if k < 0 else ("per scenario" if k % 2 == 0 else "shared")
            sweep_run.minimum_time_groups = (lambda pending: {}) if way == "per scenario" else shared_groups
            count0, cpu0 = sum(client.run(_count).values()), sum(client.run(_cpu_s).values())
            driver0, wall0 = time.process_time(), time.perf_counter()
            frame = sweep_run.run(spec, client=client)
            wall = time.perf_counter() - wall0
            driver = time.process_time() - driver0
            cpu = sum(client.run(_cpu_s).values()) - cpu0
            solves = sum(client.run(_count).values()) - count0
            energy = frame["energy_kWh"].to_numpy()
            reference = energy if reference is None else reference
            diff = float(max(abs(energy / reference - 1.0)))
            runs.append(
                {
                    "way": way,
                    "wall_s": wall,
                    "worker_cpu_s": cpu,
                    "driver_cpu_s": driver,
                    "minimum_time_solves": solves,
                    "ok": int((frame["status"] == "ok").sum()),
                    "energy_rel_diff_max": diff,
                    # how many of each track's reserves each worker ran
                    "reserves_per_worker": {
                        route: rows["worker"].value_counts().sort_index().tolist()
                        for route, rows in frame.groupby("route")
                    },
                }
            )
            print(json.dumps(runs[-1]))
    sweep_run.minimum_time_groups = shared_groups
    doc = {
        "tracks": TRACKS,
        "reserves_percent": RESERVES,
        "runs": runs,
        "load_before": load_before,
        "load_after": list(os.getloadavg()),
        "cpu": cpu_model(),
        **git_state(),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep_reserves.json").write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
