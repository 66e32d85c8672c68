"""Import and export of the TTOBench track format (JSON).

TTOBench (https://github.com/dkouzoup/TTOBench, BSD 2-Clause) is a benchmark library of
train trajectory optimisation problems. Each track is one JSON file holding ``metadata``,
an optional start ``altitude``, ``stops``, ``speed limits`` and the optional
``gradients`` and ``curvatures``; ``scenarios/ttobench/README.md`` is the library's own
description of the fields. The sixteen tracks of TTOBench v1.5 ship with rail_ocp and are
named ``ttobench:<ID>``, e.g. ``ttobench:CH_StGallen_Wil``. The v1.5 additions, ``tunnels``
(position, length, cross-section) and the track's ``ETCS braking data``, are read into
``Route.tunnels`` and ``Route.etcs`` (data for later use: the model has no tunnel
resistance). TTOBench's trains and journeys are read by
:mod:`rail_ocp.scenario.ttobench_train` and :mod:`rail_ocp.scenario.journey`.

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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rail_ocp.io.files import write_atomic
from rail_ocp.scenario.names import did_you_mean
from rail_ocp.scenario.schema import MAX_GRADIENT, MAX_ROUTE_LENGTH_M, validate
from rail_ocp.scenario.shipped import scenario_dir
from rail_ocp.scenario.ttobench_schema import TrackFileV15
from rail_ocp.scenario.types import EtcsTrackData, Route, ScenarioError, Tunnel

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

LIBRARY_VERSION = "TTOBench v1.5"
"""Format version written by :func:`route_to_ttobench`: v1.5, whose tunnels and ETCS data
it writes where the route has them (a document without them is valid v1.2 as well)."""

PREFIX = "ttobench:"

# Conversion factors into SI units, per quantity.
_LENGTH_UNITS = {"m": 1.0, "km": 1000.0}
_SPEED_UNITS = {"km/h": 1.0 / 3.6, "m/s": 1.0}
_SLOPE_UNITS = {"permil": 1e-3, "‰": 1e-3, "percent": 1e-2, "%": 1e-2}
# Per column of a profile (the field names of the schema's unit models).
_UNIT_FACTORS = {
    "position": _LENGTH_UNITS,
    "velocity": _SPEED_UNITS,
    "slope": _SLOPE_UNITS,
    "radius_at_start": _LENGTH_UNITS,
    "radius_at_end": _LENGTH_UNITS,
}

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
                text,
                "route",
                f"unknown TTOBench track {track_id!r}{did_you_mean(track_id, known)}; known: {', '.join(known)}",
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
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError, or an integer of > 4300 digits
        raise ScenarioError(path, "route", f"not valid JSON ({exc})") from None
    except RecursionError:
        raise ScenarioError(path, "route", "not valid JSON (nested too deeply)") from None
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
        Width of the C2 smoothing of every profile breakpoint; at most the shortest
        stop-to-stop interval.

    Raises
    ------
    ScenarioError
        If a field is missing or violates the rules of the TTOBench README; unknown keys
        are refused (see :mod:`rail_ocp.scenario.schema`).
    """
    if (
        isinstance(smoothing_length_m, bool)
        or not isinstance(smoothing_length_m, int | float)
        or not 0 < smoothing_length_m < math.inf
    ):
        raise ScenarioError(
            source, "smoothing_length_m", f"expected a positive number, got {smoothing_length_m!r}"
        )
    spec = validate(TrackFileV15, data, source, "route")
    if spec.metadata.library_version is None:
        logger.warning("%s: metadata has no 'library version'", source)

    stops = _stops(spec.stops, source, smoothing_length_m)
    length_m = stops[-1]
    altitude_m = 0.0 if spec.altitude is None else _LENGTH_UNITS[spec.altitude.unit] * spec.altitude.value

    speed_limits = _si_rows(source, "speed limits", spec.speed_limits, length_m)
    _check_values(
        source, "speed limits", speed_limits, lambda v: v > 0.0, "expected a positive speed, got {:g} m/s"
    )
    gradients = [(0.0, 0.0)]
    if spec.gradients is not None:
        gradients = _si_rows(source, "gradients", spec.gradients, length_m)
        _check_values(
            source,
            "gradients",
            gradients,
            lambda g: abs(g) <= MAX_GRADIENT,
            "gradient {:g} is steeper than 1 in 5 (200 permil)",
        )
    curvatures = [(0.0, 0.0, 0.0)]
    if spec.curvatures is not None:
        radii = _si_rows(source, "curvatures", spec.curvatures, length_m)
        curvatures = [(pos, _curvature(r0), _curvature(r1)) for pos, r0, r1 in radii]

    tunnels = _tunnels(spec.tunnels, source, length_m)
    etcs = None
    if spec.etcs_braking_data is not None:
        etcs = EtcsTrackData(spec.etcs_braking_data.M_NVAVADH.si(), spec.etcs_braking_data.Kt_int.si())
    sections = tuple((f"stop{i}-stop{i + 1}", a, b) for i, (a, b) in enumerate(itertools.pairwise(stops)))
    route = Route(
        name=spec.metadata.id,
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
        tunnels=tunnels,
        etcs=etcs,
    )
    logger.debug(
        "TTOBench track %s: %.1f m, %d stops, %d speed limits, %d gradients, %d curvatures",
        spec.metadata.id,
        length_m,
        len(stops),
        len(speed_limits),
        len(gradients),
        len(curvatures),
    )
    return route


def _stops(stops: Any, source: str | Path, smoothing_length_m: float) -> list[float]:
    """Stop positions in metres: from 0, strictly increasing, each interval at least the
    smoothing length, the last (the track's length) at most MAX_ROUTE_LENGTH_M."""
    values = stops.values
    factor = _LENGTH_UNITS[stops.unit]
    out = [factor * v for v in values]
    if out[0] != 0.0:
        raise ScenarioError(source, "stops.values[0]", f"the first stop must be at 0, got {values[0]!r}")
    for i in range(1, len(out)):
        if not out[i] > out[i - 1]:
            raise ScenarioError(
                source,
                f"stops.values[{i}]",
                f"stops must be strictly increasing; {values[i]!r} follows {values[i - 1]!r}",
            )
        if out[i] - out[i - 1] < smoothing_length_m:
            raise ScenarioError(
                source,
                f"stops.values[{i}]",
                f"{out[i] - out[i - 1]:.6g} m after the previous stop, shorter than the smoothing "
                f"length {smoothing_length_m:g} m",
            )
    if out[-1] > MAX_ROUTE_LENGTH_M:
        raise ScenarioError(
            source,
            f"stops.values[{len(out) - 1}]",
            f"a track of {out[-1]:.4g} m; at most {MAX_ROUTE_LENGTH_M:g} m",
        )
    return out


def _tunnels(table: Any, source: str | Path, length_m: float) -> tuple[Tunnel, ...]:
    """The tunnels in metres: positions strictly increasing, each ending on the track."""
    if table is None:
        return ()
    units = table.units
    out: list[Tunnel] = []
    for i, (pos, length, area) in enumerate(table.values):
        tunnel = Tunnel(_LENGTH_UNITS[units.position] * pos, _LENGTH_UNITS[units.length] * length, area)
        if out and not tunnel.position_m > out[-1].position_m:
            raise ScenarioError(
                source,
                f"tunnels.values[{i}]",
                f"positions must be strictly increasing; {pos!r} follows an equal or later one",
            )
        if tunnel.position_m + tunnel.length_m > length_m:
            raise ScenarioError(
                source,
                f"tunnels.values[{i}]",
                f"the tunnel ends at {tunnel.position_m + tunnel.length_m:.6g} m, past the track's end at {length_m:.6g} m",
            )
        out.append(tunnel)
    return tuple(out)


def _si_rows(source: str | Path, key: str, table: Any, length_m: float) -> list[tuple[float, ...]]:
    """The rows of a profile model in SI units, each column scaled by its unit."""
    units = table.units
    factors = tuple(_UNIT_FACTORS[name][getattr(units, name)] for name in type(units).model_fields)
    return _rows(source, key, table.values, factors, length_m)


def _rows(
    source: str | Path,
    key: str,
    rows: Sequence[tuple[float, ...]],
    factors: tuple[float, ...],
    length_m: float,
) -> list[tuple[float, ...]]:
    """A profile's rows in SI units; positions from 0, strictly increasing, before the end."""
    out: list[tuple[float, ...]] = []
    for i, row in enumerate(rows):
        field_name = f"{key}.values[{i}]"
        scaled = tuple(f * v for f, v in zip(factors, row, strict=True))
        pos = scaled[0]
        if i == 0 and pos != 0.0:
            raise ScenarioError(source, field_name, f"the first position must be 0, got {row[0]!r}")
        if i > 0 and not pos > out[-1][0]:
            raise ScenarioError(
                source,
                field_name,
                f"positions must be strictly increasing; {row[0]!r} follows {rows[i - 1][0]!r}",
            )
        if not pos < length_m:
            raise ScenarioError(
                source, field_name, f"position {row[0]!r} must be smaller than the track length {length_m}"
            )
        if out and scaled[1:] == out[-1][1:] and (len(row) == 2 or scaled[1] == scaled[2]):
            logger.info("%s: %s repeats the value of its predecessor", source, field_name)
        out.append(scaled)
    return out


def _check_values(
    source: str | Path, key: str, rows: list[tuple[float, ...]], ok: Callable[[float], bool], message: str
) -> None:
    """A :class:`ScenarioError` for the first row whose value (in SI units) is not ``ok``."""
    for i, row in enumerate(rows):
        if not ok(row[1]):
            raise ScenarioError(source, f"{key}.values[{i}][1]", message.format(row[1]))


def _curvature(radius_m: float) -> float:
    """Curvature (1/m, positive to the left) of a TTOBench radius (positive to the right)."""
    return 0.0 if math.isinf(radius_m) else -1.0 / radius_m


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
    if route.tunnels:
        doc["tunnels"] = {
            "units": {"position": "m", "length": "m", "cross section": "m^2"},
            "values": [[t.position_m, t.length_m, t.cross_section_m2] for t in route.tunnels],
        }
    if route.etcs is not None:
        doc["ETCS braking data"] = {
            "M_NVAVADH": {"unit": "-", "value": route.etcs.brake_delay_national_value},
            "Kt_int": {"unit": "-", "value": route.etcs.intervention_correction},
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
