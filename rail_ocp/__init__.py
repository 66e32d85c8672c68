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
