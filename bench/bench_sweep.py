"""The sweep on Dask (issue #18): speed-up, per-scenario overhead, traffic, ship vs rebuild.

Run from the repository root::

    python bench/bench_sweep.py [--runs 200] [--out bench/results]

In one run:

1. ``--runs`` feedback IS scenarios on the test route (BR232 + Gondola, multibody), a
   grid over the gain and the locomotive's carbody mass, swept on a local cluster of one
   worker and on one of two, as ``railocp sweep`` starts them (each started, and warmed
   up by a sweep of two runs per worker in which every worker imports the package and
   builds the model, before its sweep is timed, and closed after it, so that only one is
   alive at a time; each sweep writing its own results directory), ``--rounds`` times alternating; the median
   round's ratio is quoted. Target: two workers take at most
   0.55 of one.
2. The per-scenario overhead of the sweep: its wall time times the workers, less the time
   the workers spent in the runs (``model_s + run_s`` of every row), per scenario, against
   the mean run. Target: at most 10 %.
3. The traffic per task: the pickled bytes of a task (function and settings) and of its
   result, and the scheduler's throughput on tasks that do nothing (``--noop`` of them),
   from which the scheduler's cost per task and the worker count at which it saturates.
4. Shipping the model against rebuilding it on each worker: the driver builds the model,
   pickles it (CasADi's pickle context), scatters it to every worker and each unpickles
   it; against every worker building it. Both wall times to a model on every worker.

Writes ``results/sweep.json``, with the load average before and after (``uptime``).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import cpu_model, git_state

from rail_ocp.sweep import parse_spec, run
from rail_ocp.sweep.commands import COMMANDS, execute, model_for


def _spec(runs: int) -> dict:
    n_mass = 10 if runs >= 10 else 1
    n_gain = max(1, runs // n_mass)
    return {
        "sweep": {"command": "feedback", "route": "test", "train": "br232_gondola", "name": "bench"},
        "grid": {
            "gain": [float(g) for g in np.round(np.geomspace(150.0, 1500.0, n_gain), 3)],
            "loco.carbody mass [kg]": [float(m) for m in np.round(np.linspace(2.3, 3.3, n_mass), 4)],
        },
    }


def _cluster(n: int):
    """A local cluster as ``railocp sweep`` starts one (:func:`rail_ocp.sweep.run.local_cluster`)."""
    from distributed import Client

    from rail_ocp.sweep.run import local_cluster

    cluster = local_cluster(n)
    return cluster, Client(cluster)


def _sweep(spec, client, n_workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        frame = run(spec, client=client, out=tmp)
        wall = time.perf_counter() - t0
    busy = float((frame["model_s"] + frame["run_s"]).sum())
    n = len(frame)
    overhead = (wall * n_workers - busy) / n
    return {
        "workers": n_workers,
        "scenarios": n,
        "failed": int((frame["status"] != "ok").sum()),
        "wall_s": wall,
        "busy_s": busy,
        "mean_run_s": float(frame["run_s"].mean()),
        "median_run_s": float(frame["run_s"].median()),
        "overhead_per_scenario_s": overhead,
        "overhead_fraction_of_run": overhead / float(frame["run_s"].mean()),
        "model_builds": int((~frame["model_cached"].astype(bool)).sum()),
    }


def _timed_sweep(spec, n_workers: int) -> dict:
    """:func:`_sweep` on a cluster of its own, started and warmed up before the clock and
    closed after: only one cluster is alive at a time (an idle one's heartbeats and
    monitors would take CPU from the other's workers)."""
    cluster, client = _cluster(n_workers)
    try:
        client.wait_for_workers(n_workers)
        # warm: every worker imports the package and builds the model in a sweep of its
        # own (two runs per worker) before the clock, as the first tasks of any sweep do
        warm = _sweep(parse_spec(_spec(2 * n_workers)), client, n_workers)
        return _sweep(spec, client, n_workers) | {
            "warm_up_wall_s": warm["wall_s"],
            "warm_up_model_builds": warm["model_builds"],
        }
    finally:
        client.close()
        cluster.close()


def _noop(i: int) -> int:
    return i


def _traffic(client, noop: int) -> dict:
    settings = {"route": "test", "train": "br232_gondola", "gain": 500.0, "loco.carbody mass [kg]": 2.8}
    import cloudpickle

    task_bytes = len(cloudpickle.dumps((execute, "feedback", settings, "summary")))
    result = execute("feedback", settings)
    result_bytes = len(pickle.dumps(result))
    rates = []
    for _ in range(3):
        t0 = time.perf_counter()
        futures = client.map(_noop, range(noop), pure=False)
        client.gather(futures)
        rates.append(noop / (time.perf_counter() - t0))
        del futures
    per_task = 1.0 / statistics.median(rates)
    return {
        "task_bytes": task_bytes,
        "result_bytes": result_bytes,
        "noop_tasks_per_s": statistics.median(rates),
        "scheduler_s_per_task": per_task,
    }


def _build_on_worker(key: tuple) -> float:
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.consist import load_consist

    t0 = time.perf_counter()
    TrainModel(
        load_consist(key[1], fidelity=key[2]), load_route(key[0]), ModelOptions(yaw=key[2] == "multibody")
    )
    return time.perf_counter() - t0


def _unpickle_on_worker(blob: bytes) -> float:
    t0 = time.perf_counter()
    with ca.global_unpickle_context():
        pickle.loads(blob)
    return time.perf_counter() - t0


def _ship_or_rebuild(client, rounds: int = 5) -> dict:
    """Wall time to a model on every worker: each builds it, or the driver ships it."""
    key = ("test", "br232_gondola", "multibody")
    rebuild, ship, blob_size = [], [], 0
    for _ in range(rounds):  # alternating, so both see the same load
        t0 = time.perf_counter()
        client.run(_build_on_worker, key)
        rebuild.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        model = _fresh_model(key)
        with ca.global_pickle_context():
            blob = pickle.dumps(model)
        blob_size = len(blob)
        client.run(_unpickle_on_worker, blob)
        ship.append(time.perf_counter() - t0)
    # the shipped model runs the same scenario to the same figures
    with ca.global_pickle_context():
        blob = pickle.dumps(_fresh_model(key))
    with ca.global_unpickle_context():
        shipped = pickle.loads(blob)
    from rail_ocp.simulate.integrate import simulate_feedback

    built, _ = model_for({}, COMMANDS["feedback"])
    same = simulate_feedback(shipped).energy_J == simulate_feedback(built).energy_J
    return {
        "rebuild_median_s": statistics.median(rebuild),
        "ship_median_s": statistics.median(ship),
        "ship_bytes": blob_size,
        "shipped_model_same_energy": bool(same),
        "kept": "rebuild" if statistics.median(rebuild) <= statistics.median(ship) else "ship",
    }


def _fresh_model(key: tuple):
    from rail_ocp.model.train_model import ModelOptions, TrainModel
    from rail_ocp.scenario import load_route
    from rail_ocp.scenario.consist import load_consist

    return TrainModel(load_consist(key[1], fidelity=key[2]), load_route(key[0]), ModelOptions(yaw=True))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="feedback scenarios per sweep")
    ap.add_argument("--noop", type=int, default=2000, help="no-op tasks for the scheduler's throughput")
    ap.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="alternating one-worker and two-worker sweeps (the median ratio)",
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args()
    load_before = os.getloadavg()
    spec = parse_spec(_spec(args.runs))
    rounds = []
    for _ in range(args.rounds):  # alternating, so that both see the same machine load
        pair = (_timed_sweep(spec, 1), _timed_sweep(spec, 2))
        rounds.append(
            {"one_worker": pair[0], "two_workers": pair[1], "ratio": pair[1]["wall_s"] / pair[0]["wall_s"]}
        )
    middle = sorted(rounds, key=lambda r: r["ratio"])[len(rounds) // 2]  # the quoted round
    r1, r2 = middle["one_worker"], middle["two_workers"]
    two, two_client = _cluster(2)
    try:
        traffic = _traffic(two_client, args.noop)
        ship = _ship_or_rebuild(two_client)
    finally:
        two_client.close()
        two.close()
    ratio = middle["ratio"]
    per_run = r2["mean_run_s"]
    # 64 workers finishing a run each every per_run seconds: what reaches the scheduler and driver
    rate_64 = 64 / per_run
    scaling = {
        "tasks_per_s_at_64_workers": rate_64,
        "scheduler_load_at_64_workers": rate_64 * traffic["scheduler_s_per_task"],
        "result_traffic_at_64_workers_Bps": rate_64 * traffic["result_bytes"],
        "dispatch_traffic_at_64_workers_Bps": rate_64 * traffic["task_bytes"],
        "workers_at_scheduler_saturation": per_run / traffic["scheduler_s_per_task"],
    }
    report = {
        "one_worker": r1,
        "two_workers": r2,
        "two_over_one": ratio,
        "two_over_one_by_round": [r["ratio"] for r in rounds],
        "rounds": rounds,
        "target_two_over_one": 0.55,
        "overhead_fraction_of_run_two_workers": r2["overhead_fraction_of_run"],
        "target_overhead_fraction": 0.10,
        "traffic": traffic,
        "scaling_64_workers": scaling,
        "ship_or_rebuild": ship,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "casadi": ca.__version__,
        **git_state(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps(report, indent=2) + "\n")
    by_round = ", ".join(f"{r['ratio']:.3f}" for r in rounds)
    print(
        f"{args.runs} feedback runs: 1 worker {r1['wall_s']:.1f} s, 2 workers {r2['wall_s']:.1f} s (median round), "
        f"ratio {ratio:.3f} (target <= 0.55; rounds {by_round})"
    )
    print(
        f"overhead per scenario (2 workers): {r2['overhead_per_scenario_s'] * 1e3:.1f} ms = "
        f"{100 * r2['overhead_fraction_of_run']:.1f} % of a run of {per_run:.3f} s (target <= 10 %); "
        f"1 worker: {100 * r1['overhead_fraction_of_run']:.1f} %"
    )
    print(
        f"task {traffic['task_bytes']} B, result {traffic['result_bytes']} B; scheduler "
        f"{traffic['noop_tasks_per_s']:.0f} no-op tasks/s ({traffic['scheduler_s_per_task'] * 1e3:.2f} ms each)"
    )
    print(
        f"64 workers: {rate_64:.0f} tasks/s, scheduler {100 * scaling['scheduler_load_at_64_workers']:.0f} % busy, "
        f"results {scaling['result_traffic_at_64_workers_Bps'] / 1e3:.0f} kB/s; the scheduler saturates at "
        f"about {scaling['workers_at_scheduler_saturation']:.0f} workers"
    )
    print(
        f"model on every worker: rebuild {ship['rebuild_median_s']:.3f} s, ship {ship['ship_median_s']:.3f} s "
        f"({ship['ship_bytes'] / 1e3:.0f} kB): keep {ship['kept']}"
    )
    print(f"load average before {load_before}, after {os.getloadavg()}")


if __name__ == "__main__":
    main()
