"""The energy-optimal and minimum-time problems (rail_ocp.ocp.eco), checked against
computations that do not use the NLP: the flat-out run integrated along the track, and
the round trip (the NLP's controls replayed by the integrator)."""

from __future__ import annotations

import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp import eco
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.loader import parse_route

LINE_M = 3000.0
LIMIT_MPS = 25.0


@pytest.fixture(scope="module")
def level_line():
    """A level line of 3 km with one speed limit, the VIRM6 (a point mass with Davis)."""
    route = parse_route(
        {
            "route": {"name": "level"},
            "sections": [{"length_m": LINE_M}],
            "speed_limits": [{"position_m": 0.0, "speed_mps": LIMIT_MPS}],
            "finish": {"body": "front"},
        }
    )
    train = load_consist("ttobench:NL_Intercity_VIRM6", fidelity="point")
    return TrainModel(train, route, ModelOptions(yaw=False))


SETTINGS = eco.EcoSettings(interval_s=0.5)


@pytest.fixture(scope="module")
def minimum(level_line):
    return eco.solve_eco(level_line, SETTINGS, minimum_time=True)


def test_minimum_time_is_the_flat_out_run(level_line, minimum):
    flat = eco.flat_out_run(level_line, SETTINGS.limit_width_m)
    assert minimum.summary["ipopt_status"] == "Solve_Succeeded"
    assert minimum.summary["minimum_time_s"] == pytest.approx(flat.time_s[-1], rel=5e-3)


@pytest.fixture(scope="module")
def optimum(level_line, minimum):
    return eco.solve_eco(level_line, SETTINGS, trip_time_s=1.2 * minimum.summary["minimum_time_s"])


def test_the_eco_run_keeps_the_limits_and_the_time(level_line, optimum, minimum):
    s = optimum.summary
    assert s["ipopt_status"] == "Solve_Succeeded"
    assert s["trip_time_s"] <= 1.2 * minimum.summary["minimum_time_s"] * (1 + 1e-8)
    frame = optimum.frame
    assert (frame["speed_mps"] <= LIMIT_MPS + 1e-3).all()
    # less energy than running flat out: the time reserve is spent coasting
    assert s["energy_kWh"] < minimum.summary["energy_kWh"]


def test_the_round_trip_agrees_with_the_nlp(optimum):
    rt = optimum.summary["roundtrip"]
    assert abs(rt["arrival_time_difference"]) <= 1e-3
    assert abs(rt["energy_difference"]) <= 1e-3


def test_exactly_one_timetable_option(level_line):
    with pytest.raises(SettingsError, match="exactly one"):
        eco.solve_eco(level_line, SETTINGS, trip_time_s=100.0, minimum_time=True)
    with pytest.raises(SettingsError, match="exactly one"):
        eco.solve_eco(level_line, SETTINGS)
