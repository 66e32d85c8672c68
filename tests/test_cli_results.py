"""The command line under bad numbers and faults: options range-checked where they are parsed,
problems larger than the machine refused, results moved in as one set, what a user reads."""

from __future__ import annotations

import json
import os
import re
import subprocess
import threading
from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from typer.testing import CliRunner

from rail_ocp.cli import RUN_OUT, app
from rail_ocp.io import progress
from rail_ocp.io.results import ResultSet, clean_stale, digest, verify_set
from rail_ocp.reference.profiles import PROFILES

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()


def _invoke(*args, **kwargs):
    return runner.invoke(app, [str(a) for a in args], **kwargs)


def _flat(text):
    return " ".join(text.split())


class Computed(Exception):
    """Raised by a stand-in for the simulation or the NLP: the command got as far as computing."""


@pytest.fixture
def no_compute(monkeypatch):
    def refuse(*args, **kwargs):
        raise Computed

    # Import every module that binds these names first: a module imported while they are
    # patched (ocp.compare imports simulate_feedback) would keep the stand-in for good.
    import rail_ocp.ocp.compare
    import rail_ocp.ocp.inverse  # noqa: F401

    for target in (
        "rail_ocp.simulate.integrate.simulate_feedback",
        "rail_ocp.simulate.integrate.simulate_forward",
        "rail_ocp.ocp.inverse.solve_inverse",
        "rail_ocp.ocp.compare.compare",
        "rail_ocp.ocp.compare.sweep_gain",
    ):
        monkeypatch.setattr(target, refuse)


# ----------------------------------------------------------------- numbers on the command line
BAD_NUMBERS = [
    (["feedback", "--dt", "nan"], "--dt"),
    (["feedback", "--dt", "-1"], "--dt"),
    (["feedback", "--sigma", "inf"], "--sigma"),
    (["feedback", "--sigma", "0"], "--sigma"),
    (["feedback", "--v-des", "inf"], "--v-des"),
    (["feedback", "--gain", "nan"], "--gain"),
    (["feedback", "--gain", "inf"], "--gain"),
    (["forward", "--voltage", "nan"], "--voltage"),
    (["forward", "--wagons", "100000"], "--wagons"),
    (["forward", "--wagons", "-1"], "--wagons"),
    (["inverse", "--tol", "1e-30"], "--tol"),
    (["inverse", "--tol", "nan"], "--tol"),
    (["inverse", "--degree", "0"], "--degree"),
    (["inverse", "--max-iter", "0"], "--max-iter"),
    (["inverse", "--window", "0"], "--window"),
    (["inverse", "--interval", "nan"], "--interval"),
    (["inverse", "--regularisation", "-1"], "--regularisation"),
    (["compare", "--gain", "-3"], "--gain"),
    (["sweep-gain", "--gains", "100,inf"], "--gains"),
    (["sweep-gain", "--gains", "100,nan"], "--gains"),
]


@pytest.mark.parametrize(("args", "option"), BAD_NUMBERS, ids=[" ".join(a) for a, _ in BAD_NUMBERS])
def test_a_bad_number_is_one_line_naming_the_option(tmp_path, no_compute, args, option):
    out = tmp_path / "out"
    result = _invoke(*args, "--out", out)
    assert result.exit_code == 1, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), result.stderr
    assert option in lines[0]
    assert not out.exists()  # refused before anything was made


@pytest.mark.parametrize(
    ("args", "what"),
    [
        (["feedback", "--dt", "1e-9"], "--dt 1e-09 would need"),
        (["forward", "--dt", "1e-9"], "--dt 1e-09 would need"),
        (["inverse", "--interval", "1e-9"], "--interval 1e-09 would need"),
        (["compare", "--interval", "1e-9"], "--interval 1e-09 would need"),
    ],
)
def test_a_problem_larger_than_the_machine_is_refused_before_allocation(tmp_path, no_compute, args, what):
    result = _invoke(*args, "--out", tmp_path / "out")
    assert result.exit_code == 1, (result.output, result.exception)
    line = _flat(result.stderr)
    assert what in line and "GiB" in line and "this machine has" in line, line
    need, have = (float(x) for x in re.findall(r"([\d.e+]+) GiB", line))
    assert need > have


def test_a_problem_that_fits_is_not_refused(tmp_path, no_compute):
    # the default settings get as far as computing
    result = _invoke("inverse", "--out", tmp_path / "out")
    assert isinstance(result.exception, Computed), result.output


def test_out_that_cannot_be_a_folder_fails_before_computing(tmp_path, no_compute):
    (tmp_path / "file").write_text("x")
    result = _invoke("feedback", "--out", tmp_path / "file" / "sub")
    assert result.exit_code == 1, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and "writable" in lines[0], result.stderr
    assert ".tmp" not in lines[0] and ".run-" not in lines[0]


# ----------------------------------------------------------------- what a user reads
@pytest.mark.parametrize(
    ("command", "words"),
    [
        ("feedback", ["[m/s]", "[s]", "[V/(m/s)]", "[1/s]", "[loads]", *PROFILES]),
        ("forward", ["[V]", "[s]"]),
        ("inverse", ["[s]", "[m/s]"]),
        ("sweep-gain", ["[V/(m/s)]", "[m/s]"]),
    ],
)
def test_help_keeps_units_and_lists_the_profiles(command, words):
    result = _invoke(command, "--help", env={"COLUMNS": "400", "TERMINAL_WIDTH": "400"})
    assert result.exit_code == 0
    text = result.stdout
    for word in words:
        assert word in text, (word, text)


def test_readme_tour_promises_only_options_the_commands_take():
    readme = (REPO / "README.md").read_text()
    rows = re.findall(r"^\| `railocp ([a-z-]+)([^`]*)`", readme, flags=re.M)
    assert len(rows) >= 7
    for command, rest in rows:
        help_text = _invoke(command, "--help", env={"COLUMNS": "400"}).stdout
        for option in re.findall(r"--[a-z][a-z-]*", rest):
            assert option in help_text, (command, option)
    # the options the text says every command takes
    for sentence in re.findall(r"Every command[^.]*\.", readme):
        for option in re.findall(r"--[a-z][a-z-]*", sentence):
            for command, _ in rows:
                assert option in _invoke(command, "--help", env={"COLUMNS": "400"}).stdout, (command, option)


# ----------------------------------------------------------------- results as a set
@pytest.fixture(scope="module")
def plotted_then_plain(tmp_path_factory):
    out = tmp_path_factory.mktemp("sets")
    first = _invoke("feedback", "--gain", 500, "--out", out, "--plot")
    listed_first = json.loads((out / "feedback_summary.json").read_text())["files"]
    second = _invoke("feedback", "--gain", 400, "--out", out)
    return out, first, listed_first, second


def test_summary_lists_its_files_with_digests(plotted_then_plain):
    _out, first, listed, _ = plotted_then_plain
    assert first.exit_code == 0, first.output
    assert sorted(listed) == sorted(
        ["feedback.csv", *(f"feedback_{k}.png" for k in ("speed", "tractive_force", "voltage", "positions"))]
    )
    assert all(re.fullmatch(r"[0-9a-f]{64}", d) for d in listed.values())


def test_a_new_run_replaces_the_whole_set(plotted_then_plain):
    # the second run, without --plot, leaves no figure of the first beside its CSV
    out, _, _, second = plotted_then_plain
    assert second.exit_code == 0, second.output
    assert sorted(p.name for p in out.iterdir()) == ["feedback.csv", "feedback_summary.json"]
    assert verify_set(out, "feedback_summary.json") == {"feedback.csv": digest(out / "feedback.csv")}
    assert json.loads((out / "feedback_summary.json").read_text())["gain_V_per_mps"] == 400


def _staged_set(out, tag, n=5):
    rs = ResultSet(out, "run_summary.json")
    rs.__enter__()
    for k in range(n):
        rs.path(f"part{k}.txt").write_text(f"{tag} {k}\n")
    rs.summary = {"tag": tag}
    return rs


def test_a_move_cut_short_never_leaves_the_old_summary_beside_new_files(tmp_path, monkeypatch):
    out = tmp_path / "out"
    rs = _staged_set(out, "old")
    rs.__exit__(None, None, None)
    assert verify_set(out, "run_summary.json")
    real_replace = os.replace
    moves = []

    def replace_then_die(src, dst):
        if len(moves) == 2:
            raise KeyboardInterrupt  # killed in the middle of the move
        moves.append(dst)
        real_replace(src, dst)

    monkeypatch.setattr("rail_ocp.io.results.os.replace", replace_then_die)
    rs = _staged_set(out, "new")
    with pytest.raises(KeyboardInterrupt):
        rs.__exit__(None, None, None)
    monkeypatch.undo()
    # two new files are in, the old summary is gone: no summary names a mixed set
    assert (out / "part0.txt").read_text() == "new 0\n"
    assert not (out / "run_summary.json").exists()
    assert not list(out.glob(".run-*"))  # the staging folder is cleaned


def test_concurrent_runs_into_one_folder_never_mix(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    sets = [_staged_set(out, f"run{k}", n=40) for k in range(4)]
    threads = [threading.Thread(target=rs.__exit__, args=(None, None, None)) for rs in sets]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    listed = verify_set(out, "run_summary.json")
    tag = json.loads((out / "run_summary.json").read_text())["tag"]
    assert len(listed) == 40
    assert {(out / name).read_text().split()[0] for name in listed} == {tag}


def test_a_failed_run_changes_nothing_and_leaves_no_folder(tmp_path):
    out = tmp_path / "new"
    with pytest.raises(RuntimeError), ResultSet(out, "x_summary.json") as rs:
        rs.path("x.csv").write_text("1\n")
        raise RuntimeError("failed while computing")
    assert not out.exists()


def test_leftovers_of_dead_runs_are_cleaned(tmp_path):
    dead = subprocess.run(["sh", "-c", "echo $$"], capture_output=True, text=True, check=True)
    pid = int(dead.stdout)  # a process that has exited
    stale_dir = tmp_path / f".run-{pid}-abc123"
    stale_dir.mkdir()
    (stale_dir / "feedback.csv").write_text("half")
    stale_tmp = tmp_path / f".feedback.csv.{pid}.k2j4_x.tmp"
    stale_tmp.write_text("half")
    live = tmp_path / f".run-{os.getpid()}-live"
    live.mkdir()
    assert sorted(p.name for p in clean_stale(tmp_path)) == sorted([stale_dir.name, stale_tmp.name])
    assert live.exists() and not stale_dir.exists() and not stale_tmp.exists()


# ----------------------------------------------------------------- a clean checkout
def test_run_commands_write_into_an_ignored_folder_by_default(tmp_path, monkeypatch):
    assert RUN_OUT == Path("out")
    ignored = subprocess.run(
        [
            "git",
            "-c",
            "safe.directory=*",
            "-C",
            str(REPO),
            "check-ignore",
            "out/feedback.csv",
            "results/.run-1-x/a.csv",
        ],
        check=False,
        capture_output=True,
        text=True,
    )
    if ignored.returncode == 128:
        pytest.skip(f"not a git checkout: {ignored.stderr.strip()}")
    assert ignored.stdout.split() == ["out/feedback.csv", "results/.run-1-x/a.csv"]
    monkeypatch.chdir(tmp_path)
    result = _invoke("forward", "-q")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["forward.csv", "forward_summary.json"]
    for command in ("forward", "feedback", "inverse", "compare", "sweep-gain", "route"):
        help_text = _invoke(command, "--help", env={"COLUMNS": "400"}).stdout
        assert "results" not in help_text.split("--out")[1].split("\n")[0], command


# ----------------------------------------------------------------- progress
def test_the_gain_sweep_and_the_simulation_report_progress():
    from rail_ocp.model.train_model import TrainModel
    from rail_ocp.ocp.compare import sweep_gain
    from rail_ocp.scenario import load_route, load_train

    model = TrainModel(load_train("br232_gondola"), load_route("test"))
    seen = []
    with progress.reporting(lambda done, total, label, detail: seen.append((label, done, total, detail))):
        sweep_gain(model, [200.0, 500.0])
    progress.report(1, 1, "outside")  # no sink: nothing
    gains = [s for s in seen if s[0] == "gain sweep"]
    assert [(d, t) for _, d, t, _ in gains] == [(1, 2), (2, 2)]
    assert gains[-1][3] == "K = 500"
    sim = [s for s in seen if s[0] == "simulation"]
    assert sim and sim[-1][1] == sim[-1][2]  # each run reaches the finish
    assert all(0 <= d <= t for _, d, t, _ in sim)
    assert "outside" not in {s[0] for s in seen}


# ----------------------------------------------------------------- a real line
@pytest.fixture(scope="module")
def real_line(tmp_path_factory):
    out = tmp_path_factory.mktemp("real")
    figures = []
    with pytest.MonkeyPatch.context() as mp:
        import rail_ocp.reports.plots as plots

        real_save = plots.save_figure

        def keep(fig, path):
            legend = fig.axes[0].get_legend()
            texts = [] if legend is None else [t.get_text() for t in legend.get_texts()]
            figures.append((Path(path).name, texts,
                            fig.axes[0].get_ylim(), [line.get_ydata() for line in fig.axes[0].get_lines()]))  # fmt: skip
            return real_save(fig, path)

        mp.setattr(plots, "save_figure", keep)
        result = _invoke("feedback", "--route", "ttobench:CH_StGallen_Wil", "--train", "class232_freight",
                         "--fidelity", "vehicle", "--gain", 100, "--plot", "--out", out,
                         env={"COLUMNS": "200"})  # fmt: skip
    plt.close("all")
    return result, out, figures


def test_a_real_line_is_summarised_in_railway_units(real_line):
    result, out, _ = real_line
    assert result.exit_code == 0, result.output
    text = result.stdout
    assert "km/h" in text and "kWh" in text and " kN" in text
    assert "steady" not in text and " J," not in text
    summ = json.loads((out / "feedback_summary.json").read_text())
    segs = summ["segments"]
    assert len(segs) >= 5
    assert sum(s["energy_kWh"] for s in segs) == pytest.approx(summ["energy_J"] / 3.6e6, rel=0.02)
    assert sum(s["time_s"] for s in segs) == pytest.approx(summ["journey_time_s"], rel=0.02)
    assert all(s["max_speed_kmh"] <= s["speed_limit_kmh"] + 1e-6 for s in segs)


def test_a_speed_limit_reference_is_labelled_drawn_and_inside_the_axes(real_line):
    _, _, figures = real_line
    _name, legend, (_, top), lines = next(f for f in figures if f[0] == "feedback_speed.png")
    assert "speed-limit reference" in legend and "speed limit" in legend
    assert not any("Eq. 18" in t for t in legend)
    assert top >= max(float(max(y)) for y in lines)


def test_a_log_line_is_printed_once_beside_a_root_handler(tmp_path):
    # a host application (or logging.basicConfig) with its own handler on stderr
    import logging
    import sys

    class Stderr(logging.StreamHandler):
        @property
        def stream(self):
            return sys.stderr

        @stream.setter
        def stream(self, value):
            pass

    root = logging.getLogger()
    handler = Stderr()
    root.addHandler(handler)
    try:
        result = _invoke("forward", "--out", tmp_path)
    finally:
        root.removeHandler(handler)
    assert result.exit_code == 0, result.output
    assert result.stderr.count("reached the finish") == 1, result.stderr


def test_the_command_line_draws_a_bar_with_count_and_eta(tmp_path, monkeypatch):
    import io

    from rich.console import Console

    import rail_ocp.cli as cli

    screen = io.StringIO()
    monkeypatch.setattr(cli, "err_console", Console(file=screen, force_terminal=True, width=120))
    result = _invoke("sweep-gain", "--gains", "200,500", "--out", tmp_path)
    assert result.exit_code == 0, result.output
    text = screen.getvalue()
    assert "gain sweep K = 500" in text and "2/2" in text and "ETA" in text


def test_the_inverse_reports_its_windows_and_writes_its_set(tmp_path):
    seen = []
    with progress.reporting(lambda done, total, label, detail: seen.append((label, done, total, detail))):
        result = _invoke("inverse", "--out", tmp_path, "-q")
    assert result.exit_code == 0, (result.output, result.exception)
    windows = [s for s in seen if s[0] == "inverse"]
    assert windows and windows[0][3] == "window 1"
    assert all(0 <= d <= t for _, d, t, _ in windows)
    assert sorted(verify_set(tmp_path, "inverse_summary.json")) == ["inverse.csv", "inverse_nlp.csv"]


def test_write_csv_of_columns_is_the_dataframe_file_without_pandas(tmp_path):
    """A mapping of numeric columns is written byte for byte as its DataFrame is, and
    without importing pandas (the eco command's table)."""
    import subprocess
    import sys

    import numpy as np
    import pandas as pd

    from rail_ocp.io.files import write_csv

    rng = np.random.default_rng(3)
    columns = {"time_s": np.linspace(0.0, 1.0, 7), "speed_mps": rng.normal(size=7) * 1e3}
    columns["speed_mps"][2] = 1.0 / 3.0
    a = write_csv(columns, tmp_path / "a.csv")
    b = write_csv(pd.DataFrame(columns), tmp_path / "b.csv")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().splitlines()[3].split(",")[1] == "0.3333333333"
    code = (
        "import sys, numpy as np; from rail_ocp.io.files import write_csv; "
        f"write_csv({{'x_m': np.arange(3.0)}}, __import__('pathlib').Path({str(tmp_path / 'c.csv')!r})); "
        "print('pandas' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert (tmp_path / "c.csv").read_text() == "x_m\n0\n1\n2\n"
