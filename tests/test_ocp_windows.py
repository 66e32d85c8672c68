"""The windows runner (rail_ocp.ocp.windows) on a real small problem: the exact inverse on
the paper's test route, in windows of 10 s overlapping by 3 s, one after the other and
shared between two processes."""

from __future__ import annotations

import itertools
import sys
from functools import partial

import casadi as ca
import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.defaults import resolve_collocation, resolve_ipopt
from rail_ocp.ocp.inverse import tracking_problem
from rail_ocp.ocp.settings import CollocationSettings, IpoptSettings
from rail_ocp.ocp.transcription import transcribe
from rail_ocp.ocp.windows import (
    WarmTrack,
    join_difference,
    plan_windows,
    solve_split,
    solve_windows,
    window_problem,
)
from rail_ocp.reference.profiles import Reference, ReferenceSettings
from rail_ocp.simulate.integrate import finish_point

WINDOW_S, OVERLAP_S = 10.0, 3.0
# Where the voltage limits do not bind, the exact inverse tracks to zero: windows change
# only the look-ahead, which does not matter where the reference can be followed. Both
# are held to the tracking floor of tests/test_inverse.py (1e-3 m/s after the start).
TRACKING_FLOOR_MPS = 1e-3


@pytest.fixture(scope="module")
def setup(train, route, feedback_sol):
    model = TrainModel(train, route, ModelOptions(yaw=False))
    ref = Reference(
        ReferenceSettings(), route, train.length_m, brake_deceleration_mps2=train.brake_deceleration_mps2
    )
    col = resolve_collocation(CollocationSettings(window_s=WINDOW_S, overlap_s=OVERLAP_S), model)
    schedule = plan_windows(
        col, feedback_sol.journey_time_s + col.horizon_margin_s, False, finish_point(model)[1]
    )
    problem = tracking_problem(model, ref, feedback_sol, col, schedule.horizon_s)
    tr = transcribe(
        window_problem(problem, schedule), schedule.n_intervals, col.interval_s, col.degree,
        resolve_ipopt(IpoptSettings(), model),
    )  # fmt: skip
    warm = WarmTrack.of(feedback_sol, model, tr.finish_body)
    return model, ref, schedule, tr, warm


@pytest.fixture(scope="module")
def alone(setup):
    model, _, schedule, tr, warm = setup
    before = tr.bounds()
    kept = list(solve_windows(tr, schedule, warm, model.initial_state(), 0.0, 0))
    return kept, before


def _speeds(model, kept, d=3):
    states = np.hstack([w.states[:, ::d][:, : None if w.last else -1] for w in kept])
    t = np.concatenate([w.time_s[: None if w.last else -1] for w in kept])
    return t, states[model.slices()["v"].start + model.ref]


def test_windows_follow_the_schedule_and_join(setup, alone):
    model, ref, schedule, _, _ = setup
    kept, _ = alone
    assert len(schedule.starts) >= 6
    assert len(kept) == len(schedule.starts)
    assert kept[-1].last and not any(w.last for w in kept[:-1])
    for a, b in itertools.pairwise(kept):
        # each window starts where the previous one's kept part ends, in state and time
        assert np.allclose(b.states[:, 0], a.states[:, -1], rtol=1e-12, atol=0.0)
        assert b.time_s[0] == pytest.approx(a.time_s[-1], abs=1e-9)
    # the last window reaches the finish
    finish_body, finish_m = finish_point(model)
    positions = ca.Function("positions", [model.x], [model.body_positions_expr(model.x)])
    assert float(positions(kept[-1].states[:, -1])[finish_body]) >= finish_m
    t, speed = _speeds(model, kept)
    after = t > 1.0
    assert np.abs(speed[after] - ref.speed_at(t[after])).max() < TRACKING_FLOOR_MPS


def test_the_bounds_template_is_never_mutated(setup, alone):
    _, _, _, tr, _ = setup
    _, before = alone
    after = tr.bounds()
    for name in ("lbw", "ubw", "lbg", "ubg"):
        assert np.array_equal(getattr(before, name), getattr(after, name))
    with pytest.raises(ValueError, match="read-only"):
        tr._template.lbw[0] = 1.0


@pytest.mark.skipif(
    not sys.platform.startswith("linux"),
    reason="the second process is forked (Linux)",
)
def test_two_processes_join_where_they_agree_on_a_real_problem(setup, alone, feedback_sol):
    # The second process starts window 3 from the warm start's state (the feedback run,
    # 0.011 m/s slow); the exact inverse forgets it within a window, so the two agree and
    # the second's windows take over: the same windows, the same answer as one process.
    model, _, schedule, tr, warm = setup
    kept_alone, _ = alone
    windows = partial(solve_windows, tr, schedule, warm)
    difference = join_difference(model, feedback_sol, tr.scale, model.p0)
    kept, info = solve_split(windows, model.initial_state(), 3, schedule.keep_s, warm, difference)
    assert info["split_window"] == 4
    assert info["joined_after_window"] is not None and info["joined_after_window"] < len(kept_alone)
    assert info["join_difference"] <= 1.0
    assert len(kept) == len(kept_alone)
    t1, v1 = _speeds(model, kept_alone)
    t2, v2 = _speeds(model, kept)
    assert np.allclose(t1, t2, atol=1e-9)
    # the join allows 1e-3 of the speed scale between the two at the joint
    assert np.abs(v1 - v2).max() <= 1e-3 * tr.scale[model.slices()["v"].start]
