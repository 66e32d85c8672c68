"""The sweep on a real local Dask cluster of two worker processes (issue #18).

The scenarios are point-mass trains on the test route (a run takes well under a second),
so that the module takes some tens of seconds with the cluster's start."""

from __future__ import annotations

import importlib
import os
import re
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
def client(dask_client):
    return dask_client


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


def test_batched_tasks_give_the_rows_a_task_per_scenario_gives(swept, client, tmp_path, monkeypatch):
    # a simulation's scenarios go to the workers several per task (bench/bench_sweep.py: 200
    # runs in 37 tasks on 2 workers); here forced to 3, 1, 1, 1 per task on the 6 scenarios, the
    # first task holding a failing one: the rows must be the one-per-task sweep's, value for value
    sweep_run = importlib.import_module("rail_ocp.sweep.run")  # the package's ``run`` is the function
    spec = load_spec(swept[1])
    scenarios = spec.scenarios()
    assert [len(t) for t in sweep_run.tasks(scenarios, set(), 2)] == [1] * 6  # too few to batch
    monkeypatch.setattr(sweep_run, "TASKS_PER_WORKER", 1)
    batches = sweep_run.tasks(scenarios, set(), 2)
    assert [[s.id for s in t] for t in batches] == [[s.id for s in scenarios[:3]]] + [
        [s.id] for s in scenarios[3:]
    ]
    grouped = sweep_run.tasks(scenarios, {scenarios[0].id}, 2)  # one of a minimum-time group: alone
    assert [len(t) for t in grouped] == [1, 2, 1, 1, 1]
    frame = run(spec, client=client, out=tmp_path)
    columns = [c for c in swept[2].columns if c not in ("model_s", "model_cached", "run_s", "worker")]
    pd.testing.assert_frame_equal(_missing_as_none(frame[columns]), _missing_as_none(swept[2][columns]))
    assert list(frame["status"]) == ["ok", "ok", "failed", "failed", "ok", "ok"]
    for rid, status in zip(frame["id"], frame["status"], strict=True):
        assert (tmp_path / "runs" / rid / "summary.json").exists() == (status == "ok")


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


# --------------------------------------------------------------------------- eco

SHORT_LINE = """
[route]
name = "short"

[[sections]]
name = "level"
length_m = 1500.0

[[speed_limits]]
position_m = 0.0
speed_mps = 20.0

[finish]
body = "front"
"""

ECO_TRAIN = "ttobench:NL_Intercity_VIRM6"
ECO_INTERVAL_M = 50.0  # coarse: the plumbing, not the optimum's accuracy
ECO_TRIP_TIMES_S = (150.0, 40.0, 200.0)  # 40 s is below the minimum running time (about 112 s)
# Figures that do not depend on the machine's speed (the timings do).
ECO_FIGURES = (
    "energy_kWh",
    "trip_time_s",
    "regenerated_kWh",
    "ipopt_status",
    "ipopt_iterations",
    "flat_out_time_s",
    "trip_time_limit_s",
    "nlp_intervals",
    "energy_balance_kWh",
    "roundtrip",
)


@pytest.fixture(scope="module")
def short_line(tmp_path_factory):
    path = tmp_path_factory.mktemp("route") / "short.toml"
    path.write_text(SHORT_LINE)
    return path


@pytest.fixture(scope="module")
def eco_swept(client, short_line, tmp_path_factory):
    out = tmp_path_factory.mktemp("eco")
    spec = parse_spec(
        {
            "sweep": {
                "command": "eco",
                "route": str(short_line),
                "train": ECO_TRAIN,
                "fidelity": "point",
                "interval": ECO_INTERVAL_M,
            },
            "grid": {"trip_time": list(ECO_TRIP_TIMES_S)},
        }
    )
    return out, run(spec, client=client, out=out)


def test_eco_sweep_equals_serial_solve_eco_runs(eco_swept, short_line, client):
    from rail_ocp.ocp.eco import EcoSettings, solve_eco
    from rail_ocp.sweep.run import flatten_summary

    out, frame = eco_swept
    assert list(frame["trip_time"]) == list(ECO_TRIP_TIMES_S)
    ok = frame[frame["status"] == "ok"]
    assert list(ok["trip_time"]) == [150.0, 200.0]
    model = TrainModel(
        load_consist(ECO_TRAIN, fidelity="point"), load_route(short_line), ModelOptions(yaw=False)
    )
    for _, row in ok.iterrows():
        ref = solve_eco(model, EcoSettings(interval_m=ECO_INTERVAL_M), trip_time_s=row["trip_time"])
        flat = flatten_summary({k: ref.summary[k] for k in ECO_FIGURES})
        assert flat  # the figures compared are the summary's, flattened as the row's
        for key, value in flat.items():
            # a figure the run has not (None: no couplers) is a missing value in the table
            assert row[key] == value or (value is None and pd.isna(row[key])), key
        assert row["trip_time_s"] <= row["trip_time"] * (1 + 1e-8)
        saved = pd.read_json(out / "runs" / row["id"] / "summary.json", typ="series")
        assert saved["summary"]["energy_kWh"] == ref.summary["energy_kWh"]
    # more time, less energy: the longer trip coasts more
    e = ok.set_index("trip_time")["energy_kWh"]
    assert e[200.0] < e[150.0]
    assert set(frame["worker"]) <= set(client.scheduler_info()["workers"])


def test_failing_eco_scenario_recorded_while_the_others_finish(eco_swept):
    out, frame = eco_swept
    failed = frame[frame["status"] == "failed"]
    assert list(failed["trip_time"]) == [40.0]
    (error,) = failed["error"]
    assert error.startswith(
        "InverseError: Ipopt did not converge on short: status Infeasible_Problem_Detected"
    )
    assert "\n" not in error
    assert "trip time 40.0 s is below the flat-out run's" in failed["warnings"].iloc[0]
    assert (frame.loc[frame["status"] == "ok", "ipopt_status"] == "Solve_Succeeded").all()
    assert (out / "runs" / failed["id"].iloc[0] / "error.json").exists()


def test_compare_with_a_parameter_axis_moves_the_result(client):
    from rail_ocp.ocp.compare import compare

    spec = parse_spec(
        {
            "sweep": {"command": "compare", "route": "test", "fidelity": "point"},
            "grid": {"train mass [kg]": [9.0, 12.0]},
        }
    )
    frame = run(spec, client=client)
    assert (frame["status"] == "ok").all(), frame["error"].tolist()
    model = TrainModel(
        load_consist("br232_gondola", fidelity="point"), load_route("test"), ModelOptions(yaw=False)
    )
    for _, row in frame.iterrows():
        ref = compare(model, p=model.parameter_vector(**{"train mass [kg]": row["train mass [kg]"]})).summary
        for key in (
            "feedback_energy_J",
            "inverse_energy_J",
            "voltage_difference_rms_V",
            "journey_time_difference_s",
        ):
            assert row[key] == ref[key], key
    light, heavy = frame.set_index("train mass [kg]").loc[[9.0, 12.0]].to_dict("records")
    # the mass reached both runs: lifting and accelerating more mass takes more energy
    assert heavy["feedback_energy_J"] > light["feedback_energy_J"]
    assert heavy["inverse_energy_J"] > light["inverse_energy_J"]


# --------------------------------------------------------------------------- controller limits


@pytest.mark.parametrize(
    ("command", "train", "axis", "limit"),
    [
        ("feedback", "ttobench:NL_Intercity_VIRM6", "motor R [ohm]", "current limit's top voltage"),
        ("feedback", "ttobench:NL_Intercity_VIRM6", "motor Kt [N m/A]", "brake's traction per volt"),
        ("compare", "class232_freight", "loco.motor* Ke [V s/rad]", "rectifier's lowest voltage"),
        ("compare", "class232_freight", "loco.motor3 wheel diameter [m]", "rectifier's lowest voltage"),
        ("feedback", "ttobench:NL_Intercity_VIRM6", "train mass [kg]", "reference's braking deceleration"),
        ("inverse", "class232_freight", "train mass [kg]", "reference's braking deceleration"),
    ],
)
def test_sweeping_a_parameter_the_controller_limits_use_is_refused(command, train, axis, limit, tmp_path):
    data = {"sweep": {"command": command, "train": train, "fidelity": "point"}, "grid": {axis: [1.0]}}
    with pytest.raises(SpecError) as err:
        parse_spec(data, tmp_path / "s.toml")
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 's.toml'}: field 'grid.{axis}': ") and "\n" not in msg
    assert limit in msg
    # as a default or a case, the field named is where it is set
    data = {"sweep": {"command": command, "train": train, "fidelity": "point", axis: 1.0}}
    with pytest.raises(SpecError, match=f"field 'sweep.{re.escape(axis)}'"):
        parse_spec(data)


def test_parameters_the_controller_limits_do_not_use_are_swept():
    # the motor's inductance and the Davis terms set no limit
    parse_spec(
        {
            "sweep": {"command": "feedback", "train": "ttobench:NL_Intercity_VIRM6", "fidelity": "point"},
            "grid": {"motor L [H]": [0.1, 1.0], "train Davis a [N]": [3e3]},
        }
    )
    # the paper's train has fixed voltage limits and no brake: its motor constants and
    # masses are free
    parse_spec(
        {
            "sweep": {"command": "feedback"},
            "grid": {"loco.motor* R [ohm]": [1.0], "loco.carbody mass [kg]": [3.0]},
        }
    )
    # without the limits (clip off) the motor constants are free, and a forward run at a
    # fixed voltage has neither limits nor reference
    for head, axis in (
        ({"command": "feedback", "clip": False}, "motor R [ohm]"),
        ({"command": "inverse"}, "motor R [ohm]"),
        ({"command": "forward"}, "motor R [ohm]"),
        ({"command": "forward"}, "train mass [kg]"),
    ):
        parse_spec(
            {
                "sweep": head | {"train": "ttobench:NL_Intercity_VIRM6", "fidelity": "point"},
                "grid": {axis: [1.0]},
            }
        )


def test_the_controller_parameters_are_the_model_parameters_voltage_limits_read():
    """Every name :func:`controller_parameters` gives is in the parameter vector, and the
    limits of :func:`voltage_limits` move when the train's own constant changes but not
    when the parameter vector does (what the refusal guards against)."""
    from dataclasses import replace

    import casadi as ca

    from rail_ocp.simulate.integrate import voltage_limits
    from rail_ocp.sweep.commands import controller_parameters

    train = load_consist("ttobench:NL_Intercity_VIRM6", fidelity="point")
    model = TrainModel(train, load_route("test"), ModelOptions(yaw=False))
    names = controller_parameters(train)
    assert set(names) == {"train mass [kg]"} | {
        f"motor {k}"
        for k in ("R [ohm]", "Ke [V s/rad]", "Kt [N m/A]", "gear ratio [-]", "wheel diameter [m]")
    }
    assert set(names) <= set(model.parameter_names)
    v = ca.SX.sym("v")
    assert not ca.depends_on(ca.vertcat(*voltage_limits(model, v)), model.p)

    def top_V(tr, speed_mps: float) -> float:
        hi = voltage_limits(TrainModel(tr, model.route, model.options), v)[1]
        return float(ca.Function("top", [v], [hi])(speed_mps))

    motor = train.motors[0]
    current_only = replace(train, power_max_W=None)
    doubled = replace(current_only, motors=(replace(motor, resistance_ohm=2 * motor.resistance_ohm),))
    speed = 10.0
    emf = motor.back_emf_V_per_rad_per_s * motor.gear_ratio * speed / (0.5 * motor.wheel_diameter_m)
    for tr, ohm in ((current_only, motor.resistance_ohm), (doubled, 2 * motor.resistance_ohm)):
        expected = min(train.voltage_max_V, ohm * train.current_max_A + emf)
        assert top_V(tr, speed) == pytest.approx(expected, rel=1e-12)
    assert top_V(doubled, speed) > top_V(current_only, speed)


@pytest.mark.parametrize(("permil", "runs"), [(7.0, True), (10.0, False)])
def test_starting_check_against_the_starting_force(permil, runs):
    """The class 232 with 40 loaded wagons (3720 t) starts with 340 kN (the train file's
    starting tractive effort): it climbs 7 permil (255 kN + Davis), not 10 (365 kN)."""
    from rail_ocp.errors import SettingsError
    from rail_ocp.scenario.loader import parse_route
    from rail_ocp.sweep.commands import starting_check

    route = parse_route(
        {
            "route": {"name": "bank"},
            "sections": [
                {"length_m": 2000.0},
                {"length_m": 2000.0, "gradient": permil / 1000},
                {"length_m": 2000.0},
            ],
            "speed_limits": [{"position_m": 0.0, "speed_mps": 20.0}],
        }
    )
    train = load_consist("class232_freight", wagons=40, load="loaded", fidelity="point")
    assert train.mass_kg == pytest.approx(3.72e6)
    model = TrainModel(train, route, ModelOptions(yaw=False))
    if runs:
        starting_check(model)
        return
    with pytest.raises(SettingsError) as err:
        starting_check(model)
    assert f"{permil:.1f} permil" in str(err.value) and "starting force of 340 kN" in str(err.value)
    weight_N = 3.72e6 * 9.81 * (permil / 1000) / (1 + (permil / 1000) ** 2) ** 0.5
    davis_N = sum(v.davis_a_N for v in train.vehicles)
    assert f"{(weight_N + davis_N) / 1e3:.0f} kN needed" in str(err.value)


def test_eco_scenarios_give_exactly_one_timetable_and_no_parameters(tmp_path):
    cases = [
        ({"sweep": {"command": "eco"}}, "sweep.trip_time", "gives none"),
        (
            {"sweep": {"command": "eco", "trip_time": 100.0}, "grid": {"time_reserve": [5.0]}},
            "grid.time_reserve",
            "gives trip_time and time_reserve",
        ),
        (
            {"sweep": {"command": "eco", "minimum_time": True}, "grid": {"train mass [kg]": [1.0]}},
            "grid.train mass [kg]",
            "takes no model parameters",
        ),
    ]
    for data, field, text in cases:
        with pytest.raises(SpecError) as err:
            parse_spec(data, tmp_path / "e.toml")
        assert str(err.value).startswith(f"{tmp_path / 'e.toml'}: field '{field}': ") and text in str(
            err.value
        )
    spec = parse_spec(
        {"sweep": {"command": "eco", "minimum_time": False}, "grid": {"time_reserve": [5.0, 10.0]}}
    )
    assert len(spec.scenarios()) == 2


def test_shipped_energy_trip_time_study_and_its_plot(tmp_path):
    from rail_ocp.sweep.plot import plot_results

    spec = load_spec("scenarios/sweeps/energy_trip_time.toml")
    scenarios = spec.scenarios()
    assert len(scenarios) == 5 * 4 * 4 and spec.command == "eco"
    assert {s.settings["wagons"] for s in scenarios} == {1, 10, 20, 40}
    assert all(
        s.settings["train"] == "class232_freight" and s.settings["load"] == "loaded" for s in scenarios
    )
    # a synthetic result table: energy falls as the trip time grows, one line per wagon count
    rows = []
    for s in scenarios:
        st = s.settings
        trip = 1000.0 * (1 + st["time_reserve"] / 100)
        ok = st["wagons"] < 40
        rows.append({**{a: st[a] for a in spec.axes}, "status": "ok" if ok else "failed",
                     "trip_time_s": trip if ok else None, "energy_kWh": st["wagons"] * 1e5 / trip if ok else None,
                     "regenerated_kWh": 1.0 if ok else None})  # fmt: skip
    paths = plot_results(pd.DataFrame(rows), spec, tmp_path)
    assert [p.name for p in paths] == ["energy_kWh.png", "regenerated_kWh.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    with pytest.raises(SpecError, match=re.escape("field 'sweep.plot.lines'")):
        parse_spec(
            {"sweep": {"command": "eco", "minimum_time": True, "plot": {"x": "trip_time_s", "lines": "gain"}}}
        )
