"""The model as compiled C code (rail_ocp.model.compiled): the same numbers as CasADi's
interpreted model, a cache that is reused and checked, and a clean fallback where no
compiler works."""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import ClassVar

import casadi as ca
import numpy as np
import psutil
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

REPO = Path(__file__).resolve().parents[1]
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


# A function of three states that compiles in a fraction of a second, for the cache's tests;
# the same source in the tests' processes and in the subprocesses they start.
TINY = """
import casadi as ca
import numpy as np
import psutil
from rail_ocp.model import compiled as comp
x, u = ca.SX.sym("x", 3), ca.SX.sym("u")
fun = ca.Function("tiny", [x, u], [ca.vertcat(x[1], -SCALE * x[0] * u, ca.sin(x[2]) * u)])
tiny = comp.Compiled(fun, [np.array([1.0, 2.0, 3.0]), np.array(0.5)])
"""


def _tiny(scale: float = 1.0) -> comp.Compiled:
    namespace: dict = {}
    exec(TINY.replace("SCALE", repr(scale)), namespace)
    return namespace["tiny"]


def _library(compiled: comp.Compiled, folder) -> Path:
    """Where ``compiled``'s library is cached (the key of rail_ocp.model.compiled)."""
    key = hashlib.sha256()
    for part in (ca.__version__, " ".join(comp.compiler() + list(comp.FLAGS)), compiled.fun.serialize()):
        key.update(part.encode())
    return Path(folder) / f"{compiled.fun.name()}_{key.hexdigest()[:32]}.so"


def _run_tiny(cache, mode: str = "wait", prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    """A fresh process that asks the cache in ``cache`` for the tiny function's library
    (``mode`` "wait" or "background") and prints what it got; its log's warnings on stderr."""
    script = (
        "import logging, sys\n"
        "logging.basicConfig(level=logging.WARNING, format='%(levelname)s %(message)s')\n"
        + TINY.replace("SCALE", "1.0")
        + f"got = tiny.get(background={mode == 'background'})\n"
        "print(None if got is None else got.class_name())\n"
    )
    env = {**os.environ, "RAIL_OCP_CACHE_DIR": str(cache), "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [*(prefix or []), sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120
    )


def _warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


def _wait_for_background_build(cache) -> None:
    deadline = time.monotonic() + 60.0
    while list(cache.glob(".*.lock")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not list(cache.glob(".*.lock")), "the background build did not finish"


@pytest.fixture
def built(cache, tmp_path_factory):
    """The cache holding the tiny function's library, compiled in another folder and
    copied: this process has loaded it there, never here (damaging a library that a
    process has loaded kills that process with SIGBUS)."""
    origin = tmp_path_factory.mktemp("origin")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAIL_OCP_CACHE_DIR", str(origin))
        assert _tiny().get() is not None
    shutil.copytree(origin, cache, dirs_exist_ok=True)
    return _library(_tiny(), cache)


@needs_cc
def test_library_is_reused_and_a_garbage_one_is_never_loaded(built, cache, monkeypatch, caplog):
    library = built
    tiny = _tiny()

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again although the library is cached")

    with monkeypatch.context() as mp:
        mp.setattr(subprocess, "run", no_compiler)
        assert _tiny().get() is not None  # from the cache
    library.write_bytes(b"not a shared library")
    loads = []
    external = ca.external
    monkeypatch.setattr(ca, "external", lambda *a: loads.append(a) or external(*a))
    with caplog.at_level(logging.WARNING, logger="rail_ocp.model.compiled"):
        again = _tiny()
        assert again.get(background=True) is None  # detected; interpreted meanwhile
        again.get(background=True)  # (a run asks at every simulation)
    _wait_for_background_build(cache)
    (warning,) = _warnings(caplog)  # one line, once, which says what is wrong
    assert str(library) in warning and "SHA-256 is not the one recorded" in warning
    assert "No such file" not in warning
    assert loads == []  # the garbage was never handed to the loader
    fast = _tiny().get()  # the background build replaced it
    assert fast is not None and library.stat().st_size > 1000
    np.testing.assert_array_equal(np.array(fast(*tiny.check_inputs)), np.array(tiny.fun(*tiny.check_inputs)))


@needs_cc
def test_truncated_library_falls_back_instead_of_a_bus_error(built, cache):
    """A library cut short (a power cut before its data reached the disk) killed every
    later run with SIGBUS (exit status 135, no message) while it was loaded; its digest
    is checked first, so the run interprets the model, says why, and exits 0."""
    library = built
    with open(library, "r+b") as fh:
        fh.truncate(library.stat().st_size // 2)
    run = _run_tiny(cache, "background")
    assert run.returncode == 0, (run.returncode, run.stderr)  # not 135 (SIGBUS)
    assert run.stdout.strip() == "None"  # interpreted this time
    (warning,) = run.stderr.strip().splitlines()
    assert warning.startswith(f"WARNING cannot use {library} (its SHA-256 is not the one recorded")
    assert warning.endswith("tiny is interpreted while it is compiled again in the background")
    _wait_for_background_build(cache)
    run = _run_tiny(cache, "wait")  # the next run loads the rebuilt library, silently
    assert (run.returncode, run.stdout.strip(), run.stderr) == (0, "External", "")


@needs_cc
def test_railocp_run_survives_a_truncated_library(cache, tmp_path):
    """``railocp feedback --compile`` on the paper's test route, after its cached model
    was cut short: the run died with SIGBUS (exit status 135, no message); now it says
    so in one warning line, compiles the model again, and writes the same results."""
    env = {**os.environ, "RAIL_OCP_CACHE_DIR": str(cache), "PYTHONPATH": str(REPO)}
    cli = [sys.executable, "-m", "rail_ocp.cli", "feedback", "--compile", "--out"]
    first = subprocess.run([*cli, str(tmp_path / "a")], capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0, first.stderr
    # the model's library, and the one of its right-hand side with the guided yaw in closed form
    assert len(list(cache.glob("*.so"))) == 2
    (library,) = cache.glob("ode_with_brake_*.so")
    with open(library, "r+b") as fh:
        fh.truncate(library.stat().st_size // 2)
    run = subprocess.run([*cli, str(tmp_path / "b")], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, (run.returncode, run.stderr)  # not 135 (SIGBUS)
    (warning,) = [line for line in run.stderr.splitlines() if str(library) in line and "cannot" in line]
    assert warning == (
        f"cannot use {library} (its SHA-256 is not the one recorded when it was built: damaged or "
        "replaced); compiled it again"
    )
    assert (tmp_path / "b" / "feedback.csv").read_text() == (tmp_path / "a" / "feedback.csv").read_text()


@needs_cc
@pytest.mark.parametrize(
    ("owner", "mode", "reason"),
    [
        (4242, 0o700, "belongs to uid 4242, not to this user"),
        (None, 0o777, "is writable by other users (mode 777"),
        (None, 0o1777, "is writable by other users (mode 1777"),
        (None, 0o770, "is writable by other users (mode 770"),
    ],
    ids=["foreign-owner", "world-writable", "sticky-world-writable", "group-writable"],
)
def test_a_cache_others_can_write_is_refused(cache, monkeypatch, caplog, owner, mode, reason):
    if owner is not None:
        os.chown(cache, owner, -1)
    os.chmod(cache, mode)

    def no_load(name, path):
        raise AssertionError(f"{path} loaded from a cache that is not private")

    monkeypatch.setattr(ca, "external", no_load)
    with caplog.at_level(logging.WARNING, logger="rail_ocp.model.compiled"):
        tiny = _tiny()
        assert tiny.get() is None and tiny.get(background=True) is None
    (warning,) = _warnings(caplog)  # one line, once
    assert warning == f"not using the compiled-code cache: {cache} {reason}" + (
        f" (uid {os.geteuid()}); tiny is interpreted"
        if owner
        else "; it must be the user's own, e.g. mode 700); tiny is interpreted"
    )
    assert list(cache.iterdir()) == []  # nothing written


@needs_cc
@pytest.mark.parametrize("linked", [False, True], ids=["folder", "link-to-a-private-folder"])
def test_a_cache_inside_a_folder_others_can_change_is_refused(tmp_path, monkeypatch, caplog, linked):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)  # not sticky: another user could swap the cache for their own
    if linked:  # the link could be swapped, though the folder it names is private
        (tmp_path / "mine").mkdir(mode=0o700)
        (shared / "cache").symlink_to(tmp_path / "mine")
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(shared / "cache"))
    with caplog.at_level(logging.WARNING, logger="rail_ocp.model.compiled"):
        assert _tiny().get() is None
    assert _warnings(caplog) == [
        f"not using the compiled-code cache: {shared / 'cache'} is inside {shared}, which other users "
        "can change; tiny is interpreted"
    ]
    assert list((shared / "cache").iterdir()) == []


def test_a_new_cache_is_private(tmp_path, monkeypatch):
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(tmp_path / "new" / "cache"))
    monkeypatch.setenv("CC", "false")  # no library: only the folder is made
    _tiny().get()
    assert stat.S_IMODE(os.stat(tmp_path / "new" / "cache").st_mode) == 0o700


def _read_only_works() -> bool:
    probe = (
        subprocess.run(["unshare", "-m", "true"], capture_output=True) if shutil.which("unshare") else None
    )
    return probe is not None and probe.returncode == 0


@needs_cc
@pytest.mark.skipif(not _read_only_works(), reason="needs `unshare -m` (a private read-only mount)")
def test_read_only_cache_with_a_bad_library_falls_back(built, cache):
    """The cache on a read-only file system (a bind mount, in a mount namespace of the
    run's own): the damaged library can be neither used nor replaced; the run interprets
    the model with one warning line and exits 0."""
    library = built
    library.write_bytes(b"\x7fELF damaged")
    ro = f'mount --bind {cache} {cache} && mount -o remount,ro,bind {cache} {cache} && exec "$@"'
    run = _run_tiny(cache, "wait", prefix=["unshare", "-m", "sh", "-c", ro, "sh"])
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "None"
    (warning,) = run.stderr.strip().splitlines()
    assert warning.startswith(f"WARNING cannot use {library} (its SHA-256 is not the one recorded")
    assert "nor compile it again" in warning and "Read-only file system" in warning
    assert warning.endswith("tiny is interpreted")
    assert library.read_bytes() == b"\x7fELF damaged"  # (it was read-only indeed)


class _FakePopen:
    """A background build that is started and never runs: it stands for this process."""

    calls: ClassVar[list] = []

    def __init__(self, args, **kwargs):
        _FakePopen.calls.append(args)
        self.pid = os.getpid()


def _tag(pid: int | None = None) -> str:
    """How a lock names process ``pid`` (this one by default): host, pid and start time."""
    pid = os.getpid() if pid is None else pid
    host = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
    return f"{host}-{pid}-{psutil.Process(pid).create_time():.2f}"


def _dead_tag() -> str:
    child = subprocess.Popen(["sleep", "30"])
    tag = _tag(child.pid)
    child.kill()
    child.wait()
    return tag


@needs_cc
def test_a_lock_of_a_dead_build_is_taken_over_and_its_leftovers_removed(cache, monkeypatch, caplog):
    tiny = _tiny()
    library = _library(tiny, cache)
    dead = _dead_tag()
    lock = cache / f".{library.stem}.lock"
    lock.write_text(dead)  # a build killed a moment ago: its lock is young
    source = cache / f".{library.stem}.abc123.casadi"
    source.write_bytes(b"\0" * 1_000_000)
    build = cache / f".build-{dead}-x1y2z3"
    build.mkdir()
    (build / "tiny.c").write_text("/* half written */")
    monkeypatch.setattr(_FakePopen, "calls", [])
    monkeypatch.setattr(comp.subprocess, "Popen", _FakePopen)
    with caplog.at_level(logging.INFO, logger="rail_ocp.model.compiled"):
        assert tiny.get(background=True) is None
    assert len(_FakePopen.calls) == 1  # a new build was started at once
    assert "compiling tiny in the background" in caplog.text
    assert not source.exists() and not build.exists()
    assert lock.read_text() == _tag()  # names its (here: this) process
    # a lock of a live process holds: no second build
    assert _tiny().get(background=True) is None
    assert len(_FakePopen.calls) == 1
    assert lock.exists()


@needs_cc
def test_leftovers_of_a_killed_foreground_build_are_removed(cache):
    dead = _dead_tag()
    build = cache / f".build-{dead}-a1b2c3"
    build.mkdir()
    (build / "tiny.so").write_bytes(b"\0" * 100_000)
    orphan = cache / ".tiny_0123.q1w2e3.casadi"  # a background build's, without its lock
    orphan.write_bytes(b"\0" * 100_000)
    live = cache / f".build-{_tag()}-d4e5f6"  # this process's: kept
    live.mkdir()
    assert _tiny().get() is not None
    assert not build.exists() and not orphan.exists() and live.exists()


@needs_cc
def test_symbolic_links_in_the_cache_are_never_followed(cache, tmp_path, monkeypatch):
    """A library elsewhere linked under the library's name is not loaded; links planted
    at the temporary names of the old cache (the serialized function) and at the manifest
    are not written through."""
    elsewhere = tmp_path / "elsewhere"
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(elsewhere))
    assert _tiny().get() is not None
    outside = _library(_tiny(), elsewhere)
    outside_bytes = outside.read_bytes()
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(cache))
    library = _library(_tiny(), cache)
    library.symlink_to(outside)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (cache / f".{library.stem}.casadi").symlink_to(victim)
    (cache / "manifest.json").symlink_to(victim)
    loads = []
    external = ca.external
    monkeypatch.setattr(ca, "external", lambda *a: loads.append(a) or external(*a))
    with monkeypatch.context() as mp:
        mp.setattr(_FakePopen, "calls", [])
        mp.setattr(comp.subprocess, "Popen", _FakePopen)
        assert _tiny().get(background=True) is None
        for lock in cache.glob(".*.lock"):
            lock.unlink()  # the fake build ends
    assert _tiny().get() is not None  # built here, replacing the link
    assert not library.is_symlink() and library.is_file()
    assert all(Path(path).resolve().parent == cache.resolve() for _, path in loads)
    assert outside.read_bytes() == outside_bytes
    assert victim.read_text() == "precious"
    assert not (cache / "manifest.json").is_symlink()


@needs_cc
def test_a_planted_library_is_never_loaded(cache, tmp_path, monkeypatch, caplog):
    """A library put into the cache under the right name but not built there (no digest
    was recorded for it) is never loaded, even if it is a valid library."""
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(tmp_path / "other"))
    other = _tiny(scale=2.0)  # another function, compiled under the same name
    assert other.get() is not None
    planted = _library(other, tmp_path / "other").read_bytes()
    monkeypatch.setenv("RAIL_OCP_CACHE_DIR", str(cache))
    library = _library(_tiny(), cache)
    library.write_bytes(planted)
    loaded = []
    external = ca.external
    monkeypatch.setattr(ca, "external", lambda *a: loaded.append(Path(a[1]).read_bytes()) or external(*a))
    with caplog.at_level(logging.WARNING, logger="rail_ocp.model.compiled"):
        fast = _tiny().get()
    assert planted not in loaded
    (warning,) = _warnings(caplog)
    assert (
        warning == f"cannot use {library} (no digest of it was recorded when it was built); compiled it again"
    )
    np.testing.assert_array_equal(
        np.array(fast(*other.check_inputs)), np.array(_tiny().fun(*other.check_inputs))
    )


@needs_cc
def test_library_reaches_the_disk_before_its_rename(cache, monkeypatch):
    """The library's data, then the folder's entry, are synced to the disk (``fsync``)
    around its rename into place: after a power cut it is there whole or not at all."""
    events = []
    fsync, replace = os.fsync, os.replace

    def logged_fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        fsync(fd)

    def logged_replace(src, dst, **kw):
        events.append(("replace", str(dst)))
        replace(src, dst, **kw)

    monkeypatch.setattr(os, "fsync", logged_fsync)
    monkeypatch.setattr(os, "replace", logged_replace)
    tiny = _tiny()
    assert tiny.get() is not None
    library = str(_library(tiny, cache))
    renamed = events.index(("replace", library))
    synced = [
        i for i, (what, path) in enumerate(events) if what == "fsync" and path.endswith(Path(library).name)
    ]
    assert synced and synced[0] < renamed  # the file's data before its rename
    assert ("fsync", str(cache)) in events[renamed:]  # the folder after it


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
    assert [p.name for p in cache.iterdir() if p.name.startswith(".")] == [".guard"]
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
