"""The drive voltage of railocp eco (rail_ocp.ocp.eco._common): for a train whose motors are
alike, the NLP's control is the track voltage over the back-emf, an exact change of variable
(the track voltage is common to every motor). Checked on the class 232, six alike motors,
against the motor data by hand and against the same problem with the raw track voltage."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp import eco
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.loader import parse_route

LIMIT_MPS = 15.0
TRIP_S = 330.0  # 3 km at 15 m/s at most: the minimum is about 240 s


def _model(train) -> TrainModel:
    route = parse_route(
        {
            "route": {"name": "level"},
            "sections": [{"length_m": 3000.0}],
            "speed_limits": [{"position_m": 0.0, "speed_mps": LIMIT_MPS}],
            "finish": {"body": "front"},
        }
    )
    return TrainModel(train, route, ModelOptions(yaw=False))


@pytest.fixture(scope="module")
def class232() -> TrainModel:
    return _model(load_consist("class232_freight", wagons=1, fidelity="point"))


def _offset_V(ocp: TrainOcp, speed_mps: float) -> float:
    x = np.array(ocp.model.initial_state(), dtype=float)
    x[ocp.speed_index] = speed_mps
    return float(ca.Function("offset", [ocp.x], [ocp.voltage_offset_V])(x))


def test_alike_motors_drive_over_the_back_emf(class232) -> None:
    train = class232.train
    assert len(train.motors) == 6
    ocp = eco.eco_problem(class232, TRIP_S, eco.EcoSettings(), scale_J=1e6)
    motor = train.motors[0]
    # Eqs. (5)-(6): back-emf Ke * omega_m, omega_m = gear * v / r, by hand from the file
    emf_V_per_mps = motor.back_emf_V_per_rad_per_s * motor.gear_ratio / (0.5 * motor.wheel_diameter_m)
    assert _offset_V(ocp, 10.0) == pytest.approx(10.0 * emf_V_per_mps, rel=1e-12)
    assert _offset_V(ocp, 0.0) == 0.0
    assert ocp.drive_scale_V == pytest.approx(motor.resistance_ohm * train.current_max_A, rel=1e-12)


def test_unlike_motors_keep_the_raw_track_voltage(class232) -> None:
    train = class232.train
    motors = (
        *train.motors[:-1],
        replace(train.motors[-1], resistance_ohm=2 * train.motors[-1].resistance_ohm),
    )
    ocp = eco.eco_problem(_model(replace(train, motors=motors)), TRIP_S, eco.EcoSettings(), scale_J=1e6)
    assert ocp.voltage_offset_V is None


def test_the_change_of_variable_keeps_the_optimum(class232, monkeypatch) -> None:
    drive = eco.solve_eco(class232, eco.EcoSettings(), trip_time_s=TRIP_S)
    monkeypatch.setattr(TrainOcp, "drive_voltage", lambda self, offset_V, scale_V: None)
    raw = eco.solve_eco(class232, eco.EcoSettings(), trip_time_s=TRIP_S)
    # the same problem in other variables: the same optimum, to the mesh-doubling tolerance
    assert drive.summary["energy_kWh"] == pytest.approx(raw.summary["energy_kWh"], rel=5e-4)
    for run in (drive, raw):
        assert run.summary["trip_time_s"] <= TRIP_S * (1 + 1e-6)
        volts = np.asarray(run.nlp.voltage_V)
        train = class232.train
        assert volts.min() >= train.voltage_min_V - 1e-6 * train.voltage_max_V
        assert volts.max() <= train.voltage_max_V * (1 + 1e-6)
    # the raw voltage rings at the current limit, and the refinement pays for it
    assert drive.summary["nlp_intervals"] < raw.summary["nlp_intervals"]
