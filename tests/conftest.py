"""Shared fixtures: the paper's train on the paper's test route, one forward and one
feedback simulation of it (each takes ~0.2 s), and one exact inverse (~3 s), computed once
per test session."""

from __future__ import annotations

import pytest

from rail_ocp import (
    FeedbackSettings,
    TrainModel,
    load_route,
    load_train,
    simulate_feedback,
    simulate_forward,
)
from rail_ocp.ocp.inverse import solve_inverse

# The two runs of the paper (§2.4, §2.5, §3): 5.6 V forward, and feedback with K = 500.
FORWARD_VOLTAGE_V = 5.6
FEEDBACK_GAIN_V_PER_MPS = 500.0


@pytest.fixture(scope="session", autouse=True)
def compiled_code_cache(tmp_path_factory):
    """Compiled models (rail_ocp.model.compiled) go to a directory of this session, not to the
    user's cache: every session starts cold, as on a fresh machine. Runs wait for the
    compiler instead of leaving it working in the background (the default outside the
    tests), so that no compiler outlives the session and every run is the same."""
    mp = pytest.MonkeyPatch()
    mp.setenv("RAIL_OCP_CACHE_DIR", str(tmp_path_factory.mktemp("compiled")))
    mp.setenv("RAIL_OCP_COMPILE", "wait")
    yield
    mp.undo()


@pytest.fixture(scope="module")
def dask_client():
    """A real local Dask cluster of two worker processes (one thread each), per test module."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    with cluster, distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="session")
def train():
    """The BR232 locomotive + loaded Gondola wagon of the paper."""
    return load_train("br232_gondola")


@pytest.fixture(scope="session")
def route():
    """The seven-section test route of the paper (§2.4)."""
    return load_route("test")


@pytest.fixture(scope="session")
def model(train, route):
    """The symbolic multi-body model of the train on the test route."""
    return TrainModel(train, route)


@pytest.fixture(scope="session")
def forward_sol(model):
    """Forward simulation at a constant 5.6 V (paper Figs. 4-6)."""
    return simulate_forward(model, FORWARD_VOLTAGE_V)


@pytest.fixture(scope="session")
def feedback_sol(model):
    """Feedback inverse simulation V = K (v_ref - v), K = 500 (paper Figs. 7-10)."""
    return simulate_feedback(model, FeedbackSettings(gain_V_per_mps=FEEDBACK_GAIN_V_PER_MPS))


@pytest.fixture(scope="session")
def inverse_result(model, feedback_sol):
    """The exact inverse on the test route with the default transcription (Radau
    collocation, h = 0.05 s, degree 3, piecewise-constant voltage; Ipopt to tol 1e-8),
    warm-started from the K = 500 feedback run, and its round trip through CVODES (~3 s)."""
    return solve_inverse(model, warm_start=feedback_sol)
