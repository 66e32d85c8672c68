"""The round trip is its own step (rail_ocp.ocp.roundtrip): optional, and both trajectories
exported; the inverse's summary records the settings the model's scale decided
(rail_ocp.ocp.defaults)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from rail_ocp.cli import app
from rail_ocp.ocp.defaults import resolve_defaults
from rail_ocp.ocp.inverse import solve_inverse


def test_the_summary_records_the_settings_chosen(model, inverse_result):
    # On the G-scale test route (shorter than 1 km): one NLP of 0.05 s intervals of degree
    # 3, Ipopt to 1e-8 from the warm start, the integrator's 0.01 s grid (the documented
    # defaults of CollocationSettings, IpoptSettings and IntegratorSettings).
    chosen = inverse_result.stats["settings"]
    assert chosen == resolve_defaults(model).summary()
    assert chosen["full_scale"] is False
    assert (chosen["collocation"]["interval_s"], chosen["collocation"]["degree"]) == (0.05, 3)
    assert chosen["collocation"]["window_s"] is None
    assert (chosen["ipopt"]["tol"], chosen["ipopt"]["warm_start_init_point"]) == (1e-8, True)
    assert chosen["integrator"]["dt_s"] == 0.01
    json.dumps(chosen)  # plain values, for the summary file


def test_without_the_round_trip_the_nlp_is_the_same(model, feedback_sol, inverse_result):
    res = solve_inverse(model, warm_start=feedback_sol, roundtrip=False)
    assert res.roundtrip is None
    assert not any(key.startswith("roundtrip") for key in res.stats)
    assert np.array_equal(res.nlp.time_s, inverse_result.nlp.time_s)
    assert np.array_equal(res.nlp.states, inverse_result.nlp.states)
    # the finish read off the NLP's own trajectory: the round trip agrees with the NLP to
    # 1e-4 m/s after the start (tests/test_inverse.py), so to well within a millisecond
    assert res.nlp.finish_time_s == pytest.approx(inverse_result.roundtrip.finish_time_s, abs=1e-3)
    assert res.stats["tracking_rms_mps"] == pytest.approx(inverse_result.stats["tracking_rms_mps"], rel=1e-3)


def test_cli_writes_the_nlp_trajectory_beside_the_round_trip(tmp_path, monkeypatch, inverse_result):
    monkeypatch.setattr("rail_ocp.ocp.inverse.solve_inverse", lambda *a, **k: inverse_result)
    result = CliRunner().invoke(app, ["inverse", "-q", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    nlp = pd.read_csv(tmp_path / "inverse_nlp.csv")
    sim = pd.read_csv(tmp_path / "inverse.csv")
    assert set(nlp.columns) <= set(sim.columns)
    assert {"time_s", "speed_mps", "reference_speed_mps", "voltage_V", "current_A"} <= set(nlp.columns)
    assert np.allclose(nlp["time_s"], inverse_result.nlp.time_s)
    assert np.allclose(nlp["speed_mps"], inverse_result.nlp.speed_mps)
    assert np.allclose(sim["time_s"], inverse_result.roundtrip.time_s)
