"""The model as compiled C code (rail_ocp.model.compiled): the same numbers as CasADi's
interpreted model, a cache that is reused and checked, and a clean fallback where no
compiler works."""

from __future__ import annotations

import logging
import subprocess

import numpy as np
import pytest
from test_real_lines import _first_km

from rail_ocp.errors import SettingsError
from rail_ocp.model import compiled as comp
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    SimulationError,
    simulate_feedback,
)

needs_cc = pytest.mark.skipif(comp.compiler() is None, reason="no C compiler")


def _model(wagons: int = 1, fidelity: str = "vehicle", yaw: bool = False) -> TrainModel:
    route = _first_km(load_route("ttobench:CH_StGallen_Wil"), 4000.0)
    model = TrainModel(
        load_consist("class232_freight", fidelity=fidelity, wagons=wagons), route, ModelOptions(yaw=yaw)
    )
    if not model.geometry._bernstein_works:
        pytest.skip("this CasADi evaluates the Bernstein tables wrongly: no custom Jacobian to compile")
    assert model.ode_for_cvodes is not model.ode_with_brake  # the profiles are tables here
    return model


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(tmp_path))
    return tmp_path


@needs_cc
@pytest.mark.parametrize(("fidelity", "yaw"), [("vehicle", False), ("multibody", True)])
def test_compiled_model_and_jacobian_equal_the_interpreted(cache, fidelity, yaw):
    model = _model(wagons=3, fidelity=fidelity, yaw=yaw)
    fast = model.ode_for_cvodes_compiled.get()
    assert fast is not None and fast.class_name() == "External"
    assert len(list(cache.glob("ode_for_cvodes_*.so"))) == 1
    slow = model.ode_for_cvodes
    jac_fast, jac_slow = fast.jacobian(), slow.jacobian()
    rng = np.random.default_rng(7)
    for front in (300.0, 1500.0, 2600.0, 3700.0):
        x = model.initial_state(front) + 1e-3 * rng.standard_normal(model.nx)
        x[model.slices()["v"]] += 12.0 + rng.standard_normal()
        args = [x, 900.0 * rng.random(), 5e4 * rng.random(), model.p0]
        expected = np.array(slow(*args))
        np.testing.assert_allclose(
            np.array(fast(*args)), expected, rtol=1e-13, atol=1e-13 * np.abs(expected).max()
        )
        for got, want in zip(jac_fast(*args, expected), jac_slow(*args, expected), strict=True):
            want = np.array(want)
            np.testing.assert_allclose(
                np.array(got), want, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(want).max())
            )


@needs_cc
def test_feedback_is_the_same_with_compiled_code(cache):
    model = _model()
    fb = FeedbackSettings(gain_V_per_mps=1000.0)
    fast = simulate_feedback(model, fb, settings=IntegratorSettings(compile=True))
    slow = simulate_feedback(model, fb, settings=IntegratorSettings(compile=False))
    assert fast.states.shape == slow.states.shape
    scale = np.abs(slow.states).max(axis=1, keepdims=True) + 1e-12
    assert np.abs(fast.states - slow.states).max() / scale.min() < 1e-6
    assert fast.finish_time_s == pytest.approx(slow.finish_time_s, abs=1e-6)


@needs_cc
def test_library_is_reused_and_a_damaged_one_replaced(cache, monkeypatch, caplog):
    model = _model()
    check = [model.initial_state(), np.array(500.0), np.array(0.0), model.p0]
    assert comp.Compiled(model.ode_for_cvodes, check).get() is not None
    (library,) = cache.glob("ode_for_cvodes_*.so")

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again although the library is cached")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    assert comp.Compiled(model.ode_for_cvodes, check).get() is not None  # from the cache
    library.write_bytes(b"not a shared library")
    monkeypatch.undo()
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(cache))
    with caplog.at_level(logging.WARNING, logger="rail_ocp.model.compiled"):
        fast = comp.Compiled(model.ode_for_cvodes, check).get()  # detected, deleted, built again
    assert "deleting it" in caplog.text
    assert fast is not None and library.stat().st_size > 1000
    np.testing.assert_array_equal(np.array(fast(*check)), np.array(model.ode_for_cvodes(*check)))


def test_failing_compiler_falls_back_cleanly(cache, monkeypatch, caplog):
    model = _model()
    monkeypatch.setenv("CC", "false")  # a compiler that always fails
    with caplog.at_level(logging.WARNING, logger="rail_ocp.model.compiled"):
        assert model.ode_for_cvodes_compiled.get() is None
    assert "compiling ode_for_cvodes with" in caplog.text and "failed" in caplog.text
    assert list(cache.iterdir()) == []  # neither a library nor the build directory is left
    fb = FeedbackSettings(gain_V_per_mps=1000.0)
    sol = simulate_feedback(model, fb)  # compile=None: the interpreted model
    assert sol.finish_time_s > 0
    with pytest.raises(SimulationError, match="could not be compiled"):
        simulate_feedback(model, fb, settings=IntegratorSettings(compile=True))


@needs_cc
def test_background_compile_serves_the_next_run(cache, monkeypatch):
    """``RAIL_OCP_COMPILE=background`` (the default outside the tests): a run whose model
    is not in the cache interprets it and leaves the compiler working in a detached
    process; the next model of the same train and line loads the library."""
    import time

    monkeypatch.setenv("RAIL_OCP_COMPILE", "background")
    fb = FeedbackSettings(gain_V_per_mps=1000.0)
    first_model = _model()
    first = simulate_feedback(first_model, fb)
    assert first_model.ode_for_cvodes_compiled.loaded is None  # interpreted this time
    assert list(cache.glob(".ode_for_cvodes_*.lock")) and list(cache.glob(".ode_for_cvodes_*.casadi"))
    deadline = time.monotonic() + 120.0
    while not list(cache.glob("ode_for_cvodes_*.so")) and time.monotonic() < deadline:
        time.sleep(0.2)
    while list(cache.glob(".ode_for_cvodes_*")) and time.monotonic() < deadline:
        time.sleep(0.2)  # the build's lock and serialized function are removed after it
    assert [p.name for p in cache.iterdir() if p.name.startswith(".")] == []
    model = _model()
    second = simulate_feedback(model, fb)
    assert (
        model.ode_for_cvodes_compiled.loaded is not None
        and model.ode_for_cvodes_compiled.loaded.class_name() == "External"
    )
    np.testing.assert_allclose(second.states, first.states, rtol=0, atol=1e-6)


def test_compile_mode_from_the_environment_is_checked(monkeypatch):
    monkeypatch.setenv("RAIL_OCP_COMPILE", "sometimes")
    model = _model()
    with pytest.raises(SettingsError, match="RAIL_OCP_COMPILE"):
        simulate_feedback(model, FeedbackSettings())


def test_empty_cc_switches_compiling_off(monkeypatch):
    monkeypatch.setenv("CC", "")
    assert comp.compiler() is None
    monkeypatch.setenv("CC", "/nonexistent/cc -O2")
    assert comp.compiler() is None
    if comp.shutil.which("gcc"):
        monkeypatch.setenv("CC", "gcc -O2")
        assert comp.compiler() == ["gcc", "-O2"]


def test_cli_compile_without_a_compiler_is_one_error_and_touches_nothing(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", "false")
    out = tmp_path / "out"
    out.mkdir()
    (out / "feedback.csv").write_text("an earlier result\n")
    result = CliRunner().invoke(app, ["feedback", "--compile", "--out", str(out)])
    assert result.exit_code == 1, result.output
    # the log's warning says why, then the one error line
    warning, error = result.stderr.strip().splitlines()
    assert warning == "compiling ode_with_brake with false failed (exit status 1)"
    assert error.startswith("error: compile=True, but the model could not be compiled")
    assert "Traceback" not in result.output
    assert [p.name for p in out.iterdir()] == ["feedback.csv"]
    assert (out / "feedback.csv").read_text() == "an earlier result\n"


@pytest.mark.parametrize("compile", [True, False])
def test_voltage_history_at_constant_voltage_is_the_forward_simulation(cache, compile):
    """The round trip's integrator (``simulate_voltage_history``) hands CVODES the same
    function as the forward simulation; a constant voltage, held piecewise or as the
    continuous state, gives the forward run's speeds."""
    from rail_ocp.simulate.integrate import simulate_forward, simulate_voltage_history

    if compile and comp.compiler() is None:
        pytest.skip("no C compiler")
    model = _model()
    settings = IntegratorSettings(compile=compile)
    forward = simulate_forward(model, 600.0, settings=settings)
    t = np.arange(0.0, forward.finish_time_s + 30.0, 1.0)
    for profile, volts in (
        ("piecewise_constant", np.full(t.size - 1, 600.0)),
        ("continuous", np.full(t.size, 600.0)),
    ):
        history = simulate_voltage_history(model, t, volts, profile, settings=settings)
        assert history.finish_time_s == pytest.approx(forward.finish_time_s, abs=1e-3)
        speed = np.interp(forward.time_s, history.time_s, history.speed_mps)
        assert np.abs(speed - forward.speed_mps).max() < 1e-3 * forward.speed_mps.max()
