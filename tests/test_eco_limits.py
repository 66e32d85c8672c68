"""railocp eco with the coupler-force and adhesion limits (rail_ocp.ocp.eco + rail_ocp.ocp.limits)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.eco import EcoSettings, solve_eco
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist

FREIGHT = "class232_freight"
TRIP_S = 330.0  # 3 km, limit 15 m/s: the minimum is about 240 s


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> TrainModel:
    path = tmp_path_factory.mktemp("level") / "level.toml"
    path.write_text(
        '[route]\nname = "level"\nsmoothing_length_m = 10.0\n'
        '[[sections]]\nname = "only"\nlength_m = 3000.0\n'
        "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 15.0\n"
    )
    train = load_consist(FREIGHT, wagons=3, fidelity="vehicle")
    return TrainModel(train, load_route(path), ModelOptions(yaw=False))


@pytest.fixture(scope="module")
def free(model: TrainModel):
    return solve_eco(model, EcoSettings(), trip_time_s=TRIP_S)


def _peak_N(frame) -> float:
    cols = [c for c in frame.columns if c.startswith("coupler_") and c.endswith("_N")]
    assert len(cols) == 3  # one per coupler: loco-wagon and two between wagons
    return float(np.abs(frame[cols].to_numpy()).max())


def test_the_file_limit_does_not_bind_and_the_summary_says_which_limits_applied(model, free) -> None:
    s = free.summary
    assert s["limits"]["adhesion"] == "dry" and s["limits"]["adhesion_factor"] == 1.0
    assert s["limits"]["max_coupler_force_N"] == model.train.max_coupler_force_N == 850e3
    assert s["coupler_limit"] == {"binds": False}
    # the summary's peak is the NLP's; the table's the round trip's: close, independently computed
    assert s["max_coupler_force_N"] == pytest.approx(_peak_N(free.frame), rel=0.05)


def test_a_binding_coupler_limit_raises_the_energy_and_the_summary_says_by_how_much(model, free) -> None:
    limit_N = 0.7 * free.summary["max_coupler_force_N"]
    held = solve_eco(model, replace(EcoSettings(), max_coupler_force_N=limit_N), trip_time_s=TRIP_S)
    s = held.summary
    assert s["limits"]["max_coupler_force_source"] == "--max-coupler-force"
    assert s["max_coupler_force_N"] <= limit_N * (1 + 1e-6)
    assert s["coupler_limit"]["binds"] is True
    assert s["coupler_limit"]["energy_without_limit_kWh"] == pytest.approx(
        free.summary["energy_kWh"], rel=1e-6
    )
    assert s["energy_kWh"] > free.summary["energy_kWh"]
    assert s["coupler_limit"]["energy_rise_kWh"] == pytest.approx(
        s["energy_kWh"] - free.summary["energy_kWh"]
    )
    # the round trip keeps the limit too, to the replay's accuracy
    assert _peak_N(held.frame) <= limit_N * 1.02
