"""Tests of the distance-based reference speed (rail_ocp.speed_profile, issue #4).

The effective limit is recomputed here independently of the module: the limit at the rear
of the window plus every limit that starts inside it.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.geometry import RouteGeometry
from rail_ocp.reference.speed_limits import SpeedProfile, SpeedProfileSettings
from rail_ocp.scenario import Route, load_route
from rail_ocp.scenario.ttobench import known_ttobench

PAPER_TRAIN_LENGTH_M = 1.275  # br232_gondola, front to rear body
ROUTES = ["test", *(f"ttobench:{track}" for track in known_ttobench())]
CASES = [("test", 0.0), ("test", PAPER_TRAIN_LENGTH_M)] + [
    (name, length) for name in ROUTES[1:] for length in (0.0, 400.0)
]
DENSITY = 20  # evaluation points per grid cell
REL = 1e-12


def _limit_at(route, x):
    positions = np.array([p for p, _ in route.speed_limits_mps])
    values = np.array([v for _, v in route.speed_limits_mps])
    return values[np.clip(np.searchsorted(positions, x, side="right") - 1, 0, len(values) - 1)]


def effective_limit(route, s, length_m=0.0, margin_m=0.0):
    """Lowest limit over [s - length - margin, s + margin], computed independently."""
    lo, hi = s - length_m - margin_m, s + margin_m
    out = _limit_at(route, lo)
    for position, value in route.speed_limits_mps:
        inside = (position > lo) & (position <= hi)
        out = np.where(inside, np.minimum(out, value), out)
    return out


def dense(profile):
    return np.linspace(profile.start_m, profile.finish_m, (profile.positions_m.size - 1) * DENSITY + 1)


_CACHE: dict = {}


def profile_for(name, length_m, **kwargs):
    key = (name, length_m, tuple(sorted(kwargs.items())))
    if key not in _CACHE:
        settings = SpeedProfileSettings(train_length_m=length_m, **kwargs)
        _CACHE[key] = SpeedProfile(load_route(name), settings)
    return _CACHE[key]


def ids(case):
    return f"{case[0]}-L{case[1]:g}"


# --------------------------------------------------------------------------- every route


@pytest.mark.parametrize("case", CASES, ids=ids)
def test_never_exceeds_the_limit(case):
    profile = profile_for(*case)
    st = profile.settings
    x = dense(profile)
    v = profile.speed_at(x)
    limit = effective_limit(profile.route, x, st.train_length_m)
    assert np.all(v <= st.limit_fraction * limit * (1 + REL))
    assert np.all(v <= _limit_at(profile.route, x))  # the front's own limit
    assert np.all(v >= 0.0)
    nodes = profile.positions_m
    assert np.all(
        profile.speeds_mps
        <= st.limit_fraction * effective_limit(profile.route, nodes, st.train_length_m) * (1 + REL)
    )


@pytest.mark.parametrize("case", CASES, ids=ids)
def test_reaches_the_target_where_the_section_is_long_enough(case):
    profile = profile_for(*case)
    st = profile.settings
    s, v, h = profile.positions_m, profile.speeds_mps, profile.grid_m
    target = st.limit_fraction * effective_limit(profile.route, s, st.train_length_m)
    edges = np.flatnonzero(np.diff(target) != 0.0) + 1
    checked = 0
    for run in np.split(np.arange(s.size), edges):
        value = target[run[0]]
        needed = value**2 / (2 * st.acceleration_mps2) + value**2 / (2 * st.braking_mps2) + 3 * h
        if s[run[-1]] - s[run[0]] >= needed:
            assert v[run].max() == pytest.approx(value, rel=1e-9)
            checked += 1
    assert checked >= 1


@pytest.mark.parametrize("case", CASES, ids=ids)
def test_respects_acceleration_and_braking(case):
    profile = profile_for(*case)
    st = profile.settings
    e = 0.5 * profile.speeds_mps**2
    slope = np.diff(e) / np.diff(profile.positions_m)  # d(v^2/2)/ds
    assert slope.max() <= st.acceleration_mps2 * (1 + 1e-9) + 1e-9
    assert slope.min() >= -st.braking_mps2 * (1 + 1e-9) - 1e-9


@pytest.mark.parametrize("case", CASES, ids=ids)
def test_start_and_finish(case):
    profile = profile_for(*case)
    st = profile.settings
    route = profile.route
    finish = route.finish_position_m if route.finish_position_m is not None else route.length_m
    if route.finish_body == "rear":
        finish += st.train_length_m
    assert profile.start_m == pytest.approx(route.start_rear_position_m + st.train_length_m)
    assert profile.finish_m == pytest.approx(finish)
    assert profile.speed_at(profile.start_m) == pytest.approx(st.creep_speed_mps)
    assert profile.speed_at(profile.finish_m) == pytest.approx(st.final_speed_mps, abs=1e-12)
    # held outside the grid
    assert profile.speed_at(profile.start_m - 5.0) == pytest.approx(st.creep_speed_mps)
    assert profile.speed_at(profile.finish_m + 5.0) == pytest.approx(st.final_speed_mps, abs=1e-12)
    # the default grid: distance / 5000 clipped to [0.01, 10] m
    distance = profile.finish_m - profile.start_m
    assert profile.grid_m <= np.clip(distance / 5000, 0.01, 10.0) * (1 + 1e-9)
    assert profile.positions_m.size <= 5001


@pytest.mark.parametrize("case", CASES, ids=ids)
def test_sx_expression_equals_numpy_and_differentiates(case):
    profile = profile_for(*case)
    x = dense(profile)[::7]
    s = ca.SX.sym("s")
    expr = profile.speed_expr(s)
    assert isinstance(expr, ca.SX)
    jac = ca.jacobian(expr, s)
    hess = ca.hessian(expr, s)[0]
    f = ca.Function("f", [s], [expr, jac, hess])
    value, slope, curvature = (np.array(out).ravel() for out in f.map(x.size)(x.reshape(1, -1)))
    np.testing.assert_allclose(value, profile.speed_at(x), rtol=0, atol=1e-12)
    assert np.all(np.isfinite(slope)) and np.all(np.isfinite(curvature))
    # slope inside a cell: the chord of the two nodes
    nodes, speeds = profile.positions_m, profile.speeds_mps
    mid = 0.5 * (nodes[:-1] + nodes[1:])
    chord = np.diff(speeds) / np.diff(nodes)
    d_mid = np.array(ca.Function("d", [s], [jac]).map(mid.size)(mid.reshape(1, -1))).ravel()
    np.testing.assert_allclose(d_mid, chord, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(
        np.array(profile.function.map(x.size)(x.reshape(1, -1))).ravel(), profile.speed_at(x), atol=1e-12
    )


def test_sx_expression_inside_a_larger_function():
    profile = profile_for("ttobench:CH_StGallen_Wil", 400.0)
    s = ca.SX.sym("s", 3)
    v = ca.SX.sym("v", 3)
    ref = profile.speed_expr(s)
    assert ref.shape == (3, 1)
    cost = ca.sumsqr(v - ref)
    grad = ca.gradient(cost, ca.vertcat(s, v))
    hess = ca.hessian(cost, ca.vertcat(s, v))[0]
    f = ca.Function("f", [s, v], [cost, grad, hess])
    s0 = np.array([1000.0, 10000.0, 20000.0])
    v0 = np.array([10.0, 20.0, 30.0])
    c, g, _ = f(s0, v0)
    assert float(c) == pytest.approx(np.sum((v0 - profile.speed_at(s0)) ** 2))
    np.testing.assert_allclose(np.array(g).ravel()[3:], 2 * (v0 - profile.speed_at(s0)))
    # the expression also works inside an integrator: ds/dt = v_ref(s)
    x = ca.SX.sym("x")
    integ = ca.integrator("follow", "cvodes", {"x": x, "ode": profile.speed_expr(x)}, 0.0, 60.0)
    end = float(integ(x0=profile.start_m)["xf"])
    assert profile.start_m < end < profile.finish_m


def test_cost_of_the_expression_does_not_grow_with_the_grid():
    s = ca.SX.sym("s")
    counts = []
    for grid_m in (10.0, 1.0):
        profile = SpeedProfile(load_route("ttobench:CH_StGallen_Wil"), SpeedProfileSettings(grid_m=grid_m))
        counts.append(ca.Function("f", [s], [profile.speed_expr(s)]).n_instructions())
    assert counts[0] == counts[1] <= 10


def test_exponential_start():
    profile = profile_for("ttobench:CH_StGallen_Wil", 0.0)
    s, t = ca.SX.sym("s"), ca.SX.sym("t")
    f = ca.Function("f", [s, t], [profile.speed_expr_with_exponential_start(s, t, 8.0)])
    vd = profile.speeds_mps.max()
    assert float(f(5000.0, 0.0)) == 0.0
    assert float(f(5000.0, 0.1)) == pytest.approx(min(profile.speed_at(5000.0), vd * (1 - np.exp(-0.8))))
    assert float(f(5000.0, 100.0)) == pytest.approx(profile.speed_at(5000.0))
    with pytest.raises(SettingsError, match="sigma"):
        profile.speed_expr_with_exponential_start(s, t, 0.0)


def test_paper_test_route():
    profile = profile_for("test", PAPER_TRAIN_LENGTH_M)
    assert profile.route.speed_limits_mps == ((0.0, 0.5),)
    assert profile.speeds_mps.max() == pytest.approx(0.45)
    assert profile.grid_m == pytest.approx(0.01, rel=1e-3)


# --------------------------------------------------------------------------- by hand

HAND_ROUTE = """
[route]
name = "drop_and_rise"

[[sections]]
name = "line"
length_m = 6000.0

[[speed_limits]]
position_m = 0.0
speed_mps = 30.0
[[speed_limits]]
position_m = 2000.0
speed_mps = 10.0
[[speed_limits]]
position_m = 3000.0
speed_mps = 30.0

[finish]
body = "front"
"""


def _route_file(tmp_path_factory, name, text):
    """The route of the TOML ``text``, loaded from a file."""
    path = tmp_path_factory.mktemp("routes") / f"{name}.toml"
    path.write_text(text)
    return load_route(path)


@pytest.fixture(scope="module")
def hand_route(tmp_path_factory):
    return _route_file(tmp_path_factory, "drop_and_rise", HAND_ROUTE)


def test_braking_curve_to_a_lower_limit(hand_route):
    a, b, h = 1.0, 0.4, 1.0
    profile = SpeedProfile(hand_route, SpeedProfileSettings(acceleration_mps2=a, braking_mps2=b, grid_m=h))
    begin = 2000.0 - (27.0**2 - 9.0**2) / (2 * b)  # 1190 m
    assert begin == pytest.approx(1190.0)
    x = dense(profile)
    v = profile.speed_at(x)
    cruise = (x > 27.0**2 / (2 * a) + 2 * h) & (x <= begin - h)
    assert np.all(v[cruise] >= 27.0 * (1 - 1e-12))
    assert np.all(v[(x >= begin + h) & (x <= 2000.0)] < 27.0)
    curve = (x >= begin) & (x <= 2000.0)
    exact = np.sqrt(9.0**2 + 2 * b * (2000.0 - x[curve]))
    late = np.sqrt(9.0**2 + 2 * b * np.maximum(2000.0 - h - x[curve], 0.0))  # one cell early
    assert np.all(v[curve] <= exact * (1 + 1e-12))
    assert np.all(v[curve] >= late * (1 - 1e-12) - 2 * b * h / 9.0)
    assert np.all(v[(x >= 2000.0) & (x <= 3000.0)] <= 9.0 * (1 + 1e-12))
    assert profile.speed_at(1999.0) <= 9.0 + 2 * b * h / 9.0


@pytest.mark.parametrize("length_m", [0.0, 500.0])
def test_no_acceleration_before_the_rear_passes_the_rise(hand_route, length_m):
    a, h = 0.3, 1.0
    profile = SpeedProfile(hand_route, SpeedProfileSettings(train_length_m=length_m, grid_m=h))
    rise = 3000.0 + length_m
    x = dense(profile)
    v = profile.speed_at(x)
    assert np.all(v[(x >= 2000.0) & (x <= rise)] <= 9.0 * (1 + 1e-12))
    assert profile.speed_at(rise + 3 * h) > 9.0
    after = (x >= rise) & (x <= 5000.0)
    exact = np.minimum(np.sqrt(9.0**2 + 2 * a * (x[after] - rise)), 27.0)
    np.testing.assert_allclose(v[after], exact, atol=2 * a * h / 9.0)
    full = rise + (27.0**2 - 9.0**2) / (2 * a)  # 27 m/s 1080 m after the rear has passed
    assert np.all(v[(x >= full + 2 * h) & (x <= 5000.0)] >= 27.0 * (1 - 1e-12))
    assert np.all(v[(x >= rise) & (x <= full - h)] < 27.0)
    # the finish: braking from 27 m/s to rest at 6000 m
    assert profile.finish_m == pytest.approx(6000.0)
    assert profile.speed_at(6000.0) == 0.0
    stop = 6000.0 - 27.0**2 / (2 * 0.4)
    assert profile.speed_at(stop - 2 * h) == pytest.approx(27.0)
    assert profile.speed_at(5800.0) == pytest.approx(np.sqrt(2 * 0.4 * 200.0), abs=0.05)


def test_margin_anticipates_and_delays(hand_route):
    margin, h = 100.0, 1.0
    profile = SpeedProfile(hand_route, SpeedProfileSettings(margin_m=margin, grid_m=h, acceleration_mps2=1.0))
    x = dense(profile)
    v = profile.speed_at(x)
    assert np.all(v[(x >= 2000.0 - margin) & (x <= 3000.0 + margin)] <= 9.0 * (1 + 1e-12))
    assert profile.speed_at(2000.0 - margin - 5 * h) > 9.0
    assert profile.speed_at(3000.0 + margin + 5 * h) > 9.0


def test_final_speed_and_creep(hand_route):
    profile = SpeedProfile(
        hand_route, SpeedProfileSettings(final_speed_mps=5.0, creep_speed_mps=0.5, grid_m=2.0)
    )
    assert profile.speed_at(6000.0) == pytest.approx(5.0)
    assert profile.speed_at(0.0) == pytest.approx(0.5)
    assert profile.speed_at(10.0) == pytest.approx(np.sqrt(0.25 + 2 * 0.3 * 10.0))
    rest = SpeedProfile(hand_route, SpeedProfileSettings(creep_speed_mps=0.0, grid_m=2.0))
    assert rest.speed_at(0.0) == 0.0


# --------------------------------------------------------------------------- braking on the gradient

HILLS_ROUTE = """
[route]
name = "hills"
smoothing_length_m = 10.0

[[sections]]
name = "level"
length_m = 1500.0
[[sections]]
name = "descent"
length_m = 2500.0
gradient = -0.025
[[sections]]
name = "ascent"
length_m = 1000.0
gradient = 0.01
[[sections]]
name = "level again"
length_m = 1000.0

[[speed_limits]]
position_m = 0.0
speed_mps = 30.0
[[speed_limits]]
position_m = 2500.0
speed_mps = 10.0
[[speed_limits]]
position_m = 3200.0
speed_mps = 30.0

[finish]
body = "front"
"""
G_MPS2 = 9.81
HILLS_TRAIN_M = 400.0
FREIGHT_TRAIN_M = 632.14  # class 232 + 40 wagons, vehicle fidelity
FREIGHT_BRAKES_MPS2 = 0.5  # its [brakes] max_deceleration_mps2


def _sin(grad):
    return grad / np.sqrt(1.0 + grad**2)


@pytest.fixture(scope="module")
def hills(tmp_path_factory):
    return _route_file(tmp_path_factory, "hills", HILLS_ROUTE)


@pytest.fixture(scope="module")
def descent():
    """5 km at -25 permil under a 15 m/s limit, to the front's arrival at its end."""
    return Route(
        name="descent",
        length_m=5000.0,
        gradients=((0.0, -0.025),),
        curvatures=((0.0, 0.0, 0.0),),
        speed_limits_mps=((0.0, 15.0),),
        smoothing_length_m=10.0,
        finish_body="front",
    )


def _hills_altitude(x):
    """Altitude of the hills route by hand; its first and last sections are level, so the
    held ends of np.interp continue the route beyond both ends."""
    return np.interp(x, [0.0, 1500.0, 4000.0, 5000.0, 6000.0], [0.0, 0.0, -62.5, -52.5, -52.5])


def _capped_energy(profile):
    """Kinetic energy per mass at the nodes' caps: the target, the creep and final speed."""
    st = profile.settings
    cap = profile.targets_mps.copy()
    cap[0] = min(cap[0], st.creep_speed_mps)
    cap[-1] = min(cap[-1], st.final_speed_mps)
    return cap, 0.5 * cap**2


def _backward_forward(profile):
    """The braking and acceleration bounds node by node: a backward sweep
    e_i = min(e_cap_i, e_{i+1} + (b_i + b_{i+1}) (s_{i+1} - s_i) / 2), then a forward one."""
    st, s, b = profile.settings, profile.positions_m, profile.braking_rates_mps2
    _, e = _capped_energy(profile)
    for i in range(s.size - 2, -1, -1):
        e[i] = min(e[i], e[i + 1] + 0.5 * (b[i] + b[i + 1]) * (s[i + 1] - s[i]))
    for i in range(1, s.size):
        e[i] = min(e[i], e[i - 1] + st.acceleration_mps2 * (s[i] - s[i - 1]))
    return np.sqrt(2.0 * e)


def test_variable_braking_rate_equals_backward_integration(hills):
    d = 0.6  # 0.8 * 0.6 = 0.48 m/s2 on the level, capped at 0.4; 0.284 m/s2 on the descent
    settings = SpeedProfileSettings(
        train_length_m=HILLS_TRAIN_M, grid_m=1.0, acceleration_mps2=1.0, brake_deceleration_mps2=d
    )
    profile = SpeedProfile(hills, settings)  # at 27 m/s from 765 m
    s, rates = profile.positions_m, profile.braking_rates_mps2
    # The rate by hand, from the mean gradient under the train: the altitudes of its ends.
    grad = (_hills_altitude(s) - _hills_altitude(s - HILLS_TRAIN_M)) / HILLS_TRAIN_M
    hand = np.clip(0.8 * (d + G_MPS2 * _sin(grad)), 0.05, 0.4)
    # The 10 m smoothing of a gradient jump J moves the mean by at most J w / (8 l).
    np.testing.assert_allclose(rates, hand, rtol=0, atol=0.8 * G_MPS2 * 0.035 * 10.0 / (8 * HILLS_TRAIN_M))
    b_descent = 0.8 * (d + G_MPS2 * _sin(-0.025))
    on_descent = (s >= 1500.0 + HILLS_TRAIN_M + 5.0) & (s <= 4000.0 - 5.0)
    np.testing.assert_allclose(rates[on_descent], b_descent, rtol=1e-12)
    assert np.all(rates[s <= 1500.0 - 5.0] == 0.4)
    assert np.all(rates[s >= 4000.0 + HILLS_TRAIN_M + 5.0] == 0.4)  # ascent and level: the cap
    # The closed form equals the node-by-node sweep.
    np.testing.assert_allclose(profile.speeds_mps, _backward_forward(profile), rtol=1e-12, atol=1e-12)
    # The curve down to 9 m/s lies on the descent, with the whole train on it. It ends at
    # the node before 2500 m, whose cell reaches the lower limit (the grid is 1 m).
    x = np.array([1950.0, 2100.0, 2300.0, 2450.0, 2499.0])
    exact = np.sqrt(9.0**2 + 2 * b_descent * (2499.0 - x))
    np.testing.assert_allclose(profile.speed_at(x), exact, rtol=1e-9)
    # From 27 m/s it needs (27^2 - 9^2) / 2 = 324 m2/s2 of B: 170.0 from 1900 to 2499 m
    # (the whole train on the descent); 81.0 from 1663 m, where 0.8 (d + g sin) falls below
    # 0.4 m/s2, to 1900 m (the rate falling linearly to 0.284 m/s2 as the train runs onto
    # the descent); 65.3 at 0.4 m/s2 from 1500 m to 1663 m; and the last 7.7 at 0.4 m/s2 on
    # the level before 1500 m: the braking begins at 1480.7 m (at 1689 m at a constant
    # 0.4 m/s2).
    begin = 1500.0 - (324.0 - 0.28386 * 599.0 - 0.5 * (0.4 + 0.28386) * 236.85 - 0.4 * 163.15) / 0.4
    assert begin == pytest.approx(1480.7, abs=0.1)
    assert profile.speed_at(begin - 2.0) == pytest.approx(27.0)
    assert profile.speed_at(begin + 2.0) < 27.0 - 0.4 * 1.0 / 27.0
    # The bounds hold cell by cell, and the reference stays at or below the target.
    e = 0.5 * profile.speeds_mps**2
    cell_rates = 0.5 * (rates[1:] + rates[:-1])
    assert np.all(np.diff(e) / np.diff(s) >= -cell_rates * (1 + 1e-9) - 1e-12)
    assert np.all(np.diff(e) / np.diff(s) <= settings.acceleration_mps2 * (1 + 1e-9) + 1e-12)
    assert np.all(profile.speeds_mps <= profile.targets_mps)
    x = dense(profile)
    assert np.all(profile.speed_at(x) <= 0.9 * effective_limit(hills, x, HILLS_TRAIN_M) * (1 + REL))


@pytest.mark.parametrize("length_m", [0.0, FREIGHT_TRAIN_M])
def test_descent_reduces_the_braking_rate(descent, length_m):
    settings = SpeedProfileSettings(train_length_m=length_m, brake_deceleration_mps2=FREIGHT_BRAKES_MPS2)
    profile = SpeedProfile(descent, settings)
    b = 0.8 * (FREIGHT_BRAKES_MPS2 + G_MPS2 * _sin(-0.025))  # 0.8 * (0.5 - 0.245) m/s2
    assert b == pytest.approx(0.2039, abs=1e-4)
    np.testing.assert_allclose(profile.braking_rates_mps2, b, rtol=1e-12)
    # The stop from 13.5 m/s takes 447 m, v = sqrt(2 b (s_f - s)), exact on the nodes.
    s, v = profile.positions_m, profile.speeds_mps
    stop = s >= 5000.0 - 13.5**2 / (2 * b)
    assert 5000.0 - s[stop][0] == pytest.approx(447.0, abs=1.0)
    np.testing.assert_allclose(v[stop] ** 2, 2 * b * (5000.0 - s[stop]), rtol=1e-9, atol=1e-9)
    # At a constant 0.4 m/s2 the stop took 228 m.
    level = SpeedProfile(descent, SpeedProfileSettings(train_length_m=length_m))
    np.testing.assert_array_equal(level.braking_rates_mps2, 0.4)
    assert level.speed_at(5000.0 - 228.0) == pytest.approx(13.5, rel=1e-3)
    # (between the nodes: linear interpolation of the square root, to 1e-6)
    assert profile.speed_at(5000.0 - 228.0) == pytest.approx(np.sqrt(2 * b * 228.0), rel=1e-6)


def test_without_brakes_the_profile_is_unchanged(hills):
    # None: the constant rate exactly as before, e_brake = revcummin(e_cap + b s) - b s.
    profile = SpeedProfile(hills, SpeedProfileSettings(train_length_m=HILLS_TRAIN_M, grid_m=1.0))
    st, s = profile.settings, profile.positions_m
    cap, e_cap = _capped_energy(profile)
    a, b = st.acceleration_mps2, st.braking_mps2
    e_brake = np.minimum.accumulate((e_cap + b * s)[::-1])[::-1] - b * s
    e_ref = np.minimum.accumulate(e_brake - a * s) + a * s
    old = np.minimum(np.sqrt(np.maximum(2.0 * e_ref, 0.0)), cap)
    np.testing.assert_array_equal(profile.speeds_mps, old)
    np.testing.assert_array_equal(profile.braking_rates_mps2, b)
    # Brakes strong enough everywhere give the same profile, up to the sum's rounding.
    strong = SpeedProfile(
        hills, SpeedProfileSettings(train_length_m=HILLS_TRAIN_M, grid_m=1.0, brake_deceleration_mps2=5.0)
    )
    np.testing.assert_array_equal(strong.braking_rates_mps2, b)
    np.testing.assert_allclose(strong.speeds_mps, old, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    ("brakes_mps2", "message"),
    [(0.2, "cannot hold the train"), (0.3, "leave less than 0.05 m/s2")],  # 0.8 (d - 0.245) < 0.05
)
def test_brakes_too_weak_for_the_descent(descent, caplog, brakes_mps2, message):
    settings = SpeedProfileSettings(train_length_m=FREIGHT_TRAIN_M, brake_deceleration_mps2=brakes_mps2)
    with caplog.at_level(logging.WARNING, logger="rail_ocp.reference.speed_limits"):
        profile = SpeedProfile(descent, settings)
    assert message in caplog.text
    np.testing.assert_array_equal(profile.braking_rates_mps2, 0.05)  # the floor
    assert profile.speed_at(5000.0 - 100.0) == pytest.approx(np.sqrt(2 * 0.05 * 100.0), rel=1e-5)


def test_mean_gradient_is_the_models(hills):
    # The model's smoothed gradient (RouteGeometry.gradient_at), averaged over the train.
    geometry = RouteGeometry(hills)
    x = np.sort(np.concatenate([np.linspace(-100.0, 6500.0, 3001), 1500.0 + np.linspace(-6.0, 6.0, 25)]))
    np.testing.assert_allclose(geometry.mean_gradient_at(x, 0.0), geometry.gradient_at(x), rtol=0, atol=1e-15)
    fine = np.linspace(-1000.0, 7000.0, 800_001)  # 1 cm
    grad = geometry.gradient_at(fine)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (grad[1:] + grad[:-1]) * np.diff(fine))])
    length = 50.0
    quadrature = (np.interp(x, fine, integral) - np.interp(x - length, fine, integral)) / length
    np.testing.assert_allclose(geometry.mean_gradient_at(x, length), quadrature, rtol=0, atol=1e-8)


# --------------------------------------------------------------------------- settings


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"limit_fraction": 0.0}, "limit_fraction"),
        ({"limit_fraction": 1.5}, "limit_fraction"),
        ({"acceleration_mps2": 0.0}, "acceleration_mps2"),
        ({"braking_mps2": -0.4}, "braking_mps2"),
        ({"braking_mps2": float("nan")}, "braking_mps2"),
        ({"final_speed_mps": -1.0}, "final_speed_mps"),
        ({"margin_m": -1.0}, "margin_m"),
        ({"grid_m": 0.0}, "grid_m"),
        ({"grid_m": float("inf")}, "grid_m"),
        ({"train_length_m": -5.0}, "train_length_m"),
        ({"creep_speed_mps": -0.1}, "creep_speed_mps"),
        ({"acceleration_mps2": "fast"}, "acceleration_mps2"),
        ({"brake_deceleration_mps2": 0.0}, "brake_deceleration_mps2"),
        ({"brake_deceleration_mps2": float("nan")}, "brake_deceleration_mps2"),
        ({"brake_fraction": 0.0}, "brake_fraction"),
        ({"brake_fraction": 1.5}, "brake_fraction"),
        ({"min_braking_mps2": 0.0}, "min_braking_mps2"),
        ({"gravity_mps2": -9.81}, "gravity_mps2"),
    ],
)
def test_settings_are_validated(kwargs, match):
    with pytest.raises(SettingsError, match=match):
        SpeedProfileSettings(**kwargs)


def test_train_longer_than_the_route(hand_route):
    with pytest.raises(SettingsError, match="ahead of the start"):
        SpeedProfile(hand_route, SpeedProfileSettings(train_length_m=7000.0))


def test_grid_too_fine(hand_route):
    with pytest.raises(SettingsError, match="coarser grid"):
        SpeedProfile(hand_route, SpeedProfileSettings(grid_m=1e-4))
