"""One NLP over a long horizon (issue #15): the profile tables of a route where only one
profile has many breakpoints, and the re-timed clock of the inverse's guess.

The expected values are worked by hand: the smoothed step of docs/model.md, and the
integral of a constant clock rate.
"""

from __future__ import annotations

import tomllib
from types import SimpleNamespace

import casadi as ca
import numpy as np

from rail_ocp.model.geometry import RouteGeometry
from rail_ocp.ocp.windows import _CLOCK_TRACKING
from rail_ocp.ocp.windows import tracking_clock as _tracking_clock
from rail_ocp.scenario import parse_route, scenario_dir

GRADIENT = 1.0 / 60.0  # test.toml: the incline and the descent


def _test_route_repeated(k: int) -> dict:
    data = tomllib.loads((scenario_dir() / "routes" / "test.toml").read_text())
    sections = [dict(sec, name=f"{sec['name']}_{c}") for c in range(1, k + 1) for sec in data["sections"]]
    return data | {"sections": sections, "finish": {"body": "rear", "section": f"curve_{k}"}}


def test_one_long_profile_reads_both_from_the_table():
    """Four copies of the test route: 16 gradient breakpoints (above the threshold), 8
    curvature ones (below). Both profiles come from the one table, so that the NLP's
    derivatives call it once per body (profiles_taylor has symbols to substitute)."""
    geometry = RouteGeometry(parse_route(_test_route_repeated(4)))
    assert len(geometry.route.gradients) - 1 > RouteGeometry.TABLE_THRESHOLD
    assert len(geometry._curvature_breaks) <= RouteGeometry.TABLE_THRESHOLD
    s = ca.SX.sym("s", 2)
    _, symbols, _ = geometry.profiles_taylor(s)
    assert symbols.numel() > 0
    # mid-incline of the third copy (29.5 m per copy: five 5 m flats and slopes, a quarter
    # circle of 0.92154 m radius) and mid-flat after it: the gradient, away from any step
    copy_m = 25.0 + 0.5 * np.pi * 0.92154 + 5.0
    grad, kappa = geometry.profiles_expr(s)
    f = ca.Function("f", [s], [grad, kappa])
    g_val, k_val = (np.array(v).ravel() for v in f(ca.DM([2 * copy_m + 7.5, 2 * copy_m + 12.5])))
    np.testing.assert_allclose(g_val, [GRADIENT, 0.0], atol=1e-9)  # the table's fit: ~1e-7 relative
    np.testing.assert_allclose(k_val, [0.0, 0.0], atol=1e-9)


def test_the_paper_route_keeps_the_sums():
    """The test route itself (4 and 2 breakpoints) is evaluated as sums: nothing to substitute."""
    geometry = RouteGeometry(parse_route(_test_route_repeated(1)))
    _, symbols, _ = geometry.profiles_taylor(ca.SX.sym("s", 2))
    assert symbols.numel() == 0


def test_tracking_clock_runs_at_the_speed_ratio():
    """A warm start 2 % below its reference runs the clock at 0.98: after 100 s it reads
    98 s. At rest (speed 0 against a positive reference) and 20 % below it (beyond
    _CLOCK_TRACKING), the clock keeps the warm start's rate."""
    t = np.linspace(0.0, 100.0, 1001)
    ref = np.full_like(t, 0.45)
    warm = SimpleNamespace(time_s=t, speed_mps=0.98 * ref, reference_speed_mps=ref)
    np.testing.assert_allclose(_tracking_clock(warm), 0.98 * t, rtol=1e-12)
    assert _CLOCK_TRACKING < 0.2
    speed = np.where(t < 10.0, 0.0, np.where(t < 50.0, 0.8 * ref, 0.98 * ref))
    clock = _tracking_clock(SimpleNamespace(time_s=t, speed_mps=speed, reference_speed_mps=ref))
    # rate 1 up to 49.9 s, the trapezoid's mean rate 0.99 over the 0.1 s step to 50 s, then 0.98
    before = t < 49.95
    np.testing.assert_allclose(clock[before], t[before], rtol=1e-12)
    np.testing.assert_allclose(clock[-1], 49.9 + 0.099 + 0.98 * 50.0, rtol=1e-12)
