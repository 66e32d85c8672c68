"""Energy-optimal driving of a timetabled journey: one eco problem per leg (issue #17).

The legs come from :func:`rail_ocp.ocp.timetable.plan_legs`; each is solved by
:func:`rail_ocp.ocp.eco.solve_eco` on the journey's track cut to the leg (the front from
the departure stop to the arrival stop, at rest at both), with the leg's passing points
as events (time window and speed bounds where the front passes) and its arrival window.
The departure of each leg waits for the previous arrival and the dwell
(:func:`~rail_ocp.ocp.timetable.departure_time_s`). The trajectory of the journey is the
legs' round trips one after the other, with a row at rest at each station's departure.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp.eco import EcoResult, EcoSettings, solve_eco
from rail_ocp.ocp.timetable import Leg, PassingPoint, check_reachable, departure_time_s, plan_legs
from rail_ocp.scenario.types import Journey, Train
from rail_ocp.simulate.integrate import IntegratorSettings

__all__ = ["JourneyResult", "leg_model", "solve_journey"]

log = logging.getLogger(__name__)


@dataclass
class JourneyResult:
    """The legs' optima, the journey's table (``eco.csv``) and its summary."""

    legs: list[EcoResult]
    frame: Any
    summary: dict[str, Any]


def leg_model(train: Train, journey: Journey, leg: Leg, options: ModelOptions) -> TrainModel:
    """The train on the journey's track, from the leg's departure to its arrival (front)."""
    length_m = float(sum(v.length_m for v in train.vehicles))
    route = journey.route
    start = route.start_rear_position_m if leg.start_m is None else leg.start_m - length_m
    if start < 0.0:
        raise SettingsError(
            f"{journey.name}: the train ({length_m:.0f} m) does not fit behind the stop at {leg.start_m:.6g} m"
        )
    cut = replace(route, start_rear_position_m=start, finish_position_m=leg.finish_m, finish_body="front")
    return TrainModel(train, cut, options)


def _shifted(leg: Leg, departure_s: float) -> tuple[tuple[PassingPoint, ...], tuple[float, float]]:
    """The leg's passing points and arrival window in the leg's own time (from its departure)."""
    passing = tuple(
        replace(p, time_window_s=(p.time_window_s[0] - departure_s, p.time_window_s[1] - departure_s))
        for p in leg.passing
    )
    lo, hi = leg.arrival_window_s
    return passing, (lo - departure_s, hi - departure_s)


def solve_journey(
    train: Train,
    journey: Journey,
    settings: EcoSettings,
    options: ModelOptions | None = None,
    min_dwell_s: float = 0.0,
    output: IntegratorSettings | None = None,
) -> JourneyResult:
    """The energy-optimal run of every leg of ``journey``, in order.

    Parameters
    ----------
    train
        The train (a TTOBench train, or a consist at any fidelity).
    journey
        The timetable, with its track.
    settings
        The eco grid and solver.
    options
        The model's options (default: no yaw states).
    min_dwell_s
        The shortest stand at each intermediate station.
    output
        The round trips' integrator settings.
    """
    import pandas as pd

    options = ModelOptions(yaw=False) if options is None else options
    legs = plan_legs(journey, min_dwell_s)
    top = np.inf if train.limits is None else train.limits.speed_max_mps
    check_reachable(journey, top)
    results: list[EcoResult] = []
    frames, rows = [], []
    arrival: float | None = None
    for n, leg in enumerate(legs):
        depart = departure_time_s(leg, arrival)
        passing, (earliest, latest) = _shifted(leg, depart)
        model = leg_model(train, journey, leg, options)
        log.info("%s leg %d: %.6g m to %.6g m, departing at %.1f s", journey.name, n + 1,
                 model.route.start_rear_position_m, leg.finish_m, depart)  # fmt: skip
        res = solve_eco(
            model,
            settings,
            trip_time_s=latest,
            output=output,
            passing=passing,
            earliest_arrival_s=max(earliest, 0.0) if np.isfinite(earliest) else None,
        )
        results.append(res)
        frame = res.frame.copy()
        frame["time_s"] += depart
        if frames:
            frame["energy_kWh"] += frames[-1]["energy_kWh"].iloc[-1]
        frame.insert(0, "leg", n + 1)
        frames.append(frame)
        s = res.summary
        arrival = depart + s["trip_time_s"]
        rows.append(
            {
                "leg": n + 1,
                "from_m": None if leg.start_m is None else leg.start_m,
                "to_m": leg.finish_m,
                "departure_s": depart,
                "arrival_s": arrival,
                "arrival_window_s": list(leg.arrival_window_s),
                "coupled_to_previous": leg.coupled,
                "energy_kWh": s["energy_kWh"],
                "regenerated_kWh": s["regenerated_kWh"],
                "ipopt_status": s["ipopt_status"],
                "ipopt_iterations": s["ipopt_iterations"],
                "roundtrip": s["roundtrip"],
            }
        )
    frame = pd.concat(frames, ignore_index=True)
    summary = {
        "journey": journey.name,
        "route": journey.route.name,
        "train": train.name,
        "energy_kWh": float(sum(r["energy_kWh"] for r in rows)),
        "regenerated_kWh": float(sum(r["regenerated_kWh"] for r in rows)),
        "trip_time_s": float(arrival or 0.0),
        "ipopt_iterations": int(sum(r["ipopt_iterations"] for r in rows)),
        "build_time_s": float(sum(r.summary["build_time_s"] for r in results)),
        "solve_time_s": float(sum(r.summary["solve_time_s"] for r in results)),
        "min_dwell_s": float(min_dwell_s),
        "legs": rows,
    }
    return JourneyResult(results, frame, summary)
