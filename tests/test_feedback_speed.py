"""The fast paths of the feedback IS (issue #18): CasADi calls on NumPy buffers give
CasADi's own values, and the compiled model serves every route, the G-scale test route
too."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import rail_ocp.model.numeric as numeric
from rail_ocp.model.numeric import call, call_along
from rail_ocp.simulate import integrate
from rail_ocp.simulate.integrate import IntegratorSettings


def _fun() -> ca.Function:
    """Dense and sparse outputs, a matrix output, and a shared parameter input."""
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    outs = [ca.vertcat(x[0] * p[0], x[1] + p[1]), ca.sin(x[2]) ** 2, ca.SX(2, 1), ca.diag(x) * p[1]]
    return ca.Function("f", [x, p], outs)


@pytest.mark.parametrize("block", [numeric.BLOCK, 3])  # one block, and several with a padded last one
def test_call_along_equals_casadi_map(monkeypatch, block):
    monkeypatch.setattr(numeric, "BLOCK", block)
    rng = np.random.default_rng(1)
    x, p = rng.normal(size=(3, 8)), np.array([2.0, -3.0])
    fun = _fun()
    got = call_along(fun, [x], [p])
    want = [np.array(v) for v in fun.map(8)(x, np.repeat(p[:, None], 8, axis=1))]
    assert got[1].shape == (8,)  # a scalar output comes back as one value per sample
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g.reshape(w.shape), w)
    assert np.abs(got[0]).min() > 0 and np.all(got[2] == 0)


def test_call_equals_a_casadi_call_and_leaves_missing_inputs_zero():
    fun = _fun()
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.25])
    for g, w in zip(call(fun, [x, p]), fun(x, p), strict=True):
        np.testing.assert_array_equal(g, np.array(w))
    np.testing.assert_array_equal(call(fun, {0: x})[0], np.array(fun(x, 0)[0]))


def test_integrator_through_buffers_equals_its_call_and_fails_as_it_does():
    x = ca.SX.sym("x", 2)
    dae = {"x": x, "p": ca.SX.sym("k"), "ode": ca.vertcat(x[1], -x[0])}
    integ = ca.integrator(
        "osc", "cvodes", dae, 0.0, np.linspace(0.1, 1.0, 10), {"abstol": 1e-10, "reltol": 1e-10}
    )
    x0 = np.array([1.0, 0.0])
    got = integrate._integrate(integ, x0, np.array([0.0]))
    np.testing.assert_array_equal(got, np.array(integ(x0=x0, p=0.0)["xf"]))
    np.testing.assert_allclose(got[0], np.cos(np.linspace(0.1, 1.0, 10)), atol=1e-7)
    dae["ode"] = -1e6 * x
    stiff = ca.integrator("stiff", "cvodes", dae, 0.0, [1.0], {"max_num_steps": 3})
    with pytest.raises(RuntimeError, match="CV_TOO_MUCH_WORK"):
        integrate._integrate(stiff, x0, np.array([0.0]))


def test_outputs_are_those_of_evaluate_outputs(feedback_sol, model):
    want = model.evaluate_outputs(
        feedback_sol.states, feedback_sol.voltage_V, feedback_sol.p, feedback_sol.brake_N
    )
    assert set(feedback_sol.outputs) == set(want)
    for name, value in want.items():
        np.testing.assert_array_equal(feedback_sol.outputs[name], value, err_msg=name)


def test_reference_along_the_run_is_speed_along(feedback_sol, model):
    from rail_ocp.reference.profiles import Reference

    ref = Reference(
        integrate.FeedbackSettings().reference,
        model.route,
        model.train.length_m,
        brake_deceleration_mps2=model.train.brake_deceleration_mps2,
    )
    front = feedback_sol.positions_m[model.train.front_index]
    want = ref.speed_along(feedback_sol.time_s, front)
    np.testing.assert_allclose(feedback_sol.reference_speed_mps, want, rtol=0, atol=1e-15)
    assert np.ptp(want) > 0.4  # the exponential rise of Eq. (18), not a constant


def test_the_test_route_is_integrated_as_compiled_code(model, monkeypatch):
    # compiled code on every route, not only where the model reads tables (real lines)
    assert model.ode_for_cvodes is model.ode_with_brake  # no tables on the test route
    monkeypatch.setenv("RAIL_OCP_COMPILE", "wait")
    fn = integrate._ode_function(model, integrate.resolved(IntegratorSettings(), model))
    assert fn is model.ode_for_cvodes_compiled.get()
    assert fn is not model.ode_for_cvodes and fn.class_name() == "External"
    monkeypatch.setenv("RAIL_OCP_COMPILE", "off")
    assert (
        integrate._ode_function(model, integrate.resolved(IntegratorSettings(), model))
        is model.ode_for_cvodes
    )


def _counting_steps(monkeypatch) -> list[int]:
    """CVODES's steps of every integrator call from now on."""
    steps: list[int] = []

    def counting(integ, x0, p):
        stats: dict = {}
        xf = call(integ, {integ.index_in("x0"): x0, integ.index_in("p"): p}, stats)
        steps.append(int(stats["nsteps"]))
        return xf[integ.index_out("xf")]

    monkeypatch.setattr(integrate, "_integrate", counting)
    return steps


def _fresh(model, **kwargs):
    """A feedback run with nothing of the model's cache of loops and integrators."""
    integrate._CACHE.pop(model, None)
    return integrate.simulate_feedback(model, **kwargs)


def test_a_cached_loop_gives_what_a_fresh_one_gives_for_another_gain_and_mass(model):
    # the integrators are kept per model and law; the gain and the parameter vector are
    # parameters of the DAE, so a run with other values through the kept integrators must
    # be the run a fresh build gives, to the bit
    from rail_ocp.simulate.integrate import FeedbackSettings

    p = model.parameter_vector()
    p[model.parameter_names.index("loco.carbody mass [kg]")] *= 1.1
    fb = FeedbackSettings(gain_V_per_mps=300.0)
    integrate.simulate_feedback(model)  # the loop of this law is in the cache now
    kept = integrate.simulate_feedback(model, fb, p=p)
    assert len(integrate._CACHE[model]) >= 2  # the loop and the reference, not rebuilt
    fresh = _fresh(model, feedback=fb, p=p)
    np.testing.assert_array_equal(kept.states, fresh.states)
    np.testing.assert_array_equal(kept.voltage_V, fresh.voltage_V)
    assert kept.journey_time_s == fresh.journey_time_s
    default = integrate.simulate_feedback(model)
    # and the other gain and mass did change the run (the cache did not hand back the first)
    assert abs(default.journey_time_s - kept.journey_time_s) > 1e-3


def test_the_last_chunk_stops_soon_after_the_finish_and_changes_nothing_before_it(model, monkeypatch):
    steps = _counting_steps(monkeypatch)
    cut = _fresh(model)
    cut_steps = list(steps)
    steps.clear()
    monkeypatch.setattr(integrate, "_chunk_to_finish", lambda n_plan, *_: n_plan)
    whole = _fresh(model)
    assert len(cut_steps) == len(steps) == 5  # the same chunks, the last one shorter
    assert cut_steps[:-1] == steps[:-1]
    assert cut_steps[-1] < 0.5 * steps[-1]  # 20 s of output after a finish 0.37 s into it
    np.testing.assert_array_equal(cut.time_s, whole.time_s)
    np.testing.assert_array_equal(cut.states, whole.states)
    assert cut.journey_time_s == whole.journey_time_s


def test_chunk_to_finish_halves_while_the_finish_stays_inside():
    # 0.17 m at 0.45 m/s: 2 * 0.378 s + 1 s = 1.76 s, 176 intervals of 0.01 s
    assert integrate._chunk_to_finish(2000, 0.17, 0.45, 0.01) == 250
    assert integrate._chunk_to_finish(2000, 0.5, 0.45, 0.01) == 500  # 3.22 s: more than 250
    assert integrate._chunk_to_finish(2000, 100.0, 0.45, 0.01) == 2000  # not in this chunk
    assert integrate._chunk_to_finish(2000, 0.17, 0.0, 0.01) == 2000  # standing: no guess
    assert integrate._chunk_to_finish(1937, 0.0, 1.0, 0.01) == 1937  # odd: never cut


def test_the_finish_position_is_the_models_body_position(model):
    rng = np.random.default_rng(3)
    x = model.initial_state()[:, None] + rng.normal(scale=0.1, size=(model.nx, 7))
    loop = integrate._build_loop(
        model, (ca.SX(0), None, ca.SX.sym("V"), ca.SX.sym("t"), None), model.ode_with_brake,
        integrate.resolved(IntegratorSettings(), model),
    )  # fmt: skip
    body, _ = integrate.finish_point(model)
    fun = ca.Function("pos", [model.x], [model.body_positions_expr(model.x)[body]])
    want = np.array([float(fun(x[:, k])) for k in range(x.shape[1])])
    assert loop.finish_row is not None  # linear: a NumPy product
    np.testing.assert_allclose(loop.finish_position(x), want, rtol=1e-15, atol=1e-12)
    assert loop.finish_position(x[:, 2]) == pytest.approx(want[2], rel=1e-15)
    assert np.ptp(want) > 0.1  # the state does move the body
    loop.finish_row = None  # the CasADi function, where the chainage would not be linear
    np.testing.assert_allclose(loop.finish_position(x), want, rtol=1e-15, atol=1e-12)
    assert loop.finish_position(x[:, 2]) == pytest.approx(want[2], rel=1e-15)


def test_call_along_builds_each_map_once():
    fun = _fun()
    x, p = np.ones((3, 5)), np.array([1.0, 2.0])
    call_along(fun, [x], [p])
    mapped = numeric._MAPPED[fun][5]
    again = call_along(fun, [2 * x], [p])  # through the kept map, on other values
    assert numeric._MAPPED[fun][5] is mapped
    want = fun.map(5)(2 * x, np.repeat(p[:, None], 5, axis=1))
    np.testing.assert_array_equal(again[0], np.array(want[0]))


def test_outputs_come_from_the_compiled_library_and_are_its_interpreted_values(feedback_sol, model):
    # the outputs are compiled into the model's library; a run loads it, and a Solution's
    # outputs are then evaluated by the compiled code, to the same values
    compiled = model.ode_for_cvodes_compiled
    assert compiled.loaded is not None  # the fixture's run loaded the library
    fast = compiled.extra("outputs")
    assert fast is not None and fast.class_name() == "External"
    n = feedback_sol.time_s.size
    along = [feedback_sol.states, feedback_sol.voltage_V.reshape(1, -1), np.zeros((1, n))]
    got = call_along(fast, along, [feedback_sol.p])
    want = call_along(model.outputs, along, [feedback_sol.p])
    for name, g, w in zip(model.output_names, got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(w).max()), err_msg=name)
    assert np.ptp(feedback_sol.outputs["power_W"]) > 0.1  # a run that draws power, not zeros


def test_a_background_build_compiles_the_extra_functions_too(tmp_path, monkeypatch):
    import time

    from rail_ocp.model import compiled as comp

    if comp.compiler() is None:
        pytest.skip("no C compiler")
    cache = tmp_path / "cache"
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(cache))
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    fun = ca.Function("tiny_main", [x, u], [ca.vertcat(x[1], -x[0] * u)])
    extra = ca.Function("tiny_extra", [x, u], [ca.sin(x[0]) * u + x[1] ** 3])
    check = [np.array([0.3, -1.2]), np.array(0.7)]
    assert comp.Compiled(fun, check, extra=[extra]).get(background=True) is None  # building
    deadline = time.monotonic() + 120
    while True:
        again = comp.Compiled(fun, check, extra=[extra])
        if again.get(background=True) is not None or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    got = again.extra("tiny_extra")
    assert got is not None and got.class_name() == "External"
    point = [np.array([1.1, 0.4]), np.array(-2.0)]
    assert float(got(*point)) == pytest.approx(float(extra(*point)), rel=1e-14)
    assert float(got(*point)) == pytest.approx(np.sin(1.1) * -2.0 + 0.4**3, rel=1e-14)
    for _ in range(50):  # the build removes its serialized functions and its lock as it ends
        if not list(cache.glob(".*.casadi")) and not list(cache.glob("*.lock")):
            break
        time.sleep(0.1)
    assert not list(cache.glob(".*.casadi"))


# ---------------------------------------------------------- the guided bodies' yaw
def _heading_slope_error(geometry) -> float:
    """Largest difference of the heading's derivative (by AD) from the smoothed curvature."""
    s = ca.SX.sym("s")
    slope = ca.Function("dh", [s], [ca.jacobian(geometry.heading_expr(s), s) - geometry.curvature_expr(s)])
    chainage = np.linspace(-1.0, 30.0, 31001)
    return float(np.abs(np.array(slope.map(chainage.size)(chainage))).max())


def test_the_smoothed_heading_is_the_integral_of_the_smoothed_curvature(model):
    from rail_ocp.model.geometry import smoothramp, smoothramp_integral
    from rail_ocp.model.train_model import TrainModel

    s = ca.SX.sym("s")
    w = 0.05
    # smoothramp_integral' = smoothramp, and past the transition it is x**2/2 + w**2/56
    d_ramp = ca.Function("d", [s], [ca.jacobian(smoothramp_integral(s, w), s) - smoothramp(s, w)])
    grid = np.linspace(-0.2, 0.2, 4001)
    assert np.abs(np.array(d_ramp.map(grid.size)(grid))).max() < 1e-14
    after = ca.Function("after", [s], [smoothramp_integral(s, w)])
    assert float(after(1.0)) == pytest.approx(0.5 + w**2 / 56, rel=1e-14)
    assert float(after(-w / 2)) == 0.0
    # the test route: the heading's derivative is the curvature, and the quarter circle turns pi/2
    geometry = model.geometry
    assert _heading_slope_error(geometry) < 1e-12
    heading = ca.Function("h", [s], [geometry.heading_expr(s)])
    assert float(heading(30.0)) - float(heading(0.0)) == pytest.approx(0.5 * np.pi, rel=1e-14)
    # and a route with clothoids (kinks of the curvature): in 1 m to 1/2 m^-1, 1 m of arc, out
    from dataclasses import replace

    curves = ((0.0, 0.0, 0.0), (5.0, 0.0, 0.5), (6.0, 0.5, 0.5), (7.0, 0.5, 0.0), (8.0, 0.0, 0.0))
    clothoids = TrainModel(model.train, replace(model.route, curvatures=curves)).geometry
    assert any(dslope != 0.0 for _, _, dslope in clothoids._curvature_breaks)
    assert _heading_slope_error(clothoids) < 1e-12
    h = ca.Function("h", [s], [clothoids.heading_expr(s)])
    beyond = np.array([9.0, 20.0])  # past the last kink: the exact heading, 0.25 + 0.5 + 0.25 rad
    np.testing.assert_allclose(np.array(h.map(2)(beyond)).ravel(), clothoids.heading_at(beyond), atol=1e-12)
    assert clothoids.heading_at(beyond)[0] == pytest.approx(1.0, rel=1e-12)


@pytest.fixture
def uncached(model):
    """The model with its cache of loops (and of the guided yaw's closed form) dropped
    after the test: a test that patches ``_guided_yaw`` leaves none behind."""
    yield model
    integrate._CACHE.pop(model, None)


def test_the_guided_bodies_yaw_in_closed_form_is_the_integrated_model(uncached, monkeypatch):
    model = uncached
    # CVODES integrates the model without the guided bodies' yaw rows, which follow from
    # their chainage and speed (Eq. 10 as completed); the run must be the integration of
    # all 42 states, compared at tight tolerances where both are exact to ~1e-8
    tight = IntegratorSettings(rtol=1e-10, atol=1e-13)
    closed = _fresh(model, settings=tight)
    loop = next(v for k, v in integrate._CACHE[model].items() if k[0] == "loop")
    n_guided = sum(b.guided for b in model.train.bodies)
    assert loop.dae["x"].numel() == model.nx - 2 * n_guided  # 30 of 42 on the test route
    monkeypatch.setattr(integrate, "_guided_yaw", lambda m: None)
    whole = _fresh(model, settings=tight)
    n = min(closed.time_s.size, whole.time_s.size)
    np.testing.assert_allclose(closed.states[:, :n], whole.states[:, :n], rtol=0, atol=1e-7)
    assert closed.journey_time_s == pytest.approx(whole.journey_time_s, abs=1e-9)
    yaw = model.slices()["psi"]
    assert np.ptp(whole.states[yaw]) > 1.5  # the train does turn its quarter circle


def test_without_the_guided_yaw_rows_the_step_needs_no_cap_and_cvodes_takes_fewer(uncached, monkeypatch):
    model = uncached
    # the rows driven by a pulse at each curvature transition are gone, and with them the
    # step cap that kept CVODES from stepping over one (w / (2 v_max) = 0.042 s); what is
    # left is half the time over the shortest stretch, the quarter circle (1.45 m)
    steps = _counting_steps(monkeypatch)
    _fresh(model)
    closed = sum(steps)
    loop = next(v for k, v in integrate._CACHE[model].items() if k[0] == "loop")
    assert loop.opts["max_step_size"] == pytest.approx(0.5 * np.pi * 0.92154 / (2 * 1.2 * 0.5))
    steps.clear()
    monkeypatch.setattr(integrate, "_guided_yaw", lambda m: None)
    _fresh(model)
    loop = next(v for k, v in integrate._CACHE[model].items() if k[0] == "loop")
    assert loop.opts["max_step_size"] == pytest.approx(0.05 / (2 * 1.2 * 0.5))
    assert closed < 0.85 * sum(steps)


def test_no_closed_form_without_yaw_states_on_a_straight_or_on_a_full_scale_line(train, route):
    from dataclasses import replace

    from rail_ocp.model.train_model import ModelOptions, TrainModel

    assert integrate._guided_yaw(TrainModel(train, route)) is not None
    assert integrate._guided_yaw(TrainModel(train, route, ModelOptions(yaw=False))) is None
    assert integrate._guided_yaw(TrainModel(train, replace(route, curvatures=((0.0, 0.0, 0.0),)))) is None
    assert integrate._guided_yaw(TrainModel(train, replace(route, length_m=1000.0))) is None


def test_the_default_tolerance_with_the_yaw_in_closed_form_is_close_to_a_tight_run(model):
    # rtol 1e-5 where the guided yaw is in closed form (1e-6 bought only the integrated
    # yaw): measured 7.3e-7 m/s, 3.7e-4 V, 1.2e-5 rad and 3e-7 s from a run at 1e-10; a
    # tenfold looser rtol (1e-4) misses three of them
    integrate._CACHE.pop(model, None)
    assert integrate.closed_form_yaw(model)
    default = _fresh(model)
    tight = _fresh(model, settings=IntegratorSettings(rtol=1e-10, atol=1e-13))
    n = min(default.time_s.size, tight.time_s.size)
    yaw = model.slices()["psi"]
    assert np.abs(default.speed_mps[:n] - tight.speed_mps[:n]).max() < 3e-6
    assert np.abs(default.voltage_V[:n] - tight.voltage_V[:n]).max() < 1.5e-3
    assert np.abs(default.states[yaw, :n] - tight.states[yaw, :n]).max() < 5e-5
    assert default.journey_time_s == pytest.approx(tight.journey_time_s, abs=2e-6)
