"""Tables of energy-optimal runs: the Pareto front of one train on one route, and the
TTOBench reference table (issue #17).

* :func:`pareto_front` (``railocp eco --pareto 0,5,10,20``): the minimum running time,
  solved once, then the energy-optimal run at each time reserve over it. A reserve whose
  solve fails is a row with status ``failed`` and its one-line message; the others go on.
* The TTOBench reference table (``railocp eco-table``): every TTOBench track with each
  train that can run it (:func:`check_pairs`, by the rule :func:`can_run`), at time
  reserves of 5, 10 and 20 % by default. The runs are a study on the sweep
  (:func:`rail_ocp.sweep.eco_table.reference_study`, on Dask); this module turns their rows
  into the table (:func:`reference_frame`) and writes it (:func:`write_reference`) as
  ``ttobench_reference.csv`` and ``ttobench_reference.md`` (the template
  ``templates/ttobench_reference.md``), with the machine each run ran on
  (:func:`machine_line`), the commit and the date. A pair whose runs fail is a row saying
  why.

Every run is one point-fidelity NLP from the first stop of the track to its last, from
rest to rest, passing the intermediate stops (as ``railocp eco --route ttobench:<ID>``).
"""

from __future__ import annotations

import functools
import logging
import math
import platform
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rail_ocp.errors import RailOcpError, SettingsError
from rail_ocp.io import progress
from rail_ocp.io.files import write_atomic, write_csv
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.eco import EcoResult, EcoSettings, solve_eco
from rail_ocp.reports.templates import render_template
from rail_ocp.scenario.types import Route, Train
from rail_ocp.simulate.integrate import IntegratorSettings

__all__ = [
    "PARETO_COLUMNS",
    "REFERENCE_COLUMNS",
    "Pair",
    "ParetoFront",
    "ReferenceTable",
    "TrainChoice",
    "can_run",
    "check_pairs",
    "code_version",
    "default_trains",
    "machine",
    "machine_line",
    "one_line",
    "pareto_front",
    "parse_reserves",
    "parse_trains",
    "reference_frame",
    "train_facts",
    "ttobench_tracks",
    "write_reference",
]

log = logging.getLogger(__name__)

PARETO_COLUMNS = (
    "reserve_percent",
    "minimum_time_s",
    "trip_time_limit_s",
    "trip_time_s",
    "energy_kWh",
    "regenerated_kWh",
    "regenerated_share",
    "ipopt_iterations",
    "ipopt_status",
    "solve_time_s",
    "status",
    "message",
)
"""The columns of ``pareto.csv``, one row per time reserve. ``regenerated_share`` is the
regenerated energy over the traction energy drawn from the supply; ``solve_time_s`` is
Ipopt's time for the reserve's run (the minimum-time run is solved once, before)."""

REFERENCE_COLUMNS = ("track", "train", *PARETO_COLUMNS, "minimum_time_solve_s", "machine", "run_id")
"""The columns of ``ttobench_reference.csv``: a Pareto front's per track and train, the
minimum-time run's solve time, the machine each run ran on (:func:`machine_line`) and the
sweep's id of the run (its files are ``<work>/reserves/runs/<run_id>/``); a pair the rule
of :func:`can_run` excludes is one row with status ``excluded`` and the reason."""

MAX_RESERVE_PERCENT = 1000.0


# ---------------------------------------------------------------------- parsing
def parse_reserves(text: str, option: str = "--pareto") -> tuple[float, ...]:
    """Time reserves in percent from ``"0,5,10,20"``; an error names ``option``.

    Raises
    ------
    SettingsError
        An entry that is not a number in [0, 1000], a repeated one, or none at all.
    """
    out: list[float] = []
    for item in (p.strip().removesuffix("%").strip() for p in text.split(",")):
        try:
            value = float(item)
        except ValueError:
            raise SettingsError(f"{option} {text}: {item!r} is not a number of percent") from None
        if not (math.isfinite(value) and 0.0 <= value <= MAX_RESERVE_PERCENT):
            raise SettingsError(f"{option} {text}: {item} is outside 0-{MAX_RESERVE_PERCENT:g} %")
        if value in out:
            raise SettingsError(f"{option} {text}: {item} is given twice")
        out.append(value)
    return tuple(out)


@dataclass(frozen=True)
class TrainChoice:
    """A train of the table: a name or path as ``--train`` takes it, its wagon count and
    load (``None``: as in its file), at point fidelity."""

    name: str
    wagons: int | None = None
    load: str | None = None

    @property
    def label(self) -> str:
        """``name``, with ``:<wagons>`` where the count is set and ``:<load>`` where the load
        is (as :func:`parse_trains` reads it)."""
        if self.wagons is None:
            return self.name
        return f"{self.name}:{self.wagons}" + ("" if self.load is None else f":{self.load}")

    def load_train(self) -> Train:
        """The train, at point fidelity."""
        from rail_ocp.scenario.consist import load_consist

        return load_consist(self.name, wagons=self.wagons, load=self.load, fidelity="point")


def default_trains() -> tuple[TrainChoice, ...]:
    """The four TTOBench trains, and the class 232 with 20 loaded wagons."""
    from rail_ocp.scenario.ttobench_train import known_ttobench_trains

    return (*(TrainChoice(f"ttobench:{t}") for t in known_ttobench_trains()),
            TrainChoice("class232_freight", wagons=20, load="loaded"))  # fmt: skip


def parse_trains(text: str) -> tuple[TrainChoice, ...]:
    """Trains from ``"ttobench:NL_Intercity_VIRM6,class232_freight:20:loaded"``: a name or
    path, then optionally ``:<wagons>`` and after it ``:<load>``."""
    out = []
    for item in (p.strip() for p in text.split(",") if p.strip()):
        head, _, tail = item.rpartition(":")
        load = None
        if head and not tail.isdigit():
            name, _, count = head.rpartition(":")
            if name and count.isdigit():
                head, tail, load = name, count, tail
        out.append(TrainChoice(head, int(tail), load) if head and tail.isdigit() else TrainChoice(item))
    if not out:
        raise SettingsError(f"--trains {text!r}: no train given")
    return tuple(out)


def ttobench_tracks() -> tuple[str, ...]:
    """Every shipped TTOBench track, as ``ttobench:<ID>``."""
    from rail_ocp.scenario.ttobench import known_ttobench

    return tuple(f"ttobench:{t}" for t in known_ttobench())


# ---------------------------------------------------------------------- the Pareto front
@dataclass
class ParetoFront:
    """The minimum-time run, and one row (and, where it succeeded, one run) per reserve."""

    minimum: EcoResult
    table: pd.DataFrame
    runs: dict[float, EcoResult] = field(default_factory=dict)

    @property
    def failed(self) -> list[float]:
        """The reserves (percent) whose solve failed."""
        return [float(r) for r in self.table.loc[self.table["status"] != "ok", "reserve_percent"]]


def one_line(exc: BaseException) -> str:
    """An error as one line: a user's error as its message, anything else with its type."""
    lines = [ln for ln in str(exc).splitlines() if ln.strip()] or [""]
    return lines[-1] if isinstance(exc, RailOcpError) else f"{type(exc).__name__}: {lines[-1]}"


def _failed_row(
    reserve: float, minimum_s: float | None, message: str, status: str = "failed"
) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(PARETO_COLUMNS)
    row |= {"reserve_percent": reserve, "minimum_time_s": minimum_s, "status": status, "message": message}
    if minimum_s is not None:
        row["trip_time_limit_s"] = minimum_s * (1.0 + reserve / 100.0)
    return row


def _row(reserve: float, minimum_s: float, figures: Mapping[str, Any], drawn_kWh: float) -> dict[str, Any]:
    """A run's row: ``figures`` holds its summary's figures, ``drawn_kWh`` the traction energy drawn."""
    return {
        "reserve_percent": reserve,
        "minimum_time_s": minimum_s,
        "trip_time_limit_s": figures["trip_time_limit_s"],
        "trip_time_s": figures["trip_time_s"],
        "energy_kWh": figures["energy_kWh"],
        "regenerated_kWh": figures["regenerated_kWh"],
        "regenerated_share": figures["regenerated_kWh"] / drawn_kWh if drawn_kWh > 0 else None,
        "ipopt_iterations": figures["ipopt_iterations"],
        "ipopt_status": figures["ipopt_status"],
        "solve_time_s": figures["solve_time_s"],
        "status": "ok",
        "message": "",
    }


def pareto_front(
    model: TrainModel,
    settings: EcoSettings,
    reserves_percent: Sequence[float],
    output: IntegratorSettings | None = None,
) -> ParetoFront:
    """The energy-optimal runs at each time reserve over the minimum running time.

    Parameters
    ----------
    model
        The train on its route (as :func:`rail_ocp.ocp.eco.solve_eco` takes it).
    settings
        The grid and the solver, the same for every run.
    reserves_percent
        Time reserves in percent: the trip time of each run is ``(1 + r / 100)`` times the
        minimum running time, which is solved once.
    output
        The round trips' integrator settings.

    Returns
    -------
    ParetoFront
        A row per reserve (:data:`PARETO_COLUMNS`), in the order given; a reserve whose
        solve raised is a row with status ``failed`` and the error's one line.

    Raises
    ------
    RailOcpError
        When the minimum-time run fails: there is no front without it.
    """
    minimum = solve_eco(model, settings, minimum_time=True, output=output)
    minimum_s = float(minimum.summary["minimum_time_s"])
    rows, runs = [], {}
    for k, reserve in enumerate(reserves_percent, start=1):
        progress.report(k - 1, len(reserves_percent), "pareto", f"reserve {reserve:g} %")
        try:
            run = solve_eco(model, settings, trip_time_s=minimum_s * (1.0 + reserve / 100.0), output=output)
        except Exception as exc:  # a failed reserve is a row; the front goes on
            log.warning("time reserve %g %%: %s", reserve, one_line(exc))
            rows.append(_failed_row(reserve, minimum_s, one_line(exc)))
            continue
        runs[float(reserve)] = run
        rows.append(_row(reserve, minimum_s, run.summary, run.summary["energy_balance_kWh"]["drawn_kWh"]))
    progress.report(len(reserves_percent), len(reserves_percent), "pareto")
    return ParetoFront(minimum, pd.DataFrame(rows, columns=list(PARETO_COLUMNS)), runs)


# ---------------------------------------------------------------------- which train runs where
def _top_speed_mps(train: Train) -> float:
    """The file's top speed, or else the motors' no-load speed at the top voltage."""
    if train.limits is not None:
        return train.limits.speed_max_mps
    return min(
        train.voltage_max_V * 0.5 * m.wheel_diameter_m / (m.back_emf_V_per_rad_per_s * m.gear_ratio)
        for m in train.motors
    )


def _starting_force_N(train: Train) -> float:
    """The tractive force at standstill: the file's, or every motor at its current limit (Eq. 7)."""
    if train.limits is not None:
        return train.limits.traction_force_max_N
    current_A = np.inf if train.current_max_A is None else train.current_max_A
    return float(
        sum(2.0 * m.torque_Nm_per_A * m.count / (0.5 * m.wheel_diameter_m) * current_A for m in train.motors)
    )


def _length_m(train: Train) -> float | None:
    if train.limits is not None and train.limits.length_m:
        return train.limits.length_m
    length = sum(v.length_m for v in train.vehicles)
    return length if length > 0 else None


RULE = (
    "A train runs a track when (1) its top speed reaches the track's lowest speed limit "
    "(otherwise no limit of the track binds it, and the speed-limit variants of the "
    "synthetic line are all the same run); (2) its tractive force at standstill exceeds its "
    "Davis constant term plus gravity on the steepest uphill gradient of the track, so that "
    "it can restart anywhere on the line, for example after a stop at a signal; (3) it is "
    "shorter than the shortest distance between two stops of the track (a length the file "
    "does not give is not checked). Top speed: the train file's, or for a train without one "
    "the motors' no-load speed at the top voltage; force at standstill: the file's, or every "
    "motor at its current limit (Eq. 7); mass: the static mass. TTOBench pairs no trains "
    "with tracks."
)
"""The rule of :func:`can_run`, as the report states it."""


def can_run(train: Train, route: Route) -> tuple[bool, str]:
    """Whether ``train`` can run ``route`` by the rule :data:`RULE`, and why not.

    Returns
    -------
    tuple[bool, str]
        ``(True, "")``, or ``(False, reason)`` naming the first rule broken and its numbers.
    """
    top = _top_speed_mps(train)
    lowest = route.min_speed_limit_mps
    if top < lowest - 1e-9:
        return False, (
            f"top speed {top * 3.6:.0f} km/h below the track's lowest speed limit {lowest * 3.6:.0f} km/h"
        )
    steepest = max((g for _, g in route.gradients), default=0.0)
    mass = train.limits.static_mass_kg if train.limits is not None else train.mass_kg
    needed = sum(v.davis_a_N for v in train.vehicles) + mass * train.gravity_mps2 * max(steepest, 0.0)
    have = _starting_force_N(train)
    if have <= needed:
        return False, (
            f"cannot restart on the steepest uphill gradient, {steepest * 1e3:.1f} ‰: needs "
            f"{needed / 1e3:.0f} kN, has {have / 1e3:.0f} kN"
        )
    length = _length_m(train)
    stops = sorted({0.0, route.length_m, *route.stops_m})
    shortest = float(np.min(np.diff(stops)))
    if length is not None and length >= shortest:
        return False, f"{length:.0f} m long, the track's stops are as close as {shortest:.0f} m"
    return True, ""


# ---------------------------------------------------------------------- the reference table
def machine() -> dict[str, Any]:
    """The machine this process runs on: CPU model, cores, host, Python, CasADi, NumPy, the OS."""
    import casadi
    import psutil

    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "physical_cores": psutil.cpu_count(logical=False),
        "logical_cpus": psutil.cpu_count(logical=True),
        "host": platform.node(),
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "os": f"{platform.system()} {platform.release()}",
    }


@functools.cache
def machine_line() -> str:
    """:func:`machine` as one line (computed once per process)."""
    m = machine()
    return (
        f"{m['cpu']}, {m['physical_cores']} cores ({m['logical_cpus']} logical), host {m['host']}, "
        f"Python {m['python']}, CasADi {m['casadi']}, NumPy {m['numpy']}, {m['os']}"
    )


def code_version() -> dict[str, str]:
    """The git commit of the imported rail_ocp, and the files of ``rail_ocp/`` that differ
    from it (``"unknown"`` outside a git checkout)."""
    where = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", *args], capture_output=True, text=True, cwd=where, check=True)
        except (OSError, subprocess.CalledProcessError):
            return None
        return done.stdout

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--", "rail_ocp") or ""
    return {
        "commit": "unknown" if commit is None else commit.strip(),
        "changed": " ".join(ln[3:] for ln in status.splitlines() if ln.strip()),
    }


@dataclass(frozen=True)
class Pair:
    """A track and a train of the table, and whether it runs.

    Attributes
    ----------
    track
        The route as ``--route`` takes it.
    choice
        The train.
    status
        ``"run"``, ``"excluded"`` (by :func:`can_run`) or ``"failed"`` (the track or the
        train does not load).
    message
        Why it does not run (``""`` when it does).
    """

    track: str
    choice: TrainChoice
    status: str
    message: str = ""

    @property
    def track_label(self) -> str:
        """The track's name in the table (``ttobench:`` dropped)."""
        return self.track.removeprefix("ttobench:")


def check_pairs(tracks: Sequence[str], trains: Sequence[TrainChoice]) -> list[Pair]:
    """Every track with every train, in that order, with the verdict of :func:`can_run`."""
    from rail_ocp.scenario import load_route

    pairs = []
    for track in tracks:
        for choice in trains:
            try:
                runs, reason = can_run(choice.load_train(), load_route(track))
            except Exception as exc:  # a track or train that does not load is rows saying why
                pairs.append(Pair(track, choice, "failed", one_line(exc)))
                continue
            pairs.append(Pair(track, choice, "run" if runs else "excluded", reason))
    return pairs


def _message(row: Mapping[str, Any]) -> str:
    error = row.get("error")
    return "" if error is None or (isinstance(error, float) and math.isnan(error)) else str(error)


def reference_frame(
    pairs: Sequence[Pair],
    reserves_percent: Sequence[float],
    minimum: Mapping[int, Mapping[str, Any]],
    runs: Mapping[tuple[int, float], Mapping[str, Any]],
) -> pd.DataFrame:
    """The table's rows (:data:`REFERENCE_COLUMNS`) from the rows of the runs.

    Parameters
    ----------
    pairs
        The tracks and trains (:func:`check_pairs`), in the table's order.
    reserves_percent
        The time reserves, in the table's order.
    minimum
        By the index of a pair that runs: the row of its minimum-time run, as the sweep
        gives it (``status``, ``error``, ``minimum_time_s``, ``solve_time_s``, ``machine``).
    runs
        By ``(pair index, reserve)``: the row of the energy-optimal run at that reserve
        (a pair whose minimum-time run failed has none), with the summary's figures
        flattened as the sweep flattens them (``energy_balance_kWh.drawn_kWh``).

    Returns
    -------
    pandas.DataFrame
        A row per pair and reserve; an excluded pair is one row (status ``excluded``, the
        reason in ``message``), a run that failed a row with status ``failed`` and its
        one-line message.
    """
    rows: list[dict[str, Any]] = []
    for k, pair in enumerate(pairs):
        head = {"track": pair.track_label, "train": pair.choice.label}
        if pair.status == "excluded":
            rows.append(head | _failed_row(math.nan, None, pair.message, status="excluded"))
            continue
        if pair.status == "failed":
            rows += [head | _failed_row(r, None, pair.message) for r in reserves_percent]
            continue
        least = minimum[k]
        if least["status"] != "ok":
            message = f"minimum-time run: {_message(least)}"
            rows += [head | _failed_row(r, None, message) | {"machine": least.get("machine")}
                     for r in reserves_percent]  # fmt: skip
            continue
        minimum_s = float(least["minimum_time_s"])
        for r in reserves_percent:
            run = runs[(k, r)]
            if run["status"] == "ok":
                row = _row(r, minimum_s, run, run["energy_balance_kWh.drawn_kWh"])
                row["ipopt_iterations"] = int(row["ipopt_iterations"])
            else:
                row = _failed_row(r, minimum_s, _message(run))
            extra = {"minimum_time_solve_s": least["solve_time_s"], "machine": run.get("machine"),
                     "run_id": run.get("id")}  # fmt: skip
            rows.append(head | row | extra)
    return pd.DataFrame(rows, columns=list(REFERENCE_COLUMNS))


@dataclass
class ReferenceTable:
    """The rows (:data:`REFERENCE_COLUMNS`) and how they were computed.

    Attributes
    ----------
    frame
        The rows.
    settings
        The eco runs' settings.
    reserves_percent
        The time reserves.
    wall_time_s
        The study's wall time (runs resumed from ``work`` took none of it).
    workers
        Where the runs ran (``"2 Dask workers (local cluster)"``).
    started_utc
        When the study started.
    trains
        What :func:`can_run` read of each train (:func:`train_facts`).
    load_average
        The driver machine's load averages (1, 5, 15 min) before and after the runs.
    resumed
        Runs taken from ``work`` as done by an earlier study.
    work
        The folder of the runs (``""``: none, nothing kept).
    """

    frame: pd.DataFrame
    settings: EcoSettings
    reserves_percent: tuple[float, ...]
    wall_time_s: float
    workers: str
    started_utc: str
    trains: list[dict[str, Any]] = field(default_factory=list)
    load_average: dict[str, list[float]] = field(default_factory=dict)
    resumed: int = 0
    work: str = ""


def train_facts(trains: Sequence[TrainChoice]) -> list[dict[str, Any]]:
    """What the rule of :func:`can_run` reads of each train (a train that does not load is left out)."""
    facts = []
    for choice in trains:
        try:
            train = choice.load_train()
        except Exception as exc:  # its rows say why already
            log.info("train %s: %s", choice.label, one_line(exc))
            continue
        facts.append({
            "train": choice.label,
            "mass_t": (train.limits.static_mass_kg if train.limits is not None else train.mass_kg) / 1e3,
            "top_speed_kmh": _top_speed_mps(train) * 3.6,
            "starting_force_kN": _starting_force_N(train) / 1e3,
            "length_m": _length_m(train),
        })  # fmt: skip
    return facts


def _cell(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return format(value, spec)


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]], align: str) -> str:
    from rail_ocp.reports.reproduce import _table

    return _table(list(header), [list(r) for r in rows], align)


def _results_markdown(frame: pd.DataFrame) -> str:
    header = ("Track", "Train", "Reserve", "Minimum time [s]", "Trip time [s]", "Energy [kWh]",
              "Regenerated", "Iterations", "Solve [s]", "Status")  # fmt: skip
    rows = []
    for r in frame.itertuples(index=False):
        share = (
            None if r.regenerated_share is None or pd.isna(r.regenerated_share) else 100 * r.regenerated_share
        )
        status = "ok" if r.status == "ok" else f"{r.status}: {r.message}"
        rows.append((r.track, r.train, f"{r.reserve_percent:g} %", _cell(r.minimum_time_s, ".1f"),
                     _cell(r.trip_time_s, ".1f"), _cell(r.energy_kWh, ".2f"),
                     "–" if share is None else f"{share:.1f} %", _cell(r.ipopt_iterations, ".0f"),
                     _cell(r.solve_time_s, ".2f"), status))  # fmt: skip
    return _markdown(header, rows, "llrrrrrrrl") if rows else "(none)"


def _trains_markdown(trains: list[dict[str, Any]]) -> str:
    header = ("Train", "Mass [t]", "Top speed [km/h]", "Force at standstill [kN]", "Length [m]")
    rows = [
        (f["train"], f"{f['mass_t']:.0f}", f"{f['top_speed_kmh']:.0f}", f"{f['starting_force_kN']:.0f}",
         _cell(f["length_m"], ".0f"))
        for f in trains
    ]  # fmt: skip
    return _markdown(header, rows, "lrrrr") if rows else "(none)"


def write_reference(table: ReferenceTable, out_dir: Path, command: str) -> list[Path]:
    """``ttobench_reference.csv`` and ``ttobench_reference.md`` into ``out_dir`` (a result
    set's staging folder); ``command`` is the command line the report names."""
    frame = table.frame
    ran = frame[frame["status"] != "excluded"]
    excluded = frame[frame["status"] == "excluded"]
    failed = ran[ran["status"] != "ok"]
    s = table.settings
    machines = [str(m) for m in dict.fromkeys(frame["machine"].dropna())] or [machine_line()]
    code = code_version()
    load = table.load_average

    def loads(when: str) -> str:
        return " / ".join(f"{x:.2f}" for x in load.get(when, [])) or "unknown"

    fields = {
        "command": command,
        "started_utc": table.started_utc,
        "machine": "; ".join(machines),
        "load_before": loads("before"),
        "load_after": loads("after"),
        "commit": code["commit"] + (f" (with changes to {code['changed']})" if code["changed"] else ""),
        "workers": table.workers,
        "wall_time_s": table.wall_time_s,
        "resumed": table.resumed,
        "work": table.work or "(none)",
        "reserves": ", ".join(f"{r:g} %" for r in table.reserves_percent),
        "settings": ", ".join(f"{k} = {v}" for k, v in _settings_items(s)),
        "rule": RULE,
        "pairs_run": ran[["track", "train"]].drop_duplicates().shape[0],
        "pairs_excluded": len(excluded),
        "runs_ok": int((ran["status"] == "ok").sum()),
        "runs_failed": len(failed),
        "results_table": _results_markdown(ran),
        "trains_table": _trains_markdown(table.trains),
        "excluded_table": _markdown(
            ("Track", "Train", "Why not"),
            [(r.track, r.train, r.message) for r in excluded.itertuples(index=False)],
            "lll",
        )
        if len(excluded)
        else "(none)",
    }
    csv = write_csv(frame, out_dir / "ttobench_reference.csv")
    text = render_template("ttobench_reference.md", fields)
    md = write_atomic(out_dir / "ttobench_reference.md", lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return [csv, md]


def _settings_items(settings: EcoSettings) -> list[tuple[str, Any]]:
    """The settings' fields that are numbers or names, for the report."""
    items = getattr(settings, "__dataclass_fields__", {})
    return [(k, getattr(settings, k)) for k in items if isinstance(getattr(settings, k), int | float | str)]
