"""Feedback IS against the exact inverse, and the feedback's convergence in the gain.

Pipeline position: simulate (feedback) + inverse -> **compare** -> export / plots.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from rail_ocp.io.progress import report as report_progress
from rail_ocp.model.solution import Solution
from rail_ocp.model.steady import inverse_steady
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.inverse import CollocationSettings, InverseResult, IpoptSettings, solve_inverse
from rail_ocp.reference.profiles import ReferenceSettings
from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings, simulate_feedback
from rail_ocp.simulate.stability import critical_gain, detect_limit_cycle

__all__ = ["PAPER", "Comparison", "compare", "compare_frame", "fit_slope", "sweep_gain"]

log = logging.getLogger(__name__)

#: Figures the paper reports (§3), by section, for the feedback IS at K = 500.
PAPER = {
    "feedback_voltage_V": {"flat1": 5.6, "incline": 6.07, "flat2": 5.6, "descent": 5.12, "flat3": 5.6},
    "journey_time_difference_s": 2.0,
}


@dataclass
class Comparison:
    """The two answers on one scenario and the figures that set them side by side."""

    feedback: Solution
    inverse: InverseResult
    sections: list[dict[str, Any]]
    summary: dict[str, Any]


def _after(sol: Solution, t_s: float) -> np.ndarray:
    return sol.time_s > t_s


def compare(
    model: TrainModel,
    feedback: FeedbackSettings | None = None,
    collocation: CollocationSettings | None = None,
    ipopt: IpoptSettings | None = None,
    output: IntegratorSettings | None = None,
    transient_s: float = 2.0,
    p: np.ndarray | None = None,
) -> Comparison:
    """Run feedback IS and the exact inverse on one scenario and compare them.

    Parameters
    ----------
    transient_s
        Voltage differences and tracking errors are taken after this time, when the
        start transient of Eq. (18) (time constant 1/sigma) is over.
    p
        The model's parameter vector (default ``model.p0``), the same for both runs.
    """
    feedback = feedback or FeedbackSettings()
    output = output or IntegratorSettings()
    fb = simulate_feedback(model, feedback, p=p, settings=output)
    inv = solve_inverse(model, feedback.reference, collocation, ipopt, p=p, output=output)
    ex = inv.roundtrip

    # Compare at the feedback's output times, within both journeys (the grids may differ).
    both = fb.time_s <= min(fb.time_s[-1], ex.time_s[-1])
    dv = fb.voltage_V[both] - _at(ex, ex.voltage_V, fb.time_s[both])
    late = fb.time_s[both] > transient_s
    sections = []
    for steady_fb, steady_ex, (name, _, _) in zip(
        fb.section_steady(), ex.section_steady(), model.route.sections, strict=True
    ):
        row: dict[str, Any] = {"section": name}
        if steady_fb is not None and steady_ex is not None:
            row |= {
                "feedback_voltage_V": steady_fb.voltage_V,
                "inverse_voltage_V": steady_ex.voltage_V,
                "voltage_difference_V": steady_fb.voltage_V - steady_ex.voltage_V,
                "feedback_speed_mps": steady_fb.speed_mps,
                "inverse_speed_mps": steady_ex.speed_mps,
            }
        if name in PAPER["feedback_voltage_V"]:
            row["paper_voltage_V"] = PAPER["feedback_voltage_V"][name]
        sections.append(row)

    def tracking(sol: Solution) -> dict[str, float]:
        err = (sol.speed_mps - sol.reference_speed_mps)[_after(sol, transient_s)]
        return {"rms_mps": float(np.sqrt(np.mean(err**2))), "max_mps": float(np.abs(err).max())}

    summary = {
        "route": model.route.name,
        "train": model.train.name,
        "gain_V_per_mps": feedback.gain_V_per_mps,
        "transient_s": transient_s,
        "voltage_difference_rms_V": float(np.sqrt(np.mean(dv[late] ** 2))),
        "voltage_difference_max_V": float(np.abs(dv[late]).max()),
        "feedback_tracking": tracking(fb),
        "inverse_tracking": tracking(ex),
        "feedback_energy_J": fb.energy_J,
        "inverse_energy_J": ex.energy_J,
        "feedback_journey_time_s": fb.journey_time_s,
        "inverse_journey_time_s": ex.journey_time_s,
        "journey_time_difference_s": fb.journey_time_s - ex.journey_time_s,
        "paper_journey_time_difference_s": PAPER["journey_time_difference_s"],
        "inverse_stats": inv.stats,
        "sections": sections,
    }
    return Comparison(fb, inv, sections, summary)


def _at(sol: Solution, series: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """A solution's series at times ``t_s``; NaN after its last output."""
    out = np.interp(t_s, sol.time_s, series)
    out[t_s > sol.time_s[-1] + 1e-12] = np.nan
    return out


def compare_frame(cmp: Comparison) -> pd.DataFrame:
    """Both histories on the finer of the two output grids, to the later finish; a
    method's columns are empty after its own finish."""
    fb, ex = cmp.feedback, cmp.inverse.roundtrip
    dt = min(np.diff(fb.time_s).min(), np.diff(ex.time_s).min())
    t_end = max(fb.time_s[-1], ex.time_s[-1])
    t = dt * np.arange(int(np.floor(t_end / dt + 1e-9)) + 1)
    ref = fb if fb.time_s[-1] >= ex.time_s[-1] else ex
    return pd.DataFrame(
        {
            "time_s": t,
            "reference_speed_mps": np.interp(t, ref.time_s, ref.reference_speed_mps),
            "feedback_voltage_V": _at(fb, fb.voltage_V, t),
            "inverse_voltage_V": _at(ex, ex.voltage_V, t),
            "feedback_speed_mps": _at(fb, fb.speed_mps, t),
            "inverse_speed_mps": _at(ex, ex.speed_mps, t),
            "feedback_tractive_force_N": _at(fb, fb.tractive_force_N, t),
            "inverse_tractive_force_N": _at(ex, ex.tractive_force_N, t),
        }
    )


def fit_slope(gains: np.ndarray, errors: np.ndarray) -> float:
    """Least-squares slope of log(error) against log(gain)."""
    return float(np.polyfit(np.log(gains), np.log(errors), 1)[0])


def sweep_gain(
    model: TrainModel,
    gains: list[float],
    reference: ReferenceSettings | None = None,
    section: str | None = None,
    output: IntegratorSettings | None = None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Feedback IS at each gain: the steady-voltage error against the exact inverse.

    The exact steady voltage on each section follows in closed form from the force
    balance at the desired speed (:func:`rail_ocp.model.steady.inverse_steady`). Each gain is
    marked stable or unstable by the linearised loop (:mod:`rail_ocp.simulate.stability`) and by
    what the simulation did: a saturated limit cycle is reported, never averaged.
    """
    reference = reference or ReferenceSettings()
    output = output or IntegratorSettings()
    first = next(name for name, _, _ in model.route.sections)
    section = section or first
    v_des = reference.desired_speed_mps or reference.limit_fraction * model.route.min_speed_limit_mps
    k_crit = critical_gain(model, v_des, section)
    k_crit_qs = critical_gain(model, v_des, section, quasi_steady_current=True)
    rows = []
    for k, gain in enumerate(gains, start=1):
        fb = simulate_feedback(
            model, replace(FeedbackSettings(gain_V_per_mps=gain), reference=reference), settings=output
        )
        cycle = detect_limit_cycle(fb)
        linear_stable = k_crit is None or gain < k_crit
        for steady, (name, a, b) in zip(fb.section_steady(), model.route.sections, strict=True):
            if steady is None:
                continue
            grad = float(model.geometry.gradient_at([0.5 * (a + b)])[0])
            exact = inverse_steady(model.train, v_des, grad)
            valid = linear_stable and not cycle.detected
            rows.append(
                {
                    "gain_V_per_mps": gain,
                    "section": name,
                    "stable": valid,
                    "limit_cycle": cycle.detected,
                    "feedback_voltage_V": steady.voltage_V if valid else math.nan,
                    "exact_voltage_V": exact.voltage_V,
                    "voltage_error_V": abs(steady.voltage_V - exact.voltage_V) if valid else math.nan,
                    "speed_error_mps": abs(steady.speed_mps - v_des) if valid else math.nan,
                }
            )
        log.info(
            "K = %g: %s",
            gain,
            "limit cycle" if cycle.detected else ("stable" if linear_stable else "unstable"),
        )
        report_progress(k, len(gains), "gain sweep", f"K = {gain:g}")
    frame = pd.DataFrame(rows)
    ok = frame[frame["stable"] & (frame["section"] == section)]
    slope = (
        fit_slope(ok["gain_V_per_mps"].to_numpy(), ok["voltage_error_V"].to_numpy()) if len(ok) >= 2 else None
    )
    summary = {
        "section": section,
        "desired_speed_mps": v_des,
        "critical_gain_V_per_mps": k_crit,
        "critical_gain_quasi_steady_current_V_per_mps": k_crit_qs,
        "fitted_slope": slope,
        "gains": list(gains),
    }
    return frame, summary
