"""Eco of the class 232 with loaded wagons at vehicle fidelity, as ``railocp eco`` runs it
(issue #17, "Speed": 40 wagons on CH_StGallen_Wil at a 10 % time reserve in 60 s).

Usage::

    python bench/bench_eco_wagons.py [--wagons 1,10,40] [--km 0] [--reserve 0.10]
        [--baseline-mu 0.1] [--out bench/results]

What is measured, per number of wagons
--------------------------------------
* the whole :func:`~rail_ocp.ocp.eco.solve_eco` with ``time_reserve`` (the minimum-time
  NLP, then the eco NLP, then the round trip), with the adhesion and coupler-force limits
  (the train file's 850 kN), as ``railocp eco --route ttobench:CH_StGallen_Wil --train
  class232_freight --wagons N --fidelity vehicle --time-reserve 10%`` does: wall and CPU
  time, Ipopt's iterations of each NLP, intervals, build and solve time, energy, trip time,
  peak coupler force;
* the same consist at point fidelity, one body, on the same line at the same trip time:
  its energy, and the vehicle fidelity's energy relative to it (``energy_vs_point``; the
  fidelities agree to 0.5 % where no coupler limit binds), the point train's grid refined
  by its defects as ``railocp eco`` does for one body, and on the grid the vehicle fidelity
  gets (``energy_vs_point_same_grid``, ``refinement_rounds=0``): the fidelities' own
  difference, without the coarser grid's error;
* with ``--baseline-mu M``: each case again with ``EcoSettings.coupled_mu_init = M``
  (0.1: the barrier start every train had before), run right after it in the same process;
* with ``--baseline-pivtol P``: each case again with ``EcoSettings.coupled_mumps_pivtol = P``
  (1e-6: Ipopt's default, every train's before), likewise;
* with ``--no-point``: without the point train's runs (the energy comparison).

``--km L`` cuts the line to its first ``L`` km (0: the whole 29.6 km). Results are printed
and written to ``<out>/eco_wagons.json`` after every case (a partial run keeps its rows).
The machine may be shared: compare the baseline with its own case, not across runs.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from _common import cpu_model, git_state  # bench/ is on sys.path when run as a script

HERE = Path(__file__).resolve().parent
ROUTE = "ttobench:CH_StGallen_Wil"


def _route(km: float):
    """The line, or its first ``km`` km (its profiles cut there, the finish at the cut)."""
    from rail_ocp.scenario import load_route

    route = load_route(ROUTE)
    if km <= 0:
        return route
    end_m = 1000.0 * km
    return replace(
        route,
        name=f"{route.name}_first_{km:g}km",
        length_m=end_m,
        finish_position_m=end_m,
        gradients=tuple(g for g in route.gradients if g[0] < end_m),
        curvatures=tuple(c for c in route.curvatures if c[0] < end_m),
        speed_limits_mps=tuple(v for v in route.speed_limits_mps if v[0] < end_m),
        sections=(),
        stops_m=(),
        tunnels=(),
    )


def _case(route, wagons: int, reserve: float, changes: dict, with_point: bool = True) -> dict:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.ocp import eco
    from rail_ocp.ocp.eco_windows import point_model
    from rail_ocp.scenario.consist import load_consist

    train = load_consist("class232_freight", wagons=wagons, load="loaded", fidelity="vehicle")
    model = TrainModel(train, route, ModelOptions(yaw=False))
    settings = replace(eco.EcoSettings(), **changes)
    t0, c0 = time.perf_counter(), time.process_time()
    result = eco.solve_eco(model, settings, time_reserve=reserve)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = result.summary
    nan = {"energy_kWh": float("nan")}
    point = point_grid = nan
    if with_point:
        point = eco.solve_eco(point_model(model), settings, trip_time_s=s["trip_time_limit_s"]).summary
        # the point train on the grid the vehicle fidelity gets (no refinement by the defect)
        same_grid = replace(settings, refinement_rounds=0)
        point_grid = eco.solve_eco(point_model(model), same_grid, trip_time_s=s["trip_time_limit_s"]).summary
    iterations = s["minimum_time_ipopt_iterations"] + s["ipopt_iterations"]
    return {
        "route": route.name,
        "km": (route.length_m - route.start_rear_position_m) / 1000.0,
        "wagons": wagons,
        "states": model.nx,
        "coupled_mu_init": settings.coupled_mu_init,
        "coupled_mumps_pivtol": settings.coupled_mumps_pivtol,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "minimum_time_s": s["minimum_time_s"],
        "minimum_time_ipopt_iterations": s["minimum_time_ipopt_iterations"],
        "ipopt_iterations": s["ipopt_iterations"],
        "ipopt_status": s["ipopt_status"],
        "nlp_intervals": s["nlp_intervals"],
        "build_time_s": s["build_time_s"],
        "solve_time_s": s["solve_time_s"],
        "trip_time_limit_s": s["trip_time_limit_s"],
        "trip_time_s": s["trip_time_s"],
        "energy_kWh": s["energy_kWh"],
        "max_coupler_force_N": s["max_coupler_force_N"],
        "coupler_limit": s.get("coupler_limit"),
        "roundtrip_energy": s["roundtrip"].get("energy_difference"),
        "roundtrip_arrival": s["roundtrip"].get("arrival_time_difference"),
        "roundtrip_max_coupler_force_N": s["roundtrip"].get("max_coupler_force_N"),
        "point_energy_kWh": point["energy_kWh"],
        "energy_vs_point": s["energy_kWh"] / point["energy_kWh"] - 1.0,
        "point_same_grid_energy_kWh": point_grid["energy_kWh"],
        "energy_vs_point_same_grid": s["energy_kWh"] / point_grid["energy_kWh"] - 1.0,
        "cpu_s_per_iteration": cpu / iterations,
        "seconds_per_km": wall / ((route.length_m - route.start_rear_position_m) / 1000.0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wagons", default="1,10,40")
    ap.add_argument("--km", type=float, default=0.0, help="first km of the line (0: all of it)")
    ap.add_argument("--reserve", type=float, default=0.10, help="time reserve over the minimum time")
    ap.add_argument("--baseline-mu", type=float, default=None, help="rerun each case at this coupled_mu_init")
    ap.add_argument(
        "--baseline-pivtol", type=float, default=None, help="rerun each case at this coupled_mumps_pivtol"
    )
    ap.add_argument("--no-point", action="store_true", help="skip the point train's runs")
    ap.add_argument("--name", default="eco_wagons.json", help="the results file in --out")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    route = _route(args.km)
    out: dict = {"cpu": cpu_model(), **git_state(), "route": route.name, "reserve": args.reserve, "cases": []}
    args.out.mkdir(parents=True, exist_ok=True)
    variants: list[dict] = [{}]
    if args.baseline_mu is not None:
        variants.append({"coupled_mu_init": args.baseline_mu})
    if args.baseline_pivtol is not None:
        variants.append({"coupled_mumps_pivtol": args.baseline_pivtol})
    for n in (int(x) for x in args.wagons.split(",") if x):
        for changes in variants:
            row = _case(route, n, args.reserve, changes, with_point=not args.no_point)
            print(json.dumps(row), flush=True)
            out["cases"].append(row)
            (args.out / args.name).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
