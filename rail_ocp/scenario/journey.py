"""TTOBench journeys (JSON): timing points of a timetabled run, as a :class:`Journey`.

A journey (``scenarios/ttobench/journeys/README.md``) names its track
(``metadata.associated track``) and lists timing points ``[position, earliest time,
latest time, lowest speed, highest speed]``, ``null`` where a bound is not set. The one
journey of TTOBench v1.5 ships with rail_ocp, ``ttobench:CH_StGallen_Wil_Journey_01``; a
path to a ``.json`` file of that format works too, its track looked up among the shipped
tracks by ID, else as ``<ID>.json`` beside the journey (a path to it may be given).

The rules of TTOBench's ``validate_journeys.py`` are enforced:

* metadata ``id``, ``associated track`` and ``library version`` are given; the id is the
  file name and starts with the track's ID and ``_``;
* at least two timing points, positions non-decreasing and on the track (the last at
  most the track's length);
* an equal position only for an arrival and a departure stopping point (both speed bounds
  0) in the middle of the journey, never three at one position; every intermediate
  stopping point is such a pair;
* the first and last points are stops; each bound is non-negative, lower <= upper.

Positions become metres, times seconds from the departure, speeds m/s.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from rail_ocp.scenario.schema import validate
from rail_ocp.scenario.shipped import scenario_dir
from rail_ocp.scenario.ttobench import known_ttobench, load_ttobench
from rail_ocp.scenario.ttobench_schema import UNIT_FACTORS, JourneyFile
from rail_ocp.scenario.ttobench_train import check_id, read_json, resolve_ttobench
from rail_ocp.scenario.types import Journey, Route, ScenarioError, TimingPoint

__all__ = ["known_journeys", "load_journey", "parse_journey"]

logger = logging.getLogger(__name__)


def journeys_dir() -> Path:
    """Directory of the TTOBench journeys shipped with rail_ocp."""
    return scenario_dir() / "ttobench" / "journeys"


def known_journeys() -> list[str]:
    """IDs of the TTOBench journeys shipped with the package (use as ``ttobench:<ID>``)."""
    return sorted(p.stem for p in journeys_dir().glob("*.json"))


def load_journey(spec: str | Path, route: Route | str | Path | None = None) -> Journey:
    """Load and validate a TTOBench journey, with its track.

    Parameters
    ----------
    spec
        ``"ttobench:<ID>"`` for a shipped journey (see :func:`known_journeys`), or the path
        of a TTOBench journey ``.json`` file.
    route
        The track, or where to load it from; ``None``: the journey's ``associated
        track``, a shipped track or ``<ID>.json`` beside the journey file.

    Raises
    ------
    ScenarioError
        If the journey or its track is unknown or unreadable, or a timing point breaks a
        rule; the message names the file and the field.
    """
    path = resolve_ttobench(spec, journeys_dir(), known_journeys(), "journey")
    return parse_journey(read_json(path, "journey"), path, route)


def parse_journey(
    data: Any, source: str | Path = "<ttobench journey>", route: Route | str | Path | None = None
) -> Journey:
    """Build a :class:`Journey` from the decoded JSON of a TTOBench journey.

    Parameters
    ----------
    data
        The decoded JSON document.
    source
        Where it came from, for messages; a ``.json`` path must be named after its id.
    route
        As for :func:`load_journey`.
    """
    spec = validate(JourneyFile, data, source, "journey")
    meta = spec.metadata
    check_id(source, meta.id, "journey")
    if not meta.id.startswith(meta.associated_track + "_"):
        raise ScenarioError(
            source,
            "metadata.id",
            f"{meta.id!r} must start with the associated track {meta.associated_track!r} and '_'",
        )
    track = _track(route, meta.associated_track, source)
    if track.name != meta.associated_track:
        raise ScenarioError(
            source,
            "metadata.associated track",
            f"{meta.associated_track!r}, but the track given is {track.name!r}",
        )
    points = _timing_points(spec, source, track.length_m)
    journey = Journey(name=meta.id, route=track, timing_points=points, source=str(source))
    logger.debug("TTOBench journey %s: %d timing points on %s", meta.id, len(points), track.name)
    return journey


def _track(route: Route | str | Path | None, track_id: str, source: str | Path) -> Route:
    if isinstance(route, Route):
        return route
    if route is not None:
        return load_ttobench(route)
    if track_id in known_ttobench():
        return load_ttobench(f"ttobench:{track_id}")
    beside = Path(str(source)).parent / f"{track_id}.json"
    if beside.is_file():
        return load_ttobench(beside)
    raise ScenarioError(
        source,
        "metadata.associated track",
        f"unknown track {track_id!r}: not shipped (ttobench:<ID>) and no {beside.name} beside the journey",
    )


def _timing_points(spec: JourneyFile, source: str | Path, length_m: float) -> tuple[TimingPoint, ...]:
    """The rules of ``validate_journeys.py``, on the values in SI units."""
    units = spec.timing_points.units
    pos_f = UNIT_FACTORS[units.position]
    v_lo_f = UNIT_FACTORS[units.lower_speed_constraint]
    v_hi_f = UNIT_FACTORS[units.upper_speed_constraint]
    rows = spec.timing_points.values
    n = len(rows)

    def scaled(value: float | None, factor: float) -> float | None:
        return None if value is None else factor * value

    points = [
        TimingPoint(pos_f * p, t_lo, t_hi, scaled(v_lo, v_lo_f), scaled(v_hi, v_hi_f))
        for p, t_lo, t_hi, v_lo, v_hi in rows
    ]

    def fail(i: int, message: str) -> ScenarioError:
        return ScenarioError(source, f"timing points.values[{i}]", message)

    for i, pt in enumerate(points):
        if pt.earliest_s is not None and pt.latest_s is not None and pt.earliest_s > pt.latest_s:
            raise fail(i, f"earliest time {pt.earliest_s:g} s is after the latest {pt.latest_s:g} s")
        if (
            pt.speed_min_mps is not None
            and pt.speed_max_mps is not None
            and pt.speed_min_mps > pt.speed_max_mps
        ):
            raise fail(i, "the lower speed bound exceeds the upper one")
        if (i == 0 or i == n - 1) and not pt.is_stop:
            raise fail(i, "the first and last timing points must be stops (both speed bounds 0)")
        if i == 0:
            continue
        prev = points[i - 1]
        if pt.position_m < prev.position_m:
            raise fail(i, f"positions must be non-decreasing; {rows[i][0]!r} follows {rows[i - 1][0]!r}")
        if pt.position_m == prev.position_m:
            if i == 1 or i == n - 1:
                raise fail(i, "an equal position is only allowed for an intermediate arrival and departure")
            if not (pt.is_stop and prev.is_stop):
                raise fail(
                    i, "an equal position is only allowed for two stopping points (arrival, departure)"
                )
            if i > 1 and pt.position_m == points[i - 2].position_m:
                raise fail(i, "more than two timing points at one position")
    for i in range(1, n - 1):
        pt = points[i]
        if pt.is_stop and pt.position_m not in (points[i - 1].position_m, points[i + 1].position_m):
            raise fail(i, "an intermediate stopping point must be an arrival/departure pair at one position")
    if points[-1].position_m > length_m:
        raise fail(
            n - 1,
            f"the arrival at {points[-1].position_m:.6g} m lies past the track's end ({length_m:.6g} m)",
        )
    return tuple(points)
