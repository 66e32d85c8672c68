"""railocp eco with the coupler-force and adhesion limits (rail_ocp.ocp.eco + rail_ocp.ocp.limits)."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.coupler_backoff import hold_coupler_limit
from rail_ocp.ocp.eco import EcoSettings, solve_eco
from rail_ocp.ocp.limits import adhesion_limit, coupler_constraints, coupler_limit
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.settings import InverseError, IpoptSettings
from rail_ocp.ocp.transcription import transcribe
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist

FREIGHT = "class232_freight"
TRIP_S = 330.0  # 3 km, limit 15 m/s: the minimum is about 240 s


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> TrainModel:
    path = tmp_path_factory.mktemp("level") / "level.toml"
    path.write_text(
        '[route]\nname = "level"\nsmoothing_length_m = 10.0\n'
        '[[sections]]\nname = "only"\nlength_m = 3000.0\n'
        "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 15.0\n"
    )
    train = load_consist(FREIGHT, wagons=3, fidelity="vehicle")
    return TrainModel(train, load_route(path), ModelOptions(yaw=False))


@pytest.fixture(scope="module")
def free(model: TrainModel):
    return solve_eco(model, EcoSettings(), trip_time_s=TRIP_S)


def _peak_N(frame) -> float:
    cols = [c for c in frame.columns if c.startswith("coupler_") and c.endswith("_N")]
    assert len(cols) == 3  # one per coupler: loco-wagon and two between wagons
    return float(np.abs(frame[cols].to_numpy()).max())


def test_the_file_limit_does_not_bind_and_the_summary_says_which_limits_applied(model, free) -> None:
    s = free.summary
    assert s["limits"]["adhesion"] == "dry" and s["limits"]["adhesion_factor"] == 1.0
    assert s["limits"]["max_coupler_force_N"] == model.train.max_coupler_force_N == 850e3
    assert s["coupler_limit"] == {"binds": False}
    # the summary's peak is the NLP's; the table's the round trip's: close, independently computed
    assert s["max_coupler_force_N"] == pytest.approx(_peak_N(free.frame), rel=0.05)


@pytest.fixture(scope="module")
def held(model: TrainModel, free):
    limit_N = 0.7 * free.summary["max_coupler_force_N"]
    return limit_N, solve_eco(model, replace(EcoSettings(), max_coupler_force_N=limit_N), trip_time_s=TRIP_S)


def test_a_binding_coupler_limit_raises_the_energy_and_the_summary_says_by_how_much(free, held) -> None:
    limit_N, held = held
    s = held.summary
    assert s["limits"]["max_coupler_force_source"] == "--max-coupler-force"
    assert s["max_coupler_force_N"] <= limit_N * (1 + 1e-6)
    assert s["coupler_limit"]["binds"] is True
    assert s["coupler_limit"]["energy_without_limit_kWh"] == pytest.approx(
        free.summary["energy_kWh"], rel=1e-6
    )
    assert s["energy_kWh"] > free.summary["energy_kWh"]
    assert s["coupler_limit"]["energy_rise_kWh"] == pytest.approx(
        s["energy_kWh"] - free.summary["energy_kWh"]
    )
    # the summary reports the replay's own peak, computed here from its table
    assert s["roundtrip"]["max_coupler_force_N"] == pytest.approx(_peak_N(held.frame), rel=1e-9)
    assert s["coupler_limit"]["replay_peak_N"] == pytest.approx(_peak_N(held.frame), rel=1e-9)
    assert s["coupler_limit"]["backoff"][-1]["replay_peak_N"] == s["coupler_limit"]["replay_peak_N"]


def test_the_round_trip_keeps_a_binding_coupler_limit(held) -> None:
    limit_N, held = held
    s = held.summary
    assert _peak_N(held.frame) <= limit_N * 1.01
    # by tightening the NLP's own limit below the one asked for, and solving again
    assert s["coupler_limit"]["replay_held"] is True
    assert s["coupler_limit"]["backoff_rounds"] >= 1
    assert s["coupler_limit"]["nlp_limit_N"] < limit_N
    assert "warning" not in s["coupler_limit"]
    # the tightened NLP and its replay still agree
    assert abs(s["roundtrip"]["arrival_time_difference"]) < 1e-3
    assert abs(s["roundtrip"]["energy_difference"]) < 1e-3


def test_a_replay_over_the_limit_after_the_last_round_is_reported(model, free, caplog) -> None:
    limit_N = 0.7 * free.summary["max_coupler_force_N"]
    settings = replace(EcoSettings(), max_coupler_force_N=limit_N, coupler_backoff_rounds=0)
    with caplog.at_level("WARNING", logger="rail_ocp.ocp.coupler_backoff"):
        once = solve_eco(model, settings, trip_time_s=TRIP_S)
    s = once.summary["coupler_limit"]
    peak_N = _peak_N(once.frame)
    assert peak_N > limit_N * 1.01  # the NLP's limit alone: the replay overshoots it
    assert s["binds"] is True and s["replay_held"] is False and s["backoff_rounds"] == 0
    assert s["nlp_limit_N"] == limit_N
    assert s["replay_peak_N"] == pytest.approx(peak_N, rel=1e-9)
    assert f"{peak_N / limit_N - 1:.2%}" in s["warning"]
    assert [r.getMessage() for r in caplog.records] == [f"warning: {s['warning']}"]


def test_the_path_rows_of_a_coupler_limit_are_its_constraint_rows(model) -> None:
    """Transcription.path_rows against the NLP's own constraint function, at an arbitrary
    point: each coupler's rows are ``F / L - 1`` and ``-1 - F / L`` at every collocation
    point, ``F`` from the model's coupler forces (the drive voltage's rows, the adhesion
    limits before them and the power limit after them in the layout)."""
    limit_N = 2e5
    ocp = TrainOcp(model, "distance", 5.0)
    adhesion_limit(ocp, 1.0)
    coupler_limit(ocp, limit_N)
    ocp.drive_voltage(ocp.speed_mps, 100.0)
    ocp.subject_to(ocp.power_W, upper=1e6, scale=1e6)
    tr = transcribe(ocp, 4, 10.0, 3, IpoptSettings(), "pointwise")
    w = np.random.default_rng(0).normal(size=tr.layout.nw)
    g = np.array(tr.solver.get_function("nlp_jac_g")(w, np.concatenate([tr.p, [0.0]]))[0]).ravel()
    z = w[: tr.layout.nz].reshape(tr.nx, -1, order="F") * tr.scale[:, None]
    forces_N = np.array(model.coupler_forces(z[: model.nx, 1:], model.p0))  # every point, in order
    indices = coupler_constraints(ocp)
    assert [ocp.constraints[k].name for k in indices] == [f"coupler force: {n}" for n in model.coupler_names]
    for c, k in enumerate(indices):
        upper, lower = tr.path_rows(k)
        assert upper.shape == lower.shape == (4, 3)
        assert g[upper].ravel() == pytest.approx(forces_N[c] / limit_N - 1.0, rel=1e-12, abs=1e-12)
        assert g[lower].ravel() == pytest.approx(-1.0 - forces_N[c] / limit_N, rel=1e-12, abs=1e-12)


def test_the_minimum_time_replay_keeps_a_binding_coupler_limit_too(model) -> None:
    limit_N = 119.586e3  # the eco tests' limit: the flat-out start pulls harder
    s = solve_eco(model, replace(EcoSettings(), max_coupler_force_N=limit_N), minimum_time=True).summary
    assert s["coupler_limit"]["binds"] is True and "energy_rise_kWh" not in s["coupler_limit"]
    assert s["coupler_limit"]["backoff"][0]["replay_peak_N"] > limit_N * 1.01  # without the back-off
    assert s["roundtrip"]["max_coupler_force_N"] <= limit_N * 1.001
    assert s["coupler_limit"]["replay_held"] is True


class _FailingTranscription:
    """A solved NLP of two intervals whose tightened solve fails (Ipopt's error)."""

    n_int = 2

    def __init__(self, model: TrainModel) -> None:
        self.problem = TrainOcp(model)
        coupler_limit(self.problem, 1.0)
        self.solves = 0

    def path_rows(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros((2, 3), dtype=int) + 2 * index, np.zeros((2, 3), dtype=int) + 2 * index + 1

    def bounds(self) -> SimpleNamespace:
        return SimpleNamespace(ubg=np.zeros(6))

    def solve(self, *args, **kwargs) -> None:
        self.solves += 1
        raise InverseError("Ipopt did not converge with the coupler limit tightened: status Infeasible")


def test_a_failed_tightened_solve_keeps_the_last_optimum_and_says_so(model, caplog) -> None:
    states = np.zeros((model.nx, 9))  # the initial state and 4 samples in each of 2 intervals
    states[model.slices()["e"], 5:] = 0.01  # stretched couplers in the second interval
    sol = SimpleNamespace(time_s=np.arange(9.0), states=states, p=model.p0)
    each_N = np.abs(np.array(model.coupler_forces(states, model.p0))).max(axis=1)
    forces_N = each_N.max()
    assert forces_N > 0
    tr, res = _FailingTranscription(model), SimpleNamespace(w=None, lam_w=None, lam_g=None, iterations=7)
    replayed = (sol, "the first replay")
    with caplog.at_level("WARNING", logger="rail_ocp.ocp.coupler_backoff"):
        out, again, record = hold_coupler_limit(model, tr, res, 0.8 * forces_N, replayed, None, 5)
    assert tr.solves == 1 and out is res and again is replayed
    assert record["held"] is False and record["rounds"] == 0
    assert record["nlp_limit_N"] == 0.8 * forces_N  # the limit of the optimum that stands
    assert record["replay_peak_N"] == pytest.approx(forces_N, rel=1e-12)
    # the couplers over the limit, in the second interval only
    assert record["replays"][0]["overshooting_intervals"] == int((each_N > 0.8 * forces_N).sum())
    assert "by 25.00%" in record["warning"]
    assert len(caplog.records) == 2 and "Infeasible" in caplog.records[0].getMessage()
