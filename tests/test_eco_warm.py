"""The warm start of eco's refinement rounds (Transcription.start_from): an optimum carried
onto the same grid is the optimum again, and carried onto a halved grid it is close to
that grid's own optimum (solved from scratch), which Ipopt then reaches in a few
iterations."""

from __future__ import annotations

import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp import eco
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.loader import parse_route

SETTINGS = eco.EcoSettings(refinement_rounds=0)


@pytest.fixture(scope="module")
def coarse():
    """The VIRM6 on a level line of 3 km at 25 m/s, 1.2 times its minimum time: the
    declaration, its transcription and optimum, and the trip time."""
    route = parse_route(
        {
            "route": {"name": "level"},
            "sections": [{"length_m": 3000.0}],
            "speed_limits": [{"position_m": 0.0, "speed_mps": 25.0}],
            "finish": {"body": "front"},
        }
    )
    model = TrainModel(
        load_consist("ttobench:NL_Intercity_VIRM6", fidelity="point"), route, ModelOptions(yaw=False)
    )
    trip_s = 1.2 * eco.solve_eco(model, SETTINGS, minimum_time=True).summary["minimum_time_s"]
    flat = eco.flat_out_run(model, SETTINGS.limit_width_m)
    scale_J = 0.5 * model.train.mass_kg * float(flat.speed_mps.max()) ** 2

    def declare():
        return eco.eco_problem(model, trip_s, SETTINGS, scale_J)

    warm = eco._stretched(eco.quasi_static(model, flat), trip_s)
    tr, res = eco._solve(declare(), warm, trip_s, SETTINGS)
    return model, declare, tr, res, trip_s


def _grid(tr, res, split: int):
    _, nodes, chainages = tr.grid
    actual = tr.h_k * res.time_factors[tr.interval_factor_index]
    return np.repeat(actual / split, split), [split * k for k in nodes], chainages


def _residual_multipliers(tr, lam_g: np.ndarray) -> np.ndarray:
    nres = tr._n_res
    return lam_g[: nres * tr.n_int].reshape(tr.n_int, nres)[:, : tr.nx * tr.d]


def test_the_optimum_carried_onto_its_own_grid_is_the_optimum(coarse):
    model, declare, tr, res, trip_s = coarse
    nlp = eco._nlp_solution(model, tr, res)
    same, again = eco._solve(declare(), nlp, trip_s, SETTINGS, grid=_grid(tr, res, 1), start=(tr, res))
    w, _, lam_g = same.start_from(tr, res)
    states = w[: same.layout.nz].reshape(same.nx, -1, order="F") * same.scale[:, None]
    np.testing.assert_allclose(states[: model.nx], res.states, rtol=1e-12, atol=1e-9)
    # the costate estimates, unscaled, are the optimum's (the state scales differ)
    np.testing.assert_allclose(
        _residual_multipliers(same, lam_g) / np.tile(same.scale, same.d),
        _residual_multipliers(tr, res.lam_g) / np.tile(tr.scale, tr.d),
        rtol=1e-9,
        atol=1e-12,
    )
    assert res.iterations > 20  # from scratch
    assert again.iterations <= 6
    # both stop at tol 1e-8 with the barrier near 1e-9 on some 700 inequalities: their
    # objectives agree to about that product
    assert again.objective == pytest.approx(res.objective, rel=1e-6)


def test_the_optimum_carried_onto_a_halved_grid_is_near_that_grids_optimum(coarse):
    model, declare, tr, res, trip_s = coarse
    nlp = eco._nlp_solution(model, tr, res)
    grid = _grid(tr, res, 2)
    cold_tr, cold = eco._solve(declare(), nlp, trip_s, SETTINGS, grid=grid)
    warm_tr, warm = eco._solve(declare(), nlp, trip_s, SETTINGS, grid=grid, start=(tr, res))
    _, _, lam_g = warm_tr.start_from(tr, res)
    start, own = _residual_multipliers(warm_tr, lam_g), _residual_multipliers(cold_tr, cold.lam_g)
    assert np.linalg.norm(start - own) < 0.01 * np.linalg.norm(own)
    assert warm.iterations <= cold.iterations / 3
    assert warm.objective == pytest.approx(cold.objective, rel=1e-5)


class _Transcribed(Exception):
    """Raised by the stand-in transcription at the energy-optimal problem's first solve."""


@pytest.mark.parametrize("reserve", [False, True])
def test_the_eco_problems_first_solve_starts_the_barrier_at_eco_mu_init(coarse, monkeypatch, reserve):
    """The energy-optimal problem's first solve starts Ipopt's barrier at
    ``EcoSettings.eco_mu_init``, with a trip time and with a time reserve (after the
    minimum-time solve, which keeps ``ipopt.mu_init``)."""
    model, _, _, _, trip_s = coarse
    settings = eco.EcoSettings(eco_mu_init=3e-3, refinement_rounds=0)
    real = eco.transcribe
    seen = []

    def transcribe(ocp, n, h, degree, ipopt, *args, **kwargs):
        seen.append(ipopt.mu_init)
        if any(e.time_s is not None for e in ocp.events):  # the eco problem: a trip time at the finish
            raise _Transcribed
        return real(ocp, n, h, degree, ipopt, *args, **kwargs)

    monkeypatch.setattr(eco, "transcribe", transcribe)
    timing = {"time_reserve": 0.2} if reserve else {"trip_time_s": trip_s}
    with pytest.raises(_Transcribed):
        eco.solve_eco(model, settings, **timing)
    assert seen == ([settings.ipopt.mu_init, 3e-3] if reserve else [3e-3])
    assert settings.ipopt.mu_init != 3e-3


@pytest.mark.parametrize("value", [0.0, -1e-4, float("nan"), float("inf")])
def test_eco_mu_init_must_be_a_positive_number(value):
    from rail_ocp.errors import SettingsError

    with pytest.raises(SettingsError, match="eco_mu_init"):
        eco.EcoSettings(eco_mu_init=value)
