"""Property-based fuzzing of the scenario files (issue #16).

Hypothesis mutates the shipped train and route TOML files and TTOBench tracks, one
mutation per example, from these classes:

* on the parsed document: ``delete`` a key or row, ``rename`` a key (a typo),
  ``wrong_type`` (a string, a boolean, a table where a number belongs, ...), ``extreme``
  numbers (0, 1e-300, 1e308, an integer of 400 digits, inf, nan, 2**63), ``scale`` a
  number, ``shuffle`` the rows of an array (unsorted), ``duplicate_row``;
* on the file's bytes: another ``encoding`` (Latin-1, UTF-16, a BOM), ``truncate``,
  ``nest`` an array 10 to 100 000 deep, insert ``garbage`` bytes.

The property: every mutant either loads into a valid scenario, that is a
:class:`~rail_ocp.model.train_model.TrainModel` builds from it (for a route: its
:class:`~rail_ocp.model.geometry.RouteGeometry` gives finite profiles, and a train is
modelled on it), or raises the project's own error (:class:`~rail_ocp.errors.RailOcpError`,
which the command line turns into one line), within the per-example ``deadline``. One
example in :data:`SIM_EVERY` valid ones also runs a 0.2 s forward simulation.

Tally: ``PYTHONPATH=. python tests/fuzz_tally.py 3000 0`` ran 3000 mutants, 91 per kind
and class (a third trains, routes, tracks; 90 for three TTOBench classes), each under
10 s (the slowest 3.0 s). With the pydantic models: 523 loaded into a valid model,
2477 were refused with a ``RailOcpError``, none crashed or hung. Per class, loaded /
refused (trains, routes, tracks): delete 11/80, 48/43, 44/47; rename 0/91 everywhere;
wrong_type 1/90, 1/90, 2/89; extreme 10/81, 5/86, 19/72; scale 32/59, 58/33, 56/35;
shuffle 48/43, 91/0, 44/47; duplicate_row 7/84, 0/91, 0/91; encoding 0/91, 0/91, 21/70
(a Latin-1 or BOM copy of a pure-ASCII track is the same track); truncate 1/90, 16/75,
0/90; nest 0/91, 0/91, 0/90; garbage 3/88, 5/86, 0/90.

The same mutants against the code before the models (main at ``ec9b76d``, its own
shipped files): 1061 loaded, 1430 refused and 509 (17 %) crashed, with
UnicodeDecodeError 270 (encoding and garbage, TOML), RecursionError 197 (nest),
OverflowError 24 (extreme and wrong_type integers of 400 digits), ZeroDivisionError 15
(routes of 1e308 m) and TypeError 3 (a TTOBench unit given as an object or array).
"""

from __future__ import annotations

import copy
import json
import math
import random
import tomllib
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rail_ocp.errors import RailOcpError
from rail_ocp.scenario import load_route, load_train, parse_route, parse_train, scenario_dir

try:  # present once the files are validated by pydantic (issue #16)
    from rail_ocp.scenario import check_journey
except ImportError:  # pragma: no cover - for the tally against older code

    def check_journey(train: Any, route: Any) -> float:
        return 1.0


from rail_ocp.scenario.consist import reduce_fidelity
from rail_ocp.scenario.ttobench import load_ttobench, parse_ttobench

DOC_MUTATIONS = ("delete", "rename", "wrong_type", "extreme", "scale", "shuffle", "duplicate_row")
BYTE_MUTATIONS = ("encoding", "truncate", "nest", "garbage")
MUTATIONS = DOC_MUTATIONS + BYTE_MUTATIONS

BASES = {
    "train": ("br232_gondola", "class232_freight"),
    "route": ("test",),
    "ttobench": ("00_reference", "00_var_speed_limit_wind", "CH_StGallen_Wil"),
}

SIM_EVERY = 25
"""One valid mutant in this many also runs a short forward simulation."""

WEIRD: tuple[Any, ...] = (
    "",
    "x",
    "1/0",
    True,
    False,
    0,
    -1,
    2**63,
    10**400,
    1e-300,
    1e308,
    -1e308,
    math.inf,
    -math.inf,
    math.nan,
    0.5,
    2.7,
    [],
    [1, 2],
    {},
    {"unit": "m"},
)
EXTREME: tuple[Any, ...] = (
    0,
    0.0,
    -1.0,
    1e-300,
    1e-9,
    1e15,
    1e16,
    1e308,
    10**400,
    2**63,
    math.inf,
    -math.inf,
    math.nan,
)


def base_path(kind: str, name: str) -> Path:
    if kind == "ttobench":
        return scenario_dir() / "ttobench" / f"{name}.json"
    return scenario_dir() / f"{kind}s" / f"{name}.toml"


_TEXT = {
    (kind, name): base_path(kind, name).read_text(encoding="utf-8") for kind in BASES for name in BASES[kind]
}
_DOCS = {
    key: (json.loads(text) if key[0] == "ttobench" else tomllib.loads(text)) for key, text in _TEXT.items()
}
_TEST_ROUTE = load_route("test")
_PAPER_TRAIN = load_train("br232_gondola")


# --------------------------------------------------------------------------- mutations


def _nodes(doc: Any, path: tuple[Any, ...] = ()) -> list[tuple[tuple[Any, ...], Any]]:
    """Every node below ``doc`` (not ``doc`` itself), as (path, value)."""
    out: list[tuple[tuple[Any, ...], Any]] = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for key, value in items:
        out.append(((*path, key), value))
        out += _nodes(value, (*path, key))
    return out


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    for key in path[:-1]:
        doc = doc[key]
    return doc


def _typo(key: str, rnd: random.Random) -> str:
    i = rnd.randrange(len(key)) if key else 0
    edits = [
        key[:i] + key[i + 1 :],
        key[:i] + key[i : i + 1] * 2 + key[i + 1 :],
        key[:i] + key[i + 1 : i + 2] + key[i : i + 1] + key[i + 2 :],
        key.upper(),
        key + "_x",
    ]
    return rnd.choice([e for e in edits if e != key] or [key + "_x"])


def mutate_doc(doc: Any, mutation: str, rnd: random.Random) -> Any:
    """A mutated deep copy of a parsed document."""
    doc = copy.deepcopy(doc)
    nodes = _nodes(doc)
    numbers = [(p, v) for p, v in nodes if isinstance(v, int | float) and not isinstance(v, bool)]
    lists = [(p, v) for p, v in nodes if isinstance(v, list) and len(v) >= 2]
    keyed = [(p, v) for p, v in nodes if isinstance(p[-1], str)]
    if mutation == "delete":
        path, _ = rnd.choice(nodes)
        del _parent(doc, path)[path[-1]]
    elif mutation == "rename":
        path, value = rnd.choice(keyed)
        parent = _parent(doc, path)
        del parent[path[-1]]
        parent[_typo(path[-1], rnd)] = value
    elif mutation == "wrong_type":
        path, value = rnd.choice(nodes)
        _parent(doc, path)[path[-1]] = rnd.choice([w for w in WEIRD if type(w) is not type(value)])
    elif mutation in ("extreme", "scale"):
        path, value = rnd.choice(numbers)
        if mutation == "extreme":
            new = rnd.choice(EXTREME)
        else:
            new = value * rnd.choice((-1, -0.5, 0.5, 2, 10, 1000, 1e-3))
        _parent(doc, path)[path[-1]] = new
    elif mutation == "shuffle":
        _, rows = rnd.choice(lists)
        rnd.shuffle(rows)
    elif mutation == "duplicate_row":
        _, rows = rnd.choice(lists)
        rows.insert(rnd.randrange(len(rows) + 1), copy.deepcopy(rnd.choice(rows)))
    else:
        raise ValueError(mutation)
    return doc


def mutate_bytes(text: str, mutation: str, rnd: random.Random, json_doc: bool) -> bytes:
    """The file's text, mutated as bytes."""
    data = text.encode("utf-8")
    if mutation == "encoding":
        choice = rnd.randrange(4)
        if choice == 0:
            return text.encode("latin-1", errors="replace")
        if choice == 1:
            return text.encode("utf-16")
        if choice == 2:
            return b"\xef\xbb\xbf" + data
        i = rnd.randrange(len(data))
        return data[:i] + b"\xff\xfe" + data[i:]
    if mutation == "truncate":
        return data[: rnd.randrange(len(data))]
    if mutation == "nest":
        depth = rnd.choice((10, 1000, 100_000))
        deep = b"[" * depth + b"]" * depth
        if json_doc:
            return data.replace(b"{", b'{"deep": ' + deep + b", ", 1)
        return b"deep = " + deep + b"\n" + data
    if mutation == "garbage":
        i = rnd.randrange(len(data))
        return data[:i] + bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 9))) + data[i:]
    raise ValueError(mutation)


# --------------------------------------------------------------------------- the property


def _finite_profiles(route: Any) -> None:
    from rail_ocp.model.geometry import RouteGeometry

    geometry = RouteGeometry(route)
    s = np.linspace(0.0, route.length_m, 64)
    assert np.all(np.isfinite(geometry.gradient_at(s))), route
    assert np.all(np.isfinite(geometry.curvature_at(s))), route


def _model(train: Any, route: Any, simulate: bool) -> None:
    from rail_ocp.model.train_model import ModelOptions, TrainModel

    check_journey(train, route)
    if len(train.bodies) > 20:  # keep an example cheap: the train's vehicles, as bodies
        train = reduce_fidelity(train, "vehicle")
    model = TrainModel(train, route, ModelOptions(yaw=len(train.bodies) <= 20))
    assert model.nb == len(train.bodies)
    if simulate:
        from rail_ocp.simulate.integrate import IntegratorSettings, simulate_forward

        # Normally the finish is not reached in 0.2 s, a RailOcpError after a real
        # integration; a mutant that gets there has finite results.
        sol = simulate_forward(model, 5.6, settings=IntegratorSettings(t_max_s=0.2, dt_s=0.05, compile=False))
        assert np.all(np.isfinite(sol.speeds_mps))


def outcome(kind: str, name: str, mutation: str, rnd: random.Random, workdir: Path) -> str:
    """``"loaded"`` or ``"refused"`` for one mutant; any other exception propagates.

    Parameters
    ----------
    kind, name
        The shipped file (``"train"``, ``"route"`` or ``"ttobench"``, and its name).
    mutation
        One of :data:`MUTATIONS`.
    rnd
        The source of every random choice.
    workdir
        Where a byte-mutated file is written.
    """
    simulate = rnd.randrange(SIM_EVERY) == 0
    try:
        if mutation in BYTE_MUTATIONS:
            path = workdir / ("mutant.json" if kind == "ttobench" else "mutant.toml")
            path.write_bytes(mutate_bytes(_TEXT[kind, name], mutation, rnd, kind == "ttobench"))
            loaded = {"train": load_train, "route": load_route, "ttobench": load_ttobench}[kind](path)
        else:
            doc = mutate_doc(_DOCS[kind, name], mutation, rnd)
            parse = {"train": parse_train, "route": parse_route, "ttobench": parse_ttobench}[kind]
            loaded = parse(doc, f"<{name} mutant>")
        if kind == "train":
            assert loaded.mass_kg > 0 and math.isfinite(loaded.mass_kg)
            _model(loaded, _TEST_ROUTE, simulate and len(loaded.bodies) <= 20)
        else:
            _finite_profiles(loaded)
            _model(reduce_fidelity(_PAPER_TRAIN, "point"), loaded, simulate and loaded.length_m < 1000)
    except RailOcpError:
        return "refused"
    return "loaded"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _fuzz(kind: str, max_examples: int) -> Any:
    @settings(
        max_examples=max_examples,
        deadline=timedelta(seconds=10),
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
        derandomize=True,
    )
    @given(name=st.sampled_from(BASES[kind]), mutation=st.sampled_from(MUTATIONS), rnd=st.randoms())
    def run(workdir: Path, name: str, mutation: str, rnd: random.Random) -> None:
        assert outcome(kind, name, mutation, rnd, workdir) in ("loaded", "refused")

    return run


test_mutated_train_files = _fuzz("train", 60)
test_mutated_route_files = _fuzz("route", 60)
test_mutated_ttobench_tracks = _fuzz("ttobench", 60)
