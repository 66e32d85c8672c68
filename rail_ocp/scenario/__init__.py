"""Stage 1, scenarios: trains and routes as plain data, loaded from TOML or TTOBench JSON.

* :mod:`~rail_ocp.scenario.types`: the frozen dataclasses every later stage reads.
* :mod:`~rail_ocp.scenario.schema`: the files' shapes as pydantic models.
* :mod:`~rail_ocp.scenario.loader`: TOML trains and routes, validated into those types.
* :mod:`~rail_ocp.scenario.names`: safe names and "did you mean" suggestions.
* :mod:`~rail_ocp.scenario.ttobench`: TTOBench tracks as routes, and back.
* :mod:`~rail_ocp.scenario.ttobench_train`: TTOBench trains as point-fidelity trains.
* :mod:`~rail_ocp.scenario.journey`: TTOBench journeys (timing points) as :class:`Journey`.
* :mod:`~rail_ocp.scenario.ttobench_schema`: the TTOBench v1.5 files' shapes.
* :mod:`~rail_ocp.scenario.consist`: generated consists (wagon count, load, fidelity).
* :mod:`~rail_ocp.scenario.shipped`: where the shipped scenarios live.
"""

from rail_ocp.scenario.loader import check_journey, load_route, load_train, parse_route, parse_train
from rail_ocp.scenario.shipped import known_routes, known_trains, scenario_dir
from rail_ocp.scenario.types import Body, Journey, Link, Motor, Route, ScenarioError, Train, Vehicle

__all__ = [
    "Body",
    "Journey",
    "Link",
    "Motor",
    "Route",
    "ScenarioError",
    "Train",
    "Vehicle",
    "check_journey",
    "known_routes",
    "known_trains",
    "load_route",
    "load_train",
    "parse_route",
    "parse_train",
    "scenario_dir",
]
