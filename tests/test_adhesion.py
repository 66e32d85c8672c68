"""Wheel-rail adhesion (Curtius-Kniffler) in the model, the simulations and the optimal
control (issue #17): closed-form starting forces, the limit along forward and feedback
runs on a steep climb, and the NLP constraint of rail_ocp.ocp.limits."""

from __future__ import annotations

import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ADHESION_KNEE, ModelOptions, TrainModel, saturate
from rail_ocp.ocp.defaults import resolve_ipopt
from rail_ocp.ocp.limits import adhesion_limit
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.settings import IpoptSettings
from rail_ocp.ocp.transcription import transcribe
from rail_ocp.scenario import load_route, load_train
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.types import ScenarioError
from rail_ocp.simulate.integrate import FeedbackSettings, simulate_feedback, simulate_forward

FREIGHT = "class232_freight"
G_MPS2 = 9.81  # the file's gravity_mps2
WET = 0.7  # the file's [adhesion] wet_rail_factor


def mu_dry(speed_mps: np.ndarray | float) -> np.ndarray:
    """Curtius-Kniffler, written out here: 7.5 / (v [km/h] + 44) + 0.161."""
    return 7.5 / (np.abs(speed_mps) * 3.6 + 44.0) + 0.161


def route_file(tmp_path, name: str, gradient: float, length_m: float) -> str:
    """A one-section straight route of constant gradient, finished by the front."""
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'[route]\nname = "{name}"\nsmoothing_length_m = 10.0\n'
        f'[[sections]]\nname = "only"\nlength_m = {length_m}\ngradient = {gradient}\n'
        "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 15.0\n"
        '[finish]\nbody = "front"\nsection = "only"\n'
    )
    return str(path)


@pytest.fixture(scope="module")
def level(tmp_path_factory):
    return load_route(route_file(tmp_path_factory.mktemp("level"), "level", 0.0, 3000.0))


@pytest.fixture(scope="module")
def loco():
    """The locomotive's data from the multibody file: its mass (the adhesive weight: all six
    axles driven) and one motor's rim force per ampere, 2 Kt / r_w (Eq. 7)."""
    train = load_consist(FREIGHT, wagons=1)
    mass_kg = sum(b.mass_kg for b in train.bodies if b.vehicle == "loco")
    m = train.motors[0]
    return {
        "mass_kg": mass_kg,
        "force_N_per_A": 2.0 * m.torque_Nm_per_A / (0.5 * m.wheel_diameter_m),
        "motors": len(train.motors),
        "resistance_ohm": m.resistance_ohm,
        "emf_V_per_mps": m.back_emf_V_per_rad_per_s * m.gear_ratio / (0.5 * m.wheel_diameter_m),
    }


def rail_force_N(model: TrainModel, x: np.ndarray, voltage_V: float, brake_N: float = 0.0) -> float:
    """The force the rails transmit to the whole train on level track: the sum of every
    body's mass times its acceleration (the couplers cancel) plus the Davis resistance,
    written out here from the vehicles' coefficients."""
    sl = model.slices()
    accel = np.array(model.ode_with_brake(x, voltage_V, brake_N, model.p0)).ravel()[sl["v"]]
    masses = np.array([b.mass_kg for b in model.train.bodies])
    v = x[sl["v"]]
    davis = 0.0
    for veh in model.train.vehicles:
        j = model.train.body_index(veh.bodies[0])
        vj = v[j]
        davis += (
            veh.davis_a_N * np.tanh(vj / model.train.sign_speed_mps)
            + veh.davis_b_Ns_per_m * vj
            + veh.davis_c_Ns2_per_m2 * vj * abs(vj)
        )
    return float(masses @ accel + davis)


def test_curtius_kniffler_at_rest_is_the_stated_value():
    assert mu_dry(0.0) == pytest.approx(0.3315, abs=5e-5)  # the 7.5/44 + 0.161


@pytest.mark.parametrize("fidelity", ["point", "vehicle", "multibody"])
@pytest.mark.parametrize(("condition", "factor"), [("dry", 1.0), ("wet", WET)])
@pytest.mark.parametrize("voltage_V", [700.0, 10.0])
def test_starting_force_is_the_smaller_of_motor_and_adhesion(
    level, loco, fidelity, condition, factor, voltage_V
):
    # At rest on level track with the stall current V / R in every motor (no back-emf): at
    # 700 V the motors' 7.1 MN far exceed the adhesion, at 10 V (101 kN) they are far
    # below it, so the smooth saturation is exact at both.
    model = TrainModel(
        load_consist(FREIGHT, wagons=1, fidelity=fidelity), level, ModelOptions(yaw=False, adhesion=condition)
    )
    x = model.initial_state()
    x[model.slices()["i"]] = voltage_V / loco["resistance_ohm"]
    motor_N = loco["motors"] * loco["force_N_per_A"] * voltage_V / loco["resistance_ohm"]
    adhesion_N = factor * 0.33145454545 * loco["mass_kg"] * G_MPS2
    assert rail_force_N(model, x, voltage_V) == pytest.approx(min(motor_N, adhesion_N), rel=1e-9)


@pytest.mark.parametrize("speed_mps", [5.0, 15.0, 30.0])
@pytest.mark.parametrize("condition", ["dry", "wet"])
def test_force_at_speed_follows_the_law(level, loco, speed_mps, condition):
    model = TrainModel(
        load_consist(FREIGHT, wagons=1, fidelity="vehicle"),
        level,
        ModelOptions(yaw=False, adhesion=condition),
    )
    x = model.initial_state()
    x[model.slices()["v"]] = speed_mps
    x[model.slices()["i"]] = 20_000.0  # 2.4 MN of motor force: far beyond the limit
    factor = 1.0 if condition == "dry" else WET
    expected = factor * mu_dry(speed_mps) * loco["mass_kg"] * G_MPS2
    assert rail_force_N(model, x, 0.0) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("condition", ["dry", "wet"])
def test_friction_brake_is_limited_by_the_whole_train_weight(level, condition):
    # Every body's brake share within mu(v) times its weight: a demand of three times the
    # whole train's adhesion at 10 m/s transmits that adhesion (tanh(v / v_s) = 1 there),
    # a demand of half of it is transmitted whole.
    train = load_consist(FREIGHT, wagons=2, fidelity="vehicle")
    model = TrainModel(train, level, ModelOptions(yaw=False, adhesion=condition))
    x = model.initial_state()
    x[model.slices()["v"]] = 10.0
    factor = 1.0 if condition == "dry" else WET
    adhesion_N = factor * mu_dry(10.0) * sum(b.mass_kg for b in train.bodies) * G_MPS2
    assert rail_force_N(model, x, 0.0, 3.0 * adhesion_N) == pytest.approx(-adhesion_N, rel=1e-9)
    assert rail_force_N(model, x, 0.0, 0.5 * adhesion_N) == pytest.approx(-0.5 * adhesion_N, rel=1e-9)


def test_without_adhesion_the_motor_force_is_transmitted(level, loco):
    model = TrainModel(
        load_consist(FREIGHT, wagons=1, fidelity="point"), level, ModelOptions(yaw=False, adhesion="off")
    )
    x = model.initial_state()
    x[model.slices()["i"]] = 700.0 / loco["resistance_ohm"]
    motor_N = loco["motors"] * loco["force_N_per_A"] * 700.0 / loco["resistance_ohm"]
    assert rail_force_N(model, x, 700.0) == pytest.approx(motor_N, rel=1e-9)


def test_saturation_is_exact_below_the_knee_and_bounded_by_the_limit():
    force = np.linspace(-3.0, 3.0, 6001)
    out = np.array(saturate(force, 1.0)).ravel()
    inside = np.abs(force) <= ADHESION_KNEE
    assert np.array_equal(out[inside], force[inside])
    assert np.all(np.abs(out) <= 1.0)
    assert np.all(np.diff(out) >= 0.0)  # monotonic
    slope = np.diff(out) / np.diff(force)
    # no kink: the slope changes by at most the curvature's peak, 0.77 / (1 - knee) = 77,
    # times the step, 1e-3 (a kink at the knee would jump it by up to 1)
    assert np.max(np.abs(np.diff(slope))) < 0.08
    assert abs(out[-1]) > 0.9999  # at three times the limit it has reached it


def test_trains_without_an_adhesion_table_have_no_limit(route):
    gondola = load_train("br232_gondola")
    assert gondola.adhesion is None
    assert TrainModel(gondola, route, ModelOptions(yaw=False)).adhesion_factor is None
    with pytest.raises(SettingsError, match="no \\[adhesion\\] table"):
        TrainModel(gondola, route, ModelOptions(yaw=False, adhesion="wet"))
    with pytest.raises(SettingsError, match="adhesion must be one of"):
        ModelOptions(adhesion="icy")


def test_adhesion_table_is_validated(tmp_path):
    from rail_ocp.scenario.shipped import scenario_dir

    text = (scenario_dir() / "trains" / f"{FREIGHT}.toml").read_text()
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("wet_rail_factor = 0.7", "wet_rail_factor = 1.5"))
    with pytest.raises(ScenarioError, match=r"adhesion\.wet_rail_factor"):
        load_train(path)
    path.write_text(text.replace('law = "curtius_kniffler"', 'law = "polach"'))
    with pytest.raises(ScenarioError, match=r"adhesion\.law"):
        load_train(path)


# ------------------------------------------------------------------ simulations


@pytest.fixture(scope="module")
def climb(tmp_path_factory):
    """Wet rail on a 3 % climb from rest: the locomotive and 5 loaded wagons (570 t) need
    176 kN, the wet adhesion is 273 kN at rest and 210 kN at 10 m/s, the motors' current
    limit alone (feedback) gives 340 kN and 700 V (forward) meganewtons."""
    path = route_file(tmp_path_factory.mktemp("climb"), "climb", 0.03, 1500.0)
    train = load_consist(FREIGHT, wagons=5, fidelity="vehicle")
    return TrainModel(train, load_route(path), ModelOptions(yaw=False, adhesion="wet"))


def _loco_rail_force_N(model: TrainModel, sol) -> tuple[np.ndarray, np.ndarray]:
    """The locomotive's rail force at every output sample from the raw states, and the
    motors' force before adhesion: m a + coupler tension + Davis + gravity + brake share,
    each written out here (acceleration from the model's right-hand side at the state)."""
    train, sl = model.train, model.slices()
    x = sol.states
    n = x.shape[1]
    brake = np.zeros(n) if sol.brake_N is None else sol.brake_N
    accel = np.array(
        model.ode_with_brake.map(n)(x, sol.voltage_V.reshape(1, -1), brake.reshape(1, -1), model.p0)
    )
    j = model.ref
    loco_body = train.bodies[j]
    m = loco_body.mass_kg
    v = x[sl["v"]][j]
    coupler = next(link for link in train.links if link.kind == "coupler")
    a, b = train.body_index(coupler.leading), train.body_index(coupler.trailing)
    assert a == j
    e = np.vstack([x[sl["e"]][:j], np.zeros((1, n)), x[sl["e"]][j:]])  # the reference body has no deflection
    tension = coupler.k_N_per_m * (e[a] - e[b]) + coupler.c_Ns_per_m * (x[sl["v"]][a] - x[sl["v"]][b])
    veh = next(vh for vh in train.vehicles if loco_body.name in vh.bodies)
    davis = (
        veh.davis_a_N * np.tanh(v / train.sign_speed_mps)
        + veh.davis_b_Ns_per_m * v
        + veh.davis_c_Ns2_per_m2 * v * np.abs(v)
    )
    gravity = m * G_MPS2 * 0.03 / np.sqrt(1 + 0.03**2)
    brake_share = brake * m / train.mass_kg * np.tanh(v / train.sign_speed_mps)
    rail = m * accel[sl["v"]][j] + tension + davis + gravity + brake_share
    f_per_a = 2.0 * train.motors[0].torque_Nm_per_A / (0.5 * train.motors[0].wheel_diameter_m)
    motor = f_per_a * x[sl["i"]].sum(axis=0)
    return rail, motor


@pytest.mark.parametrize("run", ["forward", "feedback"])
def test_simulations_respect_the_adhesion_limit(climb, loco, run):
    sol = simulate_forward(climb, 700.0) if run == "forward" else simulate_feedback(climb, FeedbackSettings())
    v = sol.states[climb.slices()["v"]][climb.ref]
    rail, motor = _loco_rail_force_N(climb, sol)
    limit = WET * mu_dry(v) * loco["mass_kg"] * G_MPS2
    assert np.all(rail <= limit * (1 + 1e-6))
    assert np.any(motor > 1.05 * limit)  # the motors ask for more: without the limit, exceeded
    assert np.max(rail / limit) > 0.999  # and the limit is reached
    assert sol.states[0, -1] > 1400.0  # the train climbed to the finish


# ------------------------------------------------------------------ optimal control


def minimum_time(model: TrainModel, constrain=None, distance_m: float = 150.0, n: int = 50):
    """Minimum time over ``distance_m`` of level line from rest, within the current and
    power limits, and the limits ``constrain(ocp)`` adds (also used by
    tests/test_coupler_limits.py)."""
    train = model.train
    ocp = TrainOcp(model)
    nominal_s = 25.0
    s0 = float(model.initial_state()[0])
    ocp.minimize_time(scale=nominal_s)
    ocp.free_final_time((0.3, 3.0))
    ocp.bound("current_A", 0.0, train.current_max_A)
    ocp.subject_to(ocp.power_W, upper=train.power_max_W, scale=train.power_max_W)
    ocp.at_position(s0 + distance_m, passed=True, body=model.ref)
    if constrain is not None:
        constrain(ocp)
    sl = model.slices()
    scale = np.ones(model.nx)
    scale[sl["s"]], scale[sl["e"]], scale[sl["v"]], scale[sl["i"]] = 100.0, 0.05, 15.0, 3000.0
    ocp.scale_states(scale)
    tr = transcribe(ocp, n, nominal_s / n, 3, resolve_ipopt(IpoptSettings(tol=1e-9), model))
    t = tr.t_points
    accel = 2.0 * distance_m / nominal_s**2
    states = np.zeros((model.nx, len(t)))
    states[0] = s0 + 0.5 * accel * t**2
    states[sl["v"]] = accel * t
    states[sl["i"]] = 2000.0
    brake = np.zeros(n) if tr.braked else None
    res = tr.solve(tr.guess(states, np.full(len(tr.t_voltage), 300.0), brake, np.array([1.0])), tr.bounds())
    assert res.status == "Solve_Succeeded"
    return res


@pytest.fixture(scope="module")
def ocp_models(level):
    train = load_consist(FREIGHT, wagons=1, fidelity="vehicle")
    return {c: TrainModel(train, level, ModelOptions(yaw=False, adhesion=c)) for c in ("off", "wet")}


def test_adhesion_constraint_lengthens_the_minimum_time(ocp_models, loco):
    free = minimum_time(ocp_models["off"])
    wet = minimum_time(ocp_models["wet"], lambda ocp: adhesion_limit(ocp, WET))
    model = ocp_models["wet"]
    assert wet.time_s[-1] > free.time_s[-1] * 1.02
    force, _ = (np.array(a) for a in model.driven_axles(wet.states, model.p0))
    v = wet.states[model.slices()["v"]]
    # each driven axle carries 20 t; at vehicle fidelity the six sit on the loco body
    axle_limit = WET * mu_dry(v[model.ref]) * loco["mass_kg"] / 6 * G_MPS2
    ratio = np.abs(force) / axle_limit
    assert ratio.max() <= ADHESION_KNEE * (1 + 1e-6)  # within the limit at every collocation point
    assert ratio.max() >= ADHESION_KNEE * (1 - 1e-4)  # and it binds
    # without the constraint the optimum exceeds the wet limit (the motors' 340 kN)
    force_free = np.array(model.driven_axles(free.states, model.p0)[0])
    assert (
        force_free / (WET * mu_dry(free.states[model.slices()["v"]][model.ref]) * 20_000.0 * G_MPS2)
    ).max() > 1.2


# ------------------------------------------------------------------ command line


def test_cli_adhesion_option_reaches_the_model(tmp_path, loco):
    import json

    import pandas as pd
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    climb = route_file(tmp_path, "climb", 0.03, 1500.0)
    times = {}
    for condition in ("wet", "off"):
        out = tmp_path / condition
        args = ["forward", "--route", climb, "--train", FREIGHT, "--wagons", "5", "--fidelity", "vehicle",
                "--voltage", "700", "--adhesion", condition, "-q", "--out", str(out)]  # fmt: skip
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, result.output
        times[condition] = json.loads((out / "forward_summary.json").read_text())["journey_time_s"]
        frame = pd.read_csv(out / "forward.csv")
        limit = WET * mu_dry(frame["speed_mps"].to_numpy()) * loco["mass_kg"] * G_MPS2
        within = bool(np.all(frame["tractive_force_N"].to_numpy() <= limit * (1 + 1e-6)))
        assert within == (condition == "wet")
    assert times["wet"] > 2.0 * times["off"]  # 700 V on wet rail: at most 273 kN, not MN
    result = CliRunner().invoke(app, ["forward", "--train", FREIGHT, "--adhesion", "icy", "-q"])
    assert result.exit_code == 1
    assert "adhesion must be one of dry, wet, off" in result.output
