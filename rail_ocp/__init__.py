"""rail_ocp: how a train must be driven over a route.

The pipeline, one sub-package per stage, each importing only those before it::

    errors, settings_validation, interrupt, io (atomic files, result sets, progress)
      ->  scenario (Train, Route: TOML, TTOBench, consists)
      ->  model (geometry, TrainModel in CasADi, compiled code, steady states, Solution)
      ->  reference (Eq. (18), speed limits)
      ->  simulate (forward, feedback IS, stability)
      ->  ocp (problems declared, one collocation NLP with Ipopt, windows: the exact inverse; compare)
      ->  reports (export tables, plots, paper reproduction, line report)
      ->  sweep (studies of many runs on Dask)
      ->  cli (typer)

See README.md for the command line.
"""

import os

# One BLAS thread unless the user chose otherwise, set before CasADi loads its OpenBLAS
# (with Ipopt's MUMPS, at the first NLP) and, if rail_ocp comes first, NumPy's. On 2 cores
# the second thread spins instead of sharing the factorisations: the class 232 with 40
# wagons on 4 km of CH_StGallen_Wil took 72.5 s of wall and 137 s of CPU time with the
# default threads, 64.8 s and 64.8 s with one; a Dask worker per core had two more threads
# each (docs/performance.md, "The eco run from a coarse grid, one BLAS thread").
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reference.profiles import ReferenceSettings
from rail_ocp.scenario import Route, ScenarioError, Train, load_route, load_train
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    simulate_feedback,
    simulate_forward,
)

__version__ = "0.1.0"

__all__ = [
    "FeedbackSettings",
    "IntegratorSettings",
    "ModelOptions",
    "ReferenceSettings",
    "Route",
    "ScenarioError",
    "Solution",
    "Train",
    "TrainModel",
    "load_route",
    "load_train",
    "simulate_feedback",
    "simulate_forward",
]
