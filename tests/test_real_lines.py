"""Full-scale trains on real lines (issue #4): every TTOBench track through the command
line, braking within the train's limits on a steep descent, and the distance-based
reference below the effective speed limit.

Expected values come from the train file and hand calculation (force balance, the
speed-limit profile by hand), never from a run.
"""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from rail_ocp.cli import app
from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reference.profiles import Reference, ReferenceSettings
from rail_ocp.scenario import Route, load_route, load_train
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.ttobench import known_ttobench
from rail_ocp.simulate.integrate import FeedbackSettings, simulate_feedback

TRACKS = known_ttobench()
CURRENT_TOL_A = 1e-6  # rectifier: currents of hundreds of amperes, >= 0 to this


def test_sixteen_tracks_are_shipped():
    assert len(TRACKS) == 16  # TTOBench v1.5: v1.2's fifteen and 00_reference_with_tunnels
    assert "CH_StGallen_Wil" in TRACKS


def _limit_at(route: Route, s: np.ndarray) -> np.ndarray:
    """Speed limit at chainages ``s``, by hand: the last limit that starts at or before s
    (the first one also before the route start)."""
    pos = np.array([p for p, _ in route.speed_limits_mps])
    val = np.array([v for _, v in route.speed_limits_mps])
    order = np.argsort(pos, kind="stable")
    pos, val = pos[order], val[order]
    idx = np.clip(np.searchsorted(pos, s, side="right") - 1, 0, len(val) - 1)
    return val[idx]


def _effective_limit(route: Route, s: np.ndarray, length_m: float) -> np.ndarray:
    """Lowest limit over [s - length, s], by hand: the limit at both ends and at every
    limit change inside the window."""
    out = np.minimum(_limit_at(route, s), _limit_at(route, s - length_m))
    for pos, value in route.speed_limits_mps:
        inside = (s - length_m < pos) & (pos <= s)
        out = np.where(inside, np.minimum(out, value), out)
    return out


# ----------------------------------------------------------------------------- (a) CLI


@pytest.fixture(scope="module")
def cli_feedback(tmp_path_factory):
    """``railocp feedback`` on a track (10 loaded wagons, vehicle fidelity), run once per
    track and module: the exit code, the output, and feedback.csv as a table (or None)."""
    cache: dict[str, tuple] = {}

    def run(track: str) -> tuple:
        if track not in cache:
            out = tmp_path_factory.mktemp(track) / "out"
            args = ["feedback", "--route", f"ttobench:{track}", "--train", "class232_freight",
                    "--fidelity", "vehicle", "--wagons", "10", "-q", "--out", str(out)]  # fmt: skip
            result = CliRunner().invoke(app, args)
            csv = out / "feedback.csv"
            cache[track] = (result, pd.read_csv(csv) if csv.is_file() else None)
        return cache[track]

    return run


@pytest.mark.parametrize("track", TRACKS)
def test_feedback_cli_runs_on_every_ttobench_track(track, cli_feedback):
    # All sixteen take about 6 s together, so none is marked slow.
    result, frame = cli_feedback(track)
    assert result.exit_code == 0, result.output
    assert frame is not None, "feedback.csv not written"
    assert len(frame) > 10
    for col in ("time_s", "position_m", "speed_mps", "voltage_V", "brake_force_N"):
        assert np.isfinite(frame[col]).all(), col
    route = load_route(f"ttobench:{track}")
    # The run ends at the first output sample past the finish: the front (the locomotive,
    # the reference body at this fidelity) has reached the last stop, and not by much more
    # than one output interval at the final speed.
    assert frame["position_m"].iloc[-1] >= route.length_m
    assert frame["position_m"].iloc[-1] <= route.length_m + 1.0 * frame["speed_mps"].iloc[-2] + 1.0
    assert np.all(np.diff(frame["time_s"]) > 0)
    assert (frame["speed_mps"].iloc[1:] > -0.05).all(), "the train rolled back"
    # Never above the speed limit at the front's chainage (a 0.05 m/s tolerance).
    assert (frame["speed_mps"] - _limit_at(route, frame["position_m"].to_numpy())).max() <= 0.05


@pytest.mark.parametrize("track", TRACKS)
def test_feedback_cli_currents_nonnegative_with_rectifier(track, cli_feedback):
    result, frame = cli_feedback(track)
    assert result.exit_code == 0, result.output
    motors = [c for c in frame.columns if c.endswith("_current_A") and c != "current_A"]
    assert len(motors) == 6
    assert frame[motors].to_numpy().min() >= -CURRENT_TOL_A
    assert frame["power_W"].min() >= -CURRENT_TOL_A * 700.0 * 6


# ----------------------------------------------------------------------------- (b) braking

DESCENT_TOML = """
[route]
name = "steep_descent"
smoothing_length_m = 10.0

[[sections]]
name = "descent"
length_m = 5000.0
gradient = -0.025

[[speed_limits]]
position_m = 0.0
speed_mps = 15.0

[start]
rear_position_m = 0.0

[finish]
body = "front"
section = "descent"
"""
SPEED_TOL_MPS = 0.05  # the stated tolerance on v - limit (the reference aims at 90 % of it)
VOLTAGE_TOL_V = 1e-6


@pytest.fixture(scope="module")
def descent_runs(tmp_path_factory):
    path = tmp_path_factory.mktemp("descent") / "steep_descent.toml"
    path.write_text(DESCENT_TOML)
    train = load_consist("class232_freight", fidelity="vehicle")  # 40 loaded wagons, as in the file
    model = TrainModel(train, load_route(path), ModelOptions(yaw=False))
    runs = {}
    for profile in ("auto", "speed_limits"):  # auto = Eq. (18) on a one-limit route; speed_limits stops
        fb = FeedbackSettings(reference=ReferenceSettings(profile=profile))
        runs[profile] = simulate_feedback(model, fb)
    return model, runs


@pytest.mark.parametrize("profile", ["auto", "speed_limits"])
def test_descent_braking_within_limits(descent_runs, profile):
    model, runs = descent_runs
    sol = runs[profile]
    train = model.train
    assert train.brake_max_force_N == pytest.approx(0.5 * train.mass_kg)  # [brakes] 0.5 m/s2
    assert sol.brake_N is not None
    brake = sol.brake_N
    assert brake.min() >= 0.0
    assert brake.max() <= train.brake_max_force_N * (1 + 1e-12)
    # Used on the descent: after the start, the brakes hold the train for most of the run.
    on_descent = sol.time_s > 60.0
    assert brake[on_descent].max() > 0.0
    assert np.mean(brake[on_descent] > 0.0) > 0.8

    # Voltage within the fixed limits and the speed-dependent ones, computed here from the
    # motor constants: back-EMF E(v) <= V (rectifier) and V <= the power and current limits.
    volt, v = sol.voltage_V, sol.speed_mps
    assert volt.min() >= train.voltage_min_V - VOLTAGE_TOL_V
    assert volt.max() <= train.voltage_max_V + VOLTAGE_TOL_V
    m = train.motors[0]
    emf = m.back_emf_V_per_rad_per_s * m.gear_ratio * v / (0.5 * m.wheel_diameter_m)
    assert np.all(volt >= emf - VOLTAGE_TOL_V)
    assert np.all(volt <= m.resistance_ohm * train.current_max_A + emf + VOLTAGE_TOL_V)
    per_motor = train.power_max_W / train.motor_count
    v_power = 0.5 * (emf + np.sqrt(emf**2 + 4.0 * m.resistance_ohm * per_motor))
    assert np.all(volt <= v_power + VOLTAGE_TOL_V)
    assert sol.currents_A.min() >= -CURRENT_TOL_A
    assert sol.outputs["power_W"].min() >= -CURRENT_TOL_A * train.voltage_max_V * train.motor_count

    # Never above the limit: every body at its own chainage.
    limit = 15.0
    assert (sol.speeds_mps - limit).max() <= SPEED_TOL_MPS
    assert sol.speed_mps.max() <= limit + SPEED_TOL_MPS


def test_descent_brake_force_balances_gravity(descent_runs):
    """In the steady descent the brakes carry what gravity gives beyond the resistance:
    F_b = -M g sin(theta) - sum(a + b v + c v^2), by hand from the train file."""
    model, runs = descent_runs
    sol = runs["auto"]
    train = model.train
    grad = -0.025
    accel = np.gradient(sol.speed_mps, sol.time_s)
    steady = (sol.time_s > 120.0) & (np.abs(accel) < 2e-3) & (sol.brake_N > 0)
    assert steady.sum() > 50
    v = sol.speed_mps[steady]
    davis = sum(
        veh.davis_a_N + veh.davis_b_Ns_per_m * v + veh.davis_c_Ns2_per_m2 * v**2 for veh in train.vehicles
    )
    gravity = train.mass_kg * train.gravity_mps2 * grad / math.sqrt(1 + grad**2)
    expected = -gravity - davis
    assert expected.min() > 0.3 * train.brake_max_force_N  # a real braking case, well inside the limit
    # On average to 1 %; sample by sample the brake force ripples with the train's first
    # longitudinal mode (see results/CH_StGallen_Wil/report.md), bounded here at 15 %.
    assert sol.brake_N[steady].mean() == pytest.approx(expected.mean(), rel=0.01)
    assert np.abs(sol.brake_N[steady] / expected - 1.0).max() < 0.15
    # and the motors idle (rectifier): no traction while braking
    assert np.abs(sol.tractive_force_N[steady]).max() < 1e-3 * expected.min()


def test_descent_braking_curve_within_the_brakes(descent_runs):
    """Approaching the stop, the reference brakes at the rate the brakes give on -25 permil,
    by hand 0.8 (0.5 m/s2 - g sin(theta)) = 0.204 m/s2. A constant 0.4 m/s2 asked for more
    than the 0.27 m/s2 that 0.5 m/s2 of brakes less 0.245 m/s2 of gravity, plus the
    resistance, give: the controller braked at the limit and fell behind. Now it follows the
    curve without saturating the brakes."""
    model, runs = descent_runs
    sol = runs["speed_limits"]
    train = model.train
    assert train.brake_deceleration_mps2 == pytest.approx(0.5)
    rate = 0.8 * (0.5 - 9.81 * 0.025 / math.sqrt(1 + 0.025**2))
    ref = Reference(
        ReferenceSettings(profile="speed_limits"),
        model.route,
        train.length_m,
        brake_deceleration_mps2=train.brake_deceleration_mps2,
    )
    np.testing.assert_allclose(ref.profile.braking_rates_mps2, rate, rtol=1e-12)
    stopping = sol.position_m > 5000.0 - 13.5**2 / (2 * rate)  # the last 447 m
    assert stopping.sum() > 30
    assert np.abs(sol.speed_mps[stopping] - sol.reference_speed_mps[stopping]).max() < 0.5
    assert sol.brake_N.max() < train.brake_max_force_N
    assert np.all(np.diff(sol.speed_mps[stopping]) < 0)


def test_descent_stopping_profile_ends_slow(descent_runs):
    """The speed-limit reference brakes to its 1 m/s final speed at the finish."""
    _, runs = descent_runs
    sol = runs["speed_limits"]
    assert sol.speed_mps[-1] < 1.0 + 0.5


# ----------------------------------------------------------------------------- (c) reference

TRAIN_LENGTHS = {
    "point": 0.0,
    "10 wagons": load_consist("class232_freight", wagons=10, fidelity="vehicle").length_m,
    "40 wagons": load_consist("class232_freight", wagons=40, fidelity="vehicle").length_m,
}


def _dense_positions(ref: Reference, route: Route, length_m: float) -> np.ndarray:
    """Front positions from start to finish: 20 per grid cell of the profile, and +-1 mm
    around every limit change for the front and for the rear."""
    prof = ref.profile
    s = np.linspace(prof.start_m, prof.finish_m, 20 * prof.positions_m.size)
    changes = np.array([p for p, _ in route.speed_limits_mps])
    near = [changes + off + d for off in (0.0, length_m) for d in (-1e-3, 0.0, 1e-3)]
    s = np.sort(np.concatenate([s, *near]))
    return s[(s >= prof.start_m) & (s <= prof.finish_m)]


@pytest.mark.parametrize("length", list(TRAIN_LENGTHS), ids=list(TRAIN_LENGTHS))
@pytest.mark.parametrize("track", TRACKS)
def test_reference_below_effective_limit(track, length):
    route = load_route(f"ttobench:{track}")
    length_m = TRAIN_LENGTHS[length]
    ref = Reference(ReferenceSettings(), route, length_m)
    if ref.profile is None:  # one limit: the time reference of Eq. (18), 90 % of it
        assert len(route.speed_limits_mps) == 1
        t = np.linspace(0.0, 3600.0, 20001)
        assert ref.speed_at(t).max() <= route.speed_limits_mps[0][1]
        return
    s = _dense_positions(ref, route, length_m)
    v_ref = ref.speed_along(np.zeros_like(s), s)
    eff = _effective_limit(route, s, length_m)
    excess = v_ref - eff
    assert excess.max() <= 0.0, (
        f"reference above the limit by {excess.max():.3g} m/s at s = {s[np.argmax(excess)]:.1f} m"
    )
    # ... and at its 90 % target, up to the B-spline's overshoot of the profile's corners
    # (documented as about 0.02 %; 0.5 % allowed).
    ratio = v_ref / (ref.settings.limit_fraction * eff)
    assert ratio.max() <= 1.005
    # It is a real speed profile: it gets close to the target somewhere.
    assert ratio.max() > 0.95


def test_reference_is_smooth_where_the_train_starts():
    # The train stands at the profile's start; a kink of the reference there (the clamp of
    # the position) stalled Ipopt on CH_StGallen_Wil. The reference starts at the creep
    # speed with zero slope, and is positive and below the limit behind the start too.
    route = load_route("ttobench:CH_StGallen_Wil")
    ref = Reference(ReferenceSettings(), route, TRAIN_LENGTHS["40 wagons"])
    s0, grid = ref.profile.start_m, ref.profile.grid_m
    v = lambda s: ref.speed_along(np.zeros(np.size(s)), np.atleast_1d(s))  # noqa: E731
    assert v(s0)[0] == pytest.approx(0.1, abs=1e-9)
    eps = 1e-4
    assert abs(v(s0 + eps)[0] - v(s0 - eps)[0]) / (2 * eps) < 1e-3  # no slope at rest
    behind = s0 - np.linspace(0.0, 5 * grid, 500)
    assert v(behind).min() >= 0.1 - 1e-9
    assert v(behind).max() <= 0.9 * route.speed_limits_mps[0][1]
    # ... while within one cell ahead it has left the creep speed
    assert v(s0 + grid)[0] == pytest.approx(ref.profile.speeds_mps[1], rel=1e-9)


def test_reference_at_the_full_limit_is_refused():
    # The smooth reference overshoots the profile's corners by up to ~0.1 %; at the full
    # limit that would exceed it (by ~5 mm/s on CH_StGallen_Wil), so it is refused.
    route = load_route("ttobench:CH_StGallen_Wil")
    with pytest.raises(SettingsError, match="limit fraction"):
        Reference(ReferenceSettings(limit_fraction=1.0), route, TRAIN_LENGTHS["40 wagons"])


# ----------------------------------------------------------------------------- the line report

SHORT_LINE_TOML = """
[route]
name = "short_line"
smoothing_length_m = 10.0

[[sections]]
name = "climb"
length_m = 2000.0
gradient = 0.006
[[sections]]
name = "level"
length_m = 2000.0
[[sections]]
name = "descent"
length_m = 2000.0
gradient = -0.012

[[speed_limits]]
position_m = 0.0
speed_mps = 20.0
[[speed_limits]]
position_m = 3000.0
speed_mps = 15.0

[start]
rear_position_m = 0.0

[finish]
body = "front"
section = "descent"
"""


def test_line_report_writes_its_files_and_balances_energy(tmp_path):
    from rail_ocp.reports.line_report import write_line_report

    route = tmp_path / "short_line.toml"
    route.write_text(SHORT_LINE_TOML)
    out = tmp_path / "report"
    paths = write_line_report(str(route), wagons=10, out=out, gain_study=None, dt_s=0.1)
    names = {p.name for p in paths}
    assert {"report.md", "feedback.csv", "summary.json", "speed.png", "overview.png"} <= names
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    data = json.loads((out / "summary.json").read_text())
    m = data["metrics"]
    assert m["speed_over_limit_front_max_mps"] <= 0.0
    assert m["speed_over_limit_any_body_max_mps"] <= 0.0
    # Energy: rim work = resistances + brakes + potential + kinetic + dampers + springs,
    # every term integrated from the simulation; at 0.1 s output it must close to 0.1 %.
    eb = m["energy_balance_kWh"]
    assert abs(eb["residual (rim - the seven above)"]) < 1e-3 * eb["work at the rim"]
    assert eb["friction brakes"] > 0.1 * eb["work at the rim"]  # the descent is braked
    assert eb["drawn (DC link)"] > eb["work at the rim"] > 0
    assert m["distance_m"] == pytest.approx(6000.0 - m["train_length_m"], abs=1.0)
    # The shares at the power and current limits, counted again from the CSV's power and
    # motor currents (not from the labels they were split into).
    shares = m["time_share"]
    frame = pd.read_csv(out / "feedback.csv")
    train = load_train("class232_freight")
    motors = [c for c in frame.columns if c.endswith("_current_A") and c != "current_A"]
    at_power = frame["power_W"] >= (1 - 1e-3) * train.power_max_W
    at_current = frame[motors].abs().max(axis=1) >= (1 - 1e-3) * train.current_max_A
    assert shares["power_limit"] > 0.05  # the 10-wagon train climbs at full power
    assert shares["power_limit"] == pytest.approx(at_power.mean(), abs=0.02)
    assert shares["current_limit"] == pytest.approx(at_current.mean(), abs=0.02)
    assert m["journey_time_s"] > m["distance_m"] / 20.0
    text = (out / "report.md").read_text()
    assert "short_line" in text and "max (v − limit at the front position)" in text


# ----------------------------------------------------------------------------- the exact inverse


def _inverse_cli(track: str, out) -> tuple:
    args = ["inverse", "--route", f"ttobench:{track}", "--train", "class232_freight",
            "--fidelity", "vehicle", "--wagons", "1", "-q", "--out", str(out)]  # fmt: skip
    result = CliRunner().invoke(app, args)
    csv = out / "inverse.csv"
    frame = pd.read_csv(csv) if csv.is_file() else None
    summary_path = out / "inverse_summary.json"
    summ = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    return result, frame, summ


def _check_inverse_run(track: str, result, frame, summ) -> None:
    assert result.exit_code == 0, result.output
    assert frame is not None and summ is not None
    route = load_route(f"ttobench:{track}")
    train = load_consist("class232_freight", fidelity="vehicle", wagons=1)
    # The round trip (CVODES under the optimal voltage and brake) reaches the finish ...
    assert frame["position_m"].iloc[-1] >= route.length_m
    # ... and agrees with the NLP's own trajectory: the collocation is a faithful model.
    assert summ["roundtrip_speed_difference_max_mps"] < 0.05
    # Controls within their limits, every sample.
    assert frame["voltage_V"].min() >= train.voltage_min_V - 1e-6
    assert frame["voltage_V"].max() <= train.voltage_max_V + 1e-6
    assert frame["brake_force_N"].min() >= -1e-6
    assert frame["brake_force_N"].max() <= train.brake_max_force_N * (1 + 1e-9)
    assert (frame["speed_mps"].iloc[1:] > -0.05).all(), "the train rolled back"


def test_inverse_cli_on_st_gallen_wil(tmp_path):
    # The real line of the benchmark, one loaded wagon (a 40-wagon train takes minutes:
    # bench/bench_real_line.py). The exact inverse tracks the reference at least as well as
    # its warm start, feedback IS at K = 500, and much better where the train can keep up.
    result, frame, summ = _inverse_cli("CH_StGallen_Wil", tmp_path / "out")
    _check_inverse_run("CH_StGallen_Wil", result, frame, summ)
    route = load_route("ttobench:CH_StGallen_Wil")
    model = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=1), route, ModelOptions(yaw=False)
    )
    fb = simulate_feedback(model)
    fb_rms = float(np.sqrt(np.mean((fb.speed_mps - fb.reference_speed_mps) ** 2)))
    assert summ["roundtrip_tracking_rms_mps"] < 0.5 * fb_rms
    # Never above the speed limit at the front's chainage.
    assert (frame["speed_mps"] - _limit_at(route, frame["position_m"].to_numpy())).max() <= 0.05


def _first_km(route: Route, length_m: float) -> Route:
    """The first ``length_m`` of a route, with a stop at its end."""
    from dataclasses import replace

    def head(rows):
        return tuple(r for r in rows if r[0] < length_m)

    return replace(
        route, length_m=length_m, finish_position_m=length_m, finish_body="front", stops_m=(0.0, length_m),
        gradients=head(route.gradients), curvatures=head(route.curvatures),
        speed_limits_mps=head(route.speed_limits_mps),
    )  # fmt: skip


def test_inverse_heavy_train_does_not_wait_at_the_start():
    # With a reference by position, a window of fixed duration is solved best by standing
    # still: the reference at the start is a creep speed, and a train that cannot
    # accelerate as fast as the reference is "closer" to it the slower it goes. With 50 s
    # windows by time, 10 wagons never left the start; with a free duration from rest, the
    # train waited 80 s. Windows by position (from rest, of the warm start's duration)
    # must get it there no later than its feedback warm start.
    from rail_ocp.ocp.inverse import solve_inverse

    route = _first_km(load_route("ttobench:CH_StGallen_Wil"), 3000.0)
    model = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=10), route, ModelOptions(yaw=False)
    )
    res = solve_inverse(model)
    assert res.stats["windows_by"] == "position"
    assert res.stats["windows"] >= 3
    assert res.roundtrip.journey_time_s <= res.warm_start.journey_time_s + 1.0
    # it is moving within 15 s (the warm start: within 10 s)
    assert np.interp(15.0, res.nlp.time_s, res.nlp.speed_mps) > 0.5
    # The round trip reproduces the NLP. (Its tracking error is not below the warm
    # start's here: the train is at its current and power limits all along, which the NLP
    # meets with a voltage held for 1 s at every collocation point, the feedback
    # continuously: 5 % more squared error, also with one window over the whole run.)
    assert res.stats["roundtrip_speed_difference_max_mps"] < 0.05


def test_inverse_defaults_by_fidelity():
    # On a full-scale line a multibody train gets shorter windows and Ipopt's acceptable
    # tolerance (50 s windows did not converge with 40 wagons), a train of many states
    # 12 s windows, a short one keeps 50 s windows; explicit settings are kept.
    from rail_ocp.ocp.inverse import CollocationSettings, IpoptSettings, _auto, _auto_ipopt

    route = load_route("ttobench:CH_StGallen_Wil")
    models = {
        fid: TrainModel(
            load_consist("class232_freight", fidelity=fid, wagons=1), route, ModelOptions(yaw=False)
        )
        for fid in ("multibody", "vehicle", "point")
    }
    col = {fid: _auto(CollocationSettings(), m) for fid, m in models.items()}
    ipo = {fid: _auto_ipopt(IpoptSettings(), m) for fid, m in models.items()}
    assert (col["multibody"].window_s, col["multibody"].overlap_s) == (20.0, 5.0)
    assert ipo["multibody"].acceptable_tol == 1e-4
    for fid in ("vehicle", "point"):
        assert (col[fid].window_s, col[fid].overlap_s) == (50.0, 15.0)
        assert ipo[fid].acceptable_tol is None
    heavy = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=40), route, ModelOptions(yaw=False)
    )
    assert heavy.n_longitudinal == 88
    assert (_auto(CollocationSettings(), heavy).window_s, _auto(CollocationSettings(), heavy).overlap_s) == (
        12.0,
        3.0,
    )
    assert _auto(CollocationSettings(window_s=50.0), heavy).overlap_s == 15.0
    # the heavy and the multibody trains' windows are shared between two processes, the
    # others' are not
    assert _auto(CollocationSettings(), heavy).parallel is True
    assert _auto(CollocationSettings(parallel=False), heavy).parallel is False
    assert {fid: c.parallel for fid, c in col.items()} == {
        "multibody": True,
        "vehicle": False,
        "point": False,
    }
    mine = _auto(CollocationSettings(window_s=30.0, overlap_s=8.0), models["multibody"])
    assert (mine.window_s, mine.overlap_s) == (30.0, 8.0)
    assert _auto_ipopt(IpoptSettings(acceptable_tol=1e-3), models["multibody"]).acceptable_tol == 1e-3
    with pytest.raises(SettingsError, match=r"IpoptSettings\.acceptable_tol"):
        IpoptSettings(acceptable_tol=0.0)
    with pytest.raises(SettingsError, match="overlap"):
        CollocationSettings(overlap_s=-1.0)


def test_multibody_inverse_on_a_full_scale_line():
    # Every wheelset, bogie and carbody a body, on the first 1.2 km of the line with the
    # defaults: the round trip (with yaw) reproduces the NLP.
    from rail_ocp.ocp.inverse import solve_inverse

    route = _first_km(load_route("ttobench:CH_StGallen_Wil"), 1200.0)
    model = TrainModel(
        load_consist("class232_freight", fidelity="multibody", wagons=2), route, ModelOptions(yaw=True)
    )
    res = solve_inverse(model)
    assert res.stats["windows"] >= 3
    assert res.stats["roundtrip_speed_difference_max_mps"] < 0.05
    assert res.roundtrip.journey_time_s <= res.warm_start.journey_time_s + 1.0


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
    reason="the windows are shared between processes only on Linux with two cores",
)
def _one_and_two_processes() -> dict:
    """The inverse on CH_StGallen_Wil in one process and in two; run in a fresh
    interpreter (the split forks only a single-threaded process, and a test module that ran
    a Dask cluster before leaves threads behind)."""
    from rail_ocp.ocp.inverse import CollocationSettings, solve_inverse

    model = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=1),
        load_route("ttobench:CH_StGallen_Wil"),
        ModelOptions(yaw=False),
    )
    one = solve_inverse(model, collocation=CollocationSettings(parallel=False))
    two = solve_inverse(model, collocation=CollocationSettings(parallel=True), warm_start=one.warm_start)
    front = model.train.front_index
    return {
        name: {
            "stats": res.stats,
            "journey_time_s": res.roundtrip.journey_time_s,
            "front_m": np.asarray(res.nlp.positions_m[front]),
            "speed_mps": np.asarray(res.nlp.speed_mps),
        }
        for name, res in (("one", one), ("two", two))
    }


def test_two_processes_give_the_one_process_answer():
    # The windows shared between two processes (a forked one from near the journey's
    # middle, joined where the two agree) give the answer of one process: one loaded
    # wagon on the whole line, about 5 s each.
    import concurrent.futures
    import multiprocessing

    with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        runs = pool.submit(_one_and_two_processes).result()
    one, two = runs["one"], runs["two"]
    assert "split_window" not in one["stats"]
    assert two["stats"]["split_window"] > 1
    assert two["stats"]["joined_after_window"] is not None
    assert two["stats"]["join_difference"] <= 1.0
    assert two["stats"]["windows"] == one["stats"]["windows"]
    assert abs(two["journey_time_s"] - one["journey_time_s"]) < 0.5
    assert two["stats"]["tracking_rms_mps"] == pytest.approx(one["stats"]["tracking_rms_mps"], rel=0.02)
    assert two["stats"]["roundtrip_speed_difference_max_mps"] < 0.05
    # the two speed histories, by position, differ by no more than the join allows (the
    # speeds within 1e-3 of their scale; measured: 0.004 m/s at most)
    grid = np.linspace(100.0, min(one["front_m"][-1], two["front_m"][-1]), 3000)
    gap = np.interp(grid, one["front_m"], one["speed_mps"]) - np.interp(
        grid, two["front_m"], two["speed_mps"]
    )
    assert np.max(np.abs(gap)) < 1e-3 * float(np.max(one["speed_mps"]))


def _fake_windows(rate: float, fail_second: bool = False, pause_s: float = 0.0):
    """A stand-in for the inverse's windows: ten of 10 s, each forgetting the state it starts
    from at ``rate`` (the next start is ``rate x + i``), the voltage the window's number."""
    import time as _time

    from rail_ocp.ocp.inverse import InverseError, _Window

    def windows(x_start, t0, i, name="window"):
        x = np.array(x_start, dtype=float)
        while True:
            if name.startswith("second") and fail_second:
                raise InverseError("Ipopt did not converge")
            if not name.startswith("second"):
                _time.sleep(pause_s)  # this process is the slow one: the second's answer arrives
            x_next = rate * x + np.array([1.0, 2.0]) * i
            last = i == 9
            yield _Window(
                states=np.column_stack([x, 0.5 * (x + x_next), x_next]),
                time_s=t0 + np.array([0.0, 10.0]),
                voltage_V=np.array([float(i)]),
                brake_N=None,
                iterations=1,
                status="Solve_Succeeded",
                objective=0.0,
                last=last,
            )
            if last:
                return
            x, t0, i = x_next, t0 + 10.0, i + 1

    return windows


def _joined_histories(kept):
    volts = np.concatenate([w.voltage_V for w in kept])
    starts = np.array([w.time_s[0] for w in kept])
    return volts, starts


@pytest.mark.parametrize(
    ("rate", "fail", "joined"),
    [(0.5, False, 5), (1.0, False, None), (0.5, True, None)],
    ids=["agree after three windows", "never agree", "second process fails"],
)
def test_two_processes_join_where_they_agree(rate, fail, joined):
    # The second process starts window 3 (of 0..9) from a state 0.05 off this one's; the
    # windows halve the difference, so the ends agree to 1 % after window 5 (0.05 / 2^3),
    # and the second's windows 6..9 take over, shifted to this one's times. A train that
    # never forgets, or a failed second process, leaves this process's windows.
    from types import SimpleNamespace

    from rail_ocp.ocp.inverse import _solve_split

    windows = _fake_windows(rate, fail_second=fail, pause_s=0.3)
    alone = list(_fake_windows(rate)(np.zeros(2), 0.0, 0))
    x_at_3 = alone[2].states[:, -1]
    warm = SimpleNamespace(time_s=np.array([0.0, 1000.0]), states=np.column_stack([x_at_3, x_at_3]) + 0.05)
    kept, info = _solve_split(
        windows, np.zeros(2), 3, 10.0, warm, lambda a, b: float(np.abs(a - b).max()) / 1e-2
    )
    volts, starts = _joined_histories(kept)
    assert volts.tolist() == list(range(10))
    assert np.allclose(np.diff(starts), 10.0)
    assert info["split_window"] == 4
    assert info["joined_after_window"] == (None if joined is None else joined + 1)
    if joined is None:
        assert all(np.array_equal(a.states, b.states) for a, b in zip(kept, alone, strict=True))
    else:
        assert info["join_difference"] <= 1.0
        assert info["iterations"] == (joined + 1) + (10 - 3)  # this one's windows 0..5, the second's 3..9
        # the second process's windows from 6 on, which started off by 0.05 / 2^3 at 6
        assert np.allclose(kept[joined + 1].states[:, 0], alone[joined].states[:, -1] + 0.05 / 2**3)


def test_split_point_where_the_warm_start_tracks():
    # The second process starts where the warm start follows the reference (here after
    # 600 s) for two windows either side, as near the middle as that allows; a train that
    # never keeps up gives no split.
    from types import SimpleNamespace

    from rail_ocp.ocp.inverse import _split_point

    t = np.arange(0.0, 1000.0, 0.5)
    ref = np.full_like(t, 30.0)
    speed = np.where(t < 600.0, 25.0, 29.9)
    warm = SimpleNamespace(time_s=t, speed_mps=speed, reference_speed_mps=ref, journey_time_s=1000.0)
    assert _split_point(warm, 12.0) == pytest.approx(600.0 + 24.0, abs=0.5)
    warm.speed_mps = np.full_like(t, 25.0)
    assert _split_point(warm, 12.0) is None


@pytest.mark.slow
@pytest.mark.parametrize("track", TRACKS)
def test_inverse_cli_runs_on_every_ttobench_track(track, tmp_path):
    _check_inverse_run(track, *_inverse_cli(track, tmp_path / "out"))


# ----------------------------------------------------------------------------- loop stability


def test_stability_check_finds_the_steady_state_of_a_full_scale_train():
    # The steady state of the loop (Newton) used to fail for full-scale trains: its
    # absolute residual test cannot be met by di/dt rows of hundreds of volts over mH.
    from rail_ocp.model.steady import feedback_steady
    from rail_ocp.simulate.stability import analyse_loop, critical_gain

    route = load_route("ttobench:CH_StGallen_Wil")
    model = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=40), route, ModelOptions(yaw=False)
    )
    section = route.sections[0][0]
    loop = analyse_loop(model, 1000.0, 28.0, section)
    assert loop.stable
    # The speed of the linearisation point is the closed-form steady state of Eq. (17)
    # with the model's forces, on the section's mid-point gradient.
    from rail_ocp.simulate.stability import _Linearisation, _section_point

    lin = _Linearisation(model)
    s, grad = _section_point(lin.model, section)
    x, _ = lin.steady(s, 1000.0, 28.0, grad)
    closed = feedback_steady(model.train, 1000.0, 28.0, grad)
    # the closed form puts the whole train on one gradient; the model's 632 m train sits
    # on the profile around the mid-point, so the two agree to the gradient's variation
    assert x[lin.ivel] == pytest.approx(closed.speed_mps, abs=0.05)
    # ... and the scan of gains runs to its end instead of failing
    assert critical_gain(model, 28.0, section, gain_max=1e5) is None


# ----------------------------------------------------------------------------- integrator


def test_integration_method_defaults_and_validation():
    from rail_ocp.simulate.integrate import IntegratorSettings, resolved

    line = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=1),
        load_route("ttobench:CH_StGallen_Wil"),
        ModelOptions(yaw=False),
    )
    test_route = TrainModel(load_consist("br232_gondola"), load_route("test"))
    assert resolved(IntegratorSettings(), line).method == "adams"
    assert resolved(IntegratorSettings(), test_route).method == "bdf"
    assert resolved(IntegratorSettings(method="bdf"), line).method == "bdf"
    with pytest.raises(SettingsError, match="'bdf', 'adams' or None"):
        IntegratorSettings(method="rk4")


def test_adams_and_bdf_agree_on_a_full_scale_line():
    # Two integrators of the same ODE, each at a tolerance tighter than the defaults:
    # their difference bounds the integration error of either.
    from rail_ocp.simulate.integrate import IntegratorSettings

    route = _first_km(load_route("ttobench:CH_StGallen_Wil"), 4000.0)
    model = TrainModel(
        load_consist("class232_freight", fidelity="vehicle", wagons=10), route, ModelOptions(yaw=False)
    )
    fb = FeedbackSettings(gain_V_per_mps=1000.0, reference=ReferenceSettings(profile="auto"))
    runs = {
        m: simulate_feedback(model, fb, settings=IntegratorSettings(method=m, rtol=1e-7))
        for m in ("bdf", "adams")
    }
    bdf, adams = runs["bdf"], runs["adams"]
    assert adams.journey_time_s == pytest.approx(bdf.journey_time_s, abs=1e-3)
    n = min(bdf.time_s.size, adams.time_s.size)
    assert np.abs(adams.speed_mps[:n] - bdf.speed_mps[:n]).max() < 1e-4
    forces = bdf.outputs["link_forces_N"][:, :n], adams.outputs["link_forces_N"][:, :n]
    assert np.abs(forces[1] - forces[0]).max() < 1e-3 * np.abs(forces[0]).max()


@pytest.mark.parametrize(("fidelity", "yaw"), [("vehicle", False), ("multibody", True)])
def test_integrator_jacobian_is_the_models(fidelity: str, yaw: bool) -> None:
    """CVODES on a real line gets ``TrainModel.ode_for_cvodes``, whose Jacobian is built
    from the one-call-per-body Taylor profiles: through an MX graph (as the integrator
    sees it) it must equal AD of ``ode_with_brake``."""
    import casadi as ca

    route = load_route("ttobench:CH_StGallen_Wil")
    model = TrainModel(
        load_consist("class232_freight", fidelity=fidelity, wagons=3), route, ModelOptions(yaw=yaw)
    )
    if not model.geometry._bernstein_works:
        assert model.ode_for_cvodes is model.ode_with_brake  # the fallback: CasADi's own Jacobian
        pytest.skip("this CasADi evaluates B-splines wrongly: no custom Jacobian to check")
    assert model.ode_for_cvodes is not model.ode_with_brake
    # CVODES differentiates by the state only; a Jacobian in the parameters would be paid at
    # every Jacobian evaluation (197 s instead of 38 s with 40 wagons at multibody fidelity)
    assert model.ode_for_cvodes.is_diff_in() == [True, True, True, False]
    x_mx = ca.MX.sym("x", model.nx)
    volt = 0.3 * ca.sum1(x_mx[model.slices()["v"]])  # the voltage a feedback law makes of the state
    jac_int = ca.Function("j", [x_mx], [ca.jacobian(model.ode_for_cvodes(x_mx, volt, 2e4, model.p0), x_mx)])
    x = model.x
    volt_sx = 0.3 * ca.sum1(x[model.slices()["v"]])
    jac_ad = ca.Function("a", [x], [ca.jacobian(model.ode_with_brake(x, volt_sx, 2e4, model.p0), x)])
    rng = np.random.default_rng(3)
    for front in (1500.0, 12000.0, 15950.0, 27000.0):  # on curves, gradients and transitions
        x0 = np.array(model.initial_state(front)).ravel() + 1e-3 * rng.standard_normal(model.nx)
        x0[model.slices()["v"]] += 15.0
        expected, got = np.array(jac_ad(x0)), np.array(jac_int(x0))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.max(np.abs(expected)))
        values = np.array(model.ode_for_cvodes(x0, 900.0, 2e4, model.p0))
        np.testing.assert_array_equal(values, np.array(model.ode_with_brake(x0, 900.0, 2e4, model.p0)))


def test_integrator_ode_is_the_models_without_tables() -> None:
    from rail_ocp.scenario import load_train

    model = TrainModel(load_train("br232_gondola"), load_route("test"))
    assert model.ode_for_cvodes is model.ode_with_brake
