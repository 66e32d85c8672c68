"""A journey's timetable as stop-to-stop legs, each an eco problem (issue #17).

A TTOBench journey (:class:`~rail_ocp.scenario.types.Journey`) lists timing points:
stops (both speed bounds 0; an intermediate station is an arrival and a departure at one
position) and passing points, each with an earliest and a latest time and speed bounds.
The positions are the front's chainage, except the journey's departure, where the train
stands as it does on the track (its rear at the track's start, :class:`Route`).

A leg runs from one stop to the next, from rest to rest. The legs are coupled only by the
dwell between them: leg ``k`` departs at ``max(earliest departure, arrival of leg k-1 +
minimum dwell)``. Less energy is never needed with less running time, so each leg
departs as early as that allows and arrives as late as its window allows; where a leg's
latest arrival plus the minimum dwell is no later than the next earliest departure (every
journey of TTOBench v1.5), the legs are independent, and solving them one after another
is the optimum of the whole journey. Where it is later, the dwell at that station trades
running time between the two legs; the legs are still solved in order (the first one
arriving as late as it may), which keeps the timetable but may use more energy than the
joint optimum: :func:`plan_legs` says so in :attr:`Leg.coupled`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.scenario.types import Journey, Route, TimingPoint

__all__ = ["Leg", "PassingPoint", "check_reachable", "departure_time_s", "plan_legs", "running_time_bound_s"]


@dataclass(frozen=True)
class PassingPoint:
    """A timing point inside a leg: the front passes ``position_m`` within the time window
    (from the journey's departure) and the speed bounds (``-inf``/``inf`` where unset)."""

    position_m: float
    time_window_s: tuple[float, float]
    speed_mps: tuple[float, float]


@dataclass(frozen=True)
class Leg:
    """One stop-to-stop leg of a journey.

    Attributes
    ----------
    start_m
        Where the leg starts: the front's chainage at the departure stop (for the first
        leg ``None``: the train stands as on the track, its rear at the start).
    finish_m
        The front's chainage at the arrival stop.
    departure_window_s
        Earliest and latest departure, from the journey's departure (``(0, 0)`` first).
    arrival_window_s
        Earliest and latest arrival.
    passing
        The timing points the leg passes, in order.
    min_dwell_s
        The shortest stand at the departure stop before this leg.
    coupled
        Whether the dwell before this leg can trade running time with the leg before:
        the previous leg's latest arrival plus the minimum dwell is later than this
        leg's earliest departure.
    """

    start_m: float | None
    finish_m: float
    departure_window_s: tuple[float, float]
    arrival_window_s: tuple[float, float]
    passing: tuple[PassingPoint, ...]
    min_dwell_s: float = 0.0
    coupled: bool = False


def _window(point: TimingPoint) -> tuple[float, float]:
    lo = -np.inf if point.earliest_s is None else float(point.earliest_s)
    hi = np.inf if point.latest_s is None else float(point.latest_s)
    return lo, hi


def _speeds(point: TimingPoint) -> tuple[float, float]:
    lo = -np.inf if point.speed_min_mps is None else float(point.speed_min_mps)
    hi = np.inf if point.speed_max_mps is None else float(point.speed_max_mps)
    return lo, hi


def plan_legs(journey: Journey, min_dwell_s: float = 0.0) -> tuple[Leg, ...]:
    """The journey's legs, stop to stop.

    Parameters
    ----------
    journey
        A validated journey (:func:`rail_ocp.scenario.journey.load_journey`).
    min_dwell_s
        The shortest stand at an intermediate station (s), on top of what the timetable
        gives.

    Raises
    ------
    SettingsError
        If ``min_dwell_s`` is negative or the timetable leaves no time for a leg (a latest
        arrival before the earliest possible departure).
    """
    if not (np.isfinite(min_dwell_s) and min_dwell_s >= 0):
        raise SettingsError(f"the minimum dwell must be a number >= 0 s, got {min_dwell_s}")
    points = journey.timing_points
    legs: list[Leg] = []
    prev_latest_arrival = 0.0
    for n, (dep, arr) in enumerate(journey.sections):
        d, a = points[dep], points[arr]
        dep_window = (0.0, 0.0) if n == 0 else _window(d)
        arr_window = _window(a)
        coupled = n > 0 and prev_latest_arrival + min_dwell_s > dep_window[0]
        earliest_departure = max(dep_window[0], 0.0)
        if arr_window[1] <= earliest_departure:
            raise SettingsError(
                f"{journey.name}: the arrival at {a.position_m:.6g} m by {arr_window[1]:g} s "
                f"leaves no time after the earliest departure at {earliest_departure:g} s"
            )
        passing = tuple(
            PassingPoint(float(p.position_m), _window(p), _speeds(p)) for p in points[dep + 1 : arr]
        )
        legs.append(
            Leg(
                start_m=None if n == 0 else float(d.position_m),
                finish_m=float(a.position_m),
                departure_window_s=dep_window,
                arrival_window_s=arr_window,
                passing=passing,
                min_dwell_s=0.0 if n == 0 else float(min_dwell_s),
                coupled=coupled,
            )
        )
        prev_latest_arrival = arr_window[1]
    return tuple(legs)


def departure_time_s(leg: Leg, previous_arrival_s: float | None) -> float:
    """When ``leg`` departs: as early as its window and the dwell after the previous
    leg's arrival allow.

    Raises
    ------
    SettingsError
        If the previous leg arrives too late for the latest departure.
    """
    if previous_arrival_s is None:
        return max(leg.departure_window_s[0], 0.0)
    t = max(leg.departure_window_s[0], previous_arrival_s + leg.min_dwell_s)
    if t > leg.departure_window_s[1] + 1e-9:
        raise SettingsError(
            f"the leg from {leg.start_m:.6g} m cannot depart by {leg.departure_window_s[1]:g} s: "
            f"the train arrives at {previous_arrival_s:.1f} s and stands at least {leg.min_dwell_s:g} s"
        )
    return t


def running_time_bound_s(route: Route, start_m: float, end_m: float, top_speed_mps: float = np.inf) -> float:
    """A lower bound on the time to run from ``start_m`` to ``end_m``: the distance at the
    speed limit (or the train's top speed, where lower) all the way, ``integral(ds / v_max)``.
    No train that keeps the limits is faster."""
    cuts = [pos for pos, _ in route.speed_limits_mps if start_m < pos < end_m]
    edges = np.array([start_m, *cuts, end_m], dtype=float)
    total = 0.0
    for a, b in itertools.pairwise(edges):
        total += (b - a) / min(route.speed_limit_at(0.5 * (a + b)), top_speed_mps)
    return float(total)


def check_reachable(journey: Journey, top_speed_mps: float = np.inf) -> None:
    """Refuse a timetable no train can keep within the speed limits.

    For every pair of consecutive timing points, the latest time of the second less the
    earliest time of the first (the longest the timetable allows between them) must be at
    least :func:`running_time_bound_s`.

    Raises
    ------
    SettingsError
        Naming the two timing points, the time needed and the time allowed.
    """
    points = journey.timing_points
    for i in range(len(points) - 1):
        a, b = points[i], points[i + 1]
        if b.position_m == a.position_m or b.latest_s is None:
            continue
        earliest = 0.0 if i == 0 else a.earliest_s
        if earliest is None:
            continue
        allowed = b.latest_s - earliest
        needed = running_time_bound_s(journey.route, a.position_m, b.position_m, top_speed_mps)
        if needed > allowed:
            raise SettingsError(
                f"{journey.name} cannot be kept: from the timing point at {a.position_m:.6g} m "
                f"(earliest {earliest:g} s) to the one at {b.position_m:.6g} m (latest {b.latest_s:g} s) "
                f"the timetable allows {allowed:g} s, and {b.position_m - a.position_m:.6g} m take at least "
                f"{needed:.0f} s at the speed limits"
            )
