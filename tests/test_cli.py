"""The ``railocp`` command line: files it writes, and how it fails."""

from __future__ import annotations

import json
import math
import os
import stat
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from rail_ocp.cli import app
from rail_ocp.scenario import known_routes, load_train, scenario_dir

LEADING_COLUMNS = [
    "time_s",
    "position_m",
    "speed_mps",
    "reference_speed_mps",
    "voltage_V",
    "current_A",
    "tractive_force_N",
    "x_m",
    "y_m",
    "yaw_rad",
]
BODY_QUANTITIES = ("position_m", "speed_mps", "x_m", "y_m", "yaw_rad")
CURVE_END_X_M = 25.0 + 0.92154
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

runner = CliRunner()


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _flat(text):
    """Error text with the console's line wrapping undone."""
    return " ".join(text.split())


def _snapshot(directory):
    """Every file in a directory (hidden ones too), with its bytes."""
    return {p.name: p.read_bytes() for p in sorted(Path(directory).iterdir())}


def _column(name):
    return name.replace(".", "_")


# ----------------------------------------------------------------- successful runs
@pytest.fixture(scope="module")
def feedback_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("feedback")
    result = _invoke("feedback", "--gain", 500, "--out", out)
    return result, out


@pytest.fixture(scope="module")
def forward_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("forward")
    result = _invoke("forward", "--voltage", 5.6, "--out", out, "--plot")
    return result, out


def test_feedback_writes_csv_and_summary(feedback_run):
    result, out = feedback_run
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["feedback.csv", "feedback_summary.json"]
    frame = pd.read_csv(out / "feedback.csv")
    assert list(frame.columns[: len(LEADING_COLUMNS)]) == LEADING_COLUMNS
    train = load_train("br232_gondola")
    for body in train.bodies:
        for q in BODY_QUANTITIES:
            assert f"{_column(body.name)}_{q}" in frame.columns, (body.name, q)
    force_columns = [c for c in frame.columns if c.endswith("_force_N")]
    for link in train.links:
        if link.kind == "coupler":
            assert any(c.startswith("coupler") for c in force_columns), link.name
        else:
            a, b = _column(link.leading), _column(link.trailing)
            assert any(a in c and b in c for c in force_columns), link.name
    assert len(train.bodies) == 10 and len(train.links) == 9
    # The leading columns describe the locomotive carbody.
    for q in ("position_m", "speed_mps", "x_m", "y_m", "yaw_rad"):
        pd.testing.assert_series_equal(frame[q], frame[f"loco_carbody_{q}"], check_names=False)
    assert frame["time_s"].iloc[0] == 0.0
    assert frame["x_m"].iloc[-1] == pytest.approx(CURVE_END_X_M, abs=1e-6)
    assert frame["voltage_V"].between(0.0, 20.0).all()
    # Eq. (18) with sigma = 8 and v_des = 0.45 m/s.
    t = frame["time_s"]
    ref = 0.45 * (1 - (-8 * t).apply(math.exp))
    pd.testing.assert_series_equal(frame["reference_speed_mps"], ref, check_names=False, rtol=1e-8)

    summary = json.loads((out / "feedback_summary.json").read_text())
    assert {"journey_time_s", "energy_J", "sections"} <= set(summary)
    assert frame["time_s"].iloc[-2] <= summary["journey_time_s"] <= frame["time_s"].iloc[-1]
    assert summary["energy_J"] > 0
    assert [s["section"] for s in summary["sections"]] == [
        "flat1",
        "incline",
        "flat2",
        "descent",
        "flat3",
        "curve",
        "flat4",
    ]
    # The feedback steady state on the incline, Eq. (17) by hand (test_steady.py): 5.95 V.
    incline = summary["sections"][1]
    assert incline["steady_voltage_V"] == pytest.approx(5.9545, abs=1e-3)


def test_forward_writes_csv_summary_and_plots(forward_run):
    result, out = forward_run
    assert result.exit_code == 0, result.output
    frame = pd.read_csv(out / "forward.csv")
    for col in LEADING_COLUMNS:
        if col != "reference_speed_mps":  # a forward run follows no reference
            assert col in frame.columns, col
    assert (frame["voltage_V"] == 5.6).all()
    summary = json.loads((out / "forward_summary.json").read_text())
    assert summary["sections"][0]["steady_speed_mps"] == pytest.approx(0.4507, abs=1e-4)
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 4
    names = {p.stem for p in pngs}
    assert {"forward_speed", "forward_voltage", "forward_positions"} <= names
    for png in pngs:
        data = png.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5000, png.name
    assert not [p for p in out.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]


def test_output_files_follow_the_umask(feedback_run):
    _, out = feedback_run
    umask = os.umask(0)
    os.umask(umask)
    for path in out.iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path.name


def test_console_script_runs(tmp_path):
    script = Path(sys.executable).with_name("railocp")
    assert script.exists()
    proc = subprocess.run(
        [str(script), "forward", "--voltage", "5.6", "--out", str(tmp_path), "--quiet"],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    assert (tmp_path / "forward.csv").is_file()
    assert (tmp_path / "forward_summary.json").is_file()


def test_list_names_the_scenarios():
    result = _invoke("list")
    assert result.exit_code == 0
    assert "test" in result.output and "br232_gondola" in result.output


# ----------------------------------------------------------------- failures
def _shipped(kind, name):
    return (scenario_dir() / f"{kind}s" / f"{name}.toml").read_text()


def _case_gain_zero(tmp):
    return ["feedback", "--gain", "0"], ["gain", "0"]


def _case_gain_negative(tmp):
    return ["feedback", "--gain", "-5"], ["gain", "-5"]


def _case_unknown_route(tmp):
    return ["forward", "--route", "nosuch"], ["nosuch", "known routes", *known_routes()]


def _case_missing_file(tmp):
    path = "missing/route.toml"
    return ["forward", "--route", path], [path, "not found"]


def _case_syntax_error(tmp):
    lines = _shipped("route", "test").splitlines()
    row = next(i for i, line in enumerate(lines) if line.startswith("length_m = 5.0"))
    lines[row] = "length_m = = 5.0"
    (tmp / "syntax.toml").write_text("\n".join(lines) + "\n")
    return ["forward", "--route", "syntax.toml"], ["syntax.toml", f"line {row + 1}"]


def _case_negative_length(tmp):
    text = _shipped("route", "test")
    head, sep, tail = text.partition('name = "incline"\nlength_m = 5.0')
    assert sep
    (tmp / "negative_length.toml").write_text(head + 'name = "incline"\nlength_m = -5.0' + tail)
    return ["forward", "--route", "negative_length.toml"], ["negative_length.toml", "length_m", "-5"]


def _case_negative_mass(tmp):
    text = _shipped("train", "br232_gondola")
    old = "mass_kg = 2.8 "
    assert text.count(old) == 1
    (tmp / "negative_mass.toml").write_text(text.replace(old, "mass_kg = -2.8 "))
    return ["forward", "--train", "negative_mass.toml"], ["negative_mass.toml", "mass_kg", "-2.8"]


def _case_voltage_too_high(tmp):
    return ["forward", "--voltage", "25"], ["25", "20"]


# Each case writes its files into the working directory ``tmp`` and names them relative
# to it, so that messages stay short; the tests run from ``tmp``.
CASES = {
    "gain-zero": _case_gain_zero,
    "gain-negative": _case_gain_negative,
    "unknown-route": _case_unknown_route,
    "missing-file": _case_missing_file,
    "syntax-error": _case_syntax_error,
    "negative-length": _case_negative_length,
    "negative-mass": _case_negative_mass,
    "voltage-too-high": _case_voltage_too_high,
}


@pytest.fixture
def earlier_results(tmp_path, forward_run, feedback_run):
    """An output directory holding the results of earlier, successful runs."""
    out = tmp_path / "out"
    out.mkdir()
    for _, src in (forward_run, feedback_run):
        for p in src.iterdir():
            (out / p.name).write_bytes(p.read_bytes())
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_errors_are_one_clear_message_and_touch_nothing(tmp_path, monkeypatch, earlier_results, case):
    monkeypatch.chdir(tmp_path)
    args, must_name = CASES[case](tmp_path)
    before = _snapshot(earlier_results)
    result = _invoke(*args, "--out", earlier_results)
    assert result.exit_code == 1, result.output
    assert not isinstance(result.exception, Exception) or isinstance(result.exception, SystemExit)
    message = _flat(result.stderr)
    assert message.startswith("error:"), result.stderr
    assert "Traceback" not in result.output
    for word in must_name:
        assert word in message, (word, message)
    assert result.stdout == ""
    # The earlier CSVs (and everything else) are byte-identical, and no temp file is left.
    assert _snapshot(earlier_results) == before


@pytest.mark.parametrize(
    "case",
    [
        "gain-zero",
        "syntax-error",
    ],
)
def test_error_is_one_line_from_the_console_script(tmp_path, case):
    args, must_name = CASES[case](tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    proc = subprocess.run(
        [str(Path(sys.executable).with_name("railocp")), *args, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 1
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert all(word in lines[0] for word in must_name)


@pytest.mark.parametrize(
    "name",
    [
        pytest.param("route[v2].toml", id="style-like-tag"),
        pytest.param("[/v2].toml", id="closing-tag"),
    ],
)
def test_error_names_a_file_with_brackets_verbatim(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    if "/" in name:
        (tmp_path / "[").mkdir()
    (tmp_path / name).write_text("[route\n")  # a syntax error
    result = _invoke("forward", "--route", name, "--out", tmp_path / "out")
    assert result.exit_code == 1
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert name in _flat(result.stderr)


@pytest.mark.parametrize(
    ("command", "target"),
    [("inverse", "rail_ocp.ocp.inverse.solve_inverse"), ("compare", "rail_ocp.ocp.compare.compare")],
)
def test_window_option_reaches_the_nlp(tmp_path, monkeypatch, command, target):
    # `--window` and `--parallel/--serial` must reach the collocation settings (the window
    # was once dropped on the way).
    seen = []

    class Stop(Exception):
        pass

    def capture(*args, **kwargs):
        seen.extend(a for a in (*args, *kwargs.values()) if type(a).__name__ == "CollocationSettings")
        raise Stop

    monkeypatch.setattr(target, capture)
    result = runner.invoke(app, [command, "--window", "2.5", "--serial", "-q", "--out", str(tmp_path)])
    assert isinstance(result.exception, Stop)
    assert [(col.window_s, col.parallel) for col in seen] == [(2.5, False)]
    seen.clear()
    result = runner.invoke(app, [command, "--parallel", "-q", "--out", str(tmp_path)])
    assert isinstance(result.exception, Stop)
    assert [(col.window_s, col.parallel) for col in seen] == [("auto", True)]


def test_line_report_command_passes_its_options(tmp_path, monkeypatch):
    seen = {}

    def capture(*args, **kwargs):
        seen["args"], seen["kwargs"] = args, kwargs
        return [tmp_path / "report.md"]

    monkeypatch.setattr("rail_ocp.reports.line_report.write_line_report", capture)
    out = tmp_path / "line"
    args = ["line-report", "--route", "test", "--wagons", "3", "--gain", "250", "--out", str(out), "-q"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert seen["args"][:5] == ("test", "class232_freight", 3, "loaded", "vehicle")
    assert seen["args"][5].parent == out  # written into the result set's staging folder
    assert seen["kwargs"] == {"gain_V_per_mps": 250.0}


def test_line_report_command_refuses_a_file_as_out(tmp_path):
    out = tmp_path / "report.md"
    out.write_text("")
    result = runner.invoke(app, ["line-report", "--out", str(out), "-q"])
    assert result.exit_code == 1
    assert str(out) in _flat(result.stderr)


def test_table_headers_keep_their_units(feedback_run):
    # rich markup once swallowed every bracketed word starting in lower case
    result, out = feedback_run
    assert result.exit_code == 0
    text = _flat(result.stdout)
    for unit in ("[m/s]", "[V]", "[N]"):
        assert unit in text, (unit, text)
    assert f"into {out}" in text  # says where it wrote
