"""The eco figures, the Pareto front (``railocp eco --pareto``) and the rule of which train
runs which track: rail_ocp.reports.eco_plots and rail_ocp.reports.eco_table (the reference
table itself, ``railocp eco-table``, is tests/test_eco_table.py)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from rail_ocp.cli import app
from rail_ocp.errors import SettingsError
from rail_ocp.ocp.settings import InverseError
from rail_ocp.reports import eco_table
from rail_ocp.reports.eco_plots import RegimeThresholds, classify_regimes, plot_eco
from rail_ocp.reports.eco_table import TrainChoice, can_run, parse_reserves
from rail_ocp.scenario import load_route

runner = CliRunner()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _track(path, limits_kmh, stops_m=(0.0, 2000.0), gradients=((0.0, 0.0),)):
    """A TTOBench track file: level unless ``gradients`` (permil) says otherwise."""
    doc = {
        "metadata": {"id": path.stem, "library version": "TTOBench v1.5"},
        "stops": {"unit": "m", "values": list(stops_m)},
        "speed limits": {
            "units": {"position": "m", "velocity": "km/h"},
            "values": [list(x) for x in limits_kmh],
        },
        "gradients": {"units": {"position": "m", "slope": "permil"}, "values": [list(g) for g in gradients]},
    }
    path.write_text(json.dumps(doc))
    return path


# ---------------------------------------------------------------------- the regimes
DT_S = 0.5
# (regime, duration [s], acceleration [m/s2], electric force [N], friction brake [N])
PHASES = (
    ("traction", 50.0, 0.4, 150e3, 0.0),
    ("cruise", 70.0, 0.0, 30e3, 0.0),
    ("coast", 80.0, -0.02, 0.0, 0.0),
    ("cruise", 40.0, 0.0, 0.0, 20e3),  # held on a descent by the friction brake
    ("braking", 30.0, -0.4, -120e3, 0.0),
    ("braking", 10.0, -0.64, -60e3, 100e3),
)


def _synthetic():
    """A run whose regime is known at every sample, its speed the integral of its
    acceleration; in the coast the electric force rings +4 / -1 kN from one sample to the
    next (mean 1.5 kN, 1 % of the top force), as the round trip of an NLP does."""
    rows, t0, v0 = [], 0.0, 0.0
    for name, duration, accel, electric, friction in PHASES:
        t = t0 + np.arange(0.0, duration, DT_S)
        force = np.full(t.size, electric)
        if name == "coast":
            force = np.where(np.arange(t.size) % 2 == 0, 4e3, -1e3)
        rows.append(pd.DataFrame({"time_s": t, "speed_mps": v0 + accel * (t - t0), "electric_force_N": force,
                                  "friction_brake_force_N": friction, "truth": name}))  # fmt: skip
        t0, v0 = t0 + duration, v0 + accel * duration
    return pd.concat(rows, ignore_index=True)


def test_the_regimes_of_a_run_whose_regimes_are_known():
    frame = _synthetic()
    assert frame["speed_mps"].iloc[-1] == pytest.approx(0.0, abs=0.7)  # at rest at the end
    found = classify_regimes(frame)
    th = RegimeThresholds()
    # every sample more than half a window (and a sample) from a change of phase is right
    starts = np.cumsum([0.0] + [p[1] for p in PHASES])
    near = (
        np.min(np.abs(frame["time_s"].to_numpy()[:, None] - starts[None, :]), axis=1)
        <= th.window_s / 2 + DT_S
    )
    assert (found[~near] == frame["truth"].to_numpy()[~near]).all()
    # the label changes only near a change of phase: no flicker in the ringing coast
    changes = np.flatnonzero(found[1:] != found[:-1]) + 1
    assert near[changes].all()
    assert len(changes) >= 4


def test_without_the_window_the_ringing_coast_would_be_traction():
    """The window is what keeps the coast a coast (the test above would fail without it)."""
    frame = _synthetic()
    coast = frame["truth"] == "coast"
    raw = classify_regimes(frame, RegimeThresholds(window_s=DT_S / 4))
    assert (raw[coast.to_numpy()] == "traction").any()


# ---------------------------------------------------------------------- which train runs where
def test_which_train_runs_which_track(tmp_path):
    subway = TrainChoice("ttobench:CN_Beijing_Subway").load_train()
    virm6 = TrainChoice("ttobench:NL_Intercity_VIRM6").load_train()
    freight = TrainChoice("class232_freight", wagons=20, load="loaded").load_train()
    # top speed: the metro (80 km/h) sees no limit of the 140 km/h line; the VIRM6's top
    # speed is the limit itself, which counts
    runs, why = can_run(subway, load_route("ttobench:00_reference"))
    assert not runs and "80 km/h" in why and "140 km/h" in why
    assert can_run(subway, load_route("ttobench:CN_Songjiazhuang_Yizhuang")) == (True, "")
    assert can_run(virm6, load_route("ttobench:00_reference")) == (True, "")
    # restart: 1920 t on 28 permil is 527 kN of gravity alone, on 15.9 permil 300 kN;
    # the class 232 has 340 kN (6 motors at 2790 A)
    assert freight.mass_kg == pytest.approx(1.92e6)
    runs, why = can_run(freight, load_route("ttobench:CH_Stadelhofen_Altstetten"))
    assert not runs and "28.0 ‰" in why and "has 340 kN" in why
    assert can_run(freight, load_route("ttobench:CH_StGallen_Wil")) == (True, "")
    # length: 336 m of train, stops 250 m apart
    close = load_route(_track(tmp_path / "close_stops.json", [(0.0, 60)], stops_m=(0.0, 250.0, 2000.0)))
    runs, why = can_run(freight, close)
    assert not runs and "336 m long" in why and "250 m" in why
    assert can_run(virm6, close) == (True, "")  # its file gives no length: not checked


def test_reserves_are_parsed_and_checked():
    assert parse_reserves("0, 5,10 %,20") == (0.0, 5.0, 10.0, 20.0)
    for bad, says in (("5,abc", "not a number"), ("-5", "outside"), ("5,5", "twice"), ("1e9", "outside")):
        with pytest.raises(SettingsError, match=says):
            parse_reserves(bad, "--pareto")
    chosen = eco_table.parse_trains(
        "ttobench:NL_Intercity_VIRM6, class232_freight:20,class232_freight:20:loaded"
    )
    assert chosen == (
        TrainChoice("ttobench:NL_Intercity_VIRM6"),
        TrainChoice("class232_freight", wagons=20),
        TrainChoice("class232_freight", wagons=20, load="loaded"),
    )
    # a label reads back as its train, and the default class 232 says it is loaded
    assert eco_table.parse_trains(",".join(c.label for c in chosen)) == chosen
    assert eco_table.default_trains()[-1].label == "class232_freight:20:loaded"


# ---------------------------------------------------------------------- the Pareto front
FAILING_RESERVE = 50.0


@pytest.fixture(scope="module")
def pareto_run(tmp_path_factory):
    """``railocp eco --pareto 5,20,50 --plot`` on a 2 km line, the VIRM6, with the solve at
    the 50 % reserve failing (a stand-in for Ipopt's failure) and the solver calls counted."""
    tmp = tmp_path_factory.mktemp("pareto")
    track = _track(tmp / "short.json", [(0.0, 90), (1200.0, 60)])
    real = eco_table.solve_eco
    calls = []

    def solve(model, settings, **kw):
        calls.append(kw)
        if kw.get("trip_time_s") and kw["trip_time_s"] > (1 + 0.9 * FAILING_RESERVE / 100) * minimum[0]:
            raise InverseError("Ipopt did not converge: status Maximum_Iterations_Exceeded (stand-in)")
        result = real(model, settings, **kw)
        if kw.get("minimum_time"):
            minimum.append(result.summary["minimum_time_s"])
        return result

    minimum: list[float] = []
    out = tmp / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(eco_table, "solve_eco", solve)
        args = ["eco", "--route", track, "--train", "ttobench:NL_Intercity_VIRM6",
                "--pareto", "5,20,50", "--plot", "--out", out]  # fmt: skip
        result = runner.invoke(app, [str(a) for a in args])
    return result, out, calls


def test_pareto_energy_falls_as_the_reserve_grows(pareto_run):
    _, out, calls = pareto_run
    table = pd.read_csv(out / "pareto.csv")
    assert list(table.columns) == list(eco_table.PARETO_COLUMNS)
    ok = table[table["status"] == "ok"]
    assert list(ok["reserve_percent"]) == [5.0, 20.0]
    energy = ok["energy_kWh"].to_numpy()
    assert energy[1] < 0.9 * energy[0]  # 20 % more time: markedly less energy
    minimum = table["minimum_time_s"].iloc[0]
    assert (ok["trip_time_s"] > minimum).all()
    assert ok["trip_time_s"].iloc[1] <= 1.2 * minimum * (1 + 1e-6)
    assert ok["trip_time_s"].iloc[1] > ok["trip_time_s"].iloc[0]
    # the minimum running time is solved once, for all reserves
    assert sum(bool(c.get("minimum_time")) for c in calls) == 1


def test_pareto_records_a_failed_reserve_and_exits_non_zero(pareto_run):
    result, out, _ = pareto_run
    assert result.exit_code == 1
    assert "50 %" in result.output and "Traceback" not in result.output
    table = pd.read_csv(out / "pareto.csv")
    failed = table[table["reserve_percent"] == FAILING_RESERVE].iloc[0]
    assert failed["status"] == "failed"
    assert "Maximum_Iterations_Exceeded" in failed["message"]
    assert pd.isna(failed["energy_kWh"])
    summary = json.loads((out / "eco_summary.json").read_text())
    assert summary["failed_reserves_percent"] == [FAILING_RESERVE]
    assert not (out / "eco_reserve_50.csv").exists()


def test_pareto_writes_its_figures(pareto_run, tmp_path):
    _, out, _ = pareto_run
    names = ["pareto.png"] + [
        f"eco_reserve_{r}_{k}.png" for r in (5, 20) for k in ("speed", "forces", "energy")
    ]
    for name in names:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000, name
    assert not list(out.glob("*_couplers.png"))  # a point train has no couplers
    listed = json.loads((out / "eco_summary.json").read_text())["files"]
    assert set(names) <= set(listed)
    # a table with coupler columns gets their figure too
    frame = pd.read_csv(out / "eco_reserve_5.csv")
    frame["coupler_loco-wagon1_N"] = 0.1 * frame["electric_force_N"]
    frame["coupler_wagon1-wagon2_N"] = 0.05 * frame["electric_force_N"]
    written = plot_eco(frame, tmp_path, "withcouplers")
    assert [p.name for p in written][-1] == "withcouplers_couplers.png"
    assert (tmp_path / "withcouplers_couplers.png").read_bytes().startswith(PNG_MAGIC)
