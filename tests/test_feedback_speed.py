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
