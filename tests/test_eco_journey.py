"""railocp eco --journey: a TTOBench timetable, leg by leg (rail_ocp.ocp.eco_journey)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions
from rail_ocp.ocp.eco import EcoSettings, solve_eco
from rail_ocp.ocp.eco_journey import leg_model, solve_journey
from rail_ocp.ocp.timetable import check_reachable, plan_legs, running_time_bound_s
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.journey import journeys_dir, load_journey

JOURNEY = "CH_StGallen_Wil_Journey_01"


@pytest.fixture(scope="module")
def train():
    return load_consist("ttobench:NL_Intercity_VIRM6", fidelity="point")


@pytest.fixture(scope="module")
def feasible(tmp_path_factory: pytest.TempPathFactory):
    """The shipped journey with its passing point at 20 km 200 s earlier (1000-1100 s):
    the published window cannot be kept (see the next test)."""
    folder = tmp_path_factory.mktemp("journey")
    data = json.loads((journeys_dir() / f"{JOURNEY}.json").read_text())
    data["timing points"]["values"][4] = [20000, 1000, 1100, None, None]
    path = folder / f"{JOURNEY}.json"
    path.write_text(json.dumps(data))
    return load_journey(path)


def test_the_published_journey_cannot_be_kept_within_the_speed_limits() -> None:
    journey = load_journey(f"ttobench:{JOURNEY}")
    # 20000 -> 29556.1 m at 90 / 105 / 90 / 80 km/h, computed by hand from the track file
    limits_kmh = [
        (20000.0, 20761.3, 90),
        (20761.3, 28178.7, 105),
        (28178.7, 28456.1, 90),
        (28456.1, 29556.1, 80),
    ]
    by_hand = sum((b - a) / (v / 3.6) for a, b, v in limits_kmh)
    assert running_time_bound_s(journey.route, 20000.0, 29556.1) == pytest.approx(by_hand, rel=1e-12)
    assert by_hand > 1450 - 1200
    with pytest.raises(
        SettingsError, match=r"20000 m \(earliest 1200 s\).*29556.1 m \(latest 1450 s\).*250 s"
    ):
        check_reachable(journey)


def test_a_journey_runs_leg_by_leg_and_keeps_every_timing_point(train, feasible) -> None:
    result = solve_journey(train, feasible, EcoSettings())
    first, second = result.summary["legs"]
    assert first["departure_s"] == 0.0 and second["departure_s"] == 800.0
    # least energy uses all the time the windows give: each leg arrives at its latest
    assert first["arrival_s"] == pytest.approx(680.0, abs=0.05)
    assert second["arrival_s"] == pytest.approx(1450.0, abs=0.05)
    checks = [(0, 12500.0, (480.0, 540.0), 10 / 3.6), (1, 20000.0, (1000.0, 1100.0), None)]
    for leg, position_m, (lo, hi), v_min in checks:
        sol = result.legs[leg].nlp
        front = np.asarray(sol.positions_m[sol.model.train.front_index])
        t_pass = np.interp(position_m, front, sol.time_s) + (first, second)[leg]["departure_s"]
        assert lo - 0.5 <= t_pass <= hi + 0.5
        if v_min is not None:
            assert np.interp(position_m, front, sol.speed_mps) >= v_min * (1 - 1e-6)
    # the replayed journey's cumulative energy (CVODES, leg after leg) lands on the NLPs' total
    assert result.frame["energy_kWh"].iloc[-1] == pytest.approx(result.summary["energy_kWh"], rel=1e-3)
    frame = result.frame
    assert list(frame["leg"].unique()) == [1, 2]
    assert np.all(np.diff(frame["time_s"]) >= 0)
    # leg 2's rows start at its departure, its cumulative energy on top of leg 1's
    leg2 = frame[frame["leg"] == 2]
    assert leg2["time_s"].iloc[0] == pytest.approx(800.0)
    assert leg2["energy_kWh"].iloc[0] == pytest.approx(frame[frame["leg"] == 1]["energy_kWh"].iloc[-1])


def test_the_passing_point_binds_and_costs_energy(train, feasible) -> None:
    leg = plan_legs(feasible)[0]
    model = leg_model(train, feasible, leg, ModelOptions(yaw=False))
    free = solve_eco(model, EcoSettings(), trip_time_s=680.0)
    front = np.asarray(free.nlp.positions_m[model.train.front_index])
    assert np.interp(12500.0, front, free.nlp.time_s) > 540.0  # left alone, the train passes later
    held = solve_eco(model, EcoSettings(), trip_time_s=680.0, passing=leg.passing)
    assert held.summary["energy_kWh"] > free.summary["energy_kWh"]


def test_the_command_refuses_the_published_journey_in_one_line(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    res = CliRunner().invoke(app, ["eco", "--journey", f"ttobench:{JOURNEY}", "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert res.output.count("\n") == 1 and "cannot be kept" in res.output
    assert not (tmp_path / "o" / "eco.csv").exists()
    res = CliRunner().invoke(app, ["eco", "--journey", f"ttobench:{JOURNEY}", "--trip-time", "100"])
    assert res.exit_code == 1 and "--journey sets the times" in res.output
