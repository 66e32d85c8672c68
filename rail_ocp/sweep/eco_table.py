"""The TTOBench reference table as a study on the sweep (``railocp eco-table``, issue #17).

The table's runs are two sweeps of the ``eco`` command (:data:`rail_ocp.sweep.COMMANDS`),
run by :func:`rail_ocp.sweep.run` on one Dask client (a local cluster, or an existing one
by its scheduler):

1. ``minimum_time``: a case per track and train that can run it (the rule of
   :func:`rail_ocp.reports.eco_table.can_run`), the minimum running time alone;
2. ``reserves``: a case per such pair whose minimum-time run succeeded and per time
   reserve, with ``trip_time`` the pair's minimum running time times ``(1 + reserve)``.

So the minimum time is solved once per pair, as ``railocp eco --pareto`` does. With a
``work`` folder, each sweep keeps its runs in ``<work>/<sweep>/runs/<id>/`` (the id a
digest of the scenario), and a study run again skips the finished runs: the minimum-time
runs it finds give the same trip times, hence the same ids, to the reserves' runs. The
table itself is formatted from the sweeps' rows by :mod:`rail_ocp.reports.eco_table`.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rail_ocp.ocp.eco import settings_with_interval
from rail_ocp.reports.eco_table import (
    Pair,
    ReferenceTable,
    TrainChoice,
    check_pairs,
    default_trains,
    reference_frame,
    train_facts,
    ttobench_tracks,
)
from rail_ocp.sweep.run import connect, finished, run
from rail_ocp.sweep.spec import SweepSpec, parse_spec

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["SWEEPS", "reference_specs", "reference_study"]

log = logging.getLogger(__name__)

SWEEPS = ("minimum_time", "reserves")
"""The study's two sweeps, and the names of their folders in the work folder."""


def _model_keys(pair: Pair) -> dict[str, Any]:
    keys: dict[str, Any] = {"route": pair.track, "train": pair.choice.name}
    if pair.choice.wagons is not None:
        keys["wagons"] = pair.choice.wagons
    if pair.choice.load is not None:
        keys["load"] = pair.choice.load
    return keys


def _spec(name: str, cases: list[dict[str, Any]], interval_m: float | None) -> SweepSpec:
    head: dict[str, Any] = {"command": "eco", "name": name, "fidelity": "point"}
    if interval_m is not None:
        head["interval"] = float(interval_m)
    return parse_spec({"sweep": head, "cases": cases}, f"<eco-table {name}>")


def reference_specs(
    pairs: Sequence[Pair],
    reserves_percent: Sequence[float],
    minimum_time_s: dict[int, float] | None = None,
    interval_m: float | None = None,
) -> tuple[SweepSpec | None, SweepSpec | None, list[tuple[int, float]]]:
    """The study's sweeps: the minimum-time runs, and the runs at each reserve.

    Parameters
    ----------
    pairs
        The tracks and trains (:func:`~rail_ocp.reports.eco_table.check_pairs`); only
        those with status ``run`` are run.
    reserves_percent
        The time reserves.
    minimum_time_s
        By pair index, the minimum running time its minimum-time run found (``None``: the
        reserves' sweep is not built yet).
    interval_m
        ``--interval`` (``None``: eco's default).

    Returns
    -------
    tuple
        The minimum-time sweep (``None`` when no pair runs), the reserves' sweep (``None``
        without ``minimum_time_s`` or when no minimum-time run succeeded), and for each of
        the reserves' scenarios, in order, its ``(pair index, reserve)``.
    """
    runnable = [(k, p) for k, p in enumerate(pairs) if p.status == "run"]
    if not runnable:
        return None, None, []
    minimum = _spec(
        "minimum_time", [_model_keys(p) | {"minimum_time": True} for _, p in runnable], interval_m
    )
    if minimum_time_s is None:
        return minimum, None, []
    cases, where = [], []
    for k, pair in runnable:
        if k not in minimum_time_s:
            continue
        for r in reserves_percent:
            cases.append(_model_keys(pair) | {"trip_time": minimum_time_s[k] * (1.0 + r / 100.0)})
            where.append((k, r))
    return minimum, (_spec("reserves", cases, interval_m) if cases else None), where


def _describe(client: Client, scheduler: str | None) -> str:
    n = len(client.scheduler_info()["workers"])
    return f"{n} Dask worker(s) " + (f"of the scheduler {scheduler}" if scheduler else "(local cluster)")


def reference_study(
    tracks: Sequence[str] | None = None,
    trains: Sequence[TrainChoice] | None = None,
    reserves_percent: Sequence[float] = (5.0, 10.0, 20.0),
    interval_m: float | None = None,
    work: str | Path | None = None,
    client: Client | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
) -> ReferenceTable:
    """Every track with each train that can run it, at each reserve, on Dask.

    Parameters
    ----------
    tracks
        Routes as ``--route`` takes them (default: every shipped TTOBench track).
    trains
        The trains (default: :func:`~rail_ocp.reports.eco_table.default_trains`).
    reserves_percent
        Time reserves in percent over each pair's minimum running time.
    interval_m
        The collocation interval along the track (``None``: eco's default).
    work
        The folder of the runs (``<work>/minimum_time/``, ``<work>/reserves/``); finished
        runs found there are not run again. ``None``: nothing is kept.
    client
        A Dask ``Client`` to run on; ``None`` connects to ``scheduler`` or starts a local
        cluster of ``workers`` processes.
    scheduler, workers, progress
        As :func:`rail_ocp.sweep.run` takes them.

    Returns
    -------
    ReferenceTable
        One row per track, train and reserve, in that order (see
        :func:`~rail_ocp.reports.eco_table.reference_frame`).
    """
    tracks = tuple(tracks or ttobench_tracks())
    trains = tuple(trains or default_trains())
    reserves = tuple(float(r) for r in reserves_percent)
    settings = settings_with_interval(interval_m)
    pairs = check_pairs(tracks, trains)
    folders = {name: None if work is None else Path(work) / name for name in SWEEPS}
    started = datetime.now(UTC).isoformat(timespec="seconds")
    load_before = list(os.getloadavg())
    t0 = time.perf_counter()
    minimum_spec, _, _ = reference_specs(pairs, reserves, interval_m=interval_m)
    minimum: dict[int, dict[str, Any]] = {}
    runs: dict[tuple[int, float], dict[str, Any]] = {}
    resumed = 0
    where = "no Dask workers (nothing to run)"
    if minimum_spec is not None:
        with connect(client, scheduler, workers) as c:
            where = _describe(c, scheduler)
            resumed += _resumed(minimum_spec, folders["minimum_time"])
            frame = run(minimum_spec, client=c, out=folders["minimum_time"], progress=progress)
            runnable = [k for k, p in enumerate(pairs) if p.status == "run"]
            minimum = dict(zip(runnable, frame.to_dict("records"), strict=True))
            found = {k: float(row["minimum_time_s"]) for k, row in minimum.items() if row["status"] == "ok"}
            _, reserve_spec, at = reference_specs(pairs, reserves, found, interval_m)
            if reserve_spec is not None:
                resumed += _resumed(reserve_spec, folders["reserves"])
                frame = run(reserve_spec, client=c, out=folders["reserves"], progress=progress)
                runs = dict(zip(at, frame.to_dict("records"), strict=True))
    wall = time.perf_counter() - t0
    return ReferenceTable(
        reference_frame(pairs, reserves, minimum, runs),
        settings,
        reserves,
        wall,
        where,
        started,
        train_facts(trains),
        {"before": load_before, "after": list(os.getloadavg())},
        resumed,
        "" if work is None else str(work),
    )


def _resumed(spec: SweepSpec, out: Path | None) -> int:
    return 0 if out is None else len(finished(spec.scenarios(), out))
