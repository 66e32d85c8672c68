"""Forward and feedback simulations of the paper's test route, against the closed-form
steady states (rail_ocp.steady, checked by hand in test_steady.py), the route geometry and
the paper's figures (Figs. 4-10)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rail_ocp import TrainModel, load_route, simulate_forward
from rail_ocp.io.files import write_csv
from rail_ocp.model.steady import feedback_steady, forward_steady, traction_coefficients
from rail_ocp.reports.export import solution_frame

FORWARD_VOLTAGE_V = 5.6  # the fixtures' runs (conftest.py): 5.6 V forward ...
FEEDBACK_GAIN_V_PER_MPS = 500.0  # ... and feedback with K = 500
GRADIENT = 1.0 / 60.0
SECTION_GRADIENT = {"flat1": 0.0, "incline": GRADIENT, "flat2": 0.0, "descent": -GRADIENT, "flat3": 0.0}
CURVE_RADIUS_M = 0.92154
CURVE_START_M = 25.0
CURVE_END_M = CURVE_START_M + 0.5 * math.pi * CURVE_RADIUS_M
INCLINE_START_M = 5.0
DESIRED_SPEED_MPS = 0.45  # 90 % of the 0.5 m/s restriction (§2.4)


def _section(sol, name):
    steady = {s.section: s for s in sol.section_steady() if s is not None}
    return steady[name]


def _entry_times(sol, chainage_m):
    """Time at which every body passes ``chainage_m`` (all bodies move forwards)."""
    out = []
    for j in range(sol.positions_m.shape[0]):
        pos = sol.positions_m[j]
        assert np.all(np.diff(pos) > 0), "a body moved backwards"
        out.append(float(np.interp(chainage_m, pos, sol.time_s)))
    return np.array(out)


def _at_body_chainage(sol, j, chainage_m, signal):
    """``signal`` when body ``j`` is at ``chainage_m``."""
    t = np.interp(chainage_m, sol.positions_m[j], sol.time_s)
    return float(np.interp(t, sol.time_s, signal))


# ----------------------------------------------------------------- steady states per section
@pytest.mark.parametrize("section", list(SECTION_GRADIENT))
def test_forward_settles_to_the_closed_form(train, forward_sol, section):
    got = _section(forward_sol, section)
    want = forward_steady(train, FORWARD_VOLTAGE_V, SECTION_GRADIENT[section])
    assert got.speed_mps == pytest.approx(want.speed_mps, abs=1e-4)
    assert got.voltage_V == pytest.approx(FORWARD_VOLTAGE_V, abs=1e-3)
    assert got.tractive_force_N == pytest.approx(want.tractive_force_N, abs=1e-3)


@pytest.mark.parametrize("section", list(SECTION_GRADIENT))
def test_feedback_settles_to_the_closed_form(train, feedback_sol, section):
    assert feedback_sol.info["desired_speed_mps"] == pytest.approx(DESIRED_SPEED_MPS, rel=1e-12)
    got = _section(feedback_sol, section)
    want = feedback_steady(train, FEEDBACK_GAIN_V_PER_MPS, DESIRED_SPEED_MPS, SECTION_GRADIENT[section])
    assert got.speed_mps == pytest.approx(want.speed_mps, abs=1e-4)
    assert got.voltage_V == pytest.approx(want.voltage_V, abs=1e-3)
    assert got.tractive_force_N == pytest.approx(want.tractive_force_N, abs=1e-3)


def test_sections_too_short_for_a_steady_state_are_none(forward_sol, feedback_sol):
    # The whole train (1.275 m) is on the 1.45 m curve for well under 2 s, and the run
    # ends as the rear leaves the curve, so neither the curve nor flat4 has a steady state.
    for sol in (forward_sol, feedback_sol):
        steady = sol.section_steady()
        assert [s.section for s in steady[:5]] == list(SECTION_GRADIENT)
        assert steady[5] is None and steady[6] is None


# ----------------------------------------------------------------- Fig. 4 and Fig. 9 stairs
def test_bodies_enter_the_incline_one_by_one(train, forward_sol, feedback_sol):
    offsets = np.array([b.offset_m for b in train.bodies])
    ref = train.body_index(train.reference_body)
    for sol in (forward_sol, feedback_sol):
        times = _entry_times(sol, INCLINE_START_M)
        order = np.argsort(times)
        assert list(order) == list(np.argsort(offsets)), "bodies must enter front to back"
        assert len(set(np.round(times, 3))) == len(train.bodies) == 10
        # At each entry the carbody is (springs deflect by < 1 mm) where a rigid train puts it.
        for j, t_j in enumerate(times):
            s_ref = np.interp(t_j, sol.time_s, sol.position_m)
            assert s_ref == pytest.approx(INCLINE_START_M + offsets[j] - offsets[ref], abs=1e-3)


def test_forward_speed_drops_in_a_step_at_every_body_entry(train, forward_sol):
    """Fig. 4: "each drop in speed corresponds to a successive component entering the
    incline". Body j's weight component m_j g sin(theta) switches on over the smoothing
    length w as it passes 5 m; for a quasi-rigid train the carbody's deceleration then
    steps by m_j g sin(theta) / M, and its jerk has a dip of peak -15/8 m_j g sin(theta) v
    / (M w) (the peak slope of the quintic smoothstep is 15/8). The dip is measured
    against the jerk 0.035 m either side, outside this body's transition (w/2 = 0.025 m)
    but inside the 0.08 m gap to the neighbouring axle's."""
    sol = forward_sol
    w = sol.model.route.smoothing_length_m
    assert w == pytest.approx(0.05)
    t, v = sol.time_s, sol.speed_mps
    jerk = np.gradient(np.gradient(v, t), t)
    mass = train.mass_kg
    sin_theta = math.sin(math.atan(GRADIENT))
    for j, body in enumerate(train.bodies):
        before, at, after = (
            _at_body_chainage(sol, j, INCLINE_START_M + d, jerk) for d in (-0.035, 0.0, 0.035)
        )
        v_j = _at_body_chainage(sol, j, INCLINE_START_M, v)
        dip = at - 0.5 * (before + after)
        predicted = -15 / 8 * body.mass_kg * train.gravity_mps2 * sin_theta * v_j / (mass * w)
        # The locomotive's bodies hang on stiff, heavily damped suspensions (m/c <= 0.011 s,
        # short against the 0.11 s the body takes to cross w): rigid within 10 %. The
        # wagon's reach the carbody through the coupler (omega ~ 28 rad/s, zeta ~ 0.7),
        # whose lag is comparable to that 0.11 s and smooths the pulse: 25 %.
        rel = 0.10 if body.vehicle == "loco" else 0.25
        assert dip == pytest.approx(predicted, rel=rel), body.name
    # And the speed itself falls through every entry.
    for j in range(len(train.bodies)):
        v_before = _at_body_chainage(sol, j, INCLINE_START_M - 0.035, v)
        v_after = _at_body_chainage(sol, j, INCLINE_START_M + 0.035, v)
        assert v_after < v_before


def test_feedback_voltage_rises_in_a_step_at_every_body_entry(train, feedback_sol):
    """Fig. 9: "the track voltage rises in accordance with successive components entering
    the incline. Smaller rises are needed for the wheelsets and bogie frames, and larger
    jumps are needed for the carbody and fully loaded wagon container." The loop is fast
    (A K / M ~ 166 1/s), so each step is the steady one of Eq. (17):
    dV = K m_j g sin(theta) / (A K + B + b), with b the Davis speed coefficients."""
    sol = feedback_sol
    a_coef, b_coef = traction_coefficients(train)
    b_davis = sum(v.davis_b_Ns_per_m for v in train.vehicles)
    k = FEEDBACK_GAIN_V_PER_MPS
    sin_theta = math.sin(math.atan(GRADIENT))
    steps = {}
    for j, body in enumerate(train.bodies):
        before = _at_body_chainage(sol, j, INCLINE_START_M - 0.035, sol.voltage_V)
        after = _at_body_chainage(sol, j, INCLINE_START_M + 0.035, sol.voltage_V)
        steps[body.name] = after - before
        predicted = k * body.mass_kg * train.gravity_mps2 * sin_theta / (a_coef * k + b_coef + b_davis)
        assert steps[body.name] > 0, body.name
        if body.mass_kg >= 0.1:
            # Within the oscillatory transients the paper notes (§3): 25 %.
            assert steps[body.name] == pytest.approx(predicted, rel=0.25), body.name
        # The wagon bogies (0.025 kg, a 0.002 V step) are below those transients: sign only.
    big = min(steps["loco.carbody"], steps["wagon.container"])
    small = max(v for n, v in steps.items() if n not in ("loco.carbody", "wagon.container"))
    assert big > 3 * small


# ----------------------------------------------------------------- the curve
def _route_to_end_of_flat4(tmp_path, body):
    text = Path(load_route("test").source).read_text()
    assert 'section = "curve"' in text and 'body = "rear"' in text
    text = text.replace('section = "curve"', 'section = "flat4"').replace('body = "rear"', f'body = "{body}"')
    path = tmp_path / f"test_to_flat4_{body}.toml"
    path.write_text(text)
    return load_route(path)


@pytest.mark.parametrize("body", ["front", "rear"])
def test_every_body_turns_a_quarter_circle(train, tmp_path, body):
    # Run on to the end of flat4 (5 m past the curve, ~11 s: every yaw mode has settled).
    # With the rear as the finish body, the front runs 1.3 m past the end of the route,
    # where the geometry continues straight.
    route = _route_to_end_of_flat4(tmp_path, body)
    assert route.finish_position_m == pytest.approx(CURVE_END_M + 5.0, abs=1e-9)
    model = TrainModel(train, route)
    sol = simulate_forward(model, FORWARD_VOLTAGE_V)
    psi = sol.states[model.slices()["psi"]]
    assert np.all(np.abs(psi[:, 0]) < 1e-12), "the train starts on the straight heading +x"
    np.testing.assert_allclose(psi[:, -1], 0.5 * math.pi, atol=1e-3)
    finish_body = train.front_index if body == "front" else train.rear_index
    assert sol.positions_m[finish_body, -1] >= route.finish_position_m


def test_forward_run_ends_beyond_the_curve(forward_sol):
    # Fig. 6: the longitudinal position settles at 25 + R = 25.92154 m; the lateral keeps
    # growing past R. At the last sample the carbody is on flat4, which heads +y.
    frame = solution_frame(forward_sol)
    last = frame.iloc[-1]
    s_ref = last["position_m"]
    assert s_ref > CURVE_END_M
    assert last["x_m"] == pytest.approx(CURVE_START_M + CURVE_RADIUS_M, abs=1e-6)
    assert last["y_m"] > CURVE_RADIUS_M
    assert last["y_m"] == pytest.approx(CURVE_RADIUS_M + (s_ref - CURVE_END_M), abs=1e-6)
    # The run stops when the rear body leaves the curve (§2.4).
    rear = forward_sol.positions_m.min(axis=0)
    assert rear[-1] >= CURVE_END_M > rear[-2]
    assert forward_sol.time_s[-2] <= forward_sol.finish_time_s <= forward_sol.time_s[-1]


def test_feedback_voltage_within_controller_limits(train, feedback_sol):
    assert train.voltage_min_V == 0.0 and train.voltage_max_V == 20.0
    assert feedback_sol.voltage_V.min() >= 0.0
    assert feedback_sol.voltage_V.max() <= 20.0


def _in_curve(sol):
    """Samples at which any body is on the curve."""
    pos = sol.positions_m
    return (pos.max(axis=0) >= CURVE_START_M) & (pos.min(axis=0) <= CURVE_END_M)


def test_forward_speed_dip_in_the_curve(forward_sol):
    # §3: "a maximum speed drop to 0.447 m/s observed upon entry to the curve"; the
    # curving coefficient is calibrated to it (scenarios/trains/br232_gondola.toml).
    inside = _in_curve(forward_sol)
    assert inside.sum() > 100
    assert forward_sol.speed_mps[inside].min() == pytest.approx(0.447, abs=5e-4)
    # The dip is a dip: the speed before the curve is the flat steady speed, above it.
    assert forward_sol.speed_mps[~inside & (forward_sol.position_m < CURVE_START_M)][-1] > 0.450


def test_curving_resistance_matches_the_closed_form(train, forward_sol):
    # While every body is on the arc (beyond the w/2 smoothing at each end), the model's
    # curving resistance must be the closed form's: traction - Davis at the closed-form
    # curve speed, which is M g C / R.
    kappa = 1.0 / CURVE_RADIUS_M
    ss = forward_steady(train, FORWARD_VOLTAGE_V, curvature_per_m=kappa)
    davis = sum(
        v.davis_a_N + v.davis_b_Ns_per_m * ss.speed_mps + v.davis_c_Ns2_per_m2 * ss.speed_mps**2
        for v in train.vehicles
    )
    closed = ss.tractive_force_N - davis
    assert closed == pytest.approx(train.mass_kg * 9.81 * train.curving_coefficient_m * kappa, rel=1e-10)
    half_w = 0.5 * forward_sol.model.route.smoothing_length_m
    pos = forward_sol.positions_m
    whole = (pos.min(axis=0) >= CURVE_START_M + half_w) & (pos.max(axis=0) <= CURVE_END_M - half_w)
    assert whole.sum() >= 10
    got = forward_sol.outputs["curving_resistance_N"].ravel()[whole]
    # |kappa| is smoothed as sqrt(k^2 + eps^2) - eps with eps = 1e-4 1/m: 1e-4 of kappa.
    np.testing.assert_allclose(got, closed, rtol=2e-4)
    # Off the curve there is none.
    straight = (pos.max(axis=0) < CURVE_START_M - half_w) | (pos.min(axis=0) > CURVE_END_M + half_w)
    assert np.all(np.abs(forward_sol.outputs["curving_resistance_N"].ravel()[straight]) < 1e-6)


# ----------------------------------------------------------------- energy
def _csv_frame(sol, tmp_path):
    path = write_csv(solution_frame(sol), tmp_path / f"{sol.method}.csv")
    return pd.read_csv(path)


def _energy_to_finish(frame, t_finish):
    """Trapezoid of V * i over the CSV rows, up to the finish time exactly."""
    t = frame["time_s"].to_numpy()
    power = (frame["voltage_V"] * frame["current_A"]).to_numpy()
    keep = t <= t_finish
    t_k, p_k = t[keep], power[keep]
    energy = float(np.sum(0.5 * (p_k[1:] + p_k[:-1]) * np.diff(t_k)))
    if t_k[-1] < t_finish:  # the last, partial interval
        p_fin = float(np.interp(t_finish, t, power))
        energy += 0.5 * (p_k[-1] + p_fin) * (t_finish - t_k[-1])
    return energy, power


@pytest.mark.parametrize("which", ["forward", "feedback"])
def test_energy_is_the_integral_of_voltage_times_current(request, tmp_path, which):
    sol = request.getfixturevalue(f"{which}_sol")
    frame = _csv_frame(sol, tmp_path)
    motors = [c for c in frame.columns if c.endswith("_current_A") and c != "current_A"]
    assert len(motors) == 2
    np.testing.assert_allclose(frame["current_A"], frame[motors].sum(axis=1), rtol=1e-9, atol=1e-12)
    energy, power = _energy_to_finish(frame, sol.finish_time_s)
    assert energy > 0
    # The journey's energy to within what one output interval of power can hold.
    dt = float(np.diff(frame["time_s"]).max())
    assert abs(sol.energy_J - energy) <= power.max() * dt


def test_energy_runs_to_the_finish_time(forward_sol, tmp_path):
    frame = _csv_frame(forward_sol, tmp_path)
    energy, _ = _energy_to_finish(frame, forward_sol.finish_time_s)
    assert forward_sol.energy_J == pytest.approx(energy, rel=1e-7)


# ----------------------------------------------------------------- parameter sweep
def test_mass_sweep_without_rebuild(train, model):
    name = "loco.carbody mass [kg]"
    ode_before, p0_before = model.ode_without_brake, model.p0.copy()
    p = model.parameter_vector(**{name: 3.0})
    assert p[model.parameter_names.index(name)] == 3.0
    assert np.count_nonzero(p != model.p0) == 1
    sol = simulate_forward(model, FORWARD_VOLTAGE_V, p=p)
    assert model.ode_without_brake is ode_before, "the model was rebuilt"
    np.testing.assert_array_equal(model.p0, p0_before)
    bodies = tuple(
        dataclasses.replace(b, mass_kg=3.0) if b.name == "loco.carbody" else b for b in train.bodies
    )
    heavy = dataclasses.replace(train, bodies=bodies)
    for section in ("incline", "flat2", "descent"):
        want = forward_steady(heavy, FORWARD_VOLTAGE_V, SECTION_GRADIENT[section]).speed_mps
        assert _section(sol, section).speed_mps == pytest.approx(want, abs=1e-4), section
    # The change is visible: 0.2 kg more moves the incline speed by ~0.0015 m/s.
    light = forward_steady(train, FORWARD_VOLTAGE_V, GRADIENT).speed_mps
    assert light - _section(sol, "incline").speed_mps > 0.001
