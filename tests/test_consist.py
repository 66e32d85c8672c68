"""Consist generation (rail_ocp.consist): wagon count, load, and the three model fidelities.

The fidelities must agree in steady state: on level (or constant-gradient) straight track
the internal link forces cancel, so the multibody, vehicle and point trains must reach the
speed of rail_ocp.model.steady.forward_steady, and with it the same tractive force (= total
resistance, so a vehicle whose Davis resistance were lost or counted twice would show).
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.steady import forward_steady
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.scenario import ScenarioError, load_route, load_train
from rail_ocp.scenario.consist import (
    FIDELITIES,
    POINT_BODY,
    adjust_consist,
    load_consist,
    powered_wheelsets,
    reduce_fidelity,
    vehicle_body_name,
)
from rail_ocp.simulate.integrate import IntegratorSettings, simulate_forward

FULL = "class232_freight"
PAPER = "br232_gondola"
LOCO_KG = 120_000.0  # class232_freight.toml: 6 x 4.5 t + 2 x 10.5 t + 72 t
LOADED_KG = 90_000.0  # Eanos, gross
EMPTY_KG = 25_000.0  # Eanos, tare
REL_TOL = 1e-6  # steady speed / force agreement after many time constants


def _route(tmp_path, length_m: float, speed_mps: float, gradient: float = 0.0):
    path = tmp_path / f"flat_{length_m:g}.toml"
    path.write_text(
        textwrap.dedent(
            f"""
            [route]
            name = "flat"
            [[sections]]
            name = "flat"
            length_m = {length_m}
            gradient = {gradient}
            [[speed_limits]]
            position_m = 0.0
            speed_mps = {speed_mps}
            """
        )
    )
    return load_route(path)


def _model(train, route, yaw: bool):
    """The model; its ODE must have one row per state, also for a one-body train."""
    model = TrainModel(train, route, ModelOptions(yaw=yaw))
    assert model.ode_without_brake.size_out(0)[0] == model.nx
    return model


# ----------------------------------------------------------------- wagons and loads


def test_default_consist_is_the_file():
    assert load_consist(FULL) == load_train(FULL)
    assert load_consist(PAPER) == load_train(PAPER)


@pytest.mark.parametrize("n", [1, 3, 40])
@pytest.mark.parametrize(("load", "wagon_kg"), [("loaded", LOADED_KG), ("empty", EMPTY_KG)])
def test_wagons_and_load_set_the_mass(n, load, wagon_kg):
    train = load_consist(FULL, wagons=n, load=load)
    assert math.isclose(train.mass_kg, LOCO_KG + n * wagon_kg, rel_tol=1e-12)
    assert len(train.vehicles) == n + 1
    assert len(train.bodies) == 9 + 3 * n
    assert {v.type for v in train.vehicles[1:]} == {f"eanos_{load}"}
    assert sum(link.kind == "coupler" for link in train.links) == n


def test_load_changes_the_davis_resistance():
    loaded = load_consist(FULL, wagons=2, load="loaded").vehicles[1]
    empty = load_consist(FULL, wagons=2, load="empty").vehicles[1]
    assert loaded.davis_a_N > empty.davis_a_N
    assert empty.davis_c_Ns2_per_m2 > loaded.davis_c_Ns2_per_m2  # open empty box drags more


def test_paper_train_repeats_its_gondola():
    one = load_consist(PAPER)
    three = load_consist(PAPER, wagons=3)
    gondola_kg = 2 * 0.025 + 1.8
    assert math.isclose(three.mass_kg - one.mass_kg, 2 * gondola_kg, rel_tol=1e-12)
    assert [v.name for v in three.vehicles] == ["loco", "wagon1", "wagon2", "wagon3"]


def test_paper_train_has_no_loads():
    with pytest.raises(ScenarioError, match=r"no \[loads\] table"):
        load_consist(PAPER, load="empty")


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "4"])
def test_bad_wagon_count(bad):
    with pytest.raises(SettingsError, match="wagons"):
        load_consist(FULL, wagons=bad)


def test_unknown_load():
    with pytest.raises(SettingsError, match=r"unknown load 'half'.*loaded, empty"):
        load_consist(FULL, load="half")


def test_unknown_fidelity():
    with pytest.raises(SettingsError, match="unknown fidelity 'wheel'"):
        load_consist(FULL, fidelity="wheel")
    with pytest.raises(SettingsError, match="unknown fidelity"):
        reduce_fidelity(load_train(PAPER), "bogie")


def test_unknown_train():
    with pytest.raises(ScenarioError, match="unknown train"):
        load_consist("no_such_train")


def test_loads_table_errors():
    data = {
        "vehicles": {"loco": {"motors": [{}]}, "wagon": {}},
        "loads": {"loaded": "wagon", "empty": "missing"},
        "consist": [{"vehicle": "loco"}, {"vehicle": "wagon", "wagon": True}],
    }
    with pytest.raises(ScenarioError, match=r"loads\.empty.*unknown vehicle type 'missing'"):
        adjust_consist(data, load="empty")
    out = adjust_consist(data, wagons=5, load="loaded")
    assert out["consist"][1] == {"vehicle": "wagon", "count": 5}
    assert "loads" not in out and "wagon" in data["consist"][1]  # input not modified
    twice = {**data, "consist": [{"vehicle": "wagon", "wagon": True}, {"vehicle": "wagon", "wagon": True}]}
    with pytest.raises(ScenarioError, match="exactly one"):
        adjust_consist(twice, wagons=2)
    powered_last = {**data, "consist": [{"vehicle": "wagon"}, {"vehicle": "loco"}]}
    with pytest.raises(ScenarioError, match="no wagon entry"):
        adjust_consist(powered_last, wagons=2)


# ----------------------------------------------------------------- fidelity reduction


@pytest.mark.parametrize("name", [PAPER, FULL])
@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_reduction_conserves_mass_traction_and_resistance(name, fidelity):
    full = load_consist(name, wagons=3)
    red = load_consist(name, wagons=3, fidelity=fidelity)
    assert math.isclose(red.mass_kg, full.mass_kg, rel_tol=1e-12)
    assert powered_wheelsets(red) == powered_wheelsets(full)
    assert [(v.davis_a_N, v.davis_b_Ns_per_m, v.davis_c_Ns2_per_m2) for v in red.vehicles] == [
        (v.davis_a_N, v.davis_b_Ns_per_m, v.davis_c_Ns2_per_m2) for v in full.vehicles
    ]
    names = {b.name for b in red.bodies}
    assert red.reference_body in names
    assert all(set(m.wheelsets) <= names for m in red.motors)
    assert all(set(v.bodies) <= names for v in red.vehicles)
    assert math.isclose(
        forward_steady(red, 5.0).speed_mps, forward_steady(full, 5.0).speed_mps, rel_tol=1e-12
    )


def test_vehicle_fidelity_lumps_each_vehicle():
    full = load_consist(PAPER)
    red = reduce_fidelity(full, "vehicle")
    loco = full.vehicles[0]
    parts = [b for b in full.bodies if b.name in loco.bodies]
    body = red.bodies[0]
    mass = sum(b.mass_kg for b in parts)
    centre = sum(b.mass_kg * b.offset_m for b in parts) / mass
    inertia = sum(b.yaw_inertia_kgm2 + b.mass_kg * (b.offset_m - centre) ** 2 for b in parts)
    assert body.name == vehicle_body_name("loco") == red.reference_body
    assert (body.kind, body.guided) == ("carbody", True)
    assert math.isclose(body.mass_kg, mass) and math.isclose(body.offset_m, centre)
    assert math.isclose(body.yaw_inertia_kgm2, inertia)
    assert [link.kind for link in red.links] == ["coupler"]
    assert red.links[0].k_N_per_m == full.links[-1].k_N_per_m
    # each motor drove two wheelsets, so it acts twice on the locomotive body
    assert [m.wheelsets for m in red.motors] == [(body.name, body.name)] * 2


def test_point_fidelity_is_one_body():
    red = load_consist(FULL, wagons=4, fidelity="point")
    assert [b.name for b in red.bodies] == [POINT_BODY]
    assert red.links == () and red.reference_body == POINT_BODY
    assert all(v.bodies == (POINT_BODY,) for v in red.vehicles)
    with pytest.raises(SettingsError, match="cannot be reduced again"):
        reduce_fidelity(red, "vehicle")


# ----------------------------------------------------------------- steady-state agreement


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("yaw", [False, True])
def test_paper_train_fidelities_reach_the_steady_speed(tmp_path, fidelity, yaw):
    """G-scale paper train, 2 Gondolas, 20 m of level track at the paper's 5.6 V."""
    train = load_consist(PAPER, wagons=2, fidelity=fidelity)
    model = _model(train, _route(tmp_path, 20.0, 1.0), yaw)
    sol = simulate_forward(model, 5.6, settings=IntegratorSettings(dt_s=0.05))
    ref = forward_steady(train, 5.6)
    assert math.isclose(sol.speed_mps[-1], ref.speed_mps, rel_tol=REL_TOL)
    assert math.isclose(sol.tractive_force_N[-1], ref.tractive_force_N, rel_tol=REL_TOL)


def _full_scale_steady(tmp_path, fidelity, wagons, yaw, gradient=0.0, voltage_V=400.0):
    train = load_consist(FULL, wagons=wagons, load="loaded", fidelity=fidelity)
    model = _model(train, _route(tmp_path, 20_000.0, 33.3, gradient), yaw)
    sol = simulate_forward(model, voltage_V, settings=IntegratorSettings(dt_s=1.0, chunk_s=200.0))
    return train, sol


@pytest.mark.parametrize("fidelity", FIDELITIES)
@pytest.mark.parametrize("gradient", [0.0, 0.005])
def test_full_scale_fidelities_reach_the_steady_speed(tmp_path, fidelity, gradient):
    """Class 232 + 10 loaded wagons, 20 km at 400 V, level and 1 in 200 up."""
    train, sol = _full_scale_steady(tmp_path, fidelity, 10, yaw=False, gradient=gradient)
    ref = forward_steady(train, 400.0, gradient=gradient)
    assert math.isclose(sol.speed_mps[-1], ref.speed_mps, rel_tol=REL_TOL)
    assert math.isclose(sol.tractive_force_N[-1], ref.tractive_force_N, rel_tol=REL_TOL)
    assert np.ptp(sol.speeds_mps[:, -1]) < 1e-9 * ref.speed_mps  # every body at one speed


@pytest.mark.slow
@pytest.mark.parametrize("fidelity", FIDELITIES)
def test_full_train_40_wagons_with_yaw(tmp_path, fidelity):
    """The whole 3720 t train (129 bodies multibody, 522 states with yaw)."""
    train, sol = _full_scale_steady(tmp_path, fidelity, 40, yaw=True)
    ref = forward_steady(train, 400.0)
    assert math.isclose(sol.speed_mps[-1], ref.speed_mps, rel_tol=REL_TOL)
    assert math.isclose(sol.tractive_force_N[-1], ref.tractive_force_N, rel_tol=REL_TOL)
