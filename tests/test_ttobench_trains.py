"""TTOBench v1.5 trains and journeys (#17): loaded, converted to SI, modelled, validated.

The SI values are checked against the JSON files read here without rail_ocp and
converted by hand (1 kN/(km/h) = 3600 N/(m/s), 1 kN/(km/h)^2 = 12960 N/(m/s)^2); the
simulations against closed forms solved here: the force-limited acceleration
``(F_max - R(v) - m g sin(theta)) / (m (1 + rho))`` and the power-limited steady speed,
the root of ``P_max / v = r0 + r1 v + r2 v^2 + m g sin(theta)``.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reference.profiles import ReferenceSettings
from rail_ocp.scenario import Journey, ScenarioError, load_route, load_train, scenario_dir
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.journey import known_journeys, load_journey, parse_journey
from rail_ocp.scenario.ttobench import known_ttobench, parse_ttobench, route_to_ttobench
from rail_ocp.scenario.ttobench_train import (
    COPPER_LOSS,
    known_ttobench_trains,
    parse_ttobench_train,
)
from rail_ocp.simulate.integrate import FeedbackSettings, simulate_feedback

SHIPPED = scenario_dir() / "ttobench"
TRAINS = ["CH_Stadler_FLIRT_TPF", "CH_Stadler_KISS_SBB", "CN_Beijing_Subway", "NL_Intercity_VIRM6"]
JOURNEY = "CH_StGallen_Wil_Journey_01"
G = 9.81


def raw_train(train_id: str) -> dict[str, Any]:
    return json.loads((SHIPPED / "trains" / f"{train_id}.json").read_text())


def raw_journey(journey_id: str = JOURNEY) -> dict[str, Any]:
    return json.loads((SHIPPED / "journeys" / f"{journey_id}.json").read_text())


# --------------------------------------------------------------------------- shipped data


def test_four_trains_and_the_journey_ship_with_license() -> None:
    assert known_ttobench_trains() == TRAINS
    assert known_journeys() == [JOURNEY]
    for name in ("LICENSE", "SOURCE.txt", "README.md", "trains/README.md", "journeys/README.md"):
        assert (SHIPPED / name).is_file(), name
    assert "BSD 2-Clause" in (SHIPPED / "LICENSE").read_text()
    assert "v1.5" in (SHIPPED / "SOURCE.txt").read_text()


def test_wheel_includes_the_trains_and_journeys() -> None:
    """pyproject's force-include ships the whole scenarios/ folder, subfolders too."""
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert '"scenarios" = "rail_ocp/scenarios"' in text


# --------------------------------------------------------------------------- trains


@pytest.mark.parametrize("train_id", TRAINS)
def test_train_loads_in_si(train_id: str) -> None:
    doc = raw_train(train_id)
    train = load_train(f"ttobench:{train_id}")
    lim = train.limits
    assert lim is not None
    assert train.name == train_id
    assert len(train.bodies) == 1 and not train.links and len(train.vehicles) == 1
    # the four files give mass in kg, rho in %, powers in kW, forces in kN, speed in km/h
    rho = doc["rho"]["value"] / 100.0
    assert lim.static_mass_kg == doc["mass"]["value"]
    assert lim.rotating_mass_factor == pytest.approx(rho, rel=1e-15)
    assert train.mass_kg == pytest.approx(doc["mass"]["value"] * (1.0 + rho), rel=1e-15)
    assert lim.traction_power_max_W == pytest.approx(1000.0 * doc["max traction power"]["value"])
    assert lim.regen_power_max_W == pytest.approx(1000.0 * doc["max reg braking power"]["value"])
    assert lim.traction_force_max_N == pytest.approx(1000.0 * doc["max traction force"]["value"])
    assert lim.regen_force_max_N == pytest.approx(1000.0 * doc["max reg braking force"]["value"])
    assert lim.pneumatic_force_max_N == pytest.approx(1000.0 * doc["max pn braking force"]["value"])
    assert lim.speed_max_mps == pytest.approx(doc["max speed"]["value"] / 3.6)
    assert lim.davis_N == pytest.approx(1000.0 * doc["rolling resistance r0"]["value"])
    assert lim.davis_Ns_per_m == pytest.approx(3600.0 * doc["rolling resistance r1"]["value"])
    assert lim.davis_Ns2_per_m2 == pytest.approx(12960.0 * doc["rolling resistance r2"]["value"])
    assert lim.traction_efficiency == pytest.approx(doc["efficiency traction"]["value"] / 100.0)
    assert lim.regen_efficiency == pytest.approx(doc["efficiency reg brake"]["value"] / 100.0)
    veh = train.vehicles[0]
    assert (veh.davis_a_N, veh.davis_b_Ns_per_m, veh.davis_c_Ns2_per_m2) == (
        lim.davis_N,
        lim.davis_Ns_per_m,
        lim.davis_Ns2_per_m2,
    )
    # gravity acts on the static mass although the body carries the inertial one
    assert train.mass_kg * train.gravity_mps2 == pytest.approx(doc["mass"]["value"] * G, rel=1e-14)
    assert train.current_max_A is not None and train.power_max_W == lim.traction_power_max_W


def test_virm6_by_hand() -> None:
    """NL_Intercity_VIRM6: 391 t, rho 6 %, r0 5.854 kN, r1 0.0206 kN/(km/h), r2 0.001 kN/(km/h)^2."""
    lim = load_train("ttobench:NL_Intercity_VIRM6").limits
    assert lim is not None
    assert lim.inertial_mass_kg == pytest.approx(414_460.0)
    assert lim.davis_N == pytest.approx(5854.0)
    assert lim.davis_Ns_per_m == pytest.approx(74.16)
    assert lim.davis_Ns2_per_m2 == pytest.approx(12.96)
    assert lim.deceleration_max_mps2 == 0.66 and lim.acceleration_max_mps2 is None
    assert lim.tunnel_resistance_Ns2_per_m2 == () and lim.etcs is None
    assert lim.seats is None and lim.length_m is None


def test_flirt_optional_fields_by_hand() -> None:
    """The FLIRT carries every optional field: seats, coaches, length, tunnels, ETCS."""
    lim = load_train("ttobench:CH_Stadler_FLIRT_TPF").limits
    assert lim is not None
    assert (lim.seats, lim.coaches, lim.length_m) == (167, 4, 58.6)
    assert lim.acceleration_max_mps2 == 1.1 and lim.deceleration_max_mps2 == 1.1
    # 0.0011698 and 0.0005579 kN/(km/h)^2 at 24 and 40 m^2
    np.testing.assert_allclose(
        lim.tunnel_resistance_Ns2_per_m2, [(24, 15.160608), (40, 7.230384)], rtol=1e-12
    )
    etcs = lim.etcs
    assert etcs is not None
    assert etcs.emergency_brake_mps2 == ((0, 0.9), (20, 0.85), (40, 0.8), (60, 0.75))
    assert etcs.service_brake_mps2[-1] == (60, 0.4)
    assert (etcs.dry_rail_correction, etcs.wet_rail_correction) == (0.8, 0.9)
    assert (etcs.traction_cutoff_delay_s, etcs.emergency_brake_build_up_s, etcs.service_brake_build_up_s) == (
        1,
        4,
        3,
    )
    assert etcs.speed_uncertainty == pytest.approx(0.0298)


def test_beijing_zero_r1_and_pneumatic_brake_are_valid() -> None:
    """r1 = 0, rho = 0 and a pneumatic brake of 0 are allowed (non-negative fields)."""
    train = load_train("ttobench:CN_Beijing_Subway")
    assert train.limits is not None
    assert train.limits.davis_Ns_per_m == 0.0 and train.limits.pneumatic_force_max_N == 0.0
    assert train.mass_kg == 278_000.0 and train.gravity_mps2 == G
    assert train.brake_max_force_N == 260_000.0  # regenerative only, no deceleration limit


def test_brake_is_regenerative_and_pneumatic_within_the_deceleration_limit() -> None:
    train = load_train("ttobench:NL_Intercity_VIRM6")
    # 142.5 + 273.5 kN = 416 kN, more than 0.66 m/s^2 x 414.46 t = 273.54 kN
    assert train.brake_max_force_N == pytest.approx(0.66 * 414_460.0)
    assert train.brake_deceleration_mps2 == pytest.approx(0.66)


def test_path_and_consist_dispatch(tmp_path: Path) -> None:
    path = tmp_path / "NL_Intercity_VIRM6.json"
    path.write_text(json.dumps(raw_train("NL_Intercity_VIRM6")))
    by_path = load_train(path)
    by_name = load_train("ttobench:NL_Intercity_VIRM6")
    assert by_path.limits == by_name.limits and by_path.motors == by_name.motors
    assert load_consist("ttobench:NL_Intercity_VIRM6", fidelity="point").mass_kg == by_name.mass_kg
    with pytest.raises(ScenarioError, match=r"did you mean 'NL_Intercity_VIRM6'"):
        load_consist("ttobench:NL_Intercity_VIRM")


@pytest.mark.parametrize("train_id", TRAINS)
def test_model_builds(train_id: str) -> None:
    model = TrainModel(load_train(f"ttobench:{train_id}"), load_route("ttobench:00_reference"))
    assert model.nb == 1 and model.nm == 1


def _uphill(permil: float, length_m: float) -> Any:
    doc = {
        "metadata": {"id": "uphill", "library version": "TTOBench v1.5"},
        "stops": {"unit": "m", "values": [0.0, length_m]},
        "speed limits": {"units": {"position": "m", "velocity": "km/h"}, "values": [[0.0, 140]]},
        "gradients": {"units": {"position": "m", "slope": "permil"}, "values": [[0.0, permil]]},
    }
    return parse_ttobench(doc, "uphill.json")


@pytest.fixture(scope="module")
def virm6_uphill() -> Any:
    """VIRM6 from rest up 20 permil for 30 km, asked for 38 m/s: it runs at full force,
    then at full power, and settles where the power no longer overcomes the resistance."""
    train = load_train("ttobench:NL_Intercity_VIRM6")
    model = TrainModel(train, _uphill(20.0, 30_000.0), ModelOptions(yaw=False))
    fb = FeedbackSettings(reference=ReferenceSettings(desired_speed_mps=38.0))
    return train, simulate_feedback(model, fb)


def test_feedback_steady_speed_at_the_power_limit(virm6_uphill: Any) -> None:
    _, sol = virm6_uphill
    m, sin_theta = 391_000.0, 0.02 / np.sqrt(1 + 0.02**2)
    roots = np.roots([12.96, 74.16, 5854.0 + m * G * sin_theta, -2_157_000.0])
    v_steady = max(r.real for r in roots if abs(r.imag) < 1e-9)
    assert v_steady == pytest.approx(23.573, abs=1e-3)  # 84.9 km/h
    # The equivalent motor's copper loss, COPPER_LOSS x (v_c / v)^2 of the power with v_c
    # = P / F_max = 10.08 m/s, is the only gap between the electrical and the wheel power.
    loss = COPPER_LOSS * (2157.0 / 213.9 / v_steady) ** 2
    assert loss == pytest.approx(0.00915, rel=1e-3)
    assert sol.speed_mps[-1] == pytest.approx(v_steady, rel=loss)
    assert sol.tractive_force_N[-1] * sol.speed_mps[-1] == pytest.approx(2_157_000.0, rel=loss)
    # it has settled: the last 100 s change the speed by less than 1 mm/s
    assert abs(sol.speed_mps[-1] - sol.speed_mps[-101]) < 1e-3


def test_feedback_acceleration_at_the_force_limit(virm6_uphill: Any) -> None:
    """Below v_c the force is F_max; the inertial mass m (1 + rho) accelerates, gravity
    acts on m. (Gravity on m (1 + rho) would give 3.5 % less.)"""
    _, sol = virm6_uphill
    v, t = sol.speed_mps, sol.time_s
    i = int(np.searchsorted(v, 5.0))
    accel = (v[i + 1] - v[i - 1]) / (t[i + 1] - t[i - 1])
    m, sin_theta = 391_000.0, 0.02 / np.sqrt(1 + 0.02**2)
    resistance = 5854.0 + 74.16 * v[i] + 12.96 * v[i] ** 2 + m * G * sin_theta
    expected = (213_900.0 - resistance) / (m * 1.06)
    # the current reaches its limit with the motor's time constant of 1 s (t = 16 s here)
    assert t[i] > 10.0
    assert sol.tractive_force_N[i] == pytest.approx(213_900.0, rel=1e-4)
    # a central difference over 2 s of a smoothly varying acceleration
    assert accel == pytest.approx(expected, rel=2e-4)


# --------------------------------------------------------------------------- journeys


def test_journey_loads_with_its_track() -> None:
    journey = load_journey(f"ttobench:{JOURNEY}")
    assert isinstance(journey, Journey)
    assert journey.name == JOURNEY
    assert journey.route.name == "CH_StGallen_Wil"
    assert journey.route.length_m == 29556.1
    assert journey.route.etcs is not None and journey.route.etcs.intervention_correction == 1.15
    rows = raw_journey()["timing points"]["values"]
    assert len(journey.timing_points) == len(rows) == 6
    for point, row in zip(journey.timing_points, rows, strict=True):
        assert point.position_m == row[0]
        assert (point.earliest_s, point.latest_s) == (row[1], row[2])
        for got, kmh in ((point.speed_min_mps, row[3]), (point.speed_max_mps, row[4])):
            assert got is None if kmh is None else got == pytest.approx(kmh / 3.6)
    assert [p.is_stop for p in journey.timing_points] == [True, False, True, True, False, True]
    assert journey.sections == ((0, 2), (3, 5))
    # arrival at 15 km within 620-680 s, departure within 800-840 s
    assert journey.dwell_times_s == ((15000.0, 120.0, 220.0),)


def test_journey_by_path_finds_the_shipped_track(tmp_path: Path) -> None:
    path = tmp_path / f"{JOURNEY}.json"
    path.write_text(json.dumps(raw_journey()))
    assert load_journey(path).timing_points == load_journey(f"ttobench:{JOURNEY}").timing_points


# --------------------------------------------------------------------------- bad files


def _mutate(doc: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    node = out
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


_DELETE = object()

BAD_TRAINS = [
    (("mass", "unit"), "lb", "mass.unit"),
    (("mass", "value"), -1.0, "mass.value"),
    (("mass", "value"), "391000", "mass.value"),
    (("mass", "value"), True, "mass.value"),
    (("max speed",), _DELETE, "max speed"),
    (("rolling resistance r1", "unit"), "N/(km/h)", "rolling resistance r1.unit"),
    (("rolling resistance r2", "value"), 0.0, "rolling resistance r2.value"),
    (("rho", "value"), -6.0, "rho.value"),
    (("efficiency traction", "value"), 120.0, "efficiency traction"),
    (("efficiency reg brake",), _DELETE, "efficiency reg brake"),
    (("max deceleration", "value"), float("inf"), "max deceleration.value"),
    (("num seats",), {"unit": "-", "value": 2.5}, "num seats.value"),
    (
        ("tunnel resistance",),
        {"units": {"cross section": "m^2", "coefficient": "kg/m"}, "values": [[24]]},
        "tunnel resistance.values[0][1]",
    ),
    (("metadata", "library version"), _DELETE, "metadata.library version"),
    (("metadata", "id"), "NL_Intercity_VIRM7", "metadata.id"),
    (("mas",), {"unit": "kg", "value": 1.0}, "mas"),
]


@pytest.mark.parametrize(
    ("path", "value", "field"), BAD_TRAINS, ids=[b[2] + str(i) for i, b in enumerate(BAD_TRAINS)]
)
def test_bad_train_names_the_field(tmp_path: Path, path: tuple[Any, ...], value: Any, field: str) -> None:
    doc = _mutate(raw_train("NL_Intercity_VIRM6"), path, value)
    file = tmp_path / "NL_Intercity_VIRM6.json"
    file.write_text(json.dumps(doc))
    with pytest.raises(ScenarioError) as info:
        load_train(file)
    assert info.value.field == field
    assert "\n" not in str(info.value) and str(file) in str(info.value)


def _flirt_etcs(**changes: Any) -> dict[str, Any]:
    doc = raw_train("CH_Stadler_FLIRT_TPF")
    doc["ETCS braking data"].update(changes)
    return doc


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (_flirt_etcs(T_bs=None), "ETCS braking data.T_bs"),
        (_flirt_etcs(v_uncertainty={"unit": "%", "value": 150}), "ETCS braking data.v_uncertainty"),
        (
            _flirt_etcs(
                A_brake_service={
                    "units": {"velocity": "m/s", "deceleration": "m/s^2"},
                    "values": [[20, 0.5], [20, 0.4]],
                }
            ),
            "ETCS braking data.A_brake_service.values",
        ),
    ],
)
def test_bad_etcs_names_the_field(doc: dict[str, Any], field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_ttobench_train(doc, "CH_Stadler_FLIRT_TPF.json")
    assert info.value.field == field


def test_unreadable_train_file(tmp_path: Path) -> None:
    file = tmp_path / "broken.json"
    file.write_text('{"metadata": ')
    with pytest.raises(ScenarioError, match="not valid JSON") as info:
        load_train(file)
    assert info.value.field == "train"


BAD_JOURNEYS = [
    (("timing points", "values", 2, 0), 11000, "timing points.values[2]"),  # 11 km after 12.5 km
    (("timing points", "values", 0, 4), 50, "timing points.values[0]"),  # departs moving
    (("timing points", "values", 1, 1), 600, "timing points.values[1]"),  # 600 s > 540 s
    (("timing points", "values", 1, 1), -5, "timing points.values[1][1]"),
    (("timing points", "values", 4), [20000, 1200, 1250, 0, 0], "timing points.values[4]"),  # a lone stop
    (("timing points", "values", 5, 0), 30000, "timing points.values[5]"),  # past the track's end
    (
        ("timing points", "units", "lower speed constraint"),
        "mph",
        "timing points.units.lower speed constraint",
    ),
    (("timing pointz",), [], "timing pointz"),
    (("metadata", "id"), "CH_Bern_Journey_01", "metadata.id"),
    (("metadata", "associated track"), "CH_StGallen_Wi", "metadata.id"),
]


@pytest.mark.parametrize(
    ("path", "value", "field"), BAD_JOURNEYS, ids=[b[2] + str(i) for i, b in enumerate(BAD_JOURNEYS)]
)
def test_bad_journey_names_the_field(path: tuple[Any, ...], value: Any, field: str) -> None:
    doc = _mutate(raw_journey(), path, value)
    with pytest.raises(ScenarioError) as info:
        parse_journey(doc, f"{doc['metadata']['id']}.json")
    assert info.value.field == field


def test_journey_three_points_at_one_position() -> None:
    doc = raw_journey()
    doc["timing points"]["values"].insert(3, [15000, 700, 790, 0, 0])
    with pytest.raises(ScenarioError, match="more than two") as info:
        parse_journey(doc, f"{JOURNEY}.json")
    assert info.value.field == "timing points.values[4]"


def test_journey_unknown_track() -> None:
    doc = raw_journey()
    doc["metadata"]["associated track"] = "XX_Nowhere"
    doc["metadata"]["id"] = "XX_Nowhere_Journey_01"
    with pytest.raises(ScenarioError, match="unknown track 'XX_Nowhere'") as info:
        parse_journey(doc, "/nonexistent/XX_Nowhere_Journey_01.json")
    assert info.value.field == "metadata.associated track"


# --------------------------------------------------------------------------- v1.5 tracks


def test_tunnels_are_read_and_written_back() -> None:
    route = load_route("ttobench:00_reference_with_tunnels")
    assert [(t.position_m, t.length_m, t.cross_section_m2) for t in route.tunnels] == [
        (7000.0, 1050.0, 40.0),
        (20000.0, 5050.0, 24.0),
    ]
    again = parse_ttobench(route_to_ttobench(route), "again.json")
    assert again.tunnels == route.tunnels
    stgallen = load_route("ttobench:CH_StGallen_Wil")
    assert parse_ttobench(route_to_ttobench(stgallen), "again.json").etcs == stgallen.etcs


def test_tunnel_past_the_end_names_the_row() -> None:
    doc = json.loads((SHIPPED / "00_reference_with_tunnels.json").read_text())
    doc["tunnels"]["values"][1] = [48000.0, 1000.0, 24.0]
    with pytest.raises(ScenarioError, match="past the track's end") as info:
        parse_ttobench(doc, "00_reference_with_tunnels.json")
    assert info.value.field == "tunnels.values[1]"


# --------------------------------------------------------------------------- runs on TTOBench tracks

REAL = [t for t in known_ttobench() if not t.startswith("00_")]  # the five real lines; 00_* are synthetic
RUNS = [(track, train) for track in REAL for train in TRAINS] + [
    (track, "NL_Intercity_VIRM6") for track in known_ttobench() if track not in REAL
]


@pytest.mark.parametrize(("track", "train_id"), RUNS)
def test_feedback_runs_within_the_limits(track: str, train_id: str) -> None:
    """The CLI's feedback defaults (K = 500, profile auto) from stop to stop: no motor
    braking (rectifier), the brake within its limit, the force within F_max and the wheel
    power within P_max. The last two hold to the lag of the current behind the voltage
    limit (the motor's time constant of 1 s times the rate of change of the limit): at
    most 2e-5 of F_max and 0.6 % of P_max on these runs, so 1e-4 and 1 %."""
    train = load_train(f"ttobench:{train_id}")
    lim = train.limits
    model = TrainModel(train, load_route(f"ttobench:{track}"), ModelOptions(yaw=False))
    sol = simulate_feedback(
        model, FeedbackSettings(reference=ReferenceSettings(profile="auto", sigma_per_s=8.0))
    )
    assert sol.position_m[-1] >= model.route.length_m - 1.0
    force = sol.tractive_force_N
    assert force.max() <= lim.traction_force_max_N * (1 + 1e-4)
    assert force.min() >= -1e-6 * lim.traction_force_max_N
    assert (force * sol.speed_mps).max() <= lim.traction_power_max_W * 1.01
    assert sol.brake_N is not None and sol.brake_N.max() <= train.brake_max_force_N * (1 + 1e-12)


def test_steady_speed_just_below_the_top_speed() -> None:
    """CN_Beijing_Subway (80 km/h) asked for 126 km/h on the level 00_reference: the top
    voltage c v_max holds it where c (c v_max - c v) / R = r0 + r1 v + r2 v^2, with the
    equivalent motor's c = 1000 V / v_max and R = COPPER_LOSS c^2 v_c / F_max."""
    train = load_train("ttobench:CN_Beijing_Subway")
    v_max = 80 / 3.6
    c = 1000.0 / v_max
    resistance = COPPER_LOSS * c**2 * (3_100_000.0 / 310_000.0) / 310_000.0
    r0, r1, r2 = 3947.6, 0.0, 0.0022294 * 12960.0
    v_steady = max(np.roots([r2 * resistance, r1 * resistance + c**2, r0 * resistance - c * c * v_max]).real)
    assert v_max - v_steady == pytest.approx(0.0293, abs=1e-4)  # 0.1 km/h below the top speed
    model = TrainModel(train, load_route("ttobench:00_reference"), ModelOptions(yaw=False))
    sol = simulate_feedback(model, FeedbackSettings(reference=ReferenceSettings(desired_speed_mps=35.0)))
    i = int(np.searchsorted(sol.position_m, 8000.0))  # before the braking for the stop at 8.5 km
    assert sol.speed_mps[i] == pytest.approx(v_steady, rel=1e-6)


# --------------------------------------------------------------------------- command line


def test_cli_lists_and_runs_ttobench_trains(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    runner = CliRunner()
    listing = runner.invoke(app, ["list"])
    assert listing.exit_code == 0
    text = " ".join(listing.output.split())
    assert "TTOBench trains (--train ttobench:<ID>): " + ", ".join(TRAINS) in text
    assert JOURNEY in text
    wrong = runner.invoke(
        app,
        [
            "feedback",
            "--route",
            "ttobench:00_reference",
            "--train",
            "ttobench:NL_Intercity_VIRM",
            "--out",
            str(tmp_path),
        ],
    )
    assert wrong.exit_code == 1
    assert "did you mean 'NL_Intercity_VIRM6'?" in " ".join(wrong.output.split())
    wagons = runner.invoke(
        app,
        [
            "feedback",
            "--route",
            "ttobench:00_reference",
            "--train",
            "ttobench:NL_Intercity_VIRM6",
            "--wagons",
            "3",
        ],
    )
    assert wagons.exit_code == 1 and "--wagons and --load do not apply" in wagons.output
