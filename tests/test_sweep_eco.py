"""A sweep of ``eco`` scenarios with time reserves on a real 2-worker Dask cluster (#18):
one minimum-time solve per route, train and grid, shared by the group's reserves.

The lines are short and level (a VIRM6 at point fidelity runs one in about a second), and
one of them too steep for the train to start on, so that its group fails."""

from __future__ import annotations

import shutil

import pandas as pd
import pytest

from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.scenario import load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.sweep import parse_spec, run

distributed = pytest.importorskip("distributed")

TRAIN = "ttobench:NL_Intercity_VIRM6"
INTERVAL_M = 50.0  # coarse: the plumbing, not the optimum's accuracy
RESERVES = [5.0, 10.0, 20.0]

LINE = """
[route]
name = "{name}"

[[sections]]
name = "s"
length_m = {length_m}
gradient = {gradient}

[[speed_limits]]
position_m = 0.0
speed_mps = {limit_mps}

[finish]
body = "front"
"""
LINES = {  # name: (length, gradient, speed limit)
    "level_a": (1500.0, 0.0, 20.0),
    "steep": (1500.0, 0.2, 20.0),  # 200 permil: more than the VIRM6 can start on
    "level_b": (1200.0, 0.0, 25.0),
}
# Figures that do not depend on the machine's speed (the timings do).
FIGURES = (
    "energy_kWh",
    "trip_time_s",
    "regenerated_kWh",
    "minimum_time_s",
    "minimum_time_ipopt_iterations",
    "flat_out_time_s",
    "trip_time_limit_s",
    "ipopt_status",
    "ipopt_iterations",
    "nlp_intervals",
    "energy_balance_kWh",
    "roundtrip",
    "refinement",
)


def _install_counter() -> None:
    """On a worker: count the minimum-time problems declared (each is one Ipopt solve)."""
    import rail_ocp.ocp.eco as eco

    original = getattr(eco, "_uncounted_minimum_time_problem", eco.minimum_time_problem)
    eco._uncounted_minimum_time_problem = original
    eco._minimum_time_routes = []

    def counted(model, settings, scale_s):
        eco._minimum_time_routes.append(model.route.name)
        return original(model, settings, scale_s)

    eco.minimum_time_problem = counted


def _counted() -> list[str]:
    import rail_ocp.ocp.eco as eco

    return list(eco._minimum_time_routes)


def _remove_counter() -> None:
    import rail_ocp.ocp.eco as eco

    eco.minimum_time_problem = eco._uncounted_minimum_time_problem


@pytest.fixture(scope="module")
def client(dask_client):
    dask_client.run(_install_counter)
    yield dask_client
    dask_client.run(_remove_counter)


def solved(client) -> list[str]:
    """The routes of every minimum-time problem the workers have solved, sorted."""
    return sorted(r for routes in client.run(_counted).values() for r in routes)


@pytest.fixture(scope="module")
def lines(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lines")
    paths = {}
    for name, (length_m, gradient, limit_mps) in LINES.items():
        paths[name] = folder / f"{name}.toml"
        paths[name].write_text(
            LINE.format(name=name, length_m=length_m, gradient=gradient, limit_mps=limit_mps)
        )
    return paths


def _spec(lines):
    return parse_spec(
        {
            "sweep": {"command": "eco", "train": TRAIN, "fidelity": "point", "interval": INTERVAL_M},
            "grid": {"route": [str(p) for p in lines.values()], "time_reserve": RESERVES},
        }
    )


@pytest.fixture(scope="module")
def swept(client, lines, tmp_path_factory):
    out = tmp_path_factory.mktemp("eco_reserves")
    before = solved(client)
    frame = run(_spec(lines), client=client, out=out)
    return out, frame, before, solved(client)


def test_rows_equal_serial_solve_eco_runs_value_for_value(swept, lines, client):
    from rail_ocp.ocp.eco import EcoSettings, solve_eco
    from rail_ocp.sweep.run import flatten_summary

    _, frame, _, _ = swept
    # the spec's order: the routes, then the reserves
    assert list(frame["route"]) == [str(p) for p in lines.values() for _ in RESERVES]
    assert list(frame["time_reserve"]) == RESERVES * len(LINES)
    ok = frame[frame["status"] == "ok"]
    assert sorted(set(ok["route"])) == sorted([str(lines["level_a"]), str(lines["level_b"])])
    for _, row in ok.iterrows():
        model = TrainModel(
            load_consist(TRAIN, fidelity="point"), load_route(row["route"]), ModelOptions(yaw=False)
        )
        reserve = row["time_reserve"] / 100.0
        ref = solve_eco(model, EcoSettings(interval_m=INTERVAL_M), time_reserve=reserve).summary
        flat = flatten_summary({k: ref[k] for k in FIGURES})
        for key, value in flat.items():
            # a figure the run has not (None: no couplers) is a missing value in the table
            assert row[key] == value or (value is None and pd.isna(row[key])), key
        assert row["trip_time_limit_s"] == ref["minimum_time_s"] * (1 + reserve)
    assert set(frame["worker"].dropna()) <= set(client.scheduler_info()["workers"])


def test_minimum_time_solved_once_per_group(swept, lines):
    out, frame, before, after = swept
    # every worker's count: one solve per level line, none for the steep one (it fails
    # its starting check first); three per line if each reserve solved its own
    assert after == sorted([*before, "level_a", "level_b"])
    # the groups' runs are kept: their minimum time is every reserve's
    for name in ("level_a", "level_b"):
        rows = frame[frame["route"] == str(lines[name])]
        (gid,) = set(rows["minimum_time_id"])
        kept = pd.read_json(out / "runs" / gid / "summary.json", typ="series")
        assert (rows["minimum_time_s"] == kept["minimum_time_s"]).all()
        assert (out / "runs" / gid / "minimum_time.npz").exists()


def test_failing_group_fails_each_of_its_scenarios_while_others_finish(swept, lines):
    out, frame, _, _ = swept
    steep = frame[frame["route"] == str(lines["steep"])]
    assert (steep["status"] == "failed").all() and len(steep) == len(RESERVES)
    (error,) = set(steep["error"])
    assert (
        error.startswith("SettingsError: train 'NL_Intercity_VIRM6") and "cannot climb route 'steep'" in error
    )
    assert "\n" not in error
    (gid,) = set(steep["minimum_time_id"])
    assert (out / "runs" / gid / "error.json").exists()
    assert not (out / "runs" / gid / "summary.json").exists()
    assert (frame.loc[frame["route"] != str(lines["steep"]), "status"] == "ok").all()


def test_rerun_skips_the_finished_and_reuses_a_kept_minimum_time(swept, lines, client, tmp_path):
    out, frame, _, _ = swept
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = solved(client)
    again = run(_spec(lines), client=client, out=copy)
    ok = frame["status"] == "ok"
    # the finished rows are read back, timings and workers included: nothing ran again
    pd.testing.assert_frame_equal(again[ok].reset_index(drop=True), frame[ok].reset_index(drop=True))
    assert solved(client) == before
    # one reserve's run lost: it runs again from the kept minimum time, not a new solve
    lost = frame[ok].iloc[1]
    shutil.rmtree(copy / "runs" / lost["id"])
    third = run(_spec(lines), client=client, out=copy).set_index("id").loc[lost["id"]]
    assert solved(client) == before
    for key in ("energy_kWh", "trip_time_s", "minimum_time_s", "ipopt_iterations"):
        assert third[key] == lost[key], key
    assert third["run_s"] != lost["run_s"]  # this one ran again


def test_a_failed_minimum_time_fails_its_scenario_and_leaves_no_log_handler():
    # the scenario fails with the group's error before any run; the warnings collector of
    # a run must not stay on the package's logger (it did on this early return)
    import logging

    from rail_ocp.sweep.commands import execute

    logger = logging.getLogger("rail_ocp")
    before = list(logger.handlers)
    failed = {
        "status": "failed",
        "error": "TrainError: cannot start",
        "warnings": ["slipping"],
        "minimum": None,
    }
    out = execute("eco", {"time_reserve": 10.0}, minimum=failed)
    assert (out["status"], out["error"], out["warnings"]) == (
        "failed",
        "TrainError: cannot start",
        "slipping",
    )
    assert logger.handlers == before
