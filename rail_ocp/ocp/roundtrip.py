"""The round trip: the NLP's controls re-simulated by the integrator, its own step.

The NLP's trajectory satisfies the collocation equations only at the collocation points;
integrating the model (with yaw, if it has it) under the NLP's voltage and brake histories
checks it. The two trajectories are both results: the CLI writes the NLP's as
``inverse_nlp.csv`` beside the re-simulation's ``inverse.csv``.
"""

from __future__ import annotations

import numpy as np

from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.reference.profiles import Reference
from rail_ocp.simulate.integrate import IntegratorSettings, simulate_voltage_history

__all__ = ["nlp_tracking_norms", "round_trip", "roundtrip_tracking_norms"]


def round_trip(
    model: TrainModel,
    nlp: Solution,
    voltage_V: np.ndarray,
    brake_N: np.ndarray | None,
    voltage_profile: str,
    ref: Reference,
    settings: IntegratorSettings,
) -> Solution:
    """Simulate ``model`` under the NLP's controls on the NLP's interval ends.

    Parameters
    ----------
    model
        The model to integrate (with yaw states if it has them).
    nlp
        The NLP's trajectory (its times are the interval ends).
    voltage_V, brake_N
        The NLP's controls: one per interval (piecewise constant) or one per interval end
        (continuous), and the brake per interval.
    voltage_profile
        ``"piecewise_constant"`` or ``"continuous"``.
    ref
        The reference the NLP tracked (recorded along the round trip).
    settings
        The output grid and tolerances.
    """
    out = simulate_voltage_history(
        model, nlp.time_s, voltage_V, voltage_profile, p=nlp.p, settings=settings, brake_N=brake_N
    )
    out.method = "inverse"
    out.reference_speed_mps = ref.speed_along(out.time_s, out.positions_m[model.train.front_index])
    return out


def nlp_tracking_norms(nlp: Solution, finish_time_s: float) -> dict[str, float]:
    """The NLP's tracking error up to the finish."""
    keep = nlp.time_s <= finish_time_s
    err = nlp.speed_mps[keep] - nlp.reference_speed_mps[keep]
    after = nlp.time_s[keep] > 1.0
    return {
        "tracking_rms_mps": float(np.sqrt(np.mean(err**2))),
        "tracking_max_mps": float(np.abs(err).max()),
        "tracking_max_after_1s_mps": float(np.abs(err[after]).max()),
    }


def roundtrip_tracking_norms(nlp: Solution, roundtrip: Solution) -> dict[str, float]:
    """The round trip's tracking error, and its disagreement with the NLP."""
    keep = nlp.time_s <= roundtrip.journey_time_s
    rt_speed = np.interp(nlp.time_s[keep], roundtrip.time_s, roundtrip.speed_mps)
    err = roundtrip.speed_mps - roundtrip.reference_speed_mps
    return {
        "roundtrip_tracking_rms_mps": float(np.sqrt(np.mean(err**2))),
        "roundtrip_tracking_max_after_1s_mps": float(np.abs(err[roundtrip.time_s > 1.0]).max()),
        "roundtrip_speed_difference_max_mps": float(np.abs(rt_speed - nlp.speed_mps[keep]).max()),
    }
