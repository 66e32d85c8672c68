"""Stage 4, simulation: forward runs and the paper's feedback inverse simulation with CVODES.

* :mod:`~rail_ocp.simulate.integrate`: forward, feedback IS and voltage-history runs.
* :mod:`~rail_ocp.simulate.stability`: the feedback loop's linearisation and limit cycles.
* :mod:`~rail_ocp.simulate.reach`: where a trajectory could not follow its reference, and why.
"""

from rail_ocp.simulate.integrate import (
    DivergedError,
    FeedbackSettings,
    IntegratorSettings,
    SimulationError,
    simulate_feedback,
    simulate_forward,
    simulate_voltage_history,
)

__all__ = [
    "DivergedError",
    "FeedbackSettings",
    "IntegratorSettings",
    "SimulationError",
    "simulate_feedback",
    "simulate_forward",
    "simulate_voltage_history",
]
