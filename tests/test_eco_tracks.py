"""The eco round trip on TTOBench tracks and trains (issue #17): the optimal controls
replayed by CVODES (``rail_ocp.ocp.eco._replay``) arrive at the NLP's time and use the
NLP's energy to 0.1 %.

The pairs of the default run failed before the grid had nodes at the gradient changes and
was refined by the NLP's own per-interval error: the KISS on the first 2.5 km of
``CH_Stadelhofen_Altstetten`` (the gradient changes every 10 m in places, the 1.1 m/s^2
acceleration limit binds from the start), the FLIRT on the first 6 km of
``00_var_speed_limit_wind`` (its acceleration limit, two limit changes) and the Beijing
subway on the first 5 km of ``CN_Songjiazhuang_Yizhuang``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp import eco
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.loader import load_route
from rail_ocp.scenario.ttobench import known_ttobench

TOLERANCE = 1e-3  # the 0.1 %, in arrival time and in energy
TRAINS = ("CH_Stadler_FLIRT_TPF", "CH_Stadler_KISS_SBB", "CN_Beijing_Subway", "NL_Intercity_VIRM6")


def _model(track: str, train: str, finish_m: float | None = None) -> TrainModel:
    route = load_route(f"ttobench:{track}")
    if finish_m is not None:
        route = dataclasses.replace(route, finish_position_m=finish_m)
    return TrainModel(load_consist(f"ttobench:{train}", fidelity="point"), route, ModelOptions(yaw=False))


def _assert_round_trip(result: eco.EcoResult) -> None:
    rt = result.summary["roundtrip"]
    assert result.summary["ipopt_status"] == "Solve_Succeeded"
    assert abs(rt["arrival_time_difference"]) <= TOLERANCE, rt
    assert abs(rt["energy_difference"]) <= TOLERANCE, rt
    # compared at the last node before the cut (1 m plus 1e-4 of the run), not on a stretch
    # that leaves the stop out: at most one of the finest intervals (the end refinement's)
    # before it; a fixed 10 m failed on the 48.5 km lines, whose cut alone is 5.9 m
    settings = eco.EcoSettings()
    length_m = result.frame["position_m"].iloc[-1] - result.frame["position_m"].iloc[0]
    # the eco run's first grid (coarse on a long plain line), before the refinement by the defect
    finest_m = result.summary["first_interval_m"] / 2**settings.end_refinement
    cut_m = eco.ROUNDTRIP_SHORT_M + eco.ROUNDTRIP_SHORT_FRACTION * length_m
    assert rt["compared_up_to_m"] <= cut_m + finest_m, (rt["compared_up_to_m"], cut_m, finest_m)


@pytest.mark.parametrize(
    ("track", "train", "finish_m"),
    [
        ("CH_Stadelhofen_Altstetten", "CH_Stadler_KISS_SBB", 2500.0),
        ("00_var_speed_limit_wind", "CH_Stadler_FLIRT_TPF", 6000.0),
        ("CN_Songjiazhuang_Yizhuang", "CN_Beijing_Subway", 5000.0),
    ],
)
def test_the_round_trip_agrees_to_0_1_percent(track, train, finish_m):
    _assert_round_trip(eco.solve_eco(_model(track, train, finish_m), eco.EcoSettings(), time_reserve=0.1))


def test_the_grid_has_a_node_at_every_gradient_change_away_from_the_stops():
    model = _model("CH_Stadelhofen_Altstetten", "CH_Stadler_KISS_SBB", 2500.0)
    ocp = eco.eco_problem(model, 200.0, eco.EcoSettings(), 1.0)
    flat = eco.flat_out_run(model, 20.0)
    sigma = eco._sigma_m(flat, 5.0)
    front = np.asarray(flat.positions_m[model.train.front_index])
    interval_m = 2500.0 / 60
    lengths, nodes, chainages = eco._grid_at_limits(ocp, front, sigma, interval_m, 5)
    assert lengths.sum() == pytest.approx(sigma[-1], rel=1e-12)
    assert np.all(np.diff(nodes) >= 1)
    # every gradient change between the graded ends and with room for a node is pinned
    changes = [p for p, _ in model.route.gradients if 0.0 < p < 2500.0]
    s0 = front[0]
    inner = [c for c in changes if c - s0 > 2.2 * interval_m and 2500.0 - c > 2.2 * interval_m]
    assert len(inner) > 30
    assert set(inner) <= set(chainages)
    # the pinned node of each change lies where the warm start reaches it
    node_sigma = np.concatenate([[0.0], np.cumsum(lengths)])[nodes]
    assert np.allclose(node_sigma, np.interp(chainages, front, sigma), atol=1e-6)


# 64 eco runs, 27 minutes on the loaded machine: its own marker (python -m pytest -m matrix),
# outside both CI runs; bench/eco_tracks.py runs the same solves and records them.
@pytest.mark.matrix
@pytest.mark.parametrize("train", TRAINS)
@pytest.mark.parametrize("track", known_ttobench())
def test_every_ttobench_track_and_train_round_trips_to_0_1_percent(track, train):
    _assert_round_trip(eco.solve_eco(_model(track, train), eco.EcoSettings(), time_reserve=0.1))


def test_the_eco_run_from_a_coarse_first_grid_gives_the_fine_grids_energy():
    """The benchmark of issue #17 (48.5 km, 1541 s): from the coarse first grid
    (``EcoSettings.refine_from_m``) and from the 200 m one, each refined by its defects."""
    model = _model("00_var_speed_limit_100", "NL_Intercity_VIRM6")
    coarse = eco.solve_eco(model, eco.EcoSettings(), trip_time_s=1541.0)
    fine = eco.solve_eco(model, eco.settings_with_interval(200.0), trip_time_s=1541.0)  # as --interval 200
    first = [run.summary["refinement"][0]["intervals"] for run in (coarse, fine)]
    assert first[0] < 0.5 * first[1], first  # the coarse grid was the one solved first
    # the first grid's nominal interval: the run's pseudo-distance over 60, under 1000 m
    assert 200.0 < coarse.summary["first_interval_m"] <= 1000.0
    assert fine.summary["first_interval_m"] == 200.0
    # without the refinement the coarse grid's energy is 2.4e-4 above; measured 1.3e-5 apart
    assert coarse.summary["energy_kWh"] == pytest.approx(fine.summary["energy_kWh"], rel=5e-5)
    _assert_round_trip(coarse)
