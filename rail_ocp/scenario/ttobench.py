"""Import and export of the TTOBench track format (JSON).

TTOBench (https://github.com/dkouzoup/TTOBench, BSD 2-Clause) is a benchmark library of
train trajectory optimisation problems. Each track is one JSON file holding ``metadata``,
an optional start ``altitude``, ``stops``, ``speed limits`` and the optional
``gradients`` and ``curvatures``; ``scenarios/ttobench/README.md`` is the library's own
description of the fields. Fifteen tracks ship with rail_ocp and are named
``ttobench:<ID>``, e.g. ``ttobench:CH_StGallen_Wil``.

Conversion into a :class:`~rail_ocp.scenario.Route`:

* positions stay metres of chainage, speed limits go from km/h to m/s and gradients from
  permil to rise over run (``/ 1000``); the ``unit``/``units`` entries of the file are
  checked and honoured, an unknown unit is an error;
* a TTOBench radius is positive for a *right-hand* turn, whereas rail_ocp's curvature is
  positive to the *left*, so ``kappa = -1 / R``; ``"infinity"`` is straight track. A
  section whose start and end radii differ is a clothoid: its curvature varies linearly
  in distance from ``-1/R_start`` to ``-1/R_end``;
* the track length is the last stop; there is one report section per stop-to-stop
  interval (``"stop0-stop1"``, ...); the train starts with its rear at 0 and finishes
  when its front reaches the last stop;
* the format has no smoothing length. :data:`DEFAULT_SMOOTHING_LENGTH_M` (10 m) is used.
  It equals the shortest distance between two breakpoints of one profile in the shipped
  real tracks (gradients of CH_Stadelhofen_Altstetten; curvature breakpoints are at
  least 15.9 m apart), so the transitions of one profile never overlap; it is short
  against a full-scale train (100-700 m) and of the order of the vertical curves that
  round off gradient changes on real lines, and it keeps the second derivatives of the
  smoothed profiles, which the NLP solver sees, moderate. Pass ``smoothing_length_m``
  to :func:`load_ttobench` to override it.

:func:`route_to_ttobench` and :func:`write_ttobench` go the other way, for any route,
so a TOML route can be handed to other TTOBench tools.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import re
from pathlib import Path
from typing import Any

from rail_ocp.io.files import write_atomic
from rail_ocp.scenario.shipped import scenario_dir
from rail_ocp.scenario.types import Route, ScenarioError

__all__ = [
    "DEFAULT_SMOOTHING_LENGTH_M",
    "LIBRARY_VERSION",
    "known_ttobench",
    "load_ttobench",
    "parse_ttobench",
    "route_to_ttobench",
    "write_ttobench",
]

logger = logging.getLogger(__name__)

DEFAULT_SMOOTHING_LENGTH_M = 10.0
"""Smoothing length of imported tracks: width of the C2 transition at every breakpoint."""

LIBRARY_VERSION = "TTOBench v1.2"
"""Format version written by :func:`route_to_ttobench` (the one that added curvatures)."""

PREFIX = "ttobench:"

_MAX_GRADIENT = 0.2  # the same sanity limit as the TOML routes: 1 in 5

# Conversion factors into SI units, per quantity.
_LENGTH_UNITS = {"m": 1.0, "km": 1000.0}
_SPEED_UNITS = {"km/h": 1.0 / 3.6, "m/s": 1.0}
_SLOPE_UNITS = {"permil": 1e-3, "‰": 1e-3, "percent": 1e-2, "%": 1e-2}

# For each field: the keys of its "units" table and the units each key accepts.
_PROFILE_UNITS: dict[str, dict[str, dict[str, float]]] = {
    "speed limits": {"position": _LENGTH_UNITS, "velocity": _SPEED_UNITS},
    "gradients": {"position": _LENGTH_UNITS, "slope": _SLOPE_UNITS},
    "curvatures": {
        "position": _LENGTH_UNITS,
        "radius at start": _LENGTH_UNITS,
        "radius at end": _LENGTH_UNITS,
    },
}
# The unit assumed when a file gives none: the TTOBench convention.
_DEFAULT_UNITS = {
    "position": "m",
    "velocity": "km/h",
    "slope": "permil",
    "radius at start": "m",
    "radius at end": "m",
}

_INFINITY = ("infinity", "+infinity", "inf", "+inf")
_ID_PATTERN = re.compile(r"^[A-Za-z0-9_]+$")


# --------------------------------------------------------------------------- locating


def ttobench_dir() -> Path:
    """Directory of the TTOBench tracks shipped with rail_ocp."""
    return scenario_dir() / "ttobench"


def known_ttobench() -> list[str]:
    """IDs of the TTOBench tracks shipped with the package (use as ``ttobench:<ID>``)."""
    return sorted(p.stem for p in ttobench_dir().glob("*.json"))


def _resolve(spec: str | Path) -> Path:
    text = str(spec)
    if text.startswith(PREFIX):
        track_id = text[len(PREFIX) :]
        known = known_ttobench()
        if track_id not in known:
            raise ScenarioError(
                text, "route", f"unknown TTOBench track {track_id!r}; known: {', '.join(known)}"
            )
        return ttobench_dir() / f"{track_id}.json"
    path = Path(text)
    if not path.is_file():
        raise ScenarioError(path, "route", "file not found; expected a TTOBench .json file")
    return path


# --------------------------------------------------------------------------- import


def load_ttobench(spec: str | Path, *, smoothing_length_m: float = DEFAULT_SMOOTHING_LENGTH_M) -> Route:
    """Load and validate a TTOBench track as a :class:`Route`.

    Parameters
    ----------
    spec
        ``"ttobench:<ID>"`` for a shipped track (see :func:`known_ttobench`), or the path
        of a TTOBench ``.json`` file.
    smoothing_length_m
        Width of the C2 smoothing of every profile breakpoint (the format has none).

    Returns
    -------
    Route
        The track in SI units, curvature positive to the left.

    Raises
    ------
    ScenarioError
        If the track is unknown, the file cannot be read or is not valid JSON, or a field
        is missing or invalid; the message names the file and the field.
    """
    path = _resolve(spec)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(path, "route", f"not valid JSON ({exc})") from None
    except OSError as exc:
        raise ScenarioError(path, "route", f"cannot read file ({exc.strerror})") from None
    return parse_ttobench(data, path, smoothing_length_m=smoothing_length_m)


def parse_ttobench(
    data: Any,
    source: str | Path = "<ttobench>",
    *,
    smoothing_length_m: float = DEFAULT_SMOOTHING_LENGTH_M,
) -> Route:
    """Build a :class:`Route` from the parsed JSON of a TTOBench track.

    Parameters
    ----------
    data
        The decoded JSON document.
    source
        Where it came from, for error messages and ``Route.source``.
    smoothing_length_m
        Width of the C2 smoothing of every profile breakpoint.

    Raises
    ------
    ScenarioError
        If a field is missing or violates the rules of the TTOBench README.
    """
    if not isinstance(data, dict):
        raise ScenarioError(source, "route", f"expected a JSON object, got {type(data).__name__}")
    if not (isinstance(smoothing_length_m, int | float) and smoothing_length_m > 0):
        raise ScenarioError(
            source, "smoothing_length_m", f"expected a positive number, got {smoothing_length_m!r}"
        )

    track_id = _metadata(data, source)
    stops = _stops(data, source)
    length_m = stops[-1]
    altitude_m = _altitude(data, source)

    limits = _profile(data, source, "speed limits", 2, length_m, required=True)
    speed_limits: list[tuple[float, float]] = []
    for i, (pos, v) in enumerate(limits):
        if not v > 0.0:
            raise ScenarioError(
                source, f"speed limits.values[{i}][1]", f"expected a positive speed, got {v!r}"
            )
        speed_limits.append((pos, v))

    gradients: list[tuple[float, float]] = []
    for i, (pos, g) in enumerate(_profile(data, source, "gradients", 2, length_m)):
        if abs(g) > _MAX_GRADIENT:
            raise ScenarioError(
                source, f"gradients.values[{i}][1]", f"gradient {g} is steeper than 1 in 5 (200 permil)"
            )
        gradients.append((pos, g))
    if not gradients:
        gradients = [(0.0, 0.0)]

    curvatures: list[tuple[float, float, float]] = []
    for pos, k0, k1 in _profile(data, source, "curvatures", 3, length_m):
        curvatures.append((pos, k0, k1))
    if not curvatures:
        curvatures = [(0.0, 0.0, 0.0)]

    sections = tuple((f"stop{i}-stop{i + 1}", a, b) for i, (a, b) in enumerate(itertools.pairwise(stops)))
    route = Route(
        name=track_id,
        length_m=length_m,
        gradients=tuple(gradients),
        curvatures=tuple(curvatures),
        speed_limits_mps=tuple(speed_limits),
        sections=sections,
        stops_m=tuple(stops),
        smoothing_length_m=float(smoothing_length_m),
        start_rear_position_m=0.0,
        finish_position_m=length_m,
        finish_body="front",
        altitude_m=altitude_m,
        source=str(source),
    )
    logger.debug(
        "TTOBench track %s: %.1f m, %d stops, %d speed limits, %d gradients, %d curvatures",
        track_id,
        length_m,
        len(stops),
        len(speed_limits),
        len(gradients),
        len(curvatures),
    )
    return route


def _number(source: str | Path, field_name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(source, field_name, f"expected a finite number, got {value!r}")
    return float(value)


def _table(data: dict[str, Any], source: str | Path, key: str) -> dict[str, Any]:
    table = data[key]
    if not isinstance(table, dict):
        raise ScenarioError(source, key, f"expected a JSON object, got {table!r}")
    return table


def _metadata(data: dict[str, Any], source: str | Path) -> str:
    if "metadata" not in data:
        raise ScenarioError(source, "metadata", "missing; expected an object with at least 'id'")
    meta = _table(data, source, "metadata")
    track_id = meta.get("id")
    if not isinstance(track_id, str) or not track_id.strip():
        got = "missing" if "id" not in meta else f"got {track_id!r}"
        raise ScenarioError(
            source, "metadata.id", f"{got}; expected a non-empty string identifying the track"
        )
    if not _ID_PATTERN.match(track_id):
        logger.warning(
            "%s: metadata.id %r should hold only letters, digits and underscores", source, track_id
        )
    if "library version" not in meta:
        logger.warning("%s: metadata has no 'library version'", source)
    return track_id


def _unit(source: str | Path, field_name: str, value: Any, table: dict[str, float]) -> float:
    if value not in table:
        raise ScenarioError(source, field_name, f"unknown unit {value!r}; expected one of {', '.join(table)}")
    return table[value]


def _scalar_unit(table: dict[str, Any], source: str | Path, key: str) -> float:
    """Factor to metres of the ``unit`` entry of ``stops`` or ``altitude``."""
    return _unit(source, f"{key}.unit", table.get("unit", "m"), _LENGTH_UNITS)


def _altitude(data: dict[str, Any], source: str | Path) -> float:
    if "altitude" not in data:
        return 0.0
    value = data["altitude"]
    if isinstance(value, dict):
        factor = _scalar_unit(value, source, "altitude")
        if "value" not in value:
            raise ScenarioError(source, "altitude.value", "missing; expected the altitude at the start")
        return factor * _number(source, "altitude.value", value["value"])
    return _number(source, "altitude", value)


def _stops(data: dict[str, Any], source: str | Path) -> list[float]:
    if "stops" not in data:
        raise ScenarioError(source, "stops", "missing; expected the stop positions, starting at 0")
    table = _table(data, source, "stops")
    factor = _scalar_unit(table, source, "stops")
    values = table.get("values")
    if not isinstance(values, list) or len(values) < 2:
        raise ScenarioError(
            source, "stops.values", f"expected a list of at least two positions, got {values!r}"
        )
    stops = [factor * _number(source, f"stops.values[{i}]", v) for i, v in enumerate(values)]
    if stops[0] != 0.0:
        raise ScenarioError(source, "stops.values[0]", f"the first stop must be at 0, got {values[0]!r}")
    for i in range(1, len(stops)):
        if not stops[i] > stops[i - 1]:
            raise ScenarioError(
                source,
                f"stops.values[{i}]",
                f"stops must be strictly increasing; {values[i]!r} follows {values[i - 1]!r}",
            )
    return stops


def _units(table: dict[str, Any], source: str | Path, key: str) -> dict[str, float]:
    """Conversion factors into SI units for each column of a profile."""
    accepted = _PROFILE_UNITS[key]
    units = table.get("units", {})
    if not isinstance(units, dict):
        raise ScenarioError(source, f"{key}.units", f"expected an object, got {units!r}")
    for name in units:
        if name not in accepted:
            raise ScenarioError(
                source, f"{key}.units.{name}", f"unexpected unit entry; expected {', '.join(accepted)}"
            )
    return {
        name: _unit(source, f"{key}.units.{name}", units.get(name, _DEFAULT_UNITS[name]), choices)
        for name, choices in accepted.items()
    }


def _radius_to_curvature(source: str | Path, field_name: str, value: Any, factor: float) -> float:
    """Curvature (1/m, positive to the left) of a TTOBench radius (positive to the right)."""
    if isinstance(value, str):
        if value.strip().lower() in _INFINITY:
            return 0.0
        raise ScenarioError(source, field_name, f"expected a radius or 'infinity', got {value!r}")
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value) or value == 0:
        raise ScenarioError(source, field_name, f"expected a non-zero radius or 'infinity', got {value!r}")
    if math.isinf(value):
        return 0.0
    return -1.0 / (factor * float(value))


def _profile(
    data: dict[str, Any],
    source: str | Path,
    key: str,
    width: int,
    length_m: float,
    *,
    required: bool = False,
) -> list[tuple[float, ...]]:
    """Rows of a profile in SI units (curvatures as kappa), validated per the README."""
    if key not in data:
        if required:
            raise ScenarioError(source, key, "missing; expected an object with 'units' and 'values'")
        return []
    table = _table(data, source, key)
    factors = _units(table, source, key)
    columns = list(_PROFILE_UNITS[key])
    values = table.get("values")
    if not isinstance(values, list) or not values:
        raise ScenarioError(source, f"{key}.values", f"expected a non-empty list, got {values!r}")
    rows: list[tuple[float, ...]] = []
    for i, entry in enumerate(values):
        field_name = f"{key}.values[{i}]"
        if not isinstance(entry, list) or len(entry) != width:
            what = "pairs (position, value)" if width == 2 else "triples (position, radius at start, end)"
            raise ScenarioError(source, field_name, f"expected a list of {width} ({what}), got {entry!r}")
        pos = factors["position"] * _number(source, f"{field_name}[0]", entry[0])
        if i == 0 and pos != 0.0:
            raise ScenarioError(source, field_name, f"the first position must be 0, got {entry[0]!r}")
        if i > 0 and not pos > rows[-1][0]:
            raise ScenarioError(
                source,
                field_name,
                f"positions must be strictly increasing; {entry[0]!r} follows {values[i - 1][0]!r}",
            )
        if not pos < length_m:
            raise ScenarioError(
                source, field_name, f"position {entry[0]!r} must be smaller than the track length {length_m}"
            )
        if width == 2:
            row: tuple[float, ...] = (
                pos,
                factors[columns[1]] * _number(source, f"{field_name}[1]", entry[1]),
            )
        else:
            row = (
                pos,
                _radius_to_curvature(source, f"{field_name}[1]", entry[1], factors["radius at start"]),
                _radius_to_curvature(source, f"{field_name}[2]", entry[2], factors["radius at end"]),
            )
        if rows and row[1:] == rows[-1][1:] and (width == 2 or row[1] == row[2]):
            logger.info("%s: %s repeats the value of its predecessor", source, field_name)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- export


def _safe_id(name: str) -> str:
    cleaned = re.sub(r"[^A-Za-z0-9_]", "_", name.strip())
    return cleaned or "route"


def _last_per_position(rows: list[tuple[float, ...]], length_m: float) -> list[tuple[float, ...]]:
    """Sort by position, keep the last row at a repeated position, drop rows at or past the end."""
    out: list[tuple[float, ...]] = []
    for row in sorted(rows, key=lambda r: r[0]):  # stable: later rows win at equal positions
        if row[0] >= length_m:
            continue
        if out and out[-1][0] == row[0]:
            out[-1] = row
        else:
            out.append(row)
    return out


def _merge_equal(rows: list[list[Any]]) -> list[list[Any]]:
    """Drop rows that repeat the previous value (for triples: only constant-radius rows)."""
    out: list[list[Any]] = []
    for row in rows:
        if out and row[1:] == out[-1][1:] and (len(row) == 2 or row[1] == row[2]):
            continue
        out.append(row)
    return out


def _tidy(value: float) -> float:
    """Round to 15 significant digits: ``140.0`` rather than ``140.00000000000003`` km/h.

    That is within a few units in the last place, so a round trip is exact to rounding.
    """
    return float(f"{value:.15g}")


def _radius(kappa_per_m: float) -> float | str:
    """TTOBench radius (positive to the right) of a curvature (positive to the left)."""
    return "infinity" if kappa_per_m == 0.0 else _tidy(-1.0 / kappa_per_m)


def route_to_ttobench(route: Route) -> dict[str, Any]:
    """The TTOBench JSON document of a route.

    Speed limits are written in km/h, gradients in permil and curvatures as signed radii
    (positive to the right, ``"infinity"`` for straight track), each to 15 significant
    digits. Consecutive entries with equal values are merged, as the format requires.
    The stops are ``route.stops_m`` plus 0 and the route length. The start position,
    the finish and the smoothing length have no place in the format and are not
    written: :func:`load_ttobench` sets them to its own defaults.

    Parameters
    ----------
    route
        Any route, e.g. from :func:`rail_ocp.scenario.load_route`.

    Returns
    -------
    dict
        A JSON-serialisable document that :func:`parse_ttobench` reads back.

    Raises
    ------
    ScenarioError
        If the speed limits or gradients of the route do not start at position 0.
    """
    length_m = float(route.length_m)
    stops = sorted({0.0, length_m, *(float(s) for s in route.stops_m if 0.0 < s < length_m)})
    limits = _last_per_position([(p, v) for p, v in route.speed_limits_mps], length_m)
    grads = _last_per_position([(p, g) for p, g in route.gradients] or [(0.0, 0.0)], length_m)
    curvs = _last_per_position([(p, a, b) for p, a, b in route.curvatures], length_m)
    for name, rows in (("speed_limits_mps", limits), ("gradients", grads)):
        if not rows or rows[0][0] != 0.0:
            raise ScenarioError(route.source or route.name, name, "the profile must start at position 0")
    if not curvs or curvs[0][0] != 0.0:
        curvs.insert(0, (0.0, 0.0, 0.0))

    doc: dict[str, Any] = {
        "metadata": {
            "id": _safe_id(route.name),
            "description": f"Route {route.name!r} exported by rail_ocp"
            + (f" from {route.source}" if route.source else ""),
            "created by": "rail_ocp",
            "library version": LIBRARY_VERSION,
        },
        "altitude": {"unit": "m", "value": float(route.altitude_m)},
        "stops": {"unit": "m", "values": stops},
        "speed limits": {
            "units": {"position": "m", "velocity": "km/h"},
            "values": _merge_equal([[p, _tidy(v * 3.6)] for p, v in limits]),
        },
        "gradients": {
            "units": {"position": "m", "slope": "permil"},
            "values": _merge_equal([[p, _tidy(g * 1000.0)] for p, g in grads]),
        },
    }
    if any(a != 0.0 or b != 0.0 for _, a, b in curvs):
        doc["curvatures"] = {
            "units": {"position": "m", "radius at start": "m", "radius at end": "m"},
            "values": _merge_equal([[p, _radius(a), _radius(b)] for p, a, b in curvs]),
        }
    return doc


def write_ttobench(route: Route, path: Path) -> Path:
    """Write a route as a TTOBench JSON file, atomically.

    Parameters
    ----------
    route
        The route to export (see :func:`route_to_ttobench`).
    path
        Destination file; parent directories are created.

    Returns
    -------
    Path
        ``path``.
    """
    text = json.dumps(route_to_ttobench(route), indent=4, allow_nan=False) + "\n"
    written = write_atomic(Path(path), lambda tmp: tmp.write_text(text, encoding="utf-8"))
    logger.info("wrote TTOBench track %s", written)
    return written
