"""Honest outcomes: a diverged run is an error, a limit cycle is named, a reference out of
the train's reach is said to be, and Ctrl-C stops a command at once, writing nothing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from typer.testing import CliRunner

from rail_ocp import FeedbackSettings, TrainModel, load_route, load_train, simulate_feedback
from rail_ocp.cli import app
from rail_ocp.interrupt import interruptible
from rail_ocp.scenario import scenario_dir
from rail_ocp.simulate.integrate import DivergedError, SimulationError
from rail_ocp.simulate.reach import reach
from rail_ocp.simulate.stability import critical_gain, detect_limit_cycle

runner = CliRunner()
STEEP_GRADIENT = "1/5"
WEAK_VOLTAGE_MAX_V = 7.0


def _files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.rglob("*")) if directory.exists() else []


# ------------------------------------------------------------------ divergence
def test_unclipped_gain_past_critical_is_an_error_that_says_why(model):
    k_crit = critical_gain(model, 0.45, "flat1")
    assert 2000 < k_crit < 5000
    start = time.perf_counter()
    with pytest.raises(DivergedError, match=r"past its critical gain: K = 5000 V/\(m/s\) >= \d+") as exc:
        simulate_feedback(model, FeedbackSettings(gain_V_per_mps=5000.0, clip=False))
    # stopped in the first, short chunk: the divergence starts at once
    assert time.perf_counter() - start < 30.0
    assert "diverged at t = 0." in str(exc.value)


def test_unclipped_stable_gain_still_runs(model):
    sol = simulate_feedback(model, FeedbackSettings(gain_V_per_mps=500.0, clip=False))
    assert sol.speed_mps.max() < 0.5  # a journey under the speed restriction


def test_cli_diverged_run_exits_nonzero_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["feedback", "--no-clip", "--gain", "5000", "--out", str(out)])
    assert result.exit_code == 1
    text = " ".join(result.output.split())
    assert "diverged" in text and "critical gain" in text
    assert _files(out) == []


# ------------------------------------------------------------------ limit cycles
@pytest.fixture(scope="module")
def chatter_sol(model):
    """K = 2500, past the critical gain (about 2386): the voltage chatters between 0 V and
    about 13 V, never reaching the upper limit."""
    return simulate_feedback(model, FeedbackSettings(gain_V_per_mps=2500.0))


def test_one_sided_chatter_is_a_limit_cycle(chatter_sol):
    cycle = detect_limit_cycle(chatter_sol)
    assert cycle.limit_switches == 0  # one-sided: it never reaches the other limit
    assert cycle.saturated_fraction > 0.1
    assert cycle.detected


def test_stable_gain_is_no_limit_cycle(feedback_sol):
    cycle = detect_limit_cycle(feedback_sol)
    assert not cycle.detected and cycle.swings < 5


def test_cli_limit_cycle_reports_no_steady_voltage(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["feedback", "--gain", "2500", "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "feedback_summary.json").read_text())
    assert summary["limit_cycle"] is True
    assert all("steady_voltage_V" not in row for row in summary["sections"])


# ------------------------------------------------------------------ reach
def _steep_files(tmp_path: Path) -> tuple[Path, Path]:
    """The test route with a 1/5 incline, and the paper's train limited to 7 V."""
    route = (scenario_dir() / "routes" / "test.toml").read_text()
    steep = route.replace('gradient = "1/60"', f'gradient = "{STEEP_GRADIENT}"', 1)
    assert steep != route
    train = (scenario_dir() / "trains" / "br232_gondola.toml").read_text()
    weak = train.replace("voltage_max_V = 20.0", f"voltage_max_V = {WEAK_VOLTAGE_MAX_V}", 1)
    assert weak != train
    (tmp_path / "steep.toml").write_text(steep)
    (tmp_path / "weak.toml").write_text(weak)
    return tmp_path / "steep.toml", tmp_path / "weak.toml"


@pytest.fixture(scope="module")
def steep_sol(tmp_path_factory):
    route, train = _steep_files(tmp_path_factory.mktemp("steep"))
    return simulate_feedback(TrainModel(load_train(train), load_route(route)), FeedbackSettings())


def test_reach_names_the_voltage_limit_on_the_incline(steep_sol):
    r = reach(steep_sol)
    assert r is not None
    assert 0.3 < r.out_of_reach_share < 0.9
    assert set(r.limit_shares) == {"voltage"}
    # the incline (5-10 m) lies within the ranges out of reach
    assert any(a <= 5.5 and b >= 9.5 for a, b, _ in r.ranges_m)
    # the share is the time at the limit and behind the reference, counted independently
    t, v = steep_sol.time_s, steep_sol.voltage_V
    behind = steep_sol.reference_speed_mps - steep_sol.speed_mps > r.tolerance_mps
    at_limit = v >= WEAK_VOLTAGE_MAX_V * (1 - 1e-3)
    keep = t <= steep_sol.journey_time_s
    share = np.sum(np.diff(t[keep])[(behind & at_limit)[keep][:-1]]) / (t[keep][-1] - t[0])
    assert r.out_of_reach_share == pytest.approx(share, abs=0.02)


def test_reach_is_clear_where_the_train_follows(feedback_sol):
    r = reach(feedback_sol)
    assert r.out_of_reach_share == 0.0 and r.stall is None
    assert r.line().startswith("reach: no limit")


def test_cli_last_line_says_the_reference_was_out_of_reach(tmp_path):
    route, train = _steep_files(tmp_path)
    out = tmp_path / "out"
    result = runner.invoke(app, ["feedback", "--route", str(route), "--train", str(train), "--out", str(out)])
    assert result.exit_code == 0, result.output
    last = result.stdout.strip().splitlines()[-1]
    assert last.startswith("reach: the reference was out of reach") and "voltage" in last
    summary = json.loads((out / "feedback_summary.json").read_text())
    assert summary["reach"]["out_of_reach_share"] > 0.3
    assert summary["reach"]["limit_shares"].keys() == {"voltage"}


def test_inverse_summary_has_the_reach_of_nlp_and_round_trip(inverse_result):
    from rail_ocp.reports.export import summary

    assert reach(inverse_result.nlp).out_of_reach_share == 0.0
    assert summary(inverse_result.roundtrip)["reach"]["out_of_reach_share"] == 0.0


def _short_steep_route(tmp_path: Path) -> Path:
    """3 m flat, 3 m at 1 in 5, 3 m flat: a short climb the 7 V train crawls up."""
    path = tmp_path / "short_steep.toml"
    path.write_text(
        '[route]\nname = "short_steep"\nsmoothing_length_m = 0.05\n'
        '[[sections]]\nname = "flat1"\nlength_m = 3.0\n'
        f'[[sections]]\nname = "incline"\nlength_m = 3.0\ngradient = "{STEEP_GRADIENT}"\n'
        '[[sections]]\nname = "flat2"\nlength_m = 3.0\n'
        "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 0.5\n"
        '[start]\nrear_position_m = 0.0\n[finish]\nbody = "front"\nsection = "flat2"\n'
    )
    return path


def test_stall_names_its_position_and_cause(tmp_path):
    _, weak = _steep_files(tmp_path)
    weaker = weak.read_text().replace(f"voltage_max_V = {WEAK_VOLTAGE_MAX_V}", "voltage_max_V = 4.0", 1)
    (tmp_path / "weaker.toml").write_text(weaker)
    model = TrainModel(load_train(tmp_path / "weaker.toml"), load_route(_short_steep_route(tmp_path)))
    with pytest.raises(SimulationError, match=r"stalled at t = [\d.]+ s at 3\.\d\d m") as exc:
        simulate_feedback(model, FeedbackSettings())
    assert "at its voltage limit 4 V on a gradient of 200.0 permil" in str(exc.value)


@pytest.mark.slow
def test_inverse_says_a_steep_climb_was_out_of_reach(tmp_path):
    # Ipopt reports Solve_Succeeded (the NLP's optimum exists) at a tracking error of
    # 0.40 m/s: the last line must say the reference was out of reach, and why.
    _, weak = _steep_files(tmp_path)
    out = tmp_path / "out"
    args = ["inverse", "--route", str(_short_steep_route(tmp_path)), "--train", str(weak), "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "Solve_Succeeded" in result.stdout
    last = result.stdout.strip().splitlines()[-1]
    assert last.startswith("reach: the reference was out of reach") and "voltage" in last
    summary = json.loads((out / "inverse_summary.json").read_text())
    for key in ("reach", "reach_nlp"):
        assert summary[key]["out_of_reach_share"] > 0.5
        assert any(r["start_m"] <= 3.5 and r["end_m"] >= 5.5 for r in summary[key]["ranges_m"])


# ------------------------------------------------------------------ Ctrl-C
@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler, whatever this process inherited (a job started in the
    background of a shell without job control ignores SIGINT)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_interruptible_turns_a_cvodes_failure_into_keyboard_interrupt(python_sigint):
    x = ca.SX.sym("x", 2)
    dae = {"x": x, "ode": ca.vertcat(x[1], -1000 * x[0])}
    opts = {"max_num_steps": 10**8, "reltol": 1e-12, "abstol": 1e-12}
    # about a minute of CVODES uninterrupted; the signal comes after 0.5 s
    integ = ca.integrator("osc", "cvodes", dae, 0.0, np.linspace(0.01, 2e3, 1000), opts)
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt), interruptible():
            integ(x0=[1.0, 0.0])
    finally:
        timer.cancel()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_interruptible_passes_other_failures_through():
    with pytest.raises(RuntimeError, match="not an interrupt"), interruptible():
        raise RuntimeError("not an interrupt")


@pytest.mark.parametrize(
    ("args", "marker"),
    [
        (
            ["feedback", "--route", "ttobench:CH_StGallen_Wil", "--train", "class232_freight",
             "--fidelity", "vehicle"],
            "speed profile of",
        ),
        (["inverse", "--route", "test"], "inverse NLP"),
    ],
    ids=["feedback-cvodes", "inverse-ipopt"],
)  # fmt: skip
def test_ctrl_c_stops_the_command_says_interrupted_and_writes_nothing(tmp_path, args, marker):
    out = tmp_path / "out"
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rail_ocp.cli", *args, "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        # Python installs its SIGINT handler only where SIGINT is not ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    seen = []
    for line in proc.stderr:  # the solver has started once this line is logged
        seen.append(line)
        if marker in line:
            break
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    sent = time.perf_counter()
    _, err = proc.communicate(timeout=120)
    stopped_s = time.perf_counter() - sent
    assert proc.returncode == 130, "".join(seen) + err
    assert "interrupted" in err
    assert _files(out) == []
    assert stopped_s < 10.0  # within a second or two on an idle machine


def test_an_interrupt_surfacing_as_a_system_error_is_an_interrupt() -> None:
    """SIGINT inside a CasADi call can come back as SystemError with the interrupt as its
    context: that is Ctrl-C (exit 130), and any other SystemError is not swallowed."""
    import typer

    from rail_ocp.cli import _fail_cleanly

    @_fail_cleanly
    def interrupted_inside_casadi() -> None:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("<built-in method> returned a result with an exception set")  # noqa: B904

    @_fail_cleanly
    def broken() -> None:
        raise SystemError("something else")

    with pytest.raises(typer.Exit) as stop:
        interrupted_inside_casadi()
    assert stop.value.exit_code == 130
    with pytest.raises(SystemError, match="something else"):
        broken()
