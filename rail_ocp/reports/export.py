"""Export: solutions as tables (pandas) and summaries as JSON-ready dictionaries.

The command line writes these through :class:`rail_ocp.io.results.ResultSet`, which moves a
run's files into ``--out`` as one set.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from rail_ocp.io.files import clean_json
from rail_ocp.model.solution import Solution
from rail_ocp.simulate.integrate import full_scale
from rail_ocp.simulate.reach import reach

__all__ = ["column_name", "segment_summary", "solution_frame", "summary"]


def column_name(name: str) -> str:
    """A CSV-friendly name for a body or link (``loco.wheelset1`` -> ``loco_wheelset1``)."""
    return name.replace(".", "_").replace("-", "__")


def solution_frame(sol: Solution) -> pd.DataFrame:
    """One row per output time. The leading columns are those of the README; then every
    body's position, speed, yaw and plan position, and every link's force."""
    model = sol.model
    geo = model.geometry
    train = model.train
    ref = model.ref
    out = sol.outputs
    positions = sol.positions_m
    x, y = geo.xy_at(positions)
    sl = model.slices()
    cols: dict[str, np.ndarray] = {
        "time_s": sol.time_s,
        "position_m": sol.position_m,
        "speed_mps": sol.speed_mps,
    }
    if sol.reference_speed_mps is not None:
        cols["reference_speed_mps"] = sol.reference_speed_mps
    cols["voltage_V"] = sol.voltage_V
    cols["current_A"] = model.motor_counts @ sol.currents_A
    cols["tractive_force_N"] = sol.tractive_force_N
    if sol.brake_N is not None:
        cols["brake_force_N"] = sol.brake_N
    cols["x_m"] = x[ref]
    cols["y_m"] = y[ref]
    yaw = sol.states[sl["psi"]] if "psi" in sl else geo.heading_at(positions)  # no yaw states: track heading
    cols["yaw_rad"] = yaw[ref]
    cols["power_W"] = out["power_W"].ravel()
    cols["resistance_N"] = out["resistance_N"].ravel()
    cols["gravity_force_N"] = out["gravity_force_N"].ravel()
    cols["curving_resistance_N"] = out["curving_resistance_N"].ravel()
    for m, motor in enumerate(train.motors):
        cols[f"{column_name(motor.name)}_current_A"] = sol.currents_A[m]
    for j, body in enumerate(train.bodies):
        name = column_name(body.name)
        cols[f"{name}_position_m"] = positions[j]
        cols[f"{name}_speed_mps"] = sol.speeds_mps[j]
        cols[f"{name}_x_m"] = x[j]
        cols[f"{name}_y_m"] = y[j]
        cols[f"{name}_yaw_rad"] = yaw[j]
    for k, link in enumerate(train.links):
        prefix = "" if link.kind == "coupler" else "link_"
        cols[f"{prefix}{column_name(link.name)}_force_N"] = out["link_forces_N"][k]
    return pd.DataFrame(cols)


def summary(sol: Solution) -> dict[str, Any]:
    """Journey time, energy, steady values per section, the curve's speed dip, and where the
    reference was out of the train's reach (:func:`~rail_ocp.simulate.reach.reach`)."""
    model = sol.model
    route = model.route
    sections = []
    for (name, start, end), steady in zip(route.sections, sol.section_steady(), strict=True):
        row: dict[str, Any] = {"section": name, "start_m": start, "end_m": end}
        if steady is not None:
            row |= {
                "steady_speed_mps": steady.speed_mps,
                "steady_voltage_V": steady.voltage_V,
                "steady_tractive_force_N": steady.tractive_force_N,
            }
        sections.append(row)
    dip = None
    starts = {pos: (k0, k1) for pos, k0, k1 in route.curvatures}
    ends = [pos for pos, _, _ in route.curvatures[1:]] + [route.length_m]
    spans = {pos: end for (pos, _, _), end in zip(route.curvatures, ends, strict=True)}
    curved = [
        (a, b) for _, a, b in route.sections if any(starts.get(a, (0, 0))) and spans.get(a, 0) >= b - 1e-9
    ]
    if curved:
        a, b = curved[0]
        front, rear = sol.positions_m.max(axis=0), sol.positions_m.min(axis=0)
        inside = (front >= a) & (rear <= b)
        if inside.any():
            dip = float(sol.speed_mps[inside].min())
    out = {
        "method": sol.method,
        "route": route.name,
        "train": model.train.name,
        "journey_time_s": sol.journey_time_s,
        "energy_J": sol.energy_J,
        "max_speed_mps": float(sol.speed_mps.max()),
        "max_voltage_V": float(sol.voltage_V.max()),
        "min_voltage_V": float(sol.voltage_V.min()),
        "curve_min_speed_mps": dip,
        "max_coupler_force_N": _max_coupler_force(sol),
        "sections": sections,
    }
    if full_scale(model):
        out["segments"] = segment_summary(sol)
    reached = reach(sol)
    if reached is not None:
        out["reach"] = reached.as_dict()
    out |= {k: v for k, v in sol.info.items() if not isinstance(v, np.ndarray)}
    return clean_json(out)


def segment_summary(sol: Solution) -> list[dict[str, Any]]:
    """A real line's run per speed-limit segment, in the units of the railway.

    Each row covers the stretch of one speed limit, by the locomotive carbody's position:
    its start and end [km], the limit, the mean (distance over time) and top speeds [km/h],
    the time spent there [s], the energy drawn there [kWh] (the integral of the track power,
    as :attr:`Solution.energy_J`), and the largest tractive and brake forces [kN].
    """
    route = sol.model.route
    limits = list(route.speed_limits_mps)
    ends = [pos for pos, _ in limits[1:]] + [route.length_m]
    t, s = sol.time_s, sol.position_m
    keep = t <= sol.journey_time_s
    t, s = t[keep], s[keep]
    power = sol.outputs["power_W"].ravel()[keep]
    traction = sol.tractive_force_N[keep]
    brake = None if sol.brake_N is None else sol.brake_N[keep]
    rows = []
    for (start, limit), end in zip(limits, ends, strict=True):
        inside = (s >= start) & (s < end)
        if inside.sum() < 2:
            continue
        ti, si = t[inside], s[inside]
        duration = float(ti[-1] - ti[0])
        rows.append(
            {
                "start_km": start / 1e3,
                "end_km": end / 1e3,
                "speed_limit_kmh": limit * 3.6,
                "mean_speed_kmh": float(si[-1] - si[0]) / duration * 3.6 if duration > 0 else 0.0,
                "max_speed_kmh": float(sol.speed_mps[keep][inside].max()) * 3.6,
                "time_s": duration,
                "energy_kWh": float(np.trapezoid(power[inside], ti)) / 3.6e6,
                "max_tractive_force_kN": float(traction[inside].max()) / 1e3,
                "max_brake_force_kN": None if brake is None else float(brake[inside].max()) / 1e3,
            }
        )
    return rows


def _max_coupler_force(sol: Solution) -> float | None:
    idx = [k for k, link in enumerate(sol.model.train.links) if link.kind == "coupler"]
    if not idx:
        return None
    return float(np.abs(sol.outputs["link_forces_N"][idx]).max())
