"""The TTOBench reference table (``railocp eco-table``, issue #17): wall time of the table
on a subset, on a local Dask cluster of one worker against one of ``--workers``, alternating
(the cluster's start included, as the command pays it; no work folder, so nothing is
resumed).

Run from the repository root::

    python bench/bench_eco_table.py [--tracks ttobench:CH_Stadelhofen_Altstetten]
        [--trains ttobench:CN_Beijing_Subway,ttobench:CH_Stadler_FLIRT_TPF]
        [--reserves 10,20] [--interval METRES] [--workers 2] [--rounds 1]

Each round runs the same table on one worker and then on ``--workers`` (the order
alternates between rounds, so that both see the same load); reported: the median wall time
of each, their ratio, and per run (track, train, reserve) the median of Ipopt's solve time
and of the time per track-train pair on one worker. The full table is the same
command over every track and train (``railocp eco-table --out results/eco``): its own
Markdown gives its wall time and every solve time.

Writes ``results/eco_table.json``, with the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_model, git_state

from rail_ocp.reports.eco_table import parse_reserves, parse_trains
from rail_ocp.sweep.eco_table import reference_study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tracks", default="ttobench:CH_Stadelhofen_Altstetten")
    ap.add_argument("--trains", default="ttobench:CN_Beijing_Subway,ttobench:CH_Stadler_FLIRT_TPF")
    ap.add_argument("--reserves", default="10,20")
    ap.add_argument("--interval", type=float, default=None, help="collocation interval [m] (default: eco's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args()

    tracks = [t.strip() for t in args.tracks.split(",") if t.strip()]
    trains = parse_trains(args.trains)
    reserves = parse_reserves(args.reserves, "--reserves")
    load_before = os.getloadavg()
    walls: dict[int, list[float]] = {1: [], args.workers: []}
    solve_s: list[float] = []
    statuses: list[str] = []
    for k in range(args.rounds):
        order = (1, args.workers) if k % 2 == 0 else (args.workers, 1)
        for workers in order:
            t0 = time.perf_counter()
            table = reference_study(tracks, trains, reserves, args.interval, workers=workers)
            walls[workers].append(time.perf_counter() - t0)
            if workers == 1:
                frame = table.frame
                solve_s += [float(x) for x in frame.loc[frame["status"] == "ok", "solve_time_s"]]
                statuses = list(frame["status"])
            print(f"round {k + 1}, {workers} worker(s): {walls[workers][-1]:.1f} s", flush=True)
    pairs = len(tracks) * len(trains)
    serial, parallel = statistics.median(walls[1]), statistics.median(walls[args.workers])
    result = {
        "tracks": tracks,
        "trains": [t.label for t in trains],
        "reserves_percent": list(reserves),
        "interval_m": args.interval,
        "workers": args.workers,
        "rounds": args.rounds,
        "serial_wall_s": walls[1],
        "parallel_wall_s": walls[args.workers],
        "serial_median_s": serial,
        "parallel_median_s": parallel,
        "parallel_over_serial": parallel / serial,
        "serial_per_pair_s": serial / pairs,
        "solve_time_median_s": statistics.median(solve_s) if solve_s else None,
        "statuses": statuses,
        "cpu": cpu_model(),
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        **git_state(),
    }
    print(
        f"{pairs} pairs x {len(reserves)} reserves: serial {serial:.1f} s ({serial / pairs:.1f} s a pair), "
        f"{args.workers} workers {parallel:.1f} s, ratio {parallel / serial:.2f}; "
        f"median Ipopt solve {result['solve_time_median_s']} s; load {load_before[0]:.1f} -> {os.getloadavg()[0]:.1f}"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "eco_table.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
