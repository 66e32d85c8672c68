"""Coupler-force limits of the optimal control (issue #17, rail_ocp.ocp.limits): the limit's
value from the train file or the command line, and a binding limit on a tiny problem."""

from __future__ import annotations

import numpy as np
import pytest
from test_adhesion import FREIGHT, minimum_time

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.limits import coupler_limit, max_coupler_force_N, train_limits
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.scenario import load_route, load_train
from rail_ocp.scenario.consist import load_consist


def test_the_limit_comes_from_the_file_or_the_command_line():
    freight = load_train(FREIGHT)
    assert max_coupler_force_N(freight) == 850_000.0  # [coupler] max_force_N
    assert max_coupler_force_N(freight, 400_000.0) == 400_000.0  # --max-coupler-force
    with pytest.raises(SettingsError, match="--max-coupler-force"):
        max_coupler_force_N(load_train("br232_gondola"))  # the G-scale file gives none
    with pytest.raises(SettingsError, match="positive"):
        max_coupler_force_N(freight, -1.0)


def test_a_point_train_has_no_coupler_to_limit(level):
    model = TrainModel(load_consist(FREIGHT, wagons=2, fidelity="point"), level, ModelOptions(yaw=False))
    ocp = TrainOcp(model)
    assert coupler_limit(ocp) == 0
    assert ocp.constraints == []


@pytest.fixture(scope="module")
def level(tmp_path_factory):
    path = tmp_path_factory.mktemp("level") / "level.toml"
    path.write_text(
        '[route]\nname = "level"\nsmoothing_length_m = 10.0\n'
        '[[sections]]\nname = "only"\nlength_m = 3000.0\n'
        "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 15.0\n"
    )
    return load_route(path)


def coupler_force_N(model: TrainModel, states: np.ndarray) -> np.ndarray:
    """The couplers' spring-damper force at every column, written out from Eqs. (2)-(3)."""
    train, sl = model.train, model.slices()
    n = states.shape[1]
    e = np.vstack([states[sl["e"]][: model.ref], np.zeros((1, n)), states[sl["e"]][model.ref :]])
    v = states[sl["v"]]
    out = []
    for link in train.links:
        if link.kind == "coupler":
            a, b = train.body_index(link.leading), train.body_index(link.trailing)
            out.append(link.k_N_per_m * (e[a] - e[b]) + link.c_Ns_per_m * (v[a] - v[b]))
    return np.array(out)


def test_a_coupler_limit_below_the_peak_binds_and_costs_time(level):
    # Two wagons behind the locomotive, vehicle fidelity, no adhesion: the minimum-time run
    # pulls up to its peak coupler force; a limit at 70 % of it must bind (the peak equals
    # the limit) and make the run slower.
    model = TrainModel(
        load_consist(FREIGHT, wagons=2, fidelity="vehicle"), level, ModelOptions(yaw=False, adhesion="off")
    )
    free = minimum_time(model)
    peak_free = np.abs(coupler_force_N(model, free.states)).max()
    assert peak_free > 1e5  # a real pull: the wagons' share of ~340 kN
    limit = 0.7 * peak_free
    held = minimum_time(model, lambda ocp: coupler_limit(ocp, limit))
    forces = coupler_force_N(model, held.states)
    assert model.coupler_names == ["coupler_loco_wagon1", "coupler_wagon1_wagon2"]
    assert np.abs(forces).max() == pytest.approx(limit, rel=1e-3)
    assert np.abs(forces).max() <= limit * (1 + 1e-6)
    # the model's own helper gives the same forces
    assert np.allclose(np.array(model.coupler_forces(held.states, model.p0)), forces, rtol=1e-9, atol=1e-6)
    assert held.time_s[-1] > free.time_s[-1] * 1.01


def test_train_limits_applies_what_the_train_and_model_have(level):
    train = load_consist(FREIGHT, wagons=2, fidelity="vehicle")
    wet = TrainOcp(TrainModel(train, level, ModelOptions(yaw=False, adhesion="wet")))
    assert train_limits(wet) == {"adhesion_factor": 0.7, "max_coupler_force_N": 850_000.0, "couplers": 2}
    # six driven axles and two couplers (each within -limit..limit), the brake share
    assert len(wet.constraints) == 6 + 2 + 1
    off = TrainOcp(TrainModel(train, level, ModelOptions(yaw=False, adhesion="off")))
    assert train_limits(off, 4e5) == {"adhesion_factor": None, "max_coupler_force_N": 4e5, "couplers": 2}
    assert len(off.constraints) == 2
    gondola = TrainOcp(TrainModel(load_train("br232_gondola"), load_route("test"), ModelOptions(yaw=False)))
    assert train_limits(gondola) == {"adhesion_factor": None, "max_coupler_force_N": None, "couplers": 0}
    assert gondola.constraints == []
