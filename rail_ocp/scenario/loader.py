"""Scenario loading: trains and routes from TOML files, validated into dataclasses.

A scenario is plain data. ``load_train`` and ``load_route`` accept either the name of a
scenario shipped with the package (``"test"``, ``"br232_gondola"``) or a path to a TOML
file. The file's shape is checked by the pydantic models of
:mod:`rail_ocp.scenario.schema` (unknown keys, types, ranges); the checks that relate
several fields are made here, while the frozen dataclasses of
:mod:`rail_ocp.scenario.types` are built. A malformed file raises :class:`ScenarioError`,
whose message names the file, the field and what was expected.

Meanings worth knowing:

* ``[[consist]] count`` is an integer >= 1; a train has at most
  :data:`~rail_ocp.scenario.schema.MAX_BODIES` bodies;
* a motor drives wheelsets only (bodies of ``kind = "wheelset"``), and a wheelset is
  driven by at most one motor;
* a section gives ``length_m`` or ``angle_deg`` (with a constant ``radius_m``), and
  ``radius_m`` or ``radius_start_m``/``radius_end_m``, never both; a radius is at least
  :data:`~rail_ocp.scenario.schema.MIN_RADIUS_M`, ``"inf"`` is straight track;
* ``route.smoothing_length_m`` is at most the shortest section;
* speed limits may be listed in any order; they start at 0, lie before the route's end
  and at distinct positions;
* ``[finish]`` gives ``section`` or ``position_m``, not both, and lies after the start.
"""

from __future__ import annotations

import functools
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["check_journey", "load_route", "load_train", "parse_route", "parse_train", "read_toml", "resolve"]


from rail_ocp.scenario.names import did_you_mean
from rail_ocp.scenario.schema import (
    MAX_BODIES,
    MAX_ROUTE_LENGTH_M,
    RouteFile,
    TrainFile,
    VehicleType,
    validate,
)
from rail_ocp.scenario.shipped import known_routes, known_trains, scenario_dir
from rail_ocp.scenario.types import Adhesion, Body, Link, Motor, Route, ScenarioError, Train, Vehicle

# --------------------------------------------------------------------------- locating


def resolve(name_or_path: str | Path, kind: str) -> Path:
    """The file of a shipped scenario (by name) or of a path.

    Parameters
    ----------
    name_or_path
        A shipped name (``"test"``) or a path (anything ending in ``.toml``, holding a
        ``/``, or naming an existing file).
    kind
        ``"train"`` or ``"route"``.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.suffix == ".toml" or path.exists() or "/" in text:
        if not path.is_file():
            raise ScenarioError(path, kind, "file not found")
        return path
    known = known_trains() if kind == "train" else known_routes()
    candidate = scenario_dir() / f"{kind}s" / f"{text}.toml"
    if text not in known or not candidate.is_file():
        raise ScenarioError(
            text,
            kind,
            f"unknown {kind} '{text}'{did_you_mean(text, known)}; known {kind}s: {', '.join(known)}",
        )
    return candidate


def read_toml(path: Path, kind: str) -> dict[str, Any]:
    """The parsed TOML of ``path``; every failure is a :class:`ScenarioError`."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, kind, f"not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, kind, f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise ScenarioError(path, kind, f"not valid TOML ({exc})") from None
    except RecursionError:
        raise ScenarioError(path, kind, "not valid TOML (nested too deeply)") from None
    except OSError as exc:
        raise ScenarioError(path, kind, f"cannot read file ({exc.strerror})") from None


# --------------------------------------------------------------------------- trains


def load_train(name_or_path: str | Path) -> Train:
    """Load and validate a train scenario.

    Parameters
    ----------
    name_or_path
        Name of a shipped train (see :func:`known_trains`), ``ttobench:<ID>`` for a
        shipped TTOBench train, or a path to a TOML (or TTOBench ``.json``) file.
    """
    from rail_ocp.scenario.ttobench_train import is_ttobench_train, load_ttobench_train

    if is_ttobench_train(name_or_path):
        return load_ttobench_train(name_or_path)
    path = resolve(name_or_path, "train")
    return parse_train(read_toml(path, "train"), path)


def parse_train(data: dict[str, Any], source: Path | str = "<train>") -> Train:
    """Build a :class:`Train` from the parsed TOML of a train file."""
    spec = validate(TrainFile, data, source, "train")
    err = functools.partial(ScenarioError, source)
    _check_size(spec, source)
    bodies: list[Body] = []
    links: list[Link] = []
    motors: list[Motor] = []
    vehicles: list[Vehicle] = []
    front_m = 0.0
    previous_rear: str | None = None
    for vtype, vt in spec.vehicles.items():
        _check_vehicle_type(vt, f"vehicles.{vtype}", err)

    for i, entry in enumerate(spec.consist):
        if entry.vehicle not in spec.vehicles:
            raise err(
                f"consist[{i}].vehicle",
                f"unknown vehicle type {entry.vehicle!r}{did_you_mean(entry.vehicle, spec.vehicles)}; "
                f"defined: {', '.join(spec.vehicles)}",
            )
        vt = spec.vehicles[entry.vehicle]
        base = entry.name or entry.vehicle
        axle_load_kg = _axle_load_kg(vt)
        for copy in range(entry.count):
            vname = base if entry.count == 1 else f"{base}{copy + 1}"
            names = []
            for bf in vt.bodies:
                body = Body(
                    name=f"{vname}.{bf.name}",
                    vehicle=vname,
                    kind=bf.kind,
                    mass_kg=bf.mass_kg,
                    yaw_inertia_kgm2=bf.yaw_inertia_kgm2,
                    offset_m=front_m + bf.position_m,
                    guided=bf.kind == "wheelset" if bf.guided is None else bf.guided,
                )
                bodies.append(body)
                names.append(body.name)
            for lf in vt.links:
                a, b = (f"{vname}.{p}" for p in lf.bodies)
                links.append(
                    Link(
                        name=f"{a}-{b}",
                        leading=a,
                        trailing=b,
                        k_N_per_m=lf.k_N_per_m,
                        c_Ns_per_m=lf.c_Ns_per_m,
                        k_psi_Nm_per_rad=lf.k_psi_Nm_per_rad,
                        c_psi_Nms_per_rad=lf.c_psi_Nms_per_rad,
                        kind="suspension",
                    )
                )
            for mf in vt.motors:
                motors.append(
                    Motor(
                        name=f"{vname}.{mf.name}",
                        wheelsets=tuple(f"{vname}.{w}" for w in mf.wheelsets),
                        resistance_ohm=mf.resistance_ohm,
                        inductance_H=mf.inductance_H,
                        back_emf_V_per_rad_per_s=mf.back_emf_V_per_rad_per_s,
                        torque_Nm_per_A=mf.torque_Nm_per_A,
                        gear_ratio=mf.gear_ratio,
                        wheel_diameter_m=mf.wheel_diameter_m,
                        axle_load_kg=axle_load_kg,
                    )
                )
            front_body = f"{vname}.{vt.front_body}"
            if previous_rear is not None:
                for key in ("k_N_per_m", "c_Ns_per_m"):
                    if getattr(spec.coupler, key) is None:
                        raise err(f"coupler.{key}", "missing; the consist has more than one vehicle")
                links.append(
                    Link(
                        name=f"coupler_{previous_rear.split('.')[0]}_{vname}",
                        leading=previous_rear,
                        trailing=front_body,
                        k_N_per_m=float(spec.coupler.k_N_per_m or 0.0),
                        c_Ns_per_m=float(spec.coupler.c_Ns_per_m or 0.0),
                        kind="coupler",
                    )
                )
            previous_rear = f"{vname}.{vt.rear_body}"
            vehicles.append(
                Vehicle(
                    name=vname,
                    type=entry.vehicle,
                    bodies=tuple(names),
                    davis_a_N=vt.davis.a_N,
                    davis_b_Ns_per_m=vt.davis.b_Ns_per_m,
                    davis_c_Ns2_per_m2=vt.davis.c_Ns2_per_m2,
                    length_m=vt.length_m,
                )
            )
            front_m += vt.length_m + spec.coupler.gap_m

    names = [b.name for b in bodies]
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise err(
                "consist", f"two bodies are called {name!r}; give the [[consist]] entries distinct names"
            )
        seen.add(name)
    reference = spec.train.reference_body or names[0]
    if reference not in seen:
        raise err(
            "train.reference_body",
            f"unknown body {reference!r}{did_you_mean(reference, names)}; bodies: {', '.join(names)}",
        )
    _check_connected(source, names, links)
    ctl = spec.controller
    if ctl.voltage_max_V <= ctl.voltage_min_V:
        raise err(
            "controller.voltage_max_V",
            f"must exceed voltage_min_V ({ctl.voltage_min_V}), got {ctl.voltage_max_V}",
        )
    mass = sum(b.mass_kg for b in bodies)
    brakes = spec.brakes
    if brakes.max_force_N is not None and brakes.max_deceleration_mps2 is not None:
        raise err("brakes.max_force_N", "give max_force_N or max_deceleration_mps2, not both")
    brake_force = brakes.max_force_N or 0.0
    if brakes.max_deceleration_mps2 is not None:
        brake_force = mass * brakes.max_deceleration_mps2
    return Train(
        name=spec.train.name or _stem_name(source),
        bodies=tuple(bodies),
        links=tuple(links),
        motors=tuple(motors),
        vehicles=tuple(vehicles),
        reference_body=reference,
        voltage_min_V=ctl.voltage_min_V,
        voltage_max_V=ctl.voltage_max_V,
        gravity_mps2=spec.train.gravity_mps2,
        sign_speed_mps=spec.resistance.sign_speed_mps,
        curving_coefficient_m=spec.resistance.curving_coefficient_m,
        rectifier=ctl.rectifier,
        current_max_A=ctl.current_max_A,
        power_max_W=ctl.power_max_W,
        brake_max_force_N=brake_force,
        source=str(source),
        adhesion=None
        if spec.adhesion is None
        else Adhesion(spec.adhesion.wet_rail_factor, spec.adhesion.law),
        max_coupler_force_N=spec.coupler.max_force_N,
    )


def _axle_load_kg(vt: VehicleType) -> float | None:
    """The mass resting on each wheelset of a vehicle type: its mass shared equally by its
    wheelsets (static loads, no weight transfer); ``None`` for a type without wheelsets."""
    wheelsets = sum(1 for b in vt.bodies if b.kind == "wheelset")
    return sum(b.mass_kg for b in vt.bodies) / wheelsets if wheelsets else None


def _stem_name(source: Path | str) -> str:
    """The file's stem as a name, reduced to the safe characters."""
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in Path(str(source)).stem)
    return stem.lstrip("_-")[:64] or "scenario"


def _check_size(spec: TrainFile, source: Path | str) -> None:
    """Refuse a train of more than MAX_BODIES bodies before building any of it."""
    counts = [
        e.count * len(spec.vehicles[e.vehicle].bodies) if e.vehicle in spec.vehicles else 0
        for e in spec.consist
    ]
    total = sum(counts)
    if total > MAX_BODIES:
        worst = max(range(len(counts)), key=counts.__getitem__)
        motors = sum(
            e.count * len(spec.vehicles[e.vehicle].motors) for e in spec.consist if e.vehicle in spec.vehicles
        )
        raise ScenarioError(
            source,
            f"consist[{worst}].count",
            f"the train would have {total} bodies (about {4 * total + motors} states); "
            f"at most {MAX_BODIES} bodies are accepted",
        )


def _check_vehicle_type(vt: VehicleType, where: str, err: Callable[[str, str], ScenarioError]) -> None:
    """Names inside one vehicle type: bodies distinct, links, motors and ends name bodies."""
    kinds: dict[str, str] = {}
    for j, bf in enumerate(vt.bodies):
        if bf.name in kinds:
            raise err(f"{where}.bodies[{j}].name", f"duplicate body name {bf.name!r}")
        kinds[bf.name] = bf.kind
        if bf.position_m > vt.length_m:
            raise err(
                f"{where}.bodies[{j}].position_m",
                f"{bf.position_m} lies beyond the vehicle length {vt.length_m}",
            )

    def known(name: str, field_name: str) -> None:
        if name not in kinds:
            raise err(
                field_name, f"unknown body {name!r}{did_you_mean(name, kinds)}; bodies: {', '.join(kinds)}"
            )

    for j, lf in enumerate(vt.links):
        for p in lf.bodies:
            known(p, f"{where}.links[{j}].bodies")
        if lf.bodies[0] == lf.bodies[1]:
            raise err(f"{where}.links[{j}].bodies", f"links {lf.bodies[0]!r} to itself")
    driven: dict[str, str] = {}
    motor_names: set[str] = set()
    for j, mf in enumerate(vt.motors):
        field_name = f"{where}.motors[{j}].wheelsets"
        if mf.name in motor_names:
            raise err(f"{where}.motors[{j}].name", f"duplicate motor name {mf.name!r}")
        motor_names.add(mf.name)
        for w in mf.wheelsets:
            known(w, field_name)
            if kinds[w] != "wheelset":
                raise err(field_name, f"{w!r} is a {kinds[w]}; a motor drives wheelsets only")
            if w in driven:
                raise err(field_name, f"wheelset {w!r} is driven by {driven[w]!r} already")
            driven[w] = mf.name
    known(vt.front_body, f"{where}.front_body")
    known(vt.rear_body, f"{where}.rear_body")


def _check_connected(source: Path | str, names: list[str], links: list[Link]) -> None:
    adjacency: dict[str, set[str]] = {n: set() for n in names}
    for link in links:
        adjacency[link.leading].add(link.trailing)
        adjacency[link.trailing].add(link.leading)
    seen = {names[0]}
    stack = [names[0]]
    while stack:
        for nb in adjacency[stack.pop()]:
            if nb not in seen:
                seen.add(nb)
                stack.append(nb)
    missing = [n for n in names if n not in seen]
    if missing:
        raise ScenarioError(source, "links", f"bodies not linked to the train: {', '.join(missing)}")


# --------------------------------------------------------------------------- routes


def load_route(name_or_path: str | Path) -> Route:
    """Load and validate a route.

    Parameters
    ----------
    name_or_path
        Name of a shipped route (see :func:`known_routes`), ``ttobench:<ID>`` for a shipped
        TTOBench track, or a path to a TOML (or TTOBench ``.json``) file.
    """
    text = str(name_or_path)
    if text.startswith("ttobench:") or text.endswith(".json"):
        from rail_ocp.scenario.ttobench import load_ttobench

        return load_ttobench(text)
    path = resolve(name_or_path, "route")
    return parse_route(read_toml(path, "route"), path)


def parse_route(data: dict[str, Any], source: Path | str = "<route>") -> Route:
    """Build a :class:`Route` from the parsed TOML of a route file (a list of sections)."""
    spec = validate(RouteFile, data, source, "route")
    err = functools.partial(ScenarioError, source)
    s = 0.0
    gradients: list[tuple[float, float]] = []
    curvatures: list[tuple[float, float, float]] = []
    sections: list[tuple[str, float, float]] = []
    for i, sec in enumerate(spec.sections):
        where = f"sections[{i}]"
        name = sec.name or f"section{i + 1}"
        if any(n == name for n, _, _ in sections):
            raise err(f"{where}.name", f"duplicate section name {name!r}")
        sign = 1.0 if sec.direction == "left" else -1.0
        if sec.radius_m is not None and (sec.radius_start_m is not None or sec.radius_end_m is not None):
            key = "radius_start_m" if sec.radius_start_m is not None else "radius_end_m"
            raise err(f"{where}.{key}", "give radius_m or radius_start_m/radius_end_m, not both")
        if sec.radius_m is not None:
            k0 = k1 = sign / sec.radius_m
        else:
            k0 = sign / sec.radius_start_m if sec.radius_start_m is not None else 0.0
            k1 = sign / sec.radius_end_m if sec.radius_end_m is not None else 0.0
        if sec.length_m is not None and sec.angle_deg is not None:
            raise err(f"{where}.angle_deg", "give length_m or angle_deg, not both")
        if sec.length_m is not None:
            length = sec.length_m
        elif sec.angle_deg is not None:
            if k0 == 0.0 or k0 != k1:
                raise err(f"{where}.angle_deg", "needs a constant radius_m; give length_m otherwise")
            length = math.radians(sec.angle_deg) / abs(k0)
        else:
            raise err(f"{where}.length_m", "missing; expected length_m (or angle_deg with radius_m)")
        gradients.append((s, sec.gradient))
        curvatures.append((s, k0, k1))
        sections.append((name, s, s + length))
        s += length
        if s > MAX_ROUTE_LENGTH_M:
            raise err(
                f"{where}.length_m", f"the route would be {s:.4g} m long; at most {MAX_ROUTE_LENGTH_M:g} m"
            )

    smoothing = spec.route.smoothing_length_m
    shortest = min(sections, key=lambda sec: sec[2] - sec[1])
    if smoothing > shortest[2] - shortest[1]:
        raise err(
            "route.smoothing_length_m",
            f"{smoothing} m is longer than section {shortest[0]!r} ({shortest[2] - shortest[1]:.6g} m)",
        )

    order = sorted(range(len(spec.speed_limits)), key=lambda j: spec.speed_limits[j].position_m)
    limits: list[tuple[float, float]] = []
    for j in order:
        lim = spec.speed_limits[j]
        if lim.position_m >= s:
            raise err(
                f"speed_limits[{j}].position_m", f"{lim.position_m} lies at or past the route end {s:.6g}"
            )
        if limits and limits[-1][0] == lim.position_m:
            raise err(f"speed_limits[{j}].position_m", f"a second speed limit at {lim.position_m}")
        limits.append((lim.position_m, lim.speed_mps))
    if limits[0][0] != 0.0:
        raise err("speed_limits[0].position_m", "the first speed limit must start at 0")

    finish = spec.finish
    finish_pos: float | None = None
    if finish.section is not None and finish.position_m is not None:
        raise err("finish.position_m", "give finish.section or finish.position_m, not both")
    if finish.section is not None:
        ends = {n: e for n, _, e in sections}
        if finish.section not in ends:
            raise err(
                "finish.section",
                f"unknown section {finish.section!r}{did_you_mean(finish.section, ends)}; sections: {', '.join(ends)}",
            )
        finish_pos = ends[finish.section]
    elif finish.position_m is not None:
        finish_pos = finish.position_m
    if finish_pos is not None and finish_pos > s:
        raise err("finish.position_m", f"{finish_pos} lies beyond the route end {s}")
    start = spec.start.rear_position_m
    end = s if finish_pos is None else finish_pos
    if start >= end:
        raise err("start.rear_position_m", f"{start} lies at or past the finish at {end:.6g} m")

    return Route(
        name=spec.route.name or _stem_name(source),
        length_m=s,
        gradients=_merge(gradients),
        curvatures=tuple(curvatures),
        speed_limits_mps=tuple(limits),
        sections=tuple(sections),
        stops_m=(0.0, s),
        smoothing_length_m=smoothing,
        start_rear_position_m=start,
        finish_position_m=finish_pos,
        finish_body=finish.body,
        source=str(source),
    )


def check_journey(train: Train, route: Route) -> float:
    """The distance the finish body travels; a :class:`ScenarioError` if there is none.

    The train starts with its rear at ``route.start_rear_position_m`` and its front one
    train length ahead; the journey ends when the finish body (rear or front) reaches
    the finish. A route too short for the train, or a start at or past the finish,
    would give an empty simulation.

    Parameters
    ----------
    train, route
        The scenario about to be modelled.

    Returns
    -------
    float
        The journey's length in metres (> 0).
    """
    finish = route.length_m if route.finish_position_m is None else route.finish_position_m
    rear = route.start_rear_position_m
    front = rear + train.length_m
    start = front if route.finish_body == "front" else rear
    # The route must hold the train at the start, and the finish must lie ahead of the
    # finish body: both hold on a route longer than ``needed``.
    needed = max(front, start + (route.length_m - finish))
    if front > route.length_m or not finish > start:
        raise ScenarioError(
            route.source or route.name,
            "finish",
            f"the train ({train.length_m:.6g} m long, its rear at {rear:.6g} m) needs a route longer than "
            f"{needed:.6g} m to reach the finish with its {route.finish_body}; "
            f"this one is {route.length_m:.6g} m long, finish at {finish:.6g} m",
        )
    return finish - start


def _merge(profile: list[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Drop breakpoints that do not change the value."""
    out = [profile[0]]
    for pos, value in profile[1:]:
        if value != out[-1][1]:
            out.append((pos, value))
    return tuple(out)
