"""A new problem on the optimal-control layer is a declaration of a few lines
(rail_ocp.ocp.problem), transcribed by the one transcription (rail_ocp.ocp.transcription)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.defaults import resolve_ipopt
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.settings import IpoptSettings
from rail_ocp.ocp.transcription import transcribe
from rail_ocp.simulate.integrate import finish_point, simulate_forward

# The NLP against CVODES at the same voltage. With the motor's time constant L / R = 0.67
# ms far below an interval (0.05 s), the stiffly accurate Radau scheme puts the current at
# its quasi-steady value within the first interval, where CVODES resolves the lag: an
# impulse of at most 2.2e-4 m/s per volt of the step from rest (LAG_MPS_PER_V, worked in
# tests/test_inverse.py), damped by back-emf and Davis in M / B = 0.28 s, so at most
# 2.2e-4 * V_max * 0.28 s of chainage, i.e. that over the finish speed in time. The
# collocation error away from the start (order 2d - 1 = 5 in h) and CVODES's (rtol 1e-7)
# are far below it.
LAG_MPS_PER_V = 2.2e-4
DAMPING_TIME_S = 0.28
INTERVAL_S = 0.05


@pytest.fixture(scope="module")
def yaw_free_model(train, route):
    return TrainModel(train, route, ModelOptions(yaw=False))


@pytest.fixture(scope="module")
def flat_out(yaw_free_model):
    """The forward run at the controller's upper voltage limit."""
    return simulate_forward(yaw_free_model, yaw_free_model.train.voltage_max_V)


def test_minimum_time_is_the_flat_out_run(yaw_free_model, flat_out):
    # Minimum time over the paper's test route, free final time, the voltage within its
    # limits (the declaration's default), the finish passed: a train with nothing to gain
    # from less voltage runs flat out, and arrives when the forward run at V_max does.
    model, v_max = yaw_free_model, yaw_free_model.train.voltage_max_V
    t_flat = flat_out.journey_time_s
    ocp = TrainOcp(model)
    ocp.scale_states_like(flat_out)
    ocp.minimize_time(scale=t_flat)
    ocp.free_final_time((0.5, 2.0))
    ocp.pass_position(finish_point(model)[1])

    n = int(np.ceil(t_flat / INTERVAL_S))
    tr = transcribe(ocp, n, INTERVAL_S, 3, resolve_ipopt(IpoptSettings(), model))
    # the guess: the flat-out states, at 80 % of the voltage and a 5 % longer journey
    guess_t = flat_out.time_s[-1] * tr.t_points / tr.t_points[-1]
    states = np.vstack([np.interp(guess_t, flat_out.time_s, row) for row in flat_out.states])
    res = tr.solve(
        tr.guess(states, np.full(len(tr.t_voltage), 0.8 * v_max), None, np.array([1.05])), tr.bounds()
    )

    assert res.status == "Solve_Succeeded"
    assert np.all(res.voltage_V >= v_max - 0.01)  # flat out, to Ipopt's barrier (tol 1e-8)
    tolerance_s = LAG_MPS_PER_V * v_max * DAMPING_TIME_S / float(flat_out.speed_mps[-1])
    assert abs(res.time_s[-1] - t_flat) <= tolerance_s
    # the final node is at the finish (the event binds), not beyond it
    finish_body, finish_m = finish_point(model)
    positions = ca.Function("positions", [model.x], [model.body_positions_expr(model.x)])
    assert float(positions(res.states[:, -1])[finish_body]) == pytest.approx(finish_m, abs=1e-6)


def test_declarations_that_cannot_be_transcribed_say_so(model, yaw_free_model):
    with pytest.raises(SettingsError, match="distance"):
        TrainOcp(yaw_free_model, independent="space")
    with pytest.raises(SettingsError, match="yaw"):
        TrainOcp(model)  # the paper's model has yaw states
    ocp = TrainOcp(yaw_free_model)
    with pytest.raises(SettingsError, match="brake_N"):
        ocp.bound("brake_N", 0.0, 1.0)  # the G-scale train has no brakes
    with pytest.raises(SettingsError, match="lower <= upper"):
        ocp.bound("voltage_V", 5.0, 1.0)
    with pytest.raises(SettingsError, match="finite"):
        ocp.subject_to(ocp.power_W)
    ocp.pass_position(10.0)
    with pytest.raises(SettingsError, match="end has an event"):
        ocp.pass_position(20.0)


def test_a_speed_bound_at_the_finish_slows_the_minimum_time_run(yaw_free_model, flat_out):
    # The same minimum-time run, now to pass the finish at no more than 90 % of the
    # flat-out run's speed there: the train must ease off before it, so it arrives later
    # than flat out, at the bound (the event binds: the flat-out speed is above it).
    model, v_max = yaw_free_model, yaw_free_model.train.voltage_max_V
    t_flat, v_finish = flat_out.journey_time_s, float(flat_out.speed_mps[-1])
    ocp = TrainOcp(model)
    ocp.scale_states_like(flat_out)
    ocp.minimize_time(scale=t_flat)
    ocp.free_final_time((0.5, 2.0))
    ocp.at_position(finish_point(model)[1], passed=True, speed_mps=(0.0, 0.9 * v_finish))

    n = int(np.ceil(t_flat / INTERVAL_S))
    tr = transcribe(ocp, n, INTERVAL_S, 3, resolve_ipopt(IpoptSettings(), model))
    guess_t = flat_out.time_s[-1] * tr.t_points / tr.t_points[-1]
    states = np.vstack([np.interp(guess_t, flat_out.time_s, row) for row in flat_out.states])
    res = tr.solve(
        tr.guess(states, np.full(len(tr.t_voltage), 0.8 * v_max), None, np.array([1.05])), tr.bounds()
    )

    speed_end = float(res.states[model.slices()["v"].start + model.ref, -1])
    # at the bound: inside it by Ipopt's relaxation (1e-8), short of it by the barrier's
    # slack at the last barrier parameter (measured 1.8e-6 of it)
    assert 0.9 * v_finish * (1 - 1e-5) <= speed_end <= 0.9 * v_finish * (1 + 1e-8)
    assert res.time_s[-1] > t_flat + 1e-3
    assert res.voltage_V.min() < 0.5 * v_max  # it eased off somewhere


def test_minimum_time_along_the_track_is_the_flat_out_run(yaw_free_model, flat_out):
    # The same minimum-time problem posed along the track (TrainOcp(..., "distance")):
    # the grid is in the pseudo-distance sigma, time a state; the optimum still runs
    # flat out and arrives when the forward run at V_max does, within the same bound.
    model, v_max = yaw_free_model, yaw_free_model.train.voltage_max_V
    t_flat = flat_out.journey_time_s
    rest_mps = 0.05  # v_eps: a tenth of the G-scale train's speed
    ocp = TrainOcp(model, independent="distance", rest_speed_mps=rest_mps)
    ocp.scale_states_like(flat_out)
    ocp.minimize_time(scale=t_flat)
    ocp.free_final_time((0.5, 2.0))
    ocp.pass_position(finish_point(model)[1])

    w = np.sqrt(np.asarray(flat_out.speed_mps) ** 2 + rest_mps**2)
    sigma = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(flat_out.time_s))])
    n = int(np.ceil(t_flat / INTERVAL_S))
    tr = transcribe(ocp, n, sigma[-1] / n, 3, resolve_ipopt(IpoptSettings(), model))
    at = sigma[-1] * tr.t_points / tr.t_points[-1]
    states = np.vstack([np.interp(at, sigma, row) for row in flat_out.states])
    guess_t = np.interp(at, sigma, flat_out.time_s)
    res = tr.solve(
        tr.guess(states, np.full(len(tr.t_voltage), 0.8 * v_max), None, np.array([1.05]), guess_t),
        tr.bounds(),
    )

    assert res.status == "Solve_Succeeded"
    assert np.all(res.voltage_V >= v_max - 0.01)
    tolerance_s = LAG_MPS_PER_V * v_max * DAMPING_TIME_S / float(flat_out.speed_mps[-1])
    assert abs(res.time_s[-1] - t_flat) <= tolerance_s
    # time is a state: it starts at 0 and rises with sigma
    assert res.column_time_s[0] == 0.0 and np.all(np.diff(res.column_time_s) > 0)
    finish_body, finish_m = finish_point(model)
    positions = ca.Function("positions", [model.x], [model.body_positions_expr(model.x)])
    assert float(positions(res.states[:, -1])[finish_body]) == pytest.approx(finish_m, abs=1e-6)
