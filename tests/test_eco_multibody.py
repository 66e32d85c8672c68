"""Energy-optimal driving of a train of many bodies (issue #17): the class 232 with
wagons at point, vehicle and multibody fidelity.

The warm start's deflections are checked against the closed-form coupler force of a
locomotive pulling one wagon and against the model's own accelerations; the fidelities
against each other (the same train must need the same energy where no coupler limit
binds)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp import eco
from rail_ocp.ocp.warm_start import quasi_static, quasi_static_deflections
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.loader import parse_route

LINE_M = 1300.0
LIMIT_MPS = 20.0
FRONT_START_M = 100.0


def _model(fidelity: str, wagons: int = 1) -> TrainModel:
    """The class 232 with loaded wagons on a level line, its front body at
    :data:`FRONT_START_M` at the start whatever the fidelity (the route's start is the
    rear's position, and the front body is the train itself at point fidelity, the
    locomotive at vehicle fidelity and its leading wheelset at multibody fidelity), and
    the run ends when the front body reaches the end of the line: every fidelity drives
    the same distance."""
    train = load_consist("class232_freight", wagons=wagons, load="loaded", fidelity=fidelity)
    offsets = [b.offset_m for b in train.bodies]
    rear_m = FRONT_START_M - (max(offsets) - offsets[train.front_index])
    route = parse_route(
        {
            "route": {"name": "level"},
            "sections": [{"length_m": LINE_M}],
            "speed_limits": [{"position_m": 0.0, "speed_mps": LIMIT_MPS}],
            "start": {"rear_position_m": rear_m},
            "finish": {"body": "front"},
        }
    )
    return TrainModel(train, route, ModelOptions(yaw=False))


def _davis_N(vehicle, v: float, sign_speed_mps: float) -> float:
    return (
        vehicle.davis_a_N * np.tanh(v / sign_speed_mps)
        + vehicle.davis_b_Ns_per_m * v
        + vehicle.davis_c_Ns2_per_m2 * v * v
    )


def test_the_coupler_carries_the_wagons_share_of_the_acceleration():
    """Locomotive and one wagon at vehicle fidelity: the coupler's tension is the wagon's
    mass times the train's acceleration plus the wagon's resistance, ``T = m_w a + R_w``,
    with ``a = (F - R_loco - R_w) / M`` and ``F`` the six motors' force, Eq. (7)."""
    model = _model("vehicle")
    train = model.train
    sl = model.slices()
    speed, current, volts = 12.0, 1500.0, 500.0
    x = np.zeros((model.nx, 1))
    x[0] = 300.0
    x[sl["v"]] = speed
    x[sl["i"]] = current
    deflection = quasi_static_deflections(model, x, np.array([volts]), np.array([0.0]))
    loco, wagon = train.vehicles
    force_N = sum(
        2.0 * m.torque_Nm_per_A * m.count * len(m.wheelsets) / (0.5 * m.wheel_diameter_m) * current
        for m in train.motors
    )
    vs = train.sign_speed_mps
    r_loco, r_wagon = _davis_N(loco, speed, vs), _davis_N(wagon, speed, vs)
    accel = (force_N - r_loco - r_wagon) / train.mass_kg
    wagon_kg = train.bodies[1].mass_kg
    tension_N = wagon_kg * accel + r_wagon
    k = train.links[0].k_N_per_m
    # the wagon trails: a stretched coupler has the wagon behind its rigid place
    assert deflection.shape == (1, 1)
    assert deflection[0, 0] == pytest.approx(-tension_N / k, rel=1e-9)
    assert tension_N > 5e4  # a real pull (78 kN), not a vanishing one


def test_every_body_accelerates_alike_at_the_quasi_static_deflections():
    """Multibody, two wagons (wheelsets, bogies, carbodies, couplers: a tree of 15 links):
    at the deflections the warm start gives, the model's own right-hand side accelerates
    every body alike, though the motors push only the wheelsets and the brake and the
    resistances act on every body by mass."""
    model = _model("multibody", wagons=2)
    sl = model.slices()
    for speed, current, brake in ((3.0, 2500.0, 0.0), (15.0, 600.0, 0.0), (10.0, 0.0, 9e4)):
        x = np.zeros((model.nx, 1))
        x[0] = 400.0
        x[sl["v"]] = speed
        x[sl["i"]] = current
        volts = np.array([20.0 * speed + 0.012 * current])
        x[sl["e"]] = quasi_static_deflections(model, x, volts, np.array([brake]))
        accel = np.array(model.ode_with_brake(x, volts, brake, model.p0)).ravel()[sl["v"]]
        assert np.ptp(accel) < 1e-9 * max(np.abs(accel).max(), 1e-3)
        assert np.abs(x[sl["e"]]).max() > 1e-4  # the couplers carry the wagons


def test_quasi_static_leaves_a_train_of_one_body_alone():
    model = _model("point")
    flat = eco.flat_out_run(model, 20.0, points=200)
    assert quasi_static(model, flat) is flat


@pytest.fixture(scope="module")
def by_fidelity():
    """The eco optimum at each fidelity, at one trip time: 15 % over the point train's
    flat-out run, in time (along the track, the multibody train takes 200 s here)."""
    trip_s = 1.15 * float(eco.flat_out_run(_model("point"), 20.0).time_s[-1])
    settings = eco.EcoSettings(interval_s=1.0)
    return {
        f: eco.solve_eco(_model(f), settings, trip_time_s=trip_s) for f in ("point", "vehicle", "multibody")
    }


@pytest.mark.slow  # the multibody NLP: about 100 s on a loaded 2-core machine
@pytest.mark.parametrize("fidelity", ["point", "vehicle", "multibody"])
def test_every_fidelity_solves_and_replays(by_fidelity, fidelity):
    s = by_fidelity[fidelity].summary
    # the multibody train's Ipopt settings accept 1e-4 (defaults.resolve_ipopt): the round
    # trip below is the check of the result
    assert s["ipopt_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert s["trip_time_s"] <= s["trip_time_limit_s"] * (1 + 1e-8)
    assert abs(s["roundtrip"]["arrival_time_difference"]) <= 1e-3
    assert abs(s["roundtrip"]["energy_difference"]) <= 1e-3
    assert (by_fidelity[fidelity].frame["speed_mps"] <= LIMIT_MPS + 1e-3).all()


@pytest.mark.slow
@pytest.mark.parametrize("fidelity", ["vehicle", "multibody"])
def test_the_fidelities_need_the_same_energy(by_fidelity, fidelity):
    """Issue #17: point, vehicle and multibody fidelity of one train, no coupler limit:
    the same energy to 0.5 %."""
    point = by_fidelity["point"].summary["energy_kWh"]
    assert by_fidelity[fidelity].summary["energy_kWh"] == pytest.approx(point, rel=5e-3)


def _hilly_model(wagons: int) -> TrainModel:
    """The class 232 with loaded wagons at vehicle fidelity on 2.4 km: level, a 0.5 %
    climb, level; 20 m/s, a 15 m/s restriction, 22 m/s."""
    route = parse_route(
        {
            "route": {"name": "hilly"},
            "sections": [{"length_m": 960.0}, {"length_m": 720.0, "gradient": 0.005}, {"length_m": 720.0}],
            "speed_limits": [
                {"position_m": 0.0, "speed_mps": 20.0},
                {"position_m": 1200.0, "speed_mps": 15.0},
                {"position_m": 1680.0, "speed_mps": 22.0},
            ],
            "start": {"rear_position_m": 100.0},
            "finish": {"body": "front"},
        }
    )
    train = load_consist("class232_freight", wagons=wagons, load="loaded", fidelity="vehicle")
    return TrainModel(train, route, ModelOptions(yaw=False))


@pytest.fixture(scope="module")
def windowed():
    """The hilly line with one wagon, along the track: the single NLP and three windows
    of 800 m."""
    from rail_ocp.ocp.eco_windows import point_model, solve_eco_windows

    model = _hilly_model(wagons=1)
    settings = eco.EcoSettings()
    trip_s = 1.15 * float(eco.flat_out_run(point_model(model), 20.0).time_s[-1])
    single = eco.solve_eco(model, settings, trip_time_s=trip_s).summary
    return model, trip_s, single, solve_eco_windows(model, settings, trip_s, window_m=800.0)


def test_the_windows_keep_the_timetable(windowed):
    """The windows join into one run from the start to the finish, at rest, within the
    trip time, every window solved."""
    model, trip_s, _, windows = windowed
    s = windows.summary
    assert len(s["windows"]) == 3
    assert s["ipopt_status"] == "Solve_Succeeded"
    assert s["trip_time_s"] <= trip_s * (1 + 1e-8)
    front = windows.nlp.positions_m[model.train.front_index]
    assert front[-1] == pytest.approx(2400.0, abs=1e-3)
    assert windows.nlp.speed_mps[-1] <= eco.STOP_SPEED_MPS + 1e-6
    assert np.all(np.diff(windows.nlp.time_s) > 0)
    # no step back at a join (the collocation polynomial of the first interval, from the
    # relaxed couplers at rest, dips by 0.06 mm)
    assert np.all(np.diff(front) > -1e-3)


def test_the_windows_give_the_single_nlps_energy(windowed):
    """Issue #17: the decomposition (point-mass boundary times and speeds, each window's
    NLP looking one window ahead) gives the energy of the one NLP over the whole line to
    0.2 % (measured: +0.10 %)."""
    _, _, single, windows = windowed
    assert windows.summary["energy_kWh"] == pytest.approx(single["energy_kWh"], rel=2e-3)


class _Transcribed(Exception):
    """Raised by the stand-in transcription once it has seen Ipopt's settings."""


@pytest.mark.parametrize(("fidelity", "coupled"), [("point", False), ("vehicle", True)])
def test_a_train_with_couplers_starts_the_barrier_at_coupled_mu_init(monkeypatch, fidelity, coupled):
    """Ipopt's barrier starts at ``EcoSettings.coupled_mu_init`` for a train with couplers
    (at 0.1 its many inactive coupler and adhesion inequalities drive the first iterates to
    the slowest run allowed) and at ``ipopt.mu_init`` for a train of one body."""
    seen = {}

    def transcribe(ocp, n, h, degree, ipopt, *args, **kwargs):
        seen["mu_init"] = ipopt.mu_init
        raise _Transcribed

    monkeypatch.setattr(eco, "transcribe", transcribe)
    model = _model(fidelity)
    settings = eco.EcoSettings(coupled_mu_init=3e-5)
    flat = eco.flat_out_run(model, settings.limit_width_m)
    t_s = float(flat.time_s[-1])
    with pytest.raises(_Transcribed):
        eco._solve(eco.minimum_time_problem(model, settings, t_s), quasi_static(model, flat), t_s, settings)
    assert seen["mu_init"] == (3e-5 if coupled else settings.ipopt.mu_init)
    assert settings.ipopt.mu_init != 3e-5


@pytest.mark.parametrize(
    ("fidelity", "given", "expected"),
    [("point", None, None), ("vehicle", None, 2e-3), ("vehicle", 1e-5, 1e-5)],
)
def test_a_train_with_couplers_factorises_at_coupled_mumps_pivtol(monkeypatch, fidelity, given, expected):
    """MUMPS's pivot tolerance is ``EcoSettings.coupled_mumps_pivtol`` for a train with
    couplers (at Ipopt's 1e-6 its KKT matrix's factorisation needs several refinement
    solves per iteration, docs/performance.md), unless the Ipopt settings give one; a
    train of one body keeps Ipopt's default."""
    seen = {}

    def transcribe(ocp, n, h, degree, ipopt, *args, **kwargs):
        seen["pivtol"] = ipopt.options.get("mumps_pivtol")
        raise _Transcribed

    monkeypatch.setattr(eco, "transcribe", transcribe)
    model = _model(fidelity)
    settings = eco.EcoSettings(coupled_mumps_pivtol=2e-3)
    if given is not None:
        options = dict(settings.ipopt.options) | {"mumps_pivtol": given}
        settings = replace(settings, ipopt=replace(settings.ipopt, options=options))
    flat = eco.flat_out_run(model, settings.limit_width_m)
    t_s = float(flat.time_s[-1])
    # a warm start (the coupler back-off's solves) too
    assert eco._ipopt_settings(model, settings, warm=True).options.get("mumps_pivtol") == expected
    with pytest.raises(_Transcribed):
        eco._solve(eco.minimum_time_problem(model, settings, t_s), quasi_static(model, flat), t_s, settings)
    assert seen["pivtol"] == expected


@pytest.mark.parametrize("value", [0.0, 1.0, -1e-4, float("nan")])
def test_coupled_mumps_pivtol_must_lie_between_0_and_1(value):
    from rail_ocp.errors import SettingsError

    with pytest.raises(SettingsError, match="coupled_mumps_pivtol"):
        eco.EcoSettings(coupled_mumps_pivtol=value)


@pytest.mark.parametrize("value", [0.0, -1e-4, float("nan"), float("inf")])
def test_coupled_mu_init_must_be_a_positive_number(value):
    from rail_ocp.errors import SettingsError

    with pytest.raises(SettingsError, match="coupled_mu_init"):
        eco.EcoSettings(coupled_mu_init=value)
