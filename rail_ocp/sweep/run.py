"""Running a sweep on Dask distributed: a local cluster, or an existing one by its scheduler.

Every scenario is one Dask task (:func:`rail_ocp.sweep.commands.execute`). A worker keeps
the models it has built (:func:`rail_ocp.sweep.commands.model_for`), so that a model is
built once per route, train, wagons, load and fidelity on each worker, and a scenario's
parameter changes go through the parameter vector. The driver writes each result as it
arrives: ``DIR/runs/<id>/summary.json``, written atomically and last, is what makes a run
count as done, so a sweep that is interrupted (Ctrl-C, a crash, a killed driver) resumes
where it stopped. Failed runs leave ``error.json`` and are run again by the next sweep.

The ``eco`` scenarios with a ``time_reserve`` that share a model and grid
(:func:`rail_ocp.sweep.commands.minimum_time_group`) share one minimum-time solve: a task
per group (:func:`rail_ocp.sweep.commands.execute_minimum_time`) whose result the group's
scenarios take as an argument, so that Dask runs them, on any worker, once it has finished
(and several groups' minimum times side by side). Its optimum is kept in
``DIR/runs/<group id>/`` (``minimum_time.npz``, then ``summary.json``), where a later sweep
finds it instead of solving it again; a group whose scenarios have all finished is not
solved at all. A failed minimum time fails each of its group's scenarios with its error.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from rail_ocp.errors import RailOcpError
from rail_ocp.io.files import write_atomic, write_csv, write_json
from rail_ocp.sweep.commands import COMMANDS, execute, execute_batch, execute_minimum_time, minimum_time_group
from rail_ocp.sweep.spec import Scenario, SweepSpec, load_spec

if TYPE_CHECKING:
    from distributed import Client, LocalCluster

__all__ = ["MINIMUM_TIME", "connect", "finished", "flatten_summary", "minimum_time_groups", "run"]

log = logging.getLogger(__name__)

# Summary entries that repeat the inputs (the route's and train's names) or hold no figure.
_NOT_FIGURES = ("method", "route", "train", "sections")
TIMING_COLUMNS = ("model_s", "model_cached", "run_s", "worker", "machine", "warnings")
MINIMUM_TIME = "eco-minimum-time"
"""The command name in a minimum-time group's id (a :class:`Scenario` of the group's settings)."""


def flatten_summary(summ: dict[str, Any]) -> dict[str, Any]:
    """A summary as one row: scalars as they are, ``sections`` as ``<section>.<key>``,
    nested tables as ``<name>.<key>``."""
    row: dict[str, Any] = {}
    for key, value in summ.items():
        if key == "sections":
            for sec in value:
                for k, v in sec.items():
                    if k not in ("section", "start_m", "end_m"):
                        row[f"{sec['section']}.{k}"] = v
        elif isinstance(value, dict):
            row |= {f"{key}.{k}": v for k, v in value.items() if not isinstance(v, dict | list)}
        elif key not in _NOT_FIGURES and not isinstance(value, list):
            row[key] = value
    return row


def _row(
    scenario: Scenario, axes: list[str], result: dict[str, Any], group: str | None = None
) -> dict[str, Any]:
    row: dict[str, Any] = {"id": scenario.id}
    row |= {axis: scenario.settings.get(axis) for axis in axes}
    row |= {"status": result["status"], "error": result["error"]}
    row |= flatten_summary(result["summary"])
    row |= {k: result.get(k) for k in TIMING_COLUMNS}
    if group is not None:
        row["minimum_time_id"] = group
    return row


def minimum_time_groups(scenarios: list[Scenario]) -> dict[str, tuple[dict[str, Any], list[str]]]:
    """The minimum-time groups of ``scenarios`` (:func:`rail_ocp.sweep.commands.minimum_time_group`),
    in the order they first appear: by group id, the group's settings and its scenarios' ids."""
    groups: dict[str, tuple[dict[str, Any], list[str]]] = {}
    for s in scenarios:
        settings = minimum_time_group(s.command, s.settings)
        if settings is not None:
            gid = Scenario(MINIMUM_TIME, settings).id
            groups.setdefault(gid, (settings, []))[1].append(s.id)
    return groups


def _stored_minimum(run_dir: Path) -> dict[str, Any] | None:
    """A group's minimum-time result kept in ``run_dir``, as the task gave it, or ``None``."""
    import numpy as np

    from rail_ocp.ocp.eco import MinimumTime

    try:
        doc = json.loads((run_dir / "summary.json").read_text())
        with np.load(run_dir / "minimum_time.npz") as arrays:
            minimum = MinimumTime.from_arrays(arrays)
    except (OSError, ValueError, KeyError):
        return None
    return {"status": "ok", "error": None, "minimum": minimum, "warnings": doc["warnings"]}


def _record_minimum(run_dir: Path, settings: dict[str, Any], result: dict[str, Any]) -> None:
    """Keep a group's minimum-time result; ``summary.json`` last, so that it marks a complete one."""
    import numpy as np

    doc = {"command": MINIMUM_TIME, "settings": settings, "error": result["error"]}
    doc |= {k: result[k] for k in ("run_s", "worker", "warnings")}
    if result["status"] != "ok":
        write_json(doc, run_dir / "error.json")
        return
    minimum = result["minimum"]

    def save(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez(f, **minimum.arrays())

    write_atomic(run_dir / "minimum_time.npz", save)
    doc |= {"minimum_time_s": minimum.minimum_time_s, "ipopt_iterations": minimum.ipopt_iterations}
    write_json(doc, run_dir / "summary.json")
    (run_dir / "error.json").unlink(missing_ok=True)


def _done(run_dir: Path) -> dict[str, Any] | None:
    """The recorded row of a finished run, or ``None`` if it has not finished."""
    try:
        return json.loads((run_dir / "summary.json").read_text())["row"]
    except (OSError, ValueError, KeyError):
        return None


def finished(scenarios: list[Scenario], out: str | Path) -> dict[str, dict[str, Any]]:
    """The recorded rows of the scenarios that have finished in ``out`` (a sweep's
    results directory), by id: those a re-run into ``out`` skips."""
    rows = {}
    for s in scenarios:
        row = _done(Path(out) / "runs" / s.id)
        if row is not None:
            rows[s.id] = row
    return rows


def _record(run_dir: Path, scenario: Scenario, row: dict[str, Any], result: dict[str, Any]) -> None:
    """Write a run's files; ``summary.json`` last, so that it marks a complete run."""
    for name, table in result["tables"].items():
        write_csv(table, run_dir / f"{name}.csv")
    doc = {"id": scenario.id, "command": scenario.command, "settings": scenario.settings, "row": row}
    if result["status"] == "ok":
        write_json(doc | {"summary": result["summary"]}, run_dir / "summary.json")
        (run_dir / "error.json").unlink(missing_ok=True)
    else:
        write_json(doc, run_dir / "error.json")


@contextlib.contextmanager
def connect(client: Client | None, scheduler: str | None, workers: int | None) -> Iterator[Client]:
    """The client to run on: the caller's, one connected to ``scheduler``, or a new local
    cluster of ``workers`` processes (one thread each), closed afterwards."""
    if client is not None:
        yield client
        return
    try:
        from distributed import Client
    except ModuleNotFoundError:
        raise RailOcpError("the sweep runs on Dask: pip install 'rail_ocp[sweep]'") from None

    if scheduler is not None:
        with Client(scheduler) as remote:
            log.info("Dask scheduler %s: %d workers", scheduler, len(remote.scheduler_info()["workers"]))
            yield remote
        return
    n = workers or os.cpu_count() or 1
    with local_cluster(n) as cluster, Client(cluster) as local:
        if "dashboard" in cluster.scheduler.services:
            log.info("Dask local cluster of %d workers; dashboard at %s", n, local.dashboard_link)
        else:
            log.info("Dask local cluster of %d workers (no dashboard: it needs bokeh)", n)
        yield local


def local_cluster(workers: int) -> LocalCluster:
    """A Dask cluster on this machine: ``workers`` processes of one thread each, its
    dashboard on a free port, its logs silenced below errors."""
    import dask
    from distributed import LocalCluster

    # No work stealing: the scheduler queues the tasks until a worker is free (Dask's
    # default worker-saturation), so there is nothing to steal, and its periodic balancing
    # took CPU from the workers' cores (200 feedback runs on 2 workers: the driver's CPU
    # 1.7-1.75 s instead of 2.1-2.16 s, bench/bench_sweep.py). And glibc's own malloc
    # thresholds in the workers: Dask's nanny fixes MALLOC_TRIM_THRESHOLD_ at 64 KiB (to
    # hand freed memory back to the system), which also fixes the mmap threshold, so
    # every array a run allocates is mapped and faulted in afresh: a feedback IS on the
    # test route took 121 instead of 108 ms in a plain process with it set.
    environ = {
        k: v
        for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
        if k != "MALLOC_TRIM_THRESHOLD_"
    }
    settings = {"distributed.scheduler.work-stealing": False, "distributed.nanny.pre-spawn-environ": environ}
    with dask.config.set(settings):
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )


@contextlib.contextmanager
def _progress(enabled: bool, total: int) -> Iterator[Any]:
    """A rich progress bar on stderr with counts, failures and an ETA (or nothing)."""
    if not enabled:
        yield lambda failed: None
        return
    from rich.console import Console
    from rich.progress import Progress

    from rail_ocp.io.progress import bar_columns

    columns = bar_columns("sweep", "{task.fields[failed]} failed")
    with Progress(*columns, console=Console(stderr=True)) as bar:
        task = bar.add_task("sweep", total=total, failed=0)
        yield lambda failed: bar.update(task, advance=1, failed=failed)


def run(
    spec: SweepSpec | str | Path,
    client: Client | None = None,
    out: str | Path | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Run every scenario of a sweep and return one row per scenario, in the spec's order.

    Parameters
    ----------
    spec
        A validated spec, or the path of a spec TOML file.
    client
        A Dask ``Client`` to run on; ``None`` connects to ``scheduler`` or starts a local
        cluster.
    out
        Directory of the results: ``results.parquet``, ``results.csv`` and ``runs/<id>/``.
        Runs already finished there are not run again. ``None``: nothing is written and
        everything runs.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``), used when ``client``
        is ``None``. Its workers need rail_ocp installed.
    workers
        Worker processes of the local cluster (default: one per core).
    progress
        Show a progress bar on stderr.

    Returns
    -------
    pandas.DataFrame
        ``id``, a column per axis (named as in the spec), ``status`` (``ok`` or
        ``failed``), ``error``, the figures of the run's summary, and the timings
        ``model_s``, ``run_s``, ``model_cached`` and ``worker`` (with ``warnings``).
    """
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    out = None if out is None else Path(out)
    scenarios = spec.scenarios()
    axes = spec.axes
    rows = {} if out is None else finished(scenarios, out)
    pending = list({s.id: s for s in scenarios if s.id not in rows}.values())
    log.info(
        "sweep %s: %d scenarios, %d already done, %d to run",
        spec.name, len(scenarios), len(rows), len(pending),
    )  # fmt: skip
    if pending:
        _run_pending(spec, pending, axes, rows, out, client, scheduler, workers, progress)
    frame = pd.DataFrame([rows[s.id] for s in scenarios])
    if out is not None:
        write_atomic(out / "results.parquet", lambda tmp: frame.to_parquet(tmp, index=False))
        write_csv(frame, out / "results.csv")
    failed = int((frame["status"] != "ok").sum()) if len(frame) else 0
    log.info("sweep %s: %d ok, %d failed", spec.name, len(frame) - failed, failed)
    return frame


# The scenarios of a batched command (:attr:`Command.batched`: the simulations) go to the
# workers in tasks of up to BATCH_MAX, each task at most the remaining scenarios over
# TASKS_PER_WORKER times the workers (guided self-scheduling): large tasks first, then
# smaller ones, down to one scenario at the end, so that no worker waits long for the
# others to finish. 200 feedback runs on 2 workers: 37 tasks instead of 200. A sweep of
# fewer than twice TASKS_PER_WORKER runs per worker keeps a task per scenario.
BATCH_MAX = 16
TASKS_PER_WORKER = 4


def tasks(pending: list[Scenario], grouped: set[str], workers: int) -> list[list[Scenario]]:
    """The pending scenarios as Dask tasks, in the order of their first scenario: those
    of a batched command (and of no minimum-time group) in lists of equal commands, every
    other scenario alone."""
    out: list[list[Scenario]] = []
    runs: dict[str, list[Scenario]] = {}
    for s in pending:
        if COMMANDS[s.command].batched and s.id not in grouped:
            runs.setdefault(s.command, []).append(s)
        else:
            out.append([s])
    for items in runs.values():
        start = 0
        while start < len(items):
            size = max(1, min(BATCH_MAX, (len(items) - start) // (TASKS_PER_WORKER * max(1, workers))))
            out.append(items[start : start + size])
            start += size
    order = {s.id: k for k, s in enumerate(pending)}
    return sorted(out, key=lambda task: order[task[0].id])


def _run_pending(
    spec: SweepSpec, pending: list[Scenario], axes: list[str], rows: dict[str, dict[str, Any]],
    out: Path | None, client: Client | None, scheduler: str | None, workers: int | None, progress: bool,
) -> None:  # fmt: skip
    """Submit the pending scenarios (after their groups' minimum-time tasks), and record
    each result as it arrives."""
    save = spec.save
    groups = minimum_time_groups(pending)
    group_of = {sid: gid for gid, (_, ids) in groups.items() for sid in ids}
    with connect(client, scheduler, workers) as c, _progress(progress, len(pending)) as tick:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]  # this sweep's tasks, whatever the cluster still holds
        minimum: dict[str, Any] = {}  # group id -> the future of its minimum-time result
        solving: dict[str, str] = {}  # a minimum-time task's key -> its group id
        for gid, (settings, _) in groups.items():
            stored = None if out is None else _stored_minimum(out / "runs" / gid)
            if stored is not None:
                minimum[gid] = c.scatter([stored], hash=False)[0]  # a list: a dict scatters its values
            else:
                minimum[gid] = c.submit(execute_minimum_time, settings, key=f"{MINIMUM_TIME}-{gid}-{token}")
                solving[minimum[gid].key] = gid
        if groups:
            log.info("sweep: %d minimum-time groups, %d to solve", len(groups), len(solving))
        futures = []
        for task in tasks(pending, set(group_of), len(c.scheduler_info()["workers"])):
            s = task[0]
            if len(task) > 1:
                settings = [t.settings for t in task]
                key = f"{s.command}-batch-{s.id}-{len(task)}-{token}"
                fut = c.submit(execute_batch, s.command, settings, save, key=key)
            else:
                shared = () if s.id not in group_of else (minimum[group_of[s.id]],)
                fut = c.submit(
                    execute, s.command, s.settings, save, *shared, key=f"{s.command}-{s.id}-{token}"
                )
            futures.append((fut, task))
        scenarios_of = {fut.key: task for fut, task in futures}
        failed = 0
        started = time.perf_counter()
        try:
            waiting = [f for f, _ in futures] + [minimum[gid] for gid in solving.values()]
            for fut in as_completed(waiting):
                if fut.key in solving:
                    gid = solving[fut.key]
                    _take_minimum(fut, groups[gid][0], None if out is None else out / "runs" / gid)
                    continue
                task = scenarios_of[fut.key]
                for scenario, result in zip(task, _results(fut, len(task)), strict=True):
                    _take(scenario, result, axes, rows, out, group_of.get(scenario.id))
                    failed += rows[scenario.id]["status"] != "ok"
                    tick(failed)
        except BaseException:  # Ctrl-C, a lost scheduler: what has finished is on disk already
            c.cancel([f for f, _ in futures] + list(minimum.values()))
            raise
        log.info(
            "sweep: %d runs in %d tasks in %.2f s", len(pending), len(futures), time.perf_counter() - started
        )


def _take_minimum(fut: Any, settings: dict[str, Any], run_dir: Path | None) -> None:
    try:
        result = fut.result()
    except Exception as exc:  # the task was lost: its group's scenarios say so themselves
        log.warning("minimum-time task %s lost: %s", fut.key, exc)
        return
    if result["status"] != "ok":
        log.warning("minimum time of %s failed: %s", settings, result["error"])
    if run_dir is not None:
        _record_minimum(run_dir, settings, result)


def _results(fut: Any, n: int) -> list[dict[str, Any]]:
    """The results of a task's ``n`` scenarios (:func:`execute`'s, or
    :func:`execute_batch`'s), or, where the task itself was lost (a worker died, a
    scheduler error), its error for each of them."""
    try:
        result = fut.result()
    except Exception as exc:
        msg = [ln for ln in str(exc).splitlines() if ln.strip()] or [""]
        lost = {"status": "failed", "error": f"{type(exc).__name__}: {msg[-1]}", "summary": {}, "tables": {}}
        return [lost] * n
    return result if isinstance(result, list) else [result]


def _take(
    scenario: Scenario,
    result: dict[str, Any],
    axes: list[str],
    rows: dict[str, dict[str, Any]],
    out: Path | None,
    group: str | None = None,
) -> None:
    row = _row(scenario, axes, result, group)
    rows[scenario.id] = row
    if out is not None:
        _record(out / "runs" / scenario.id, scenario, row, result)
