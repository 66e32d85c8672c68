"""The eco round trip on every TTOBench track with each of the four TTOBench trains
(issue #17; the figures of ``tests/test_eco_tracks.py``'s slow test).

    python bench/eco_tracks.py [--tracks A,B] [--trains X,Y] [--out bench/results]

Each pair: ``solve_eco(..., time_reserve=0.1)`` (``railocp eco --time-reserve 10``), one
run in this process, shortest tracks first. Printed as a table (energy, the round trip's
arrival-time and energy differences, Ipopt iterations of every solve, intervals, wall
time) and written to ``<out>/eco_tracks.json`` after every pair, so that an interrupted
run keeps what it measured.
"""

from __future__ import annotations

import argparse
import json
import time
import traceback
from pathlib import Path

from _common import cpu_model, git_state

TRAINS = ("CH_Stadler_FLIRT_TPF", "CH_Stadler_KISS_SBB", "CN_Beijing_Subway", "NL_Intercity_VIRM6")


def _tracks() -> list[tuple[str, float]]:
    from rail_ocp.scenario.loader import load_route
    from rail_ocp.scenario.ttobench import known_ttobench

    return sorted(((t, load_route(f"ttobench:{t}").length_m) for t in known_ttobench()), key=lambda r: r[1])


def _pair(track: str, train: str) -> dict[str, object]:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.ocp import eco
    from rail_ocp.scenario.consist import load_consist
    from rail_ocp.scenario.loader import load_route

    model = TrainModel(
        load_consist(f"ttobench:{train}", fidelity="point"),
        load_route(f"ttobench:{track}"),
        ModelOptions(yaw=False),
    )
    t0 = time.perf_counter()
    s = eco.solve_eco(model, eco.EcoSettings(), time_reserve=0.1).summary
    rt = s["roundtrip"]
    return {
        "energy_kWh": s["energy_kWh"],
        "trip_time_s": s["trip_time_s"],
        "arrival_time_difference": rt["arrival_time_difference"],
        "energy_difference": rt["energy_difference"],
        "compared_up_to_m": rt["compared_up_to_m"],
        "minimum_time_ipopt_iterations": s["minimum_time_ipopt_iterations"],
        "ipopt_iterations": [r["ipopt_iterations"] for r in s.get("refinement", [])]
        or [s["ipopt_iterations"]],
        "intervals": [r["intervals"] for r in s.get("refinement", [])] or [s["nlp_intervals"]],
        "wall_time_s": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tracks", default="")
    ap.add_argument("--trains", default=",".join(TRAINS))
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args()
    tracks = [t for t, _ in _tracks() if not args.tracks or t in args.tracks.split(",")]
    record: dict[str, object] = {"cpu": cpu_model(), **git_state(), "pairs": {}}
    out = Path(args.out) / "eco_tracks.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    print(
        "| pair | energy kWh | arrival diff | energy diff | iterations (min time; eco per round) | intervals | wall s |"
    )
    print("|---|---|---|---|---|---|---|")
    for track in tracks:
        for train in args.trains.split(","):
            try:
                row = _pair(track, train)
                print(
                    f"| {track} / {train} | {row['energy_kWh']:.3f} | {row['arrival_time_difference']:+.2e} "
                    f"| {row['energy_difference']:+.2e} | {row['minimum_time_ipopt_iterations']}; "
                    f"{row['ipopt_iterations']} | {row['intervals']} | {row['wall_time_s']:.1f} |",
                    flush=True,
                )
            except Exception as exc:  # a pair that fails is recorded and the run goes on
                row = {"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(limit=3)}
                print(f"| {track} / {train} | failed: {row['error'][:120]} |||||", flush=True)
            record["pairs"][f"{track}/{train}"] = row  # type: ignore[index]
            out.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
