"""Reach: where a trajectory could not follow its reference, and what limited it.

Pipeline position: any :class:`~rail_ocp.model.solution.Solution` with a reference speed
(feedback IS, the exact inverse and its round trip) -> **reach** -> summary.

A sample is out of reach when the tracking error exceeds a tolerance while a limit of the
train binds in the direction that would close it: behind the reference at the top voltage,
the current limit or the power limit; ahead of it at the full brake force (or, without
brakes, at the lowest voltage). A stall is the train at rest (or rolling back) away from
the start and the finish while the reference asks it to move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rail_ocp.model.solution import Solution

__all__ = ["Reach", "Stall", "reach"]

_TOLERANCE_FRACTION = 0.02  # of the desired speed: the default tracking tolerance
_BIND_FRACTION = 0.01  # a limit binds within this share of itself (or of the voltage range)
_STALL_FRACTION = 0.01  # of the desired speed: slower than this is standing
_TRACTION = ("power", "current", "voltage")  # most specific first
_BRAKING = ("brake", "voltage_min")


@dataclass(frozen=True)
class Stall:
    """The train standing (or rolling back) where the reference asks it to move."""

    position_m: float
    time_s: float
    cause: str


@dataclass(frozen=True)
class Reach:
    """Where and why a trajectory could not follow its reference.

    Attributes
    ----------
    tolerance_mps
        Tracking errors up to this are followed.
    out_of_reach_share
        Share of the journey time out of reach (error above the tolerance, a limit binding).
    limit_shares
        That share by the limit that bound: ``voltage``, ``current``, ``power`` (behind the
        reference), ``brake``, ``voltage_min`` (ahead of it).
    ranges_m
        Chainage ranges of the reference body out of reach, ``(start_m, end_m, limit)``,
        in the order driven, with the limit that bound longest in each.
    max_error_mps
        Largest tracking error ``|v_ref - v|`` over the journey.
    stall
        The first stall, if the train stood where it should have moved.
    """

    tolerance_mps: float
    out_of_reach_share: float
    limit_shares: dict[str, float]
    ranges_m: list[tuple[float, float, str]]
    max_error_mps: float
    stall: Stall | None = None
    full_scale: bool = field(default=False, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form for the summary, with :meth:`line` under ``"line"``."""
        return {
            "tolerance_mps": self.tolerance_mps,
            "out_of_reach_share": self.out_of_reach_share,
            "limit_shares": dict(self.limit_shares),
            "ranges_m": [{"start_m": a, "end_m": b, "limit": lim} for a, b, lim in self.ranges_m],
            "max_error_mps": self.max_error_mps,
            "stall": None
            if self.stall is None
            else {
                "position_m": self.stall.position_m,
                "time_s": self.stall.time_s,
                "cause": self.stall.cause,
            },
            "line": self.line(),
        }

    def line(self, max_ranges: int = 5) -> str:
        """One line for the console: what was out of reach, where, and why."""
        if self.out_of_reach_share == 0.0 and self.stall is None:
            return (
                f"reach: no limit of the train kept it off the reference (largest error "
                f"{self.max_error_mps:.3g} m/s, tolerance {self.tolerance_mps:.3g} m/s)"
            )
        parts = []
        if self.out_of_reach_share > 0.0:
            limits = ", ".join(
                f"{name} {100 * share:.1f} %" for name, share in self.limit_shares.items() if share > 0
            )
            where = ", ".join(_span(a, b, self.full_scale) for a, b, _ in self.ranges_m[:max_ranges])
            more = len(self.ranges_m) - max_ranges
            parts.append(
                f"the reference was out of reach {100 * self.out_of_reach_share:.1f} % of the journey "
                f"(error above {self.tolerance_mps:.3g} m/s at a limit: {limits}) at {where}"
                + (f" and {more} more ranges" if more > 0 else "")
            )
        if self.stall is not None:
            parts.append(
                f"the train stalled at {_position(self.stall.position_m, self.full_scale)} "
                f"(t = {self.stall.time_s:.1f} s): {self.stall.cause}"
            )
        return "reach: " + "; ".join(parts)


def _position(s_m: float, full_scale: bool) -> str:
    return f"{s_m / 1000:.2f} km" if full_scale else f"{s_m:.2f} m"


def _span(a_m: float, b_m: float, full_scale: bool) -> str:
    if full_scale:
        return f"{a_m / 1000:.2f}-{b_m / 1000:.2f} km"
    return f"{a_m:.2f}-{b_m:.2f} m"


def _binding(sol: Solution) -> dict[str, np.ndarray]:
    """Per sample, whether each limit of the train binds."""
    train = sol.model.train
    n = sol.time_s.size
    span = max(train.voltage_max_V - train.voltage_min_V, 1e-300)
    out = {
        "voltage": sol.voltage_V >= train.voltage_max_V - _BIND_FRACTION * span,
        "voltage_min": sol.voltage_V <= train.voltage_min_V + _BIND_FRACTION * span,
        "current": np.zeros(n, dtype=bool),
        "power": np.zeros(n, dtype=bool),
        "brake": np.zeros(n, dtype=bool),
    }
    if train.current_max_A is not None and train.motors:
        out["current"] = np.abs(sol.currents_A).max(axis=0) >= (1 - _BIND_FRACTION) * train.current_max_A
    if train.power_max_W is not None:
        out["power"] = sol.outputs["power_W"].ravel() >= (1 - _BIND_FRACTION) * train.power_max_W
    if sol.brake_N is not None and train.brake_max_force_N > 0:
        out["brake"] = sol.brake_N >= (1 - _BIND_FRACTION) * train.brake_max_force_N
    if train.brake_max_force_N > 0:
        # with brakes, the lowest voltage alone does not bind: the brakes take over
        out["voltage_min"] = out["voltage_min"] & out["brake"]
    return out


def _label(binding: dict[str, np.ndarray], behind: np.ndarray, ahead: np.ndarray) -> np.ndarray:
    """The limit that keeps each sample off its reference, ``""`` where none does."""
    label = np.full(behind.size, "", dtype=object)
    for name in reversed(_TRACTION):  # the most specific is written last and wins
        label[behind & binding[name]] = name
    for name in reversed(_BRAKING):
        label[ahead & binding[name]] = name
    return label


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of the true stretches of a boolean array."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def reach(sol: Solution, tolerance_mps: float | None = None) -> Reach | None:
    """Which share of the journey the reference was out of reach, where, and why.

    Parameters
    ----------
    sol
        A trajectory with a reference speed (``None`` is returned without one).
    tolerance_mps
        Tracking errors up to this count as followed; ``None`` takes 2 % of the desired
        speed (``sol.info["desired_speed_mps"]``, else the reference's highest value).

    Returns
    -------
    Reach or None
        The analysis up to the journey time.
    """
    if sol.reference_speed_mps is None or sol.time_s.size < 2:
        return None
    model = sol.model
    keep = sol.time_s <= sol.journey_time_s + 1e-9
    t = sol.time_s[keep]
    v = sol.speed_mps[keep]
    v_ref = np.asarray(sol.reference_speed_mps)[keep]
    pos = sol.position_m[keep]
    desired = sol.info.get("desired_speed_mps") or float(np.max(v_ref))
    tol = tolerance_mps if tolerance_mps is not None else _TOLERANCE_FRACTION * desired
    err = v_ref - v
    binding = {name: mask[keep] for name, mask in _binding(sol).items()}
    label = _label(binding, err > tol, err < -tol)
    out = label != ""
    dt = np.diff(t)
    total = float(t[-1] - t[0]) if t[-1] > t[0] else 1.0
    weights = np.append(dt, 0.0)  # each sample stands for the interval it starts
    shares = {
        name: float(np.sum(weights[label == name]) / total)
        for name in (*_TRACTION, *_BRAKING)
        if np.any(label == name)
    }
    ranges = []
    for a, b in _runs(out):
        names, counts = np.unique(label[a:b].astype(str), return_counts=True)
        ranges.append((float(pos[a]), float(pos[b - 1]), str(names[np.argmax(counts)])))
    full = model.route.length_m >= 1000.0
    return Reach(
        tolerance_mps=float(tol),
        out_of_reach_share=float(np.sum(weights[out]) / total),
        limit_shares=shares,
        ranges_m=ranges,
        max_error_mps=float(np.max(np.abs(err))),
        stall=_stall(sol, keep, err, tol, desired, label),
        full_scale=full,
    )


def _stall(
    sol: Solution, keep: np.ndarray, err: np.ndarray, tol: float, desired_mps: float, label: np.ndarray
) -> Stall | None:
    """The first sample at rest (or rolling back) after the train moved, away from the
    start and the finish (a train length from either), with the reference asking for
    speed; ``None`` if there is none."""
    model = sol.model
    t, v, pos = sol.time_s[keep], sol.speed_mps[keep], sol.position_m[keep]
    slow = _STALL_FRACTION * desired_mps
    moved = np.cumsum(v > 2 * slow) > 0
    margin = max(model.train.length_m, 0.01 * model.route.length_m)
    away = (pos > pos[0] + margin) & (pos < model.route.length_m - margin)
    stalled = moved & away & (v <= slow) & (err > tol)
    if not stalled.any():
        return None
    k = int(np.argmax(stalled))
    gradient = float(model.geometry.gradient_at([float(pos[k])])[0])
    limit = str(label[k])
    cause = (f"at its {limit.replace('_', ' ')} limit" if limit else "at no limit") + (
        f", on a gradient of {1000 * gradient:.1f} permil" if math.isfinite(gradient) else ""
    )
    return Stall(float(pos[k]), float(t[k]), cause)
