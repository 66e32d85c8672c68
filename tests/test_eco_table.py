"""The TTOBench reference table (``railocp eco-table``) as a study on the sweep: two tracks
and two trains on a real local Dask cluster of two workers (issues #17, #18).

The tracks are short TTOBench files written here: a level 2 km line at 100 km/h, which
both trains run, and a 1.5 km line at 60 km/h with 900 m of a 150 permil descent and 150 m
of an 80 permil climb: the rule excludes the VIRM6 (it cannot restart on the climb), and
the FLIRT cannot hold the speed limit on the descent (its minimum-time NLP is infeasible)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

import rail_ocp
from rail_ocp.cli import app
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.eco import EcoSettings, solve_eco
from rail_ocp.reports.eco_table import REFERENCE_COLUMNS, RULE, TrainChoice
from rail_ocp.scenario import load_route
from rail_ocp.sweep.eco_table import reference_study

pytest.importorskip("distributed")

VIRM6, FLIRT = "ttobench:NL_Intercity_VIRM6", "ttobench:CH_Stadler_FLIRT_TPF"
TRAINS = (TrainChoice(VIRM6), TrainChoice(FLIRT))
RESERVES = (10.0, 20.0)
FIGURES = (
    "trip_time_limit_s",
    "trip_time_s",
    "energy_kWh",
    "regenerated_kWh",
    "ipopt_iterations",
    "ipopt_status",
)


def _track(path, limit_kmh, stops_m, gradients):
    doc = {
        "metadata": {"id": path.stem, "library version": "TTOBench v1.5"},
        "stops": {"unit": "m", "values": list(stops_m)},
        "speed limits": {"units": {"position": "m", "velocity": "km/h"}, "values": [[0.0, limit_kmh]]},
        "gradients": {"units": {"position": "m", "slope": "permil"}, "values": [list(g) for g in gradients]},
    }
    path.write_text(json.dumps(doc))
    return str(path)


@pytest.fixture(scope="module")
def tracks(tmp_path_factory):
    where = tmp_path_factory.mktemp("tracks")
    level = _track(where / "level.json", 100, (0.0, 2000.0), [(0.0, 0.0)])
    gradients = [(0.0, 0.0), (300.0, -150.0), (1200.0, 0.0), (1250.0, 80.0), (1400.0, 0.0)]
    descent = _track(where / "descent.json", 60, (0.0, 1500.0), gradients)
    return level, descent


@pytest.fixture(scope="module")
def client(dask_client):
    return dask_client


@pytest.fixture(scope="module")
def study(client, tracks, tmp_path_factory):
    work = tmp_path_factory.mktemp("work")
    return work, reference_study(tracks, TRAINS, RESERVES, work=work, client=client)


def test_rows_in_the_tables_order_equal_serial_solve_eco_runs(study, tracks, client):
    _, table = study
    frame = table.frame
    level, descent = tracks
    expected = [(level, VIRM6, r) for r in RESERVES] + [(level, FLIRT, r) for r in RESERVES]
    expected += [(descent, VIRM6, math.nan)] + [(descent, FLIRT, r) for r in RESERVES]
    got = list(zip(frame["track"], frame["train"], frame["reserve_percent"], strict=True))
    assert [(t, n) for t, n, _ in got] == [(t, n) for t, n, _ in expected]
    assert [r for *_, r in got if not math.isnan(r)] == [r for *_, r in expected if not math.isnan(r)]
    ok = frame[frame["status"] == "ok"]
    assert len(ok) == 4
    for name in (VIRM6, FLIRT):
        model = TrainModel(TrainChoice(name).load_train(), load_route(level), ModelOptions(yaw=False))
        least = solve_eco(model, EcoSettings(), minimum_time=True).summary["minimum_time_s"]
        for r in RESERVES:
            ref = solve_eco(model, EcoSettings(), trip_time_s=least * (1.0 + r / 100.0)).summary
            (row,) = ok[(ok["train"] == name) & (ok["reserve_percent"] == r)].itertuples(index=False)
            assert row.minimum_time_s == least
            for key in FIGURES:
                assert getattr(row, key) == ref[key], (name, r, key)
            assert row.regenerated_share == ref["regenerated_kWh"] / ref["energy_balance_kWh"]["drawn_kWh"]
            assert 0.0 < row.regenerated_share < 1.0
    # more time, less energy
    for name in (VIRM6, FLIRT):
        e = ok[ok["train"] == name].set_index("reserve_percent")["energy_kWh"]
        assert e[20.0] < e[10.0]
    assert ok["machine"].str.contains("cores").all()
    assert "2 Dask worker(s) (local cluster)" == table.workers


def test_excluded_and_failing_pairs_are_recorded(study, tracks):
    work, table = study
    descent = tracks[1]
    frame = table.frame.set_index(["track", "train"])
    excluded = frame.loc[(descent, VIRM6)]
    assert excluded["status"] == "excluded"
    assert excluded["message"] == (
        "cannot restart on the steepest uphill gradient, 80.0 ‰: needs 295 kN, has 214 kN"
    )
    failed = frame.loc[(descent, FLIRT)]
    assert list(failed["status"]) == ["failed", "failed"]
    assert list(failed["reserve_percent"]) == list(RESERVES)
    (message,) = set(failed["message"])
    assert message.startswith("minimum-time run: InverseError: Ipopt did not converge on descent")
    assert "\n" not in message
    assert len(list((work / "minimum_time" / "runs").glob("*/error.json"))) == 1
    assert len(list((work / "minimum_time" / "runs").glob("*/summary.json"))) == 2
    # the failed pair has no runs at the reserves: 2 pairs x 2 reserves
    assert len(list((work / "reserves" / "runs").glob("*/summary.json"))) == 4


def test_rerun_skips_the_finished_runs(study, tracks, client):
    work, first = study
    stamps = {p: p.stat().st_mtime_ns for p in work.glob("*/runs/*/summary.json")}
    assert len(stamps) == 6
    again = reference_study(tracks, TRAINS, RESERVES, work=work, client=client)
    assert {p: p.stat().st_mtime_ns for p in work.glob("*/runs/*/summary.json")} == stamps
    assert again.resumed == 6  # the failed minimum-time run is run again
    pd.testing.assert_frame_equal(again.frame, first.frame)


def test_cli_writes_the_table_with_machine_commit_and_the_pairs_left_out(study, tracks, tmp_path):
    """The command on the study's work folder (so that only the failed run is solved again),
    with a track that does not load."""
    work, first = study
    out = tmp_path / "eco"
    args = ["eco-table", "--tracks", ",".join([*tracks, "ttobench:no_such_track"]),
            "--trains", f"{VIRM6},{FLIRT}", "--reserves", "10,20", "--workers", "2",
            "--work", str(work), "--out", str(out), "--quiet"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    frame = pd.read_csv(out / "ttobench_reference.csv")
    assert list(frame.columns) == list(REFERENCE_COLUMNS)
    pd.testing.assert_series_equal(frame["energy_kWh"].iloc[:7], first.frame["energy_kWh"], check_dtype=False)
    missing = frame[frame["track"] == "no_such_track"]
    assert (
        list(missing["status"]) == ["failed"] * 4
        and missing["message"].str.contains("unknown TTOBench track").all()
    )
    md = (out / "ttobench_reference.md").read_text()
    assert md.startswith("# ") and "Generated by `railocp eco-table" in md
    header = "| Track | Train | Reserve | Minimum time [s] | Trip time [s] | Energy [kWh] |"
    assert header in md
    for energy in first.frame["energy_kWh"].dropna():
        assert f"{energy:.2f}" in md
    assert f"| {tracks[1]} | ttobench:NL_Intercity_VIRM6 | cannot restart on the steepest" in md
    assert RULE in md and "cores" in md and "load average" in md
    assert "6 run(s) were taken as done" in md
    summary = json.loads((out / "ttobench_reference.json").read_text())
    assert summary["resumed_runs"] == 6 and summary["failed"] == 2 + 4
    repo = Path(rail_ocp.__file__).resolve().parents[1]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True)
    assert f"at commit {head.stdout.strip()}" in md
    assert "| ttobench:NL_Intercity_VIRM6 | 391 | 140 | 214 | – |" in md
