"""The sweep on a real local Dask cluster of two worker processes (issue #18).

The scenarios are point-mass trains on the test route (a run takes well under a second),
so that the module takes some tens of seconds with the cluster's start."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reports.export import summary
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.simulate.integrate import FeedbackSettings, simulate_feedback
from rail_ocp.sweep import SpecError, load_spec, parse_spec, run

distributed = pytest.importorskip("distributed")

FEEDBACK_SPEC = """
[sweep]
command = "feedback"
route = "test"
train = "br232_gondola"
fidelity = "point"

[grid]
gain = [300.0, -5.0, 800.0]
"train mass [kg]" = [9.0, 12.0]
"""

FORWARD_SPEC = """
[sweep]
command = "forward"
fidelity = "point"

[grid]
voltage = [5.0, 5.3, 5.6, 5.9]
"train mass [kg]" = [9.0, 10.0, 11.0, 12.0]
"""


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    with cluster, distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def swept(client, tmp_path_factory):
    """The feedback sweep, run once into a directory of the module."""
    out = tmp_path_factory.mktemp("sweep")
    spec_path = out / "fb.toml"
    spec_path.write_text(FEEDBACK_SPEC)
    return out, spec_path, run(spec_path, client=client, out=out / "results")


def _missing_as_none(frame: pd.DataFrame) -> pd.DataFrame:
    """Missing values as ``None`` (Parquet gives ``None`` where pandas built ``NaN``)."""
    return frame.astype(object).where(frame.notna(), None)


def _serial(gain: float, mass_kg: float) -> dict:
    """The same scenario without the sweep: the model, the parameter vector, the run."""
    model = TrainModel(
        load_consist("br232_gondola", fidelity="point"), load_route("test"), ModelOptions(yaw=False)
    )
    p = model.parameter_vector(**{"train mass [kg]": mass_kg})
    return summary(simulate_feedback(model, FeedbackSettings(gain_V_per_mps=gain), p=p))


def test_rows_equal_serial_runs_value_for_value(swept, client):
    _, _, frame = swept
    # the spec's order: the grid's product, the last axis fastest
    assert list(zip(frame["gain"], frame["train mass [kg]"], strict=True)) == [
        (g, m) for g in (300.0, -5.0, 800.0) for m in (9.0, 12.0)
    ]
    ok = frame[frame["status"] == "ok"]
    assert len(ok) == 4
    for _, row in ok.iterrows():
        ref = _serial(row["gain"], row["train mass [kg]"])
        for key in ("journey_time_s", "energy_J", "max_speed_mps", "max_voltage_V", "curve_min_speed_mps"):
            assert row[key] == ref[key], key
        flat1 = next(s for s in ref["sections"] if s["section"] == "flat1")
        assert row["flat1.steady_voltage_V"] == flat1["steady_voltage_V"]
    # the mass reached the model: the heavier train needs more energy at the same gain
    e = ok.set_index(["gain", "train mass [kg]"])["energy_J"]
    assert e[(300.0, 12.0)] > e[(300.0, 9.0)]
    # run by the cluster's workers, and the model built at most once on each
    workers = set(client.scheduler_info()["workers"])
    assert set(frame["worker"]) <= workers
    assert (~frame["model_cached"].astype(bool)).sum() <= len(workers)


def test_failing_scenario_recorded_and_the_others_finish(swept):
    out, _, frame = swept
    failed = frame[frame["status"] == "failed"]
    assert list(failed["gain"]) == [-5.0, -5.0]
    assert all(
        e == "SettingsError: FeedbackSettings.gain_V_per_mps: expected a finite number > 0, got -5.0"
        for e in failed["error"]
    )
    assert frame.loc[frame["status"] == "ok", "error"].isna().all()
    on_disk = pd.read_parquet(out / "results" / "results.parquet")
    pd.testing.assert_frame_equal(_missing_as_none(on_disk), _missing_as_none(frame))
    csv = pd.read_csv(out / "results" / "results.csv")
    assert list(csv["status"]) == list(frame["status"])
    for rid, status in zip(frame["id"], frame["status"], strict=True):
        done = (out / "results" / "runs" / rid / "summary.json").exists()
        assert done == (status == "ok")


def test_rerun_skips_the_finished_runs(swept, client):
    out, spec_path, first = swept
    runs = out / "results" / "runs"
    stamps = {p.parent.name: p.stat().st_mtime_ns for p in runs.glob("*/summary.json")}
    errors = {p.parent.name: p.stat().st_mtime_ns for p in runs.glob("*/error.json")}
    again = run(spec_path, client=client, out=out / "results")
    assert {p.parent.name: p.stat().st_mtime_ns for p in runs.glob("*/summary.json")} == stamps
    # the failed ones are run again
    assert all(p.stat().st_mtime_ns > errors[p.parent.name] for p in runs.glob("*/error.json"))
    timings = ["model_s", "run_s", "model_cached", "worker"]
    pd.testing.assert_frame_equal(
        _missing_as_none(again.drop(columns=timings)), _missing_as_none(first.drop(columns=timings))
    )


def test_same_spec_gives_the_same_ids(swept):
    _, spec_path, frame = swept
    ids = [s.id for s in load_spec(spec_path).scenarios()]
    assert ids == list(frame["id"])
    assert len(set(ids)) == len(ids)
    other = parse_spec(
        {"sweep": {"command": "feedback", "fidelity": "point", "sigma": 7.0}, "grid": {"gain": [300.0]}}
    )
    assert other.scenarios()[0].id not in ids  # another default is another scenario


def test_killed_sweep_resumes(tmp_path, client):
    spec_path = tmp_path / "fw.toml"
    spec_path.write_text(FORWARD_SPEC)
    out = tmp_path / "results"
    runs = out / "runs"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rail_ocp.cli",
            "sweep",
            str(spec_path),
            "--workers",
            "1",
            "--out",
            str(out),
            "-q",
        ],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list(runs.glob("*/summary.json"))) < 3 and time.monotonic() < deadline:
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its cluster and its worker
        proc.wait()
    before = {p.parent.name: p.stat().st_mtime_ns for p in runs.glob("*/summary.json")}
    assert 3 <= len(before) < 16
    assert not (out / "results.parquet").exists()
    frame = run(spec_path, client=client, out=out)
    assert (frame["status"] == "ok").all() and len(frame) == 16
    after = {p.parent.name: p.stat().st_mtime_ns for p in runs.glob("*/summary.json")}
    assert {k: after[k] for k in before} == before  # the finished runs were not run again
    assert set(after) == set(frame["id"])
    ran_now = frame[~frame["id"].isin(before)]
    assert len(ran_now) == 16 - len(before)
    assert set(ran_now["worker"]) <= set(client.scheduler_info()["workers"])


def test_cases_come_first_then_the_grid_and_no_axes_is_one_scenario():
    spec = parse_spec(
        {
            "sweep": {"command": "feedback", "sigma": 7.0},
            "cases": [{"gain": 50.0, "wagons": 2}],
            "grid": {"gain": [100.0, 200.0], "fidelity": ["point", "vehicle"]},
        }
    )
    got = [s.settings for s in spec.scenarios()]
    assert got == [{"sigma": 7.0, "gain": 50.0, "wagons": 2}] + [
        {"sigma": 7.0, "gain": g, "fidelity": f} for g in (100.0, 200.0) for f in ("point", "vehicle")
    ]
    assert spec.axes == ["gain", "wagons", "fidelity"]
    alone = parse_spec({"sweep": {"command": "forward", "voltage": 5.0}}).scenarios()
    assert [s.settings for s in alone] == [{"voltage": 5.0}]


def test_random_samples_are_seeded_and_in_range():
    data = {
        "sweep": {"command": "feedback"},
        "grid": {"gain": [200.0, 500.0]},
        "random": {
            "seed": 3,
            "samples": 4,
            "train mass [kg]": {"distribution": "uniform", "low": 9.0, "high": 12.0},
            "profile": {"distribution": "choice", "values": ["exponential", "ramp"]},
        },
    }
    a, b = parse_spec(data).scenarios(), parse_spec(data).scenarios()
    assert [s.settings for s in a] == [s.settings for s in b]
    assert len(a) == 8 and [s.settings["gain"] for s in a] == [200.0] * 4 + [500.0] * 4
    masses = [s.settings["train mass [kg]"] for s in a[:4]]
    assert all(9.0 <= m <= 12.0 for m in masses) and len(set(masses)) == 4
    assert masses == [s.settings["train mass [kg]"] for s in a[4:]]  # the same draws per grid point
    data["random"]["seed"] = 4
    assert [s.settings for s in parse_spec(data).scenarios()] != [s.settings for s in a]


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"sweep": {"command": "fly"}}, "sweep.command"),
        ({"sweep": {"command": "feedback"}, "grid": {"gian": [1.0]}}, "grid.gian[0]"),
        ({"sweep": {"command": "feedback"}, "grid": {"gain": ["high"]}}, "grid.gain[0]"),
        ({"sweep": {"command": "forward"}, "grid": {"gain": [100.0]}}, "grid.gain[0]"),
        ({"sweep": {"command": "feedback"}, "grid": {"gain": []}}, "grid.gain"),
        ({"sweep": {"command": "feedback"}, "cases": [{"wagons": 1.5}]}, "cases[0].wagons"),
        ({"sweep": {"command": "feedback", "trip_time": 60.0}}, "sweep.trip_time"),
        (
            {
                "sweep": {"command": "feedback"},
                "random": {"seed": 1, "samples": 2, "gain": {"distribution": "beta"}},
            },
            "random.gain",
        ),
    ],
)
def test_bad_spec_is_one_line_naming_file_and_field(data, field, tmp_path):
    with pytest.raises(SpecError) as err:
        parse_spec(data, tmp_path / "s.toml")
    assert str(err.value).startswith(f"{tmp_path / 's.toml'}: field '{field}':")
    assert "\n" not in str(err.value)


def test_cli_bad_spec_exits_1(tmp_path):
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\ncommand = "feedback"\n[grid]\ngian = [1.0]\n')
    res = CliRunner().invoke(app, ["sweep", str(bad)])
    assert res.exit_code == 1
    assert "field 'grid.gian[0]'" in res.output and len(res.output.strip().splitlines()) == 1


def test_unknown_parameter_fails_its_scenario_only():
    from rail_ocp.sweep.commands import execute

    res = execute("forward", {"fidelity": "point", "loco.carbody mass [kg]": 3.0})
    assert res["status"] == "failed"
    assert res["error"].startswith("SettingsError: no model parameter 'loco.carbody mass [kg]' in train")
    res = execute("forward", {"fidelity": "point", "loco.motor* L [H]": 2e-3})
    assert res["status"] == "ok"


def test_plot_lines_for_one_axis_and_a_heat_map_for_two(tmp_path):
    from rail_ocp.sweep.plot import plot_results

    spec = parse_spec(
        {
            "sweep": {"command": "stability", "plot": {"contours": {"critical_gain_V_per_mps": [500.0]}}},
            "grid": {"gain": [100.0, 200.0, 400.0], "loco.motor* L [H]": [1e-3, 1e-2]},
        }
    )
    frame = pd.DataFrame(
        [
            {"gain": g, "loco.motor* L [H]": L, "status": "ok", "critical_gain_V_per_mps": 1e3 * g * L}
            for g in (100.0, 200.0, 400.0)
            for L in (1e-3, 1e-2)
        ]
    )
    heat = plot_results(frame, spec, tmp_path / "two")
    assert [p.name for p in heat] == ["critical_gain_V_per_mps.png"] and heat[0].stat().st_size > 0
    one = parse_spec({"sweep": {"command": "stability"}, "grid": {"gain": [100.0, 200.0, 400.0]}})
    lines = plot_results(frame[frame["loco.motor* L [H]"] == 1e-3], one, tmp_path / "one")
    assert [p.name for p in lines] == ["critical_gain_V_per_mps.png"]
    # gain_margin is none of these results' columns: no figure of it
    assert not (tmp_path / "two" / "gain_margin.png").exists()
