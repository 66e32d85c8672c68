"""The exact inverse (rail_ocp.ocp.inverse), its round trip, the feedback IS's convergence to
it (rail_ocp.ocp.compare), the loop's stability (rail_ocp.simulate.stability) and the commands
``inverse``, ``compare`` and ``sweep-gain`` (issue #3).

Every expected value below comes from the paper's equations worked by hand (constants
typed in from the paper, as in test_steady.py), from the closed forms of rail_ocp.steady
(themselves checked by hand in test_steady.py), or from the paper's figures; none is
copied from a run of the code. Each tolerance says where it comes from.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import rail_ocp.ocp.compare
from rail_ocp import IntegratorSettings, TrainModel, simulate_feedback
from rail_ocp.cli import app
from rail_ocp.errors import SettingsError
from rail_ocp.io.files import write_csv
from rail_ocp.model.steady import feedback_steady, inverse_steady
from rail_ocp.ocp.compare import compare, fit_slope, sweep_gain
from rail_ocp.ocp.inverse import (
    CollocationSettings,
    InverseError,
    InverseResult,
    IpoptSettings,
    solve_inverse,
)
from rail_ocp.reports.export import solution_frame
from rail_ocp.scenario import parse_route
from rail_ocp.simulate.integrate import _crossing, finish_point, simulate_voltage_history
from rail_ocp.simulate.stability import _Linearisation, analyse_loop, critical_gain

# ----------------------------------------------------------------- the paper's constants
R_ARMATURE_OHM = 1.5  # §2.2, Eq. (6)
L_ARMATURE_H = 0.001  # Eq. (6)
KE_V_PER_RAD_S = 0.01  # Eq. (6)
KT_NM_PER_A = 0.01  # Eq. (7)
GEAR_RATIO = 30.0  # Eq. (4)
WHEEL_RADIUS_M = 0.5 * 0.055  # Eq. (5)
N_MOTORS, WHEELSETS_PER_MOTOR = 2, 2  # two dual-shafted motors, four powered wheelsets
DAVIS = ((1.1, 0.14, 0.012), (0.15, 0.02, 0.004))  # Eqs. (8), (9): locomotive, wagon
MASS_KG = (4 * 0.1 + 2 * 0.4 + 2.8) + (2 * 0.025 + 1.8)  # §2.4, the parts: 5.85 kg
GRAVITY = 9.81
GRADIENT = 1.0 / 60.0
DESIRED_SPEED_MPS = 0.9 * 0.5  # 90 % of the 0.5 m/s restriction (§2.4)
GAIN_V_PER_MPS = 500.0  # §2.5
SECTION_GRADIENT = {"flat1": 0.0, "incline": GRADIENT, "flat2": 0.0, "descent": -GRADIENT, "flat3": 0.0}
FLATS = ("flat1", "flat2", "flat3")
CURVE_END_M = 25.0 + 0.5 * math.pi * 0.92154  # the rear body's finish (test.toml)

# Traction per ampere of every motor together: each motor drives two wheelsets, each with
# 2 Kt i / r_w (Eq. 7, dual-shafted), so 8 Kt / r_w for the train.
FORCE_PER_AMP_N = N_MOTORS * WHEELSETS_PER_MOTOR * 2.0 * KT_NM_PER_A / WHEEL_RADIUS_M
BACK_EMF_V_PER_MPS = KE_V_PER_RAD_S * GEAR_RATIO / WHEEL_RADIUS_M  # Eqs. (4)-(6)
DAVIS_B = sum(b for _, b, _ in DAVIS)
DAVIS_C = sum(c for _, _, c in DAVIS)

# Steady traction = A V - B v (test_steady.py); the voltage the exact inverse needs moves
# with the speed it holds by dV/dv = (b + B + 2 c v) / A = 11.0 V/(m/s).
A_N_PER_V = FORCE_PER_AMP_N / R_ARMATURE_OHM
B_N_PER_MPS = FORCE_PER_AMP_N * BACK_EMF_V_PER_MPS / R_ARMATURE_OHM
DV_DV = (DAVIS_B + B_N_PER_MPS + 2 * DAVIS_C * DESIRED_SPEED_MPS) / A_N_PER_V

# Tracking floor of the exact inverse after the start transient (issue #3): ten times
# better than the feedback IS at K = 500, whose speed deficit is V / K = 0.011 m/s.
TRACKING_FLOOR_MPS = 1e-3
# A steady voltage read off a run is the mean over the section's last second. Its mean
# speed is held to 1e-4 m/s (asserted below), which moves the voltage by DV_DV * 1e-4 =
# 1.1e-3 V; spring and current transients have died out well before the window. Hence:
STEADY_VOLTAGE_TOL_V = 2e-3
STEADY_SPEED_TOL_MPS = 1e-4

# The NLP's disagreement with its round trip. The collocation interval (0.05 s) is 75
# times the motor's electrical time constant L / R = 0.67 ms, so the stiffly accurate
# Radau scheme puts the current at its quasi-steady value right after every voltage step,
# while CVODES resolves the lag. After a step dV the lagging current misses a charge
# dV L / R^2, i.e. an impulse FORCE_PER_AMP * dV L / R^2, a speed change of
# LAG_MPS_PER_V * dV = 2.2e-4 m/s per volt before back-emf and Davis damp it out (M / B =
# 0.28 s). That bounds the disagreement: by the first step, from rest to V_0 (~10 V),
# over the whole run; after the start transient by the largest voltage change the route
# asks for, the gravity step V_incline - V_flat (0.49 V), i.e. 1.1e-4 m/s.
LAG_MPS_PER_V = FORCE_PER_AMP_N * L_ARMATURE_H / R_ARMATURE_OHM**2 / MASS_KG

runner = CliRunner()


# ----------------------------------------------------------------- hand calculation
def hand_inverse_voltage(v: float, gradient: float = 0.0) -> float:
    """Voltage that holds speed v: the force the Davis resistance and gravity ask for,
    the current per motor that gives it (Eq. 7), and Eq. (6) at di/dt = 0."""
    force = sum(a + b * v + c * v * v for a, b, c in DAVIS)
    force += MASS_KG * GRAVITY * math.sin(math.atan(gradient))
    current = force / FORCE_PER_AMP_N  # the same current in both motors
    return R_ARMATURE_OHM * current + BACK_EMF_V_PER_MPS * v


# The largest voltage change the route asks for after the start: the gravity step, 0.49 V.
GRAVITY_STEP_V = hand_inverse_voltage(DESIRED_SPEED_MPS, GRADIENT) - hand_inverse_voltage(DESIRED_SPEED_MPS)
LATE_ROUNDTRIP_TOL_MPS = LAG_MPS_PER_V * GRAVITY_STEP_V  # 1.1e-4 m/s, see LAG_MPS_PER_V


def _steady(sol) -> dict:
    return {s.section: s for s in sol.section_steady() if s is not None}


def _speed_difference(nlp, sim) -> np.ndarray:
    """|v_sim - v_nlp| at the NLP's interval ends up to the simulation's finish."""
    keep = nlp.time_s <= sim.journey_time_s
    return np.abs(np.interp(nlp.time_s[keep], sim.time_s, sim.speed_mps) - nlp.speed_mps[keep])


def _section_errors(sol, after_s: float = 1.0) -> dict[str, float]:
    """Largest |v - v_ref| of the carbody on each section, after ``after_s``, to the finish."""
    err = np.abs(sol.speed_mps - sol.reference_speed_mps)
    live = (sol.time_s > after_s) & (sol.time_s <= sol.journey_time_s)
    out = {}
    for name, a, b in sol.model.route.sections:
        on = live & (sol.position_m >= a) & (sol.position_m < b)
        assert on.sum() >= 10, name  # the carbody does cross every section
        out[name] = float(err[on].max())
    return out


# ----------------------------------------------------------------- steady voltages
def test_hand_inverse_voltages_are_the_worked_numbers(train):
    # Worked on paper: 5.59 V flat, 6.09 V up, 5.10 V down (to half a unit of the last digit).
    for gradient, volts in ((0.0, 5.59), (GRADIENT, 6.09), (-GRADIENT, 5.10)):
        hand = hand_inverse_voltage(DESIRED_SPEED_MPS, gradient)
        assert hand == pytest.approx(volts, abs=5e-3)
        assert inverse_steady(train, DESIRED_SPEED_MPS, gradient).voltage_V == pytest.approx(hand, rel=1e-12)


@pytest.mark.parametrize("which", ["nlp", "roundtrip"])
@pytest.mark.parametrize("section", list(SECTION_GRADIENT))
def test_inverse_settles_to_the_closed_form(train, inverse_result, which, section):
    got = _steady(getattr(inverse_result, which))[section]
    want = inverse_steady(train, DESIRED_SPEED_MPS, SECTION_GRADIENT[section])
    assert DV_DV * STEADY_SPEED_TOL_MPS < STEADY_VOLTAGE_TOL_V
    assert got.speed_mps == pytest.approx(DESIRED_SPEED_MPS, abs=STEADY_SPEED_TOL_MPS)
    assert got.voltage_V == pytest.approx(want.voltage_V, abs=STEADY_VOLTAGE_TOL_V)
    assert got.voltage_V == pytest.approx(
        hand_inverse_voltage(DESIRED_SPEED_MPS, SECTION_GRADIENT[section]), abs=STEADY_VOLTAGE_TOL_V
    )
    # The traction balances the resistance the closed form adds up (dF/dV = A).
    assert got.tractive_force_N == pytest.approx(want.tractive_force_N, abs=A_N_PER_V * STEADY_VOLTAGE_TOL_V)


def test_inverse_voltages_against_the_paper(inverse_result):
    # §3: "the voltage required to maintain a speed of 0.45 m/s" is 5.6 V on the flat,
    # 6.07 V up and 5.12 V down. "5.6" has two digits: within its rounding, 0.05 V.
    steady = _steady(inverse_result.roundtrip)
    for name in FLATS:
        assert steady[name].voltage_V == pytest.approx(5.6, abs=0.05), name
    # The gradient values are 0.25 % and 0.40 % off ours, beyond their rounding (0.1 %):
    # the paper's gravity step is smaller than ours, and the gap is the paper's (see
    # test_steady.py, test_inverse_voltages_against_the_paper). Asserted to 0.5 %.
    assert steady["incline"].voltage_V == pytest.approx(6.07, rel=0.005)
    assert steady["descent"].voltage_V == pytest.approx(5.12, rel=0.005)
    # Gravity cancels in the mean of the two, which pins the paper's flat voltage to
    # 5.595 +- 0.005 V: ours agrees within that and the steady-voltage tolerance.
    mean = 0.5 * (steady["incline"].voltage_V + steady["descent"].voltage_V)
    assert mean == pytest.approx(0.5 * (6.07 + 5.12), abs=0.005 + STEADY_VOLTAGE_TOL_V)
    assert steady["flat2"].voltage_V == pytest.approx(0.5 * (6.07 + 5.12), abs=0.005 + STEADY_VOLTAGE_TOL_V)


# ----------------------------------------------------------------- tracking floor
@pytest.mark.parametrize("which", ["nlp", "roundtrip"])
def test_tracking_floor_after_the_start_transient(inverse_result, which):
    sol = getattr(inverse_result, which)
    errors = _section_errors(sol)
    assert set(errors) == {"flat1", "incline", "flat2", "descent", "flat3", "curve", "flat4"}
    for name, err in errors.items():
        assert err < TRACKING_FLOOR_MPS, (name, err)
    # The stats say the same, on the same samples.
    key = "tracking_max_after_1s_mps" if which == "nlp" else "roundtrip_tracking_max_after_1s_mps"
    assert inverse_result.stats[key] < TRACKING_FLOOR_MPS
    if which == "nlp":
        assert inverse_result.stats[key] == pytest.approx(max(errors.values()), rel=1e-12)


def test_ipopt_converged(inverse_result):
    s = inverse_result.stats
    assert s["ipopt_status"] == "Solve_Succeeded"
    assert 1 <= s["ipopt_iterations"] <= 100  # the cap on a G-scale route (IpoptSettings)
    # N intervals of h cover the warm start's journey plus the margin.
    assert s["intervals"] == math.ceil((inverse_result.warm_start.journey_time_s + 0.5) / 0.05)
    assert len(inverse_result.nlp.time_s) == s["intervals"] + 1
    # The controller's limits (§2.4) do not bind on the test route: the solution keeps clear
    # of the 20 V bound (the bound itself is forced afterwards, clipping Ipopt's relaxation).
    assert inverse_result.nlp.voltage_V.max() < 20.0 - 5.0


# ----------------------------------------------------------------- round trip
def test_roundtrip_agrees_with_the_nlp(inverse_result):
    nlp, rt = inverse_result.nlp, inverse_result.roundtrip
    diff = _speed_difference(nlp, rt)
    assert inverse_result.stats["roundtrip_speed_difference_max_mps"] == pytest.approx(diff.max(), rel=1e-12)
    # The bound of the unresolved current lag (see LAG_MPS_PER_V): over the whole run by
    # the largest voltage step, the first one from rest (i = 0 at t = 0).
    steps = np.abs(np.diff(np.concatenate([[0.0], nlp.voltage_V])))
    assert diff.max() <= LAG_MPS_PER_V * steps.max()
    # After the start transient, by the gravity step.
    late = nlp.time_s[nlp.time_s <= rt.journey_time_s] > 1.0
    assert diff[late].max() <= LATE_ROUNDTRIP_TOL_MPS
    # The finish is the same event: the NLP's own trajectory passes the finish within one
    # interval of the round trip's finish time (the NLP's finish time is the round trip's).
    body, finish_m = finish_point(nlp.model)
    crossed = _crossing(nlp.time_s, nlp.positions_m[body], finish_m)
    assert crossed is not None
    assert crossed[1] == pytest.approx(rt.journey_time_s, abs=0.05)


def test_roundtrip_holds_the_nlp_voltage(inverse_result):
    # Piecewise constant: the round trip's output sample at t carries the value of the
    # interval [t_k, t_k+1) that contains t (right-continuous, like the NLP's own record).
    nlp, rt = inverse_result.nlp, inverse_result.roundtrip
    assert np.allclose(np.diff(rt.time_s), 0.01, rtol=0, atol=1e-12)  # the 0.01 s output grid
    k = np.floor(rt.time_s / 0.05 + 1e-9).astype(int)
    assert np.array_equal(rt.voltage_V, nlp.voltage_V[k])


def test_roundtrip_without_yaw_is_the_same(inverse_result):
    # Nothing longitudinal depends on yaw (model.py): the yaw-free model under the same
    # voltage follows the round trip (with yaw) to the integrator's tolerance (rtol 1e-8).
    nlp, rt = inverse_result.nlp, inverse_result.roundtrip
    assert not nlp.model.options.yaw and rt.model.options.yaw
    sim = simulate_voltage_history(nlp.model, nlp.time_s, nlp.voltage_V)
    n = min(len(sim.time_s), len(rt.time_s))
    assert np.abs(sim.speed_mps[:n] - rt.speed_mps[:n]).max() < 1e-6
    assert sim.journey_time_s == pytest.approx(rt.journey_time_s, abs=1e-6)


def test_roundtrip_check_fails_for_a_wrong_voltage(inverse_result):
    # +0.05 V over 22-30 s, while the whole train is on flat2 (22.35-30.6 s at 0.45 m/s).
    # On the flat the steady speed rises by A dV / (b + B + 2 c v) = 4.55e-3 m/s: forty
    # times the round trip's tolerance after the start, and past the tracking floor.
    nlp = inverse_result.nlp
    dv = 0.05
    volt = nlp.voltage_V.copy()
    volt[(nlp.time_s >= 22.0) & (nlp.time_s < 30.0)] += dv
    sim = simulate_voltage_history(nlp.model, nlp.time_s, volt)
    diff = _speed_difference(nlp, sim)
    t = nlp.time_s[nlp.time_s <= sim.journey_time_s]
    expected = dv / DV_DV
    assert expected == pytest.approx(4.55e-3, abs=5e-5)
    settled = (t > 22.0 + 5 * MASS_KG / B_N_PER_MPS) & (t < 30.0)  # five mechanical time constants
    # 3 % is 1.4e-4 m/s: the nominal disagreement (<= LATE_ROUNDTRIP_TOL_MPS) on top.
    assert np.median(diff[settled]) == pytest.approx(expected, rel=0.03)
    # The check of test_roundtrip_agrees_with_the_nlp fails by a wide margin, and so
    # does the tracking floor.
    assert diff[t > 1.0].max() > 10 * LATE_ROUNDTRIP_TOL_MPS
    assert diff.max() > TRACKING_FLOOR_MPS
    # Before the stretch the history is untouched and the agreement unchanged.
    nominal = _speed_difference(nlp, inverse_result.roundtrip)
    before = t < 22.0
    assert diff[before].max() == pytest.approx(nominal[: before.size][before].max(), abs=1e-6)


# ----------------------------------------------------------------- continuous voltage
@pytest.fixture(scope="module")
def inverse_continuous(model, feedback_sol):
    return solve_inverse(
        model, collocation=CollocationSettings(voltage_profile="continuous"), warm_start=feedback_sol
    )


def test_continuous_voltage_solves_and_round_trip_agrees(train, inverse_continuous):
    res = inverse_continuous
    nlp, rt = res.nlp, res.roundtrip
    assert res.stats["ipopt_status"] == "Solve_Succeeded" and res.stats["voltage_profile"] == "continuous"
    assert len(nlp.voltage_V) == res.stats["intervals"] + 1  # a value at every interval end
    diff = _speed_difference(nlp, rt)
    assert res.stats["roundtrip_speed_difference_max_mps"] == pytest.approx(diff.max(), rel=1e-12)
    # The voltage is continuous: its only step is the start's, from rest (i = 0) to V_0.
    assert diff.max() <= LAG_MPS_PER_V * abs(nlp.voltage_V[0])
    late = nlp.time_s[nlp.time_s <= rt.journey_time_s] > 1.0
    assert diff[late].max() <= LATE_ROUNDTRIP_TOL_MPS
    # The round trip's voltage is the NLP's, linear between the interval ends.
    assert np.allclose(rt.voltage_V, np.interp(rt.time_s, nlp.time_s, nlp.voltage_V), rtol=0, atol=1e-9)
    for which in (nlp, rt):
        for name, err in _section_errors(which).items():
            assert err < TRACKING_FLOOR_MPS, (name, err)
    for name, got in _steady(rt).items():
        want = inverse_steady(train, DESIRED_SPEED_MPS, SECTION_GRADIENT[name]).voltage_V
        assert got.voltage_V == pytest.approx(want, abs=STEADY_VOLTAGE_TOL_V), name


# ----------------------------------------------------------------- feedback vs exact
def test_feedback_at_the_paper_gain_is_0p12_V_below_the_exact_inverse(train, feedback_sol, inverse_result):
    fb, ex = _steady(feedback_sol), _steady(inverse_result.roundtrip)
    for name, gradient in SECTION_GRADIENT.items():
        closed = (
            inverse_steady(train, DESIRED_SPEED_MPS, gradient).voltage_V
            - feedback_steady(train, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, gradient).voltage_V
        )
        got = ex[name].voltage_V - fb[name].voltage_V
        assert got == pytest.approx(closed, abs=2 * STEADY_VOLTAGE_TOL_V), name
        if name in FLATS:
            # Eq. (16): an error of order 1/K; to first order dV/dv V / K = 0.123 V.
            assert got == pytest.approx(0.12, abs=0.005), name
            assert got == pytest.approx(DV_DV * ex[name].voltage_V / GAIN_V_PER_MPS, rel=0.03), name


def test_fit_slope_of_a_power_law():
    gains = np.array([10.0, 100.0, 1000.0])
    assert fit_slope(gains, 3.0 / gains) == pytest.approx(-1.0, abs=1e-12)
    assert fit_slope(gains, 3.0 / gains**2) == pytest.approx(-2.0, abs=1e-12)


SWEEP_GAINS = [100.0, 200.0, 500.0, 1000.0, 2000.0]


@pytest.fixture(scope="module")
def sweep(model):
    return sweep_gain(model, SWEEP_GAINS)


def test_sweep_gain_converges_as_one_over_k(train, sweep):
    frame, summary = sweep
    assert frame["stable"].all() and not frame["limit_cycle"].any()
    assert sorted(set(frame["gain_V_per_mps"])) == SWEEP_GAINS
    for _, row in frame.iterrows():
        gradient = SECTION_GRADIENT[row["section"]]
        exact = inverse_steady(train, DESIRED_SPEED_MPS, gradient).voltage_V
        loop = feedback_steady(train, row["gain_V_per_mps"], DESIRED_SPEED_MPS, gradient)
        assert row["exact_voltage_V"] == pytest.approx(exact, rel=1e-12)
        assert row["feedback_voltage_V"] == pytest.approx(loop.voltage_V, abs=STEADY_VOLTAGE_TOL_V)
        assert row["voltage_error_V"] == pytest.approx(exact - loop.voltage_V, abs=STEADY_VOLTAGE_TOL_V)
        assert row["speed_error_mps"] == pytest.approx(
            DESIRED_SPEED_MPS - loop.speed_mps, abs=STEADY_SPEED_TOL_MPS
        )
    # Error ~ 1/K: slope -1 in log-log, pulled up a little by the O(1/K^2) term at K = 100.
    assert summary["section"] == "flat1"
    assert -1.1 <= summary["fitted_slope"] <= -0.9
    closed = [
        inverse_steady(train, DESIRED_SPEED_MPS).voltage_V
        - feedback_steady(train, k, DESIRED_SPEED_MPS).voltage_V
        for k in SWEEP_GAINS
    ]
    assert summary["fitted_slope"] == pytest.approx(
        fit_slope(np.array(SWEEP_GAINS), np.array(closed)), abs=0.01
    )
    # The critical gain lies above the sweep and below 5000 (test_critical_gain below).
    assert SWEEP_GAINS[-1] < summary["critical_gain_V_per_mps"] < 5000.0


def _short_flat_model(train) -> TrainModel:
    """The paper's train on 4 m of flat track: 5 s fully on one section, enough for a
    steady state, at a tenth of the test route's cost."""
    route = parse_route(
        {
            "route": {"name": "short_flat"},
            "sections": [{"name": "flat", "length_m": 4.0}],
            "speed_limits": [{"position_m": 0.0, "speed_mps": 0.5}],
        }
    )
    return TrainModel(train, route)


@pytest.mark.slow
def test_sweep_gain_marks_k5000_unstable(train):
    # K = 5000 is past the critical gain (~2400, test_critical_gain): the loop chatters
    # between the voltage limits, and the sweep reports that instead of a steady value.
    frame, summary = sweep_gain(_short_flat_model(train), [500.0, 5000.0])
    row = frame.set_index("gain_V_per_mps")
    assert summary["critical_gain_V_per_mps"] < 5000.0
    assert not row.loc[5000.0, "stable"] and row.loc[5000.0, "limit_cycle"]
    assert math.isnan(row.loc[5000.0, "feedback_voltage_V"]) and math.isnan(
        row.loc[5000.0, "voltage_error_V"]
    )
    assert row.loc[500.0, "stable"] and not row.loc[500.0, "limit_cycle"]
    want = feedback_steady(train, 500.0, DESIRED_SPEED_MPS).voltage_V
    assert row.loc[500.0, "feedback_voltage_V"] == pytest.approx(want, abs=STEADY_VOLTAGE_TOL_V)
    assert summary["fitted_slope"] is None  # one stable gain: nothing to fit


# ----------------------------------------------------------------- stability
@pytest.mark.parametrize("section", ["flat1", "incline", "descent"])
def test_loop_is_stable_at_the_paper_gain(model, section):
    loop = analyse_loop(model, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, section)
    assert loop.stable and loop.stable_quasi_steady_current
    # One eigenvalue per state but the chainage (the translation mode is dropped); the
    # quasi-steady loop has one per motor fewer.
    nx = model.n_longitudinal
    assert len(loop.eigenvalues) == nx - 1
    assert len(loop.eigenvalues_quasi_steady_current) == nx - 1 - N_MOTORS


@pytest.fixture(scope="module")
def critical(model):
    return (
        critical_gain(model, DESIRED_SPEED_MPS, "flat1"),
        critical_gain(model, DESIRED_SPEED_MPS, "flat1", quasi_steady_current=True),
    )


def test_critical_gain(model, critical):
    k_crit, k_qs = critical
    # Finite with the current dynamics: above the paper's 500 (whose loop is stable,
    # as the paper says), below 5000, which the sweep marks unstable.
    assert k_crit is not None and GAIN_V_PER_MPS < k_crit < 5000.0
    # The current's lag is what destabilises: without it the loop stands a larger gain.
    assert k_qs is None or k_qs > k_crit
    below = analyse_loop(model, 0.98 * k_crit, DESIRED_SPEED_MPS, "flat1")
    above = analyse_loop(model, 1.02 * k_crit, DESIRED_SPEED_MPS, "flat1")
    assert below.stable and not above.stable
    assert above.stable_quasi_steady_current


def test_small_inductance_tends_to_the_quasi_steady_loop(model, critical):
    # L -> 0 is what "quasi-steady current" means: with a thousandth of the inductance the
    # full loop's critical gain and slow eigenvalues are the quasi-steady ones.
    _, k_qs = critical
    names = [n for n in model.parameter_names if n.endswith(" L [H]")]
    assert len(names) == N_MOTORS
    p = model.parameter_vector(**{n: 1e-3 * L_ARMATURE_H for n in names})
    k_small = critical_gain(model, DESIRED_SPEED_MPS, "flat1", p=p)
    assert k_qs is not None and k_small == pytest.approx(k_qs, rel=0.01)
    loop = analyse_loop(model, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, "flat1", p=p)
    ref = analyse_loop(model, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, "flat1")
    for lam in ref.eigenvalues_quasi_steady_current:
        assert np.abs(loop.eigenvalues - lam).min() < 0.01 * abs(lam) + 1e-6, lam


@pytest.mark.parametrize("section", ["flat1", "incline"])
def test_linearisation_matches_finite_differences(model, train, section):
    lin = _Linearisation(model)
    m = lin.model
    gradient = SECTION_GRADIENT[section]
    s_mid = {"flat1": 2.5, "incline": 7.5}[section]
    x, volt = lin.steady(s_mid, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, gradient)
    p = m.p0
    ode = lambda xx, uu: np.array(m.ode_without_brake(xx, uu, p)).ravel()  # noqa: E731

    # The linearisation point is the closed-form steady state of the loop, Eq. (17).
    want = feedback_steady(train, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, gradient)
    sl = m.slices()
    assert np.allclose(x[sl["v"]], want.speed_mps, rtol=0, atol=1e-9)
    assert np.allclose(x[sl["i"]], want.current_A, rtol=0, atol=1e-9)
    assert volt == pytest.approx(want.voltage_V, abs=1e-8)
    f0 = ode(x, volt)
    assert np.abs(f0[1:]).max() < 1e-9 and f0[0] == pytest.approx(want.speed_mps, abs=1e-9)

    # Central differences: exact for the (linear) springs, dampers and motor terms; error
    # O(h^2) for the Davis quadratic, rounding eps |f| / h elsewhere.
    _, a_ad, b_ad = (np.array(v) for v in lin.jac(x, volt, p))
    a_fd = np.zeros((m.nx, m.nx))
    for j in range(m.nx):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(m.nx)
        e[j] = h
        a_fd[:, j] = (ode(x + e, volt) - ode(x - e, volt)) / (2 * h)
    b_fd = (ode(x, volt + 1e-4) - ode(x, volt - 1e-4)) / 2e-4
    assert np.abs(a_fd - a_ad).max() <= 1e-6 * np.abs(a_ad).max()
    assert np.abs(b_fd - b_ad.ravel()).max() <= 1e-9 * np.abs(b_ad).max()
    # The motor rows by hand: dV/dt enters di/dt as 1/L, the back-emf and R as in Eq. (6).
    assert np.allclose(b_ad.ravel()[sl["i"]], 1.0 / L_ARMATURE_H, rtol=1e-12)
    cur = np.arange(m.nx)[sl["i"]]
    assert np.allclose(a_ad[cur, cur], -R_ARMATURE_OHM / L_ARMATURE_H, rtol=1e-12)

    # Closed loop from the finite-difference Jacobian, V = K (v_ref - v_carbody),
    # without the chainage (translation mode): the same eigenvalues as analyse_loop.
    ivel = sl["v"].start + m.ref
    a_cl = a_fd - GAIN_V_PER_MPS * np.outer(b_fd, np.eye(m.nx)[ivel])
    eig_fd = np.linalg.eigvals(a_cl[1:, 1:])
    eig = analyse_loop(model, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, section).eigenvalues
    scale = np.abs(eig).max()
    assert len(eig_fd) == len(eig)
    for lam in eig_fd:
        assert np.abs(eig - lam).min() <= 1e-5 * scale, lam
    assert eig_fd.real.max() < 0


# ----------------------------------------------------------------- failed solves, settings
def test_iteration_cap_raises_with_ipopt_status(model, feedback_sol):
    with pytest.raises(InverseError, match=r"Maximum_Iterations_Exceeded after 1 iterations"):
        solve_inverse(model, ipopt=IpoptSettings(max_iter=1), warm_start=feedback_sol)


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: CollocationSettings(interval_s=0.0), ["interval", "0"]),
        (lambda: CollocationSettings(interval_s=-0.05), ["interval", "-0.05"]),
        (lambda: CollocationSettings(degree=0), ["degree", "0"]),
        (lambda: CollocationSettings(degree=10), ["degree", "10"]),
        (lambda: CollocationSettings(voltage_profile="nonsense"), ["nonsense"]),
        (lambda: CollocationSettings(regularisation=-1.0), ["regularisation", "-1"]),
        (lambda: IpoptSettings(tol=0.0), ["IpoptSettings.tol", "0"]),
        (lambda: IpoptSettings(max_iter=0), ["IpoptSettings.max_iter", "0"]),
        (lambda: IpoptSettings(mu_strategy="fast"), ["mu_strategy", "fast"]),
    ],
)
def test_bad_settings_raise(make, words):
    with pytest.raises(SettingsError) as info:
        make()
    assert all(w in str(info.value) for w in words)


# A check such as `x <= 0` lets NaN (and inf) through: the settings refuse them too.
@pytest.mark.parametrize(
    "make",
    [
        pytest.param(
            lambda: CollocationSettings(interval_s=math.nan),
            id="interval-nan",
        ),
        pytest.param(
            lambda: CollocationSettings(interval_s=math.inf),
            id="interval-inf",
        ),
        pytest.param(
            lambda: CollocationSettings(regularisation=math.nan),
            id="regularisation-nan",
        ),
        pytest.param(
            lambda: IpoptSettings(tol=math.nan),
            id="tol-nan",
        ),
    ],
)
def test_non_finite_settings_raise(make):
    with pytest.raises(SettingsError):
        make()


def test_compare_aligns_histories_on_different_grids(model, monkeypatch):
    # The 'inverse' is the feedback run itself, on the 0.0125 s grid the round trip of an
    # h = 0.025 s NLP has: compared at equal times, the two voltage histories are one.
    other = simulate_feedback(model, settings=IntegratorSettings(dt_s=0.0125))
    fake = InverseResult(nlp=other, roundtrip=other, warm_start=other, stats={})
    monkeypatch.setattr(rail_ocp.ocp.compare, "solve_inverse", lambda *args, **kwargs: fake)
    cmp = compare(model)
    assert cmp.summary["voltage_difference_rms_V"] < 0.01
    frame = rail_ocp.ocp.compare.compare_frame(cmp)
    inv = np.interp(frame["time_s"], other.time_s, other.voltage_V)
    live = (frame["time_s"] > 0.1) & (frame["time_s"] <= other.time_s[-1])  # past the jump at t = 0
    assert np.abs(frame["inverse_voltage_V"][live] - inv[live]).max() < 0.01


# ----------------------------------------------------------------- command line
def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def earlier_csv(tmp_path_factory, inverse_result) -> bytes:
    path = tmp_path_factory.mktemp("earlier") / "inverse.csv"
    write_csv(solution_frame(inverse_result.roundtrip), path)
    return path.read_bytes()


@pytest.fixture
def earlier_inverse(tmp_path, earlier_csv):
    """An output directory holding an earlier, successful inverse run's files."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "inverse.csv").write_bytes(earlier_csv)
    (out / "inverse_summary.json").write_text('{"earlier": true}\n')
    return out


def test_cli_iteration_cap_is_one_error_line(earlier_inverse):
    before = _snapshot(earlier_inverse)
    result = _invoke("inverse", "--max-iter", 1, "--out", earlier_inverse)
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Maximum_Iterations_Exceeded" in errors[0], result.stderr
    assert result.stderr.splitlines()[-1] == errors[0]
    # Nothing written: the earlier inverse.csv is byte-identical, no other file appeared.
    assert _snapshot(earlier_inverse) == before


def test_cli_iteration_cap_from_the_console_script(tmp_path, earlier_inverse):
    # The console script, as a user runs it: Ipopt's own output (C level) would show here.
    before = _snapshot(earlier_inverse)
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    proc = subprocess.run(
        [
            str(Path(sys.executable).with_name("railocp")),
            "inverse",
            "--max-iter",
            "1",
            "-q",
            "--out",
            str(earlier_inverse),
        ],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 1
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error:") and "Maximum_Iterations_Exceeded" in lines[0]
    assert _snapshot(earlier_inverse) == before


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["inverse", "--interval", "0"], ["interval", "0"]),
        (["inverse", "--degree", "0"], ["degree", "0"]),
        (["inverse", "--voltage-profile", "nonsense"], ["voltage_profile", "nonsense"]),
        (["compare", "--interval", "-1"], ["interval", "-1"]),
        (["sweep-gain", "--gains", "0,100"], ["--gains", "0,100"]),
        (["sweep-gain", "--gains", "100,abc"], ["--gains", "100,abc"]),
    ],
    ids=["interval-0", "degree-0", "profile-nonsense", "compare-interval", "gains-zero", "gains-text"],
)
def test_cli_bad_settings_are_one_clear_message(earlier_inverse, args, words):
    before = _snapshot(earlier_inverse)
    result = _invoke(*args, "--out", earlier_inverse)
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    message = " ".join(result.stderr.split())
    assert message.startswith("error:") and len(result.stderr.strip().splitlines()) == 1, result.stderr
    for word in words:
        assert word in message, (word, message)
    assert result.stdout == ""
    assert _snapshot(earlier_inverse) == before


# Settings that pass validation but break the solve must still end in one "error:" line
# naming the bad value, not a traceback.
@pytest.mark.parametrize(
    "args",
    [
        pytest.param(["--interval", "nan"], id="interval-nan"),
        pytest.param(
            ["--interval", "inf"],
            id="interval-inf",
        ),
        pytest.param(
            ["--linear-solver", "nonsense"],
            id="linear-solver",
        ),
    ],
)
def test_cli_unusable_settings_are_one_clear_message(earlier_inverse, args):
    before = _snapshot(earlier_inverse)
    result = _invoke("inverse", *args, "-q", "--out", earlier_inverse)
    assert result.exit_code == 1
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.stderr.startswith("error:") and args[1] in result.stderr
    assert _snapshot(earlier_inverse) == before


COMPARE_COLUMNS = [
    "time_s",
    "reference_speed_mps",
    "feedback_voltage_V",
    "inverse_voltage_V",
    "feedback_speed_mps",
    "inverse_speed_mps",
    "feedback_tractive_force_N",
    "inverse_tractive_force_N",
]


@pytest.fixture(scope="module")
def compare_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare")
    result = _invoke("compare", "--gain", 500, "--out", out)
    return result, out


def test_cli_compare_writes_csv_and_summary(train, compare_run):
    result, out = compare_run
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["compare.csv", "compare_summary.json"]
    frame = pd.read_csv(out / "compare.csv")
    assert list(frame.columns) == COMPARE_COLUMNS
    t = frame["time_s"].to_numpy()
    assert t[0] == 0.0 and np.allclose(np.diff(t), 0.01, atol=1e-9)
    ref = DESIRED_SPEED_MPS * (1 - np.exp(-8.0 * t))  # Eq. (18), sigma = 8
    assert np.allclose(frame["reference_speed_mps"], ref, rtol=1e-8, atol=1e-12)
    # The feedback IS runs 0.011 m/s slow (V / K), so it finishes last: the inverse's
    # columns are empty at the end, the feedback's nowhere.
    assert not frame[[c for c in COMPARE_COLUMNS if c.startswith("feedback")]].isna().any().any()
    inv = frame[[c for c in COMPARE_COLUMNS if c.startswith("inverse")]]
    assert inv.isna().all(axis=1).iloc[-1] and not inv.iloc[: len(frame) // 2].isna().any().any()
    # clear of the voltage limit, as in test_ipopt_converged
    assert frame["inverse_voltage_V"].dropna().max() < 20.0 - 5.0

    summary = json.loads((out / "compare_summary.json").read_text())
    assert summary["gain_V_per_mps"] == GAIN_V_PER_MPS
    assert summary["inverse_stats"]["ipopt_status"] == "Solve_Succeeded"
    assert summary["inverse_tracking"]["max_mps"] < TRACKING_FLOOR_MPS
    # The feedback's speed deficit on the flat, V / K = 0.011 m/s (Eq. 17).
    loop = feedback_steady(train, GAIN_V_PER_MPS, DESIRED_SPEED_MPS)
    assert summary["feedback_tracking"]["max_mps"] > DESIRED_SPEED_MPS - loop.speed_mps - 1e-3
    rows = {r["section"]: r for r in summary["sections"]}
    for name, gradient in SECTION_GRADIENT.items():
        exact = inverse_steady(train, DESIRED_SPEED_MPS, gradient).voltage_V
        fbv = feedback_steady(train, GAIN_V_PER_MPS, DESIRED_SPEED_MPS, gradient).voltage_V
        assert rows[name]["inverse_voltage_V"] == pytest.approx(exact, abs=STEADY_VOLTAGE_TOL_V)
        assert rows[name]["voltage_difference_V"] == pytest.approx(fbv - exact, abs=2 * STEADY_VOLTAGE_TOL_V)
    assert [rows[n]["paper_voltage_V"] for n in ("flat1", "incline", "descent")] == [5.6, 6.07, 5.12]
    # Journey times: the inverse covers the 26.45 m the rear travels to the curve's end
    # at 0.45 m/s, the feedback at the flat loop speed (the incline's extra deficit and
    # the descent's smaller one cancel to first order): a difference of
    # 26.45 m x (1 / 0.4391 - 1 / 0.45) = 1.46 s; 0.1 s for the start transients.
    dt_hand = CURVE_END_M * (1.0 / loop.speed_mps - 1.0 / DESIRED_SPEED_MPS)
    assert dt_hand == pytest.approx(1.46, abs=0.01)
    assert summary["journey_time_difference_s"] == pytest.approx(dt_hand, abs=0.1)
    assert "exact inverse" in result.stdout


def test_cli_sweep_gain_writes_csv_and_plot(train, tmp_path):
    out = tmp_path / "sweep"
    result = _invoke("sweep-gain", "--gains", "100,500,1000", "--plot", "--out", out, "-q")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "sweep_gain.csv",
        "sweep_gain.png",
        "sweep_gain_summary.json",
    ]
    assert (out / "sweep_gain.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    frame = pd.read_csv(out / "sweep_gain.csv")
    assert len(frame) == 3 * len(SECTION_GRADIENT)
    assert frame["stable"].all()
    for _, row in frame.iterrows():
        gradient = SECTION_GRADIENT[row["section"]]
        exact = inverse_steady(train, DESIRED_SPEED_MPS, gradient).voltage_V
        loop = feedback_steady(train, row["gain_V_per_mps"], DESIRED_SPEED_MPS, gradient).voltage_V
        assert row["voltage_error_V"] == pytest.approx(exact - loop, abs=STEADY_VOLTAGE_TOL_V)
    summary = json.loads((out / "sweep_gain_summary.json").read_text())
    assert -1.1 <= summary["fitted_slope"] <= -0.9
    assert summary["gains"] == [100.0, 500.0, 1000.0]
    k_crit, k_qs = summary["critical_gain_V_per_mps"], summary["critical_gain_quasi_steady_current_V_per_mps"]
    assert 1000.0 < k_crit < 5000.0 and (k_qs is None or k_qs > k_crit)
    assert result.stdout == ""
