"""Consist generation: wagon count, load and model fidelity of a train scenario.

Pipeline position: scenario TOML -> **consist** (``Train``) -> model.

:func:`load_consist` reads a train TOML, changes its ``[[consist]]`` before the scenario
parser sees it, and reduces the resulting :class:`~rail_ocp.scenario.Train` to the wanted
fidelity with :func:`reduce_fidelity`.

TOML additions
--------------
Two optional keys, read here and removed before :func:`rail_ocp.scenario.parse_train`
is called (which accepts and ignores them, so that :func:`~rail_ocp.scenario.load_train`
reads the same file)::

    [loads]                      # load name -> vehicle type of the wagons
    loaded = "eanos_loaded"
    empty = "eanos_empty"

    [[consist]]
    vehicle = "eanos_loaded"
    name = "wagon"
    count = 40
    wagon = true                 # the entry that ``wagons=`` and ``load=`` change

If no entry is flagged ``wagon = true``, the *last* entry is taken as the wagon entry,
provided the consist has more than one entry and the last one's vehicle type has no
motors (so ``br232_gondola``'s single Gondola can be repeated). ``load=`` needs a
``[loads]`` table; a file without one (``br232_gondola``) raises :class:`ScenarioError`.

Fidelities
----------
``"multibody"``
    The train as written: every wheelset, bogie and carbody a body (paper Eqs. 1-15).
``"vehicle"``
    One body per vehicle at the vehicle's centre of mass, carrying the vehicle's mass and
    its yaw inertia about that point (parallel-axis theorem along the track). Only the
    couplers remain as links. Each motor acts on the vehicle body once per wheelset it
    drove, so the count of powered wheelsets, which multiplies Eq. (7)'s force, is kept.
``"point"``
    One body for the whole train, at the train's centre of mass, with no links. Every
    vehicle keeps its own Davis coefficients and points at that body: the model shares a
    vehicle's resistance among that vehicle's bodies by mass, so a vehicle whose only
    body is the train body applies its full resistance to it, once per vehicle. Route
    start and finish conditions apply to that single point (the train has no length).

In steady state on level, straight track all three give the same speed: the internal
link forces cancel and traction, resistance and mass are unchanged.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path
from typing import Any

from rail_ocp.errors import SettingsError
from rail_ocp.scenario.loader import parse_train, read_toml, resolve
from rail_ocp.scenario.ttobench_train import is_ttobench_train, load_ttobench_train
from rail_ocp.scenario.types import Body, Link, Motor, ScenarioError, Train

__all__ = [
    "FIDELITIES",
    "POINT_BODY",
    "adjust_consist",
    "load_consist",
    "powered_wheelsets",
    "reduce_fidelity",
    "vehicle_body_name",
]

FIDELITIES = ("multibody", "vehicle", "point")
"""Model fidelities understood by :func:`reduce_fidelity`."""

POINT_BODY = "train"
"""Name of the single body of a ``"point"`` train."""


def vehicle_body_name(vehicle: str) -> str:
    """Name of the single body that stands for ``vehicle`` in a ``"vehicle"`` train."""
    return f"{vehicle}.body"


# --------------------------------------------------------------------------- loading


def _check_fidelity(fidelity: str) -> None:
    if fidelity not in FIDELITIES:
        raise SettingsError(f"unknown fidelity {fidelity!r}; expected one of {', '.join(FIDELITIES)}")


def load_consist(
    name_or_path: str | Path,
    wagons: int | None = None,
    load: str | None = None,
    fidelity: str = "multibody",
) -> Train:
    """Load a train scenario with a chosen wagon count, load and model fidelity.

    Parameters
    ----------
    name_or_path
        Name of a shipped train (see :func:`rail_ocp.scenario.known_trains`) or path to a
        TOML file.
    wagons
        Number of wagons of the wagon entry (``None``: as in the file). At least 1.
    load
        A key of the file's ``[loads]`` table, e.g. ``"loaded"`` or ``"empty"``, selecting
        the vehicle type of the wagons (``None``: as in the file).
    fidelity
        ``"multibody"``, ``"vehicle"`` or ``"point"`` (see the module docstring).

    Returns
    -------
    Train
        The validated train, reduced to ``fidelity``.

    Raises
    ------
    SettingsError
        ``wagons`` < 1 or not an integer, ``load`` not in ``[loads]``, unknown ``fidelity``.
    ScenarioError
        The file is missing or malformed, has no wagon entry, or has no ``[loads]`` table
        although ``load`` was given.
    """
    _check_fidelity(fidelity)
    if is_ttobench_train(name_or_path):
        if wagons is not None or load is not None:
            raise SettingsError("a TTOBench train is one mass: --wagons and --load do not apply")
        return reduce_fidelity(load_ttobench_train(name_or_path), fidelity)
    path = resolve(name_or_path, "train")
    data = read_toml(path, "train")
    data = adjust_consist(data, wagons=wagons, load=load, source=path)
    return reduce_fidelity(parse_train(data, path), fidelity)


def _wagon_entries(data: dict[str, Any], source: str | Path) -> list[int]:
    """Indices of the ``[[consist]]`` entries that hold the wagons."""
    entries = data.get("consist")
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise ScenarioError(source, "consist", "expected a non-empty array of tables")
    flagged = []
    for i, entry in enumerate(entries):
        flag = entry.get("wagon", False)
        if not isinstance(flag, bool):
            raise ScenarioError(source, f"consist[{i}].wagon", f"expected true or false, got {flag!r}")
        if flag:
            flagged.append(i)
    if flagged:
        return flagged
    last = entries[-1]
    types = data.get("vehicles", {})
    vtype = types.get(last.get("vehicle"), {}) if isinstance(types, dict) else {}
    if len(entries) > 1 and isinstance(vtype, dict) and not vtype.get("motors"):
        return [len(entries) - 1]
    raise ScenarioError(
        source,
        "consist",
        "no wagon entry: flag one [[consist]] entry with 'wagon = true' "
        "(or end the consist with an unpowered vehicle)",
    )


def adjust_consist(
    data: dict[str, Any],
    wagons: int | None = None,
    load: str | None = None,
    source: str | Path = "<train>",
) -> dict[str, Any]:
    """Apply ``wagons`` and ``load`` to the parsed TOML of a train file.

    Parameters
    ----------
    data
        The parsed TOML (not modified).
    wagons, load
        See :func:`load_consist`.
    source
        Name of the file, for error messages.

    Returns
    -------
    dict
        A copy of ``data`` with the wagon entry changed and the consist-generation keys
        (``[loads]``, ``wagon``) removed, ready for :func:`rail_ocp.scenario.parse_train`.
    """
    if wagons is not None and (isinstance(wagons, bool) or not isinstance(wagons, int) or wagons < 1):
        raise SettingsError(f"wagons must be an integer >= 1, got {wagons!r}")
    out = copy.deepcopy(data)
    loads = out.pop("loads", None)
    if wagons is not None or load is not None:
        indices = _wagon_entries(out, source)
        if wagons is not None and len(indices) > 1:
            raise ScenarioError(
                source,
                "consist",
                f"{len(indices)} entries are flagged 'wagon = true'; wagons= needs exactly one",
            )
        if load is not None:
            vtype = _load_vehicle_type(loads, load, out, source)
            for i in indices:
                out["consist"][i]["vehicle"] = vtype
        if wagons is not None:
            out["consist"][indices[0]]["count"] = wagons
    for entry in out.get("consist", []):
        if isinstance(entry, dict):
            entry.pop("wagon", None)
    return out


def _load_vehicle_type(loads: Any, load: str, data: dict[str, Any], source: str | Path) -> str:
    if loads is None:
        raise ScenarioError(
            source, "loads", f"load={load!r} was asked for, but the file has no [loads] table of wagon types"
        )
    if not isinstance(loads, dict) or not all(isinstance(v, str) for v in loads.values()):
        raise ScenarioError(source, "loads", "expected a table of load name = vehicle type")
    if load not in loads:
        raise SettingsError(f"unknown load {load!r}; {source} defines: {', '.join(loads)}")
    vtype = loads[load]
    if vtype not in data.get("vehicles", {}):
        raise ScenarioError(source, f"loads.{load}", f"unknown vehicle type {vtype!r}")
    return vtype


# --------------------------------------------------------------------------- fidelity


def _lumped(name: str, vehicle: str, members: list[Body]) -> Body:
    """One guided body with the mass, centre of mass and yaw inertia of ``members``."""
    mass = sum(b.mass_kg for b in members)
    centre = sum(b.mass_kg * b.offset_m for b in members) / mass
    inertia = sum(b.yaw_inertia_kgm2 + b.mass_kg * (b.offset_m - centre) ** 2 for b in members)
    return Body(
        name=name,
        vehicle=vehicle,
        kind="carbody",
        mass_kg=mass,
        yaw_inertia_kgm2=inertia,
        offset_m=centre,
        guided=True,
    )


def _owner_map(train: Train) -> dict[str, str]:
    """Body name -> name of the vehicle it belongs to; every body in exactly one vehicle."""
    owner: dict[str, str] = {}
    for veh in train.vehicles:
        for name in veh.bodies:
            if name in owner:
                raise SettingsError(
                    f"body {name!r} belongs to vehicles {owner[name]!r} and {veh.name!r}; "
                    "a point train cannot be reduced again"
                )
            owner[name] = veh.name
    missing = [b.name for b in train.bodies if b.name not in owner]
    if missing:
        raise SettingsError(f"bodies in no vehicle: {', '.join(missing)}")
    return owner


def reduce_fidelity(train: Train, fidelity: str) -> Train:
    """The same train with fewer bodies.

    Parameters
    ----------
    train
        A train, normally as parsed (``"multibody"``).
    fidelity
        ``"multibody"`` (returned unchanged), ``"vehicle"`` or ``"point"``; see the module
        docstring for what each keeps.

    Returns
    -------
    Train
        The reduced train. Its total mass, Davis coefficients, motors and count of powered
        wheelsets equal those of ``train``; its name gets the suffix ``_vehicle`` or
        ``_point``.
    """
    _check_fidelity(fidelity)
    if fidelity == "multibody":
        return train
    owner = _owner_map(train)
    by_name = {b.name: b for b in train.bodies}
    links: tuple[Link, ...] = ()
    if fidelity == "vehicle":
        target = {name: vehicle_body_name(veh) for name, veh in owner.items()}
        bodies = tuple(
            _lumped(vehicle_body_name(v.name), v.name, [by_name[n] for n in v.bodies]) for v in train.vehicles
        )
        links = tuple(
            replace(link, leading=target[link.leading], trailing=target[link.trailing])
            for link in train.links
            if link.kind == "coupler"
        )
        vehicles = tuple(replace(v, bodies=(vehicle_body_name(v.name),)) for v in train.vehicles)
    else:
        target = dict.fromkeys(owner, POINT_BODY)
        bodies = (_lumped(POINT_BODY, POINT_BODY, list(train.bodies)),)
        vehicles = tuple(replace(v, bodies=(POINT_BODY,)) for v in train.vehicles)
    motors = tuple(_remap_motor(m, target) for m in train.motors)
    reduced = replace(
        train,
        name=f"{train.name}_{fidelity}",
        bodies=bodies,
        links=links,
        motors=motors,
        vehicles=vehicles,
        reference_body=target[train.reference_body],
    )
    return reduced


def _remap_motor(motor: Motor, target: dict[str, str]) -> Motor:
    """The motor acting on the lumped bodies, once per wheelset it drove."""
    return replace(motor, wheelsets=tuple(target[w] for w in motor.wheelsets))


def powered_wheelsets(train: Train) -> int:
    """Count of powered wheelsets (entries of every motor's ``wheelsets``)."""
    return sum(len(m.wheelsets) for m in train.motors)
