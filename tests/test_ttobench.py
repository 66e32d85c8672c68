"""TTOBench import/export: the shipped tracks against their source data, and bad files."""

from __future__ import annotations

import csv
import itertools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rail_ocp.model.geometry import RouteGeometry
from rail_ocp.scenario import Route, ScenarioError, load_route, scenario_dir
from rail_ocp.scenario.ttobench import (
    DEFAULT_SMOOTHING_LENGTH_M,
    known_ttobench,
    load_ttobench,
    route_to_ttobench,
    write_ttobench,
)

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "ttobench-v1.5" / "tracks"
SHIPPED = scenario_dir() / "ttobench"
REAL = [
    "CH_StGallen_Wil",
    "CH_Fribourg_Bern",
    "CH_Stadelhofen_Altstetten",
    "SE_Vasteras_Kolback",
    "CN_Songjiazhuang_Yizhuang",
]


def raw(track_id: str) -> dict:
    """The shipped JSON document, read without rail_ocp."""
    return json.loads((SHIPPED / f"{track_id}.json").read_text())


def close(actual: object, expected: object, rel: float = 1e-12) -> None:
    """Profiles (tuples of tuples) equal to relative tolerance ``rel``."""
    np.testing.assert_allclose(
        np.array(actual, dtype=float), np.array(expected, dtype=float), rtol=rel, atol=0
    )


def raw_kappa(radius: float | str) -> float:
    """Curvature, positive to the left, of a TTOBench radius (positive to the right)."""
    return 0.0 if radius == "infinity" else -1.0 / radius


@pytest.fixture(scope="module")
def tracks_csv() -> dict[str, dict[str, str]]:
    path = SHARED / "tracks.csv"
    if not path.is_file():
        pytest.skip(f"{path} not available")
    with path.open() as fh:
        return {row["ID"]: row for row in csv.DictReader(fh)}


# --------------------------------------------------------------------------- shipped data


def test_sixteen_tracks_ship_with_license() -> None:
    ids = known_ttobench()
    assert len(ids) == 16  # TTOBench v1.5: v1.2's fifteen and 00_reference_with_tunnels
    assert set(REAL) <= set(ids)
    for name in ("LICENSE", "README.md", "SOURCE.txt"):
        assert (SHIPPED / name).is_file()
    assert "BSD 2-Clause" in (SHIPPED / "LICENSE").read_text()


def test_shipped_files_equal_source() -> None:
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} not available")
    sources = sorted(p.name for p in SHARED.glob("*.json"))
    assert sources == sorted(f"{i}.json" for i in known_ttobench())
    for name in sources:
        assert (SHIPPED / name).read_bytes() == (SHARED / name).read_bytes(), name


@pytest.mark.parametrize("track_id", known_ttobench())
def test_every_track_loads(track_id: str) -> None:
    doc = raw(track_id)
    route = load_route(f"ttobench:{track_id}")
    stops = doc["stops"]["values"]
    assert isinstance(route, Route)
    assert route.name == doc["metadata"]["id"] == track_id
    assert route.length_m == stops[-1]
    assert route.stops_m == tuple(stops)
    assert route.finish_position_m == stops[-1]
    assert route.finish_body == "front"
    assert route.start_rear_position_m == 0.0
    assert route.smoothing_length_m == DEFAULT_SMOOTHING_LENGTH_M
    assert route.altitude_m == doc.get("altitude", {}).get("value", 0.0)
    assert [s[0] for s in route.sections] == [f"stop{i}-stop{i + 1}" for i in range(len(stops) - 1)]
    assert [(a, b) for _, a, b in route.sections] == list(itertools.pairwise(stops))
    assert route.source == str(SHIPPED / f"{track_id}.json")
    # profiles, converted from the raw file entry by entry
    close(route.speed_limits_mps, [(p, v / 3.6) for p, v in doc["speed limits"]["values"]], 1e-15)
    close(
        route.gradients,
        [(p, g / 1000.0) for p, g in doc.get("gradients", {"values": [[0.0, 0.0]]})["values"]],
        1e-15,
    )
    curv = doc.get("curvatures", {"values": [[0.0, "infinity", "infinity"]]})["values"]
    close(route.curvatures, [(p, raw_kappa(a), raw_kappa(b)) for p, a, b in curv], 1e-15)


def test_load_route_accepts_a_json_path(tmp_path: Path) -> None:
    path = tmp_path / "copy.json"
    path.write_text((SHIPPED / "SE_Vasteras_Kolback.json").read_text())
    route = load_route(str(path))
    assert route.name == "SE_Vasteras_Kolback"
    assert route.source == str(path)


@pytest.mark.parametrize("track_id", REAL)
def test_real_tracks_match_tracks_csv(track_id: str, tracks_csv: dict[str, dict[str, str]]) -> None:
    row = tracks_csv[track_id]
    route = load_ttobench(f"ttobench:{track_id}")
    assert route.length_m == pytest.approx(float(row["Length [m]"]), abs=0.05)
    assert len(route.stops_m) == int(row["Num stops [-]"])
    speeds = [v for _, v in route.speed_limits_mps]
    assert min(speeds) == pytest.approx(float(row["Min speed limit [km/h]"]) / 3.6, rel=1e-12)
    assert max(speeds) == pytest.approx(float(row["Max speed limit [km/h]"]) / 3.6, rel=1e-12)
    grads = [g for _, g in route.gradients]
    # tracks.csv rounds to 0.1 permil
    assert min(grads) == pytest.approx(float(row["Min gradient [permil]"]) / 1000.0, abs=0.051e-3)
    assert max(grads) == pytest.approx(float(row["Max gradient [permil]"]) / 1000.0, abs=0.051e-3)
    kappas = [abs(k) for _, a, b in route.curvatures for k in (a, b) if k != 0.0]
    min_radius = 1.0 / max(kappas) if kappas else math.inf
    assert min_radius == pytest.approx(float(row["Min (abs) radius [m]"]), abs=0.05)
    # tracks.csv's intervals are those between the breakpoints of all three profiles
    breaks = {p for p, *_ in (*route.speed_limits_mps, *route.gradients, *route.curvatures)}
    intervals = np.diff(sorted(breaks | {route.length_m}))
    assert len(intervals) == int(row["Num intervals [-]"])
    assert intervals.min() == pytest.approx(float(row["Min interval [m]"]), abs=0.05)
    assert intervals.max() == pytest.approx(float(row["Max interval [m]"]), abs=0.05)


# --------------------------------------------------------------------------- curvature


def test_clothoid_curvature_is_linear_between_its_radii() -> None:
    doc = raw("CH_StGallen_Wil")
    route = load_ttobench("ttobench:CH_StGallen_Wil")
    geometry = RouteGeometry(route)
    w = route.smoothing_length_m
    entries = doc["curvatures"]["values"]
    ends = [e[0] for e in entries[1:]] + [doc["stops"]["values"][-1]]
    checked = 0
    for (start, r0, r1), end in zip(entries, ends, strict=True):
        length = end - start
        if r0 == r1 or length < 4 * w:
            continue
        k0, k1 = raw_kappa(r0), raw_kappa(r1)
        s = start + np.array([w, 0.3 * length, 0.5 * length, 0.8 * length, length - w])
        expected = k0 + (k1 - k0) * (s - start) / length
        # Real tracks are evaluated through a cubic B-spline lookup table (route.py), exact
        # for linear curvature but for ringing of order 1e-7 relative near transitions.
        np.testing.assert_allclose(geometry.curvature_at(s), expected, rtol=1e-6, atol=1e-9)
        checked += 1
    assert checked > 50  # the track has 119 clothoids


def test_heading_is_the_integral_of_the_curvature() -> None:
    doc = raw("CH_StGallen_Wil")
    route = load_ttobench("ttobench:CH_StGallen_Wil")
    geometry = RouteGeometry(route)
    entries = doc["curvatures"]["values"]
    ends = [e[0] for e in entries[1:]] + [doc["stops"]["values"][-1]]
    # exact: integral of the piecewise-linear raw curvature, segment by segment
    theta = 0.0
    for (start, r0, r1), end in zip(entries, ends, strict=True):
        assert geometry.heading_at(np.array(start)) == pytest.approx(theta, abs=1e-10)
        theta += 0.5 * (raw_kappa(r0) + raw_kappa(r1)) * (end - start)
    assert geometry.heading_at(np.array(route.length_m)) == pytest.approx(theta, abs=1e-10)
    # The smoothed curvature the model sees turns the track by the same angle, away from
    # the transitions (w/2 either side of a breakpoint) and from the start (see the
    # test below). Inside a clothoid the smoothed kink at its start leaves a small lead of
    # about 0.018 w^2 dkappa/ds (< 1e-4 rad here), which the kink at its end takes back.
    w = route.smoothing_length_m
    s = np.linspace(w, route.length_m, 300_001)
    kappa = geometry.curvature_at(s)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(s))])
    turned = geometry.heading_at(s) - geometry.heading_at(s[:1])
    breaks = np.array([e[0] for e in entries] + [np.inf])
    after = np.searchsorted(breaks, s)  # index of the first breakpoint at or after s
    gap = np.minimum(breaks[after] - s, s - breaks[np.maximum(after - 1, 0)])
    away = gap > 0.5 * w
    assert away.mean() > 0.8
    np.testing.assert_allclose(integral[away], turned[away], atol=1e-4)
    assert abs(turned[-1]) > 0.5  # the track does turn (by 0.7 rad net)


def test_smoothed_curvature_is_exact_at_the_start_of_a_curved_track() -> None:
    doc = raw("CH_StGallen_Wil")
    first = doc["curvatures"]["values"][0]
    assert first[0] == 0.0 and first[1] != "infinity"  # the track starts in a curve
    route = load_ttobench("ttobench:CH_StGallen_Wil")
    geometry = RouteGeometry(route)
    s = np.linspace(0.0, 0.5 * route.smoothing_length_m, 11)
    np.testing.assert_allclose(geometry.curvature_at(s), raw_kappa(first[1]), rtol=1e-6)  # table, see above


def test_positive_radius_is_a_right_hand_turn(tmp_path: Path) -> None:
    radius_m, start_m, arc_m = 500.0, 100.0, 300.0
    doc = {
        "metadata": {"id": "right_turn", "library version": "TTOBench v1.2"},
        "stops": {"unit": "m", "values": [0.0, 1000.0]},
        "speed limits": {"units": {"position": "m", "velocity": "km/h"}, "values": [[0.0, 80]]},
        "curvatures": {
            "units": {"position": "m", "radius at start": "m", "radius at end": "m"},
            "values": [
                [0.0, "infinity", "infinity"],
                [start_m, radius_m, radius_m],
                [start_m + arc_m, "infinity", "infinity"],
            ],
        },
    }
    path = tmp_path / "right.json"
    path.write_text(json.dumps(doc))
    geometry = RouteGeometry(load_ttobench(str(path)))
    assert geometry.curvature_at([start_m + 0.5 * arc_m])[0] == pytest.approx(-1.0 / radius_m)
    # clockwise: the heading decreases by the arc angle
    assert geometry.heading_at(np.array(1000.0)) == pytest.approx(-arc_m / radius_m)
    x, y = geometry.xy_at(np.array([start_m + arc_m]))
    angle = arc_m / radius_m
    assert x[0] == pytest.approx(start_m + radius_m * math.sin(angle))
    assert y[0] == pytest.approx(-radius_m * (1.0 - math.cos(angle)))  # to the right of +x


def test_right_hand_curves_of_a_real_track_turn_clockwise() -> None:
    doc = raw("CH_StGallen_Wil")
    geometry = RouteGeometry(load_ttobench("ttobench:CH_StGallen_Wil"))
    entries = doc["curvatures"]["values"]
    ends = [e[0] for e in entries[1:]] + [doc["stops"]["values"][-1]]
    signs = set()
    for (start, r0, r1), end in zip(entries, ends, strict=True):
        if r0 == r1 and r0 != "infinity":
            turn = geometry.heading_at(np.array(end)) - geometry.heading_at(np.array(start))
            assert np.sign(turn) == -np.sign(r0)
            signs.add(np.sign(r0))
    assert signs == {-1.0, 1.0}


# --------------------------------------------------------------------------- bad files


def good_doc() -> dict:
    return {
        "metadata": {"id": "small", "library version": "TTOBench v1.2"},
        "altitude": {"unit": "m", "value": 10.0},
        "stops": {"unit": "m", "values": [0.0, 500.0, 1000.0]},
        "speed limits": {"units": {"position": "m", "velocity": "km/h"}, "values": [[0.0, 80], [400.0, 60]]},
        "gradients": {
            "units": {"position": "m", "slope": "permil"},
            "values": [[0.0, 0.0], [100.0, 5.0], [300.0, -2.0]],
        },
        "curvatures": {
            "units": {"position": "m", "radius at start": "m", "radius at end": "m"},
            "values": [[0.0, "infinity", "infinity"], [200.0, "infinity", 800.0], [260.0, 800.0, 800.0]],
        },
    }


def test_small_good_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "small.json"
    path.write_text(json.dumps(good_doc()))
    route = load_ttobench(str(path))
    assert route.length_m == 1000.0
    assert route.altitude_m == 10.0
    close(route.speed_limits_mps, [(0.0, 80 / 3.6), (400.0, 60 / 3.6)])
    close(route.gradients, [(0.0, 0.0), (100.0, 0.005), (300.0, -0.002)])
    close(route.curvatures, [(0.0, 0.0, 0.0), (200.0, 0.0, -1 / 800), (260.0, -1 / 800, -1 / 800)])
    assert [n for n, _, _ in route.sections] == ["stop0-stop1", "stop1-stop2"]


def test_units_are_honoured(tmp_path: Path) -> None:
    doc = good_doc()
    doc["stops"] = {"unit": "km", "values": [0.0, 0.5, 1.0]}
    doc["speed limits"] = {
        "units": {"position": "km", "velocity": "m/s"},
        "values": [[0.0, 20.0], [0.4, 15.0]],
    }
    doc["gradients"]["units"]["slope"] = "percent"
    path = tmp_path / "units.json"
    path.write_text(json.dumps(doc))
    route = load_ttobench(str(path))
    assert route.length_m == 1000.0
    close(route.speed_limits_mps, [(0.0, 20.0), (400.0, 15.0)])
    close(route.gradients, [(0.0, 0.0), (100.0, 0.05), (300.0, -0.02)])


def test_optional_fields_may_be_omitted(tmp_path: Path) -> None:
    doc = good_doc()
    for key in ("altitude", "gradients", "curvatures"):
        del doc[key]
    path = tmp_path / "level.json"
    path.write_text(json.dumps(doc))
    route = load_ttobench(str(path))
    assert route.altitude_m == 0.0
    geometry = RouteGeometry(route)
    s = np.linspace(0.0, 1000.0, 11)
    np.testing.assert_array_equal(geometry.gradient_at(s), 0.0)
    np.testing.assert_array_equal(geometry.curvature_at(s), 0.0)


def _set(doc: dict, keys: tuple, value: object) -> None:
    for key in keys[:-1]:
        doc = doc[key]
    doc[keys[-1]] = value


BAD = {
    "missing metadata id": (("metadata", "id"), None, "metadata.id"),
    "empty metadata id": (("metadata", "id"), "", "metadata.id"),
    "decreasing gradient positions": (("gradients", "values", 2, 0), 50.0, "gradients.values[2]"),
    "repeated speed limit position": (("speed limits", "values", 1, 0), 0.0, "speed limits.values[1]"),
    "first curvature not at 0": (("curvatures", "values", 0, 0), 5.0, "curvatures.values[0]"),
    "gradient at the end": (("gradients", "values", 2, 0), 1000.0, "gradients.values[2]"),
    "unknown velocity unit": (("speed limits", "units", "velocity"), "mph", "speed limits.units.velocity"),
    "unknown slope unit": (("gradients", "units", "slope"), "degrees", "gradients.units.slope"),
    "unknown radius unit": (("curvatures", "units", "radius at end"), "ft", "curvatures.units.radius at end"),
    "unknown stops unit": (("stops", "unit"), "miles", "stops.unit"),
    "first stop not at 0": (("stops", "values", 0), 10.0, "stops.values[0]"),
    "decreasing stops": (("stops", "values", 2), 400.0, "stops.values[2]"),
    "zero radius": (("curvatures", "values", 2, 1), 0, "curvatures.values[2][1]"),
    "text radius": (("curvatures", "values", 2, 2), "straight", "curvatures.values[2][2]"),
    "negative speed": (("speed limits", "values", 1, 1), -60, "speed limits.values[1][1]"),
    "string gradient": (("gradients", "values", 1, 1), "5", "gradients.values[1][1]"),
    "gradient as ratio": (("gradients", "values", 1, 1), 500.0, "gradients.values[1][1]"),
    "pair for a triple": (("curvatures", "values", 1), [200.0, 800.0], "curvatures.values[1][2]"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_field_names_file_and_field(case: str, tmp_path: Path) -> None:
    keys, value, field = BAD[case]
    doc = good_doc()
    if value is None:
        parent = doc
        for key in keys[:-1]:
            parent = parent[key]
        del parent[keys[-1]]
    else:
        _set(doc, keys, value)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ScenarioError) as info:
        load_ttobench(str(path))
    assert info.value.field == field
    assert str(path) in str(info.value)
    assert f"'{field}'" in str(info.value)


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"stops": {"values": [0, 1]}}, "metadata"),
        ({"metadata": {"id": "x"}, "speed limits": {"values": [[0, 50]]}}, "stops"),
        ({"metadata": {"id": "x"}, "stops": {"values": [0, 1]}}, "speed limits"),
        ([1, 2, 3], "route"),
    ],
)
def test_missing_required_fields(doc: object, field: str, tmp_path: Path) -> None:
    path = tmp_path / "missing.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ScenarioError, match=f"'{field}'") as info:
        load_ttobench(str(path))
    assert str(path) in str(info.value)


def test_invalid_json_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"metadata": {"id": "x",}')
    with pytest.raises(ScenarioError, match="not valid JSON") as info:
        load_route(str(path))
    assert str(path) in str(info.value)
    assert info.value.field == "route"


def test_missing_file_and_unknown_id() -> None:
    with pytest.raises(ScenarioError, match="file not found"):
        load_ttobench("/nonexistent/track.json")
    with pytest.raises(ScenarioError, match="unknown TTOBench track") as info:
        load_route("ttobench:CH_Nowhere")
    assert info.value.field == "route"
    assert "CH_StGallen_Wil" in str(info.value)  # lists the known tracks
    with pytest.raises(ScenarioError, match="unknown TTOBench track"):
        load_ttobench("ttobench:../routes/test")


# --------------------------------------------------------------------------- export


def _no_repeats(values: list[list]) -> bool:
    return all(a[1:] != b[1:] or (len(b) == 3 and b[1] != b[2]) for a, b in itertools.pairwise(values))


def test_test_route_exports_in_ttobench_units(tmp_path: Path) -> None:
    """The exported values come from test.toml itself, read here without rail_ocp."""
    toml = tomllib.loads((scenario_dir() / "routes" / "test.toml").read_text())
    curve = next(s for s in toml["sections"] if s["name"] == "curve")
    incline = next(s for s in toml["sections"] if s["name"] == "incline")
    path = write_ttobench(load_route("test"), tmp_path / "out" / "test.json")
    doc = json.loads(path.read_text())
    assert doc["metadata"]["id"] == "test"
    assert doc["speed limits"]["values"] == [[0.0, pytest.approx(toml["speed_limits"][0]["speed_mps"] * 3.6)]]
    num, den = incline["gradient"].split("/")
    assert doc["gradients"]["values"][1] == [5.0, pytest.approx(1000.0 * float(num) / float(den))]
    curvs = doc["curvatures"]["values"]
    assert len(curvs) == 3  # the five straight sections before the curve are merged
    assert curvs[0] == [0.0, "infinity", "infinity"]
    assert curvs[1] == [25.0, pytest.approx(-curve["radius_m"]), pytest.approx(-curve["radius_m"])]  # left
    assert curvs[2][0] == pytest.approx(25.0 + math.pi / 2 * curve["radius_m"])
    assert curvs[2][1:] == ["infinity", "infinity"]
    for key in ("speed limits", "gradients", "curvatures"):
        assert _no_repeats(doc[key]["values"]), key
    assert not list(path.parent.glob(".*.tmp"))  # written atomically, no leftovers


def _same_route(a: Route, b: Route) -> None:
    assert b.length_m == a.length_m
    assert b.altitude_m == a.altitude_m
    ga, gb = RouteGeometry(a), RouteGeometry(b)
    s = np.linspace(0.0, a.length_m, 20_001)
    np.testing.assert_allclose(gb.gradient_at(s), ga.gradient_at(s), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gb.curvature_at(s), ga.curvature_at(s), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gb.heading_at(s), ga.heading_at(s), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.array(gb.xy_at(s)), np.array(ga.xy_at(s)), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(gb.altitude_at(s), ga.altitude_at(s), rtol=1e-12, atol=1e-12)
    limits_a = [a.speed_limit_at(x) for x in s]
    limits_b = [b.speed_limit_at(x) for x in s]
    np.testing.assert_allclose(limits_b, limits_a, rtol=1e-14)


def test_round_trip_of_the_toml_test_route(tmp_path: Path) -> None:
    route = load_route("test")
    path = write_ttobench(route, tmp_path / "test.json")
    back = load_ttobench(str(path), smoothing_length_m=route.smoothing_length_m)
    _same_route(route, back)
    # the breakpoints themselves, after merging repeats
    close(back.gradients, route.gradients, 1e-14)
    straight_merged = [
        c for i, c in enumerate(route.curvatures) if i == 0 or c[1:] != route.curvatures[i - 1][1:]
    ]
    close(back.curvatures, straight_merged, 1e-14)
    close(back.speed_limits_mps, route.speed_limits_mps, 1e-14)


@pytest.mark.parametrize("track_id", ["CH_StGallen_Wil", "CN_Songjiazhuang_Yizhuang"])
def test_round_trip_of_a_real_track(track_id: str, tmp_path: Path) -> None:
    route = load_ttobench(f"ttobench:{track_id}")
    path = write_ttobench(route, tmp_path / f"{track_id}.json")
    doc, original = json.loads(path.read_text()), raw(track_id)
    assert doc["metadata"]["id"] == track_id
    assert doc["stops"]["values"] == original["stops"]["values"]
    assert doc["altitude"]["value"] == original["altitude"]["value"]
    for key in ("speed limits", "gradients", "curvatures"):
        if key not in original:
            assert key not in doc
            continue
        assert len(doc[key]["values"]) == len(original[key]["values"]), key
        for mine, theirs in zip(doc[key]["values"], original[key]["values"], strict=True):
            assert mine[0] == theirs[0]
            for m, t in zip(mine[1:], theirs[1:], strict=True):
                assert m == t if isinstance(t, str) else m == pytest.approx(t, rel=1e-14)
    back = load_ttobench(str(path))
    close(back.speed_limits_mps, route.speed_limits_mps, 1e-14)
    close(back.gradients, route.gradients, 1e-14)
    close(back.curvatures, route.curvatures, 1e-14)
    assert back.stops_m == route.stops_m
    assert back.sections == route.sections


def test_export_merges_repeats_but_not_repeated_clothoids() -> None:
    route = Route(
        name="made up-name",
        length_m=100.0,
        gradients=((0.0, 0.01), (10.0, 0.01), (20.0, 0.0)),
        curvatures=(
            (0.0, 0.0, 0.0),
            (10.0, 0.0, 0.0),
            (30.0, 0.0, 0.01),
            (40.0, 0.0, 0.01),
            (50.0, 0.01, 0.01),
        ),
        speed_limits_mps=((0.0, 10.0), (50.0, 10.0), (60.0, 5.0)),
    )
    doc = route_to_ttobench(route)
    assert doc["metadata"]["id"] == "made_up_name"
    assert [g[0] for g in doc["gradients"]["values"]] == [0.0, 20.0]
    assert [v[0] for v in doc["speed limits"]["values"]] == [0.0, 60.0]
    # two clothoids in a row are two clothoids, not one
    assert [c[0] for c in doc["curvatures"]["values"]] == [0.0, 30.0, 40.0, 50.0]
    assert doc["curvatures"]["values"][1] == [30.0, "infinity", -100.0]


# --------------------------------------------------------------------------- plots


@pytest.mark.parametrize("spec", ["test", "ttobench:CH_StGallen_Wil"])
def test_plot_route_writes_pngs(spec: str, tmp_path: Path) -> None:
    from rail_ocp.reports.route_plot import plot_route

    paths = plot_route(load_route(spec), tmp_path, prefix="r")
    assert [p.name for p in paths] == ["r_profile.png", "r_plan.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 10_000


# --------------------------------------------------------------------------- lookup tables


def _points_on(route_length_m: float, grid: np.ndarray) -> np.ndarray:
    """Random chainages on the line, and grid points (where the spline's pieces join)."""
    rng = np.random.default_rng(7)
    on_line = grid[(grid > 0) & (grid < route_length_m)]
    return np.concatenate([rng.uniform(0.0, route_length_m, 400), on_line[:: max(1, on_line.size // 400)]])


def test_bernstein_table_is_the_fitted_spline_with_its_derivatives() -> None:
    """The table the model reads (value, slope and curvature of both profiles in Bernstein
    form) against the CasADi B-spline it was converted from, differentiated by AD."""
    import casadi as ca

    route = load_ttobench("ttobench:CH_StGallen_Wil")
    geometry = RouteGeometry(route)
    if not geometry._bernstein_works:
        pytest.skip("this CasADi evaluates B-splines with repeated knots wrongly (the fallback is in use)")
    fitted = geometry._profile_table
    s = ca.MX.sym("s")
    d1 = ca.jacobian(fitted(s), s)
    reference = ca.Function("ref", [s], [fitted(s), d1, ca.jacobian(d1, s)])
    pts = _points_on(route.length_m, geometry._profile_grid)
    expected = np.vstack([np.array(o) for o in reference.map(pts.size)(pts.reshape(1, -1))])
    got = np.array(geometry._taylor_table.map(pts.size)(pts.reshape(1, -1)))
    values = np.array(geometry._value_table.map(pts.size)(pts.reshape(1, -1)))
    for row in range(6):
        scale = np.max(np.abs(expected[row]))
        assert scale > 0
        np.testing.assert_allclose(got[row], expected[row], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(values, expected[:2], rtol=0, atol=1e-12 * np.max(np.abs(expected[:2])))


def test_taylor_profiles_give_the_derivatives_of_the_lookup() -> None:
    """``profiles_taylor``: an expression of the profiles at several bodies, differentiated
    once and twice and then substituted, equals the same expression differentiated by AD
    through the fitted spline itself."""
    import casadi as ca

    route = load_ttobench("ttobench:CH_StGallen_Wil")
    geometry = RouteGeometry(route)
    fitted = geometry._profile_table
    x = ca.SX.sym("x", 2)
    s = ca.vertcat(*[x[0] - 20.0 * j + (j + 1) * x[1] for j in range(4)])
    weights = ca.DM(np.linspace(0.5, 2.0, 8))

    def expression(grad: ca.SX, kappa: ca.SX) -> ca.SX:
        prof = ca.vertcat(grad, kappa)
        return ca.dot(weights, prof) ** 2 + ca.sin(100.0 * ca.sum1(grad)) + ca.sum1(kappa * grad)

    both = ca.horzcat(*[fitted(s[j]) for j in range(4)])
    e_ref = expression(both[0, :].T, both[1, :].T)
    prof, symbols, values = geometry.profiles_taylor(s)
    # 6 coefficients and sigma per body; none where this CasADi falls back to its own AD
    assert symbols.numel() == values.numel() == (4 * 7 if geometry._bernstein_works else 0)
    e_tay = expression(prof[:4], prof[4:])
    ref = ca.Function("ref", [x], [e_ref, ca.jacobian(e_ref, x), ca.hessian(e_ref, x)[0]])
    tay = ca.Function(
        "tay",
        [x],
        ca.substitute([e_tay, ca.jacobian(e_tay, x), ca.hessian(e_tay, x)[0]], [symbols], [values]),
    )
    for point in ([1234.5, 0.01], [15900.3, -0.02], [20.0, 0.0], [29000.0, 0.1]):
        for a, b in zip(ref(point), tay(point), strict=True):
            a, b = np.array(a), np.array(b)
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-11 * max(np.max(np.abs(a)), 1e-300))


def test_short_profiles_have_nothing_to_substitute() -> None:
    import casadi as ca

    geometry = RouteGeometry(load_route("test"))  # the paper's route: a few breakpoints, no table
    s = ca.SX.sym("s", 3)
    prof, symbols, values = geometry.profiles_taylor(s)
    assert symbols.numel() == values.numel() == 0
    grad, kappa = geometry.profiles_expr(s)
    f = ca.Function("f", [s], [prof - ca.vertcat(grad, kappa)])
    assert np.max(np.abs(np.array(f([1.0, 7.5, 30.0])))) == 0.0
