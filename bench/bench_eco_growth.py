"""Growth of the windowed eco solve (``rail_ocp.ocp.eco_windows``) of the class 232 with
loaded wagons at vehicle fidelity, with the route's length and with the wagons (issue
#17, "Speed").

Usage::

    python bench/bench_eco_growth.py [--lengths 1,2,4] [--wagons 1,10,40] [--window 2000]
        [--base-km 6] [--stgallen] [--out bench/results]

What is measured
----------------
* length: the class 232 with one wagon on a synthetic line of ``--base-km`` km (level,
  a 0.5 % climb, level; 20, 15 and 22 m/s) repeated 1, 2 and 4 times end to end, at a
  trip time 15 % over the point train's flat-out run: the whole
  :func:`~rail_ocp.ocp.eco_windows.solve_eco_windows` (the point-mass NLP, then the
  windows), wall time, and build and solve time summed over the windows;
* wagons: 1, 10 and 40 loaded wagons on the base line, the same;
* ``--stgallen``: 40 loaded wagons on CH_StGallen_Wil with the adhesion and coupler-force
  limits, at 10 % over the point train's minimum running time (the issue's 60 s target),
  once.

"Linear" is read off ``seconds_per_km`` (flat across the lengths) and
``seconds_per_state`` (flat across the wagons: a vehicle-fidelity train has
``2 (wagons + 1) + 6`` states). Results are printed and written to
``<out>/eco_growth.json``. The machine is shared: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _common import cpu_model, git_state  # bench/ is on sys.path when run as a script

HERE = Path(__file__).resolve().parent


def _line(base_m: float, repeats: int):
    """The synthetic line, ``repeats`` times end to end, as a route."""
    from rail_ocp.scenario.loader import parse_route

    sections, limits = [], []
    for r in range(repeats):
        x0 = r * base_m
        sections += [
            {"length_m": 0.4 * base_m},
            {"length_m": 0.3 * base_m, "gradient": 0.005},
            {"length_m": 0.3 * base_m},
        ]
        limits += [
            {"position_m": x0, "speed_mps": 20.0},
            {"position_m": x0 + 0.5 * base_m, "speed_mps": 15.0},
            {"position_m": x0 + 0.7 * base_m, "speed_mps": 22.0},
        ]
    return parse_route(
        {
            "route": {"name": f"synthetic_{repeats}x"},
            "sections": sections,
            "speed_limits": limits,
            "start": {"rear_position_m": 100.0},
            "finish": {"body": "front"},
        }
    )


def _case(route, wagons: int, window_m: float, reserve: float, limits: bool) -> dict:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.ocp import eco
    from rail_ocp.ocp.eco_windows import point_model, solve_eco_windows
    from rail_ocp.scenario.consist import load_consist

    t0 = time.perf_counter()
    train = load_consist("class232_freight", wagons=wagons, load="loaded", fidelity="vehicle")
    model = TrainModel(train, route, ModelOptions(yaw=False))
    settings = eco.EcoSettings()
    # the reserve over the point train's minimum running time (the flat-out run is level)
    minimum = eco.solve_eco(point_model(model), settings, minimum_time=True).summary["minimum_time_s"]
    trip_s = (1.0 + reserve) * float(minimum)
    w = solve_eco_windows(model, settings, trip_s, window_m=window_m, limits=limits)
    wall = time.perf_counter() - t0
    s = w.summary
    km = (route.length_m - route.start_rear_position_m) / 1000.0
    return {
        "route": route.name,
        "km": km,
        "wagons": wagons,
        "states": model.nx,
        "windows": len(s["windows"]),
        "trip_time_limit_s": trip_s,
        "trip_time_s": s["trip_time_s"],
        "energy_kWh": s["energy_kWh"],
        "point_energy_kWh": s["point_energy_kWh"],
        "ipopt_status": s["ipopt_status"],
        "ipopt_iterations": s["ipopt_iterations"],
        "point_wall_time_s": s["point_wall_time_s"],
        "build_time_s": s["build_time_s"],
        "solve_time_s": s["solve_time_s"],
        "minimum_time_s": float(minimum),
        "wall_time_s": wall,
        "seconds_per_km": wall / km,
        "seconds_per_state": wall / model.nx,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", default="1,2,4")
    ap.add_argument("--wagons", default="1,10,40")
    ap.add_argument("--window", type=float, default=2000.0, help="window length [m]")
    ap.add_argument("--base-km", type=float, default=6.0)
    ap.add_argument("--stgallen", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    base_m = 1000.0 * args.base_km
    out: dict = {
        "cpu": cpu_model(),
        **git_state(),
        "base_km": args.base_km,
        "window_m": args.window,
        "length": [],
        "wagons": [],
    }
    args.out.mkdir(parents=True, exist_ok=True)

    def record(key: str, row: dict) -> None:  # after every case: a partial run keeps its rows
        print(json.dumps(row), flush=True)
        out[key].append(row)
        (args.out / "eco_growth.json").write_text(json.dumps(out, indent=2) + "\n")

    for rep in (int(x) for x in args.lengths.split(",") if x):
        record("length", _case(_line(base_m, rep), 1, args.window, 0.15, False))
    for n in (int(x) for x in args.wagons.split(",") if x):
        record("wagons", _case(_line(base_m, 1), n, args.window, 0.15, False))
    if args.stgallen:
        from rail_ocp.scenario import load_route

        row = _case(load_route("ttobench:CH_StGallen_Wil"), 40, args.window, 0.10, True)
        row["target_s"] = 60.0
        out["stgallen"] = []
        record("stgallen", row)


if __name__ == "__main__":
    main()
