"""Scenario loading: trains and routes from TOML files, validated into dataclasses.

A scenario is plain data. ``load_train`` and ``load_route`` accept either the name of a
scenario shipped with the package (``"test"``, ``"br232_gondola"``) or a path to a TOML
file. A malformed file raises :class:`ScenarioError`, whose message names the file, the
field and what was expected.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

__all__ = ["load_route", "load_train", "parse_route", "parse_train"]


from rail_ocp.scenario.shipped import known_routes, known_trains, scenario_dir
from rail_ocp.scenario.types import Body, Link, Motor, Route, ScenarioError, Train, Vehicle

# --------------------------------------------------------------------------- locating


def _resolve(name_or_path: str | Path, kind: str, known: list[str]) -> Path:
    text = str(name_or_path)
    path = Path(text)
    if path.suffix == ".toml" or path.exists() or "/" in text:
        if not path.is_file():
            raise ScenarioError(path, kind, "file not found")
        return path
    candidate = scenario_dir() / f"{kind}s" / f"{text}.toml"
    if not candidate.is_file():
        raise ScenarioError(text, kind, f"unknown {kind} '{text}'; known {kind}s: {', '.join(known)}")
    return candidate


def _read_toml(path: Path, kind: str) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, kind, f"not valid TOML ({exc})") from None
    except OSError as exc:
        raise ScenarioError(path, kind, f"cannot read file ({exc.strerror})") from None


class _Fields:
    """Typed access to a TOML table that reports the dotted field name on error."""

    def __init__(self, source: Path | str, table: Any, prefix: str) -> None:
        self.source = source
        self.prefix = prefix
        if not isinstance(table, dict):
            raise ScenarioError(source, prefix, f"expected a table, got {type(table).__name__}")
        self.table = table

    def _name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(self.source, self._name(key), message)

    def has(self, key: str) -> bool:
        return key in self.table

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> float:
        if key not in self.table:
            if default is None:
                raise self.error(key, "missing; expected a number")
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.error(key, f"expected a positive number, got {value!r}")
        if nonnegative and value < 0:
            raise self.error(key, f"expected a number >= 0, got {value!r}")
        return value

    def string(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        if key not in self.table:
            if default is None:
                raise self.error(key, "missing; expected a string")
            return default
        value = self.table[key]
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.table.get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def sub(self, key: str, required: bool = True) -> _Fields:
        if key not in self.table:
            if required:
                raise self.error(key, "missing table")
            return _Fields(self.source, {}, self._name(key))
        return _Fields(self.source, self.table[key], self._name(key))

    def array(self, key: str, required: bool = True) -> list[_Fields]:
        if key not in self.table:
            if required:
                raise self.error(key, "missing; expected an array of tables")
            return []
        value = self.table[key]
        if not isinstance(value, list) or not value:
            raise self.error(key, "expected a non-empty array of tables")
        return [_Fields(self.source, v, f"{self._name(key)}[{i}]") for i, v in enumerate(value)]


# --------------------------------------------------------------------------- trains

_KINDS = ("wheelset", "bogie", "carbody")


def load_train(name_or_path: str | Path) -> Train:
    """Load and validate a train scenario.

    Parameters
    ----------
    name_or_path
        Name of a shipped train (see :func:`known_trains`) or path to a TOML file.
    """
    path = _resolve(name_or_path, "train", known_trains())
    return parse_train(_read_toml(path, "train"), path)


def parse_train(data: dict[str, Any], source: Path | str = "<train>") -> Train:
    """Build a :class:`Train` from the parsed TOML of a train file."""
    root = _Fields(source, data, "")
    head = root.sub("train")
    controller = root.sub("controller", required=False)
    resistance = root.sub("resistance", required=False)
    coupler = root.sub("coupler")
    vehicle_types = root.sub("vehicles")

    bodies: list[Body] = []
    links: list[Link] = []
    motors: list[Motor] = []
    vehicles: list[Vehicle] = []
    front_m = 0.0
    previous_rear: str | None = None
    gap_m = coupler.number("gap_m", 0.0, nonnegative=True)

    for entry in root.array("consist"):
        vtype = entry.string("vehicle")
        if vtype not in vehicle_types.table:
            raise entry.error(
                "vehicle", f"unknown vehicle type {vtype!r}; defined: {', '.join(vehicle_types.table)}"
            )
        count = int(entry.number("count", 1.0, positive=True))
        base = entry.string("name", vtype)
        vt = vehicle_types.sub(vtype)
        length = vt.number("length_m", positive=True)
        davis = vt.sub("davis")
        local_bodies = vt.array("bodies")
        local_names = [b.string("name") for b in local_bodies]
        for j, bf in enumerate(local_bodies):
            if local_names.count(local_names[j]) > 1:
                raise bf.error("name", f"duplicate body name {local_names[j]!r}")
        for copy in range(count):
            vname = base if count == 1 else f"{base}{copy + 1}"

            def full(
                local: str,
                fields: _Fields,
                key: str,
                vname: str = vname,
                local_names: list[str] = local_names,
            ) -> str:
                if local not in local_names:
                    raise fields.error(key, f"unknown body {local!r}; bodies: {', '.join(local_names)}")
                return f"{vname}.{local}"

            names = []
            for bf in local_bodies:
                kind = bf.string("kind", choices=_KINDS)
                pos = bf.number("position_m", nonnegative=True)
                if pos > length:
                    raise bf.error("position_m", f"{pos} lies beyond the vehicle length {length}")
                body = Body(
                    name=f"{vname}.{bf.string('name')}",
                    vehicle=vname,
                    kind=kind,
                    mass_kg=bf.number("mass_kg", positive=True),
                    yaw_inertia_kgm2=bf.number("yaw_inertia_kgm2", positive=True),
                    offset_m=front_m + pos,
                    guided=bf.boolean("guided", kind == "wheelset"),
                )
                bodies.append(body)
                names.append(body.name)
            for lf in vt.array("links", required=False):
                pair = lf.table.get("bodies")
                if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
                    raise lf.error("bodies", "expected two body names")
                a, b = (full(p, lf, "bodies") for p in pair)
                links.append(_link(lf, a, b, "suspension"))
            for mf in vt.array("motors", required=False):
                ws = mf.table.get("wheelsets")
                if not (isinstance(ws, list) and ws):
                    raise mf.error("wheelsets", "expected a list of wheelset names")
                motors.append(
                    Motor(
                        name=f"{vname}.{mf.string('name')}",
                        wheelsets=tuple(full(w, mf, "wheelsets") for w in ws),
                        resistance_ohm=mf.number("resistance_ohm", positive=True),
                        inductance_H=mf.number("inductance_H", positive=True),
                        back_emf_V_per_rad_per_s=mf.number("back_emf_V_per_rad_per_s", positive=True),
                        torque_Nm_per_A=mf.number("torque_Nm_per_A", positive=True),
                        gear_ratio=mf.number("gear_ratio", positive=True),
                        wheel_diameter_m=mf.number("wheel_diameter_m", positive=True),
                    )
                )
            front_body = full(vt.string("front_body"), vt, "front_body")
            if previous_rear is not None:
                links.append(
                    Link(
                        name=f"coupler_{previous_rear.split('.')[0]}_{vname}",
                        leading=previous_rear,
                        trailing=front_body,
                        k_N_per_m=coupler.number("k_N_per_m", positive=True),
                        c_Ns_per_m=coupler.number("c_Ns_per_m", nonnegative=True),
                        kind="coupler",
                    )
                )
            previous_rear = full(vt.string("rear_body"), vt, "rear_body")
            vehicles.append(
                Vehicle(
                    name=vname,
                    type=vtype,
                    bodies=tuple(names),
                    davis_a_N=davis.number("a_N", nonnegative=True),
                    davis_b_Ns_per_m=davis.number("b_Ns_per_m", nonnegative=True),
                    davis_c_Ns2_per_m2=davis.number("c_Ns2_per_m2", nonnegative=True),
                    length_m=length,
                )
            )
            front_m += length + gap_m

    names = [b.name for b in bodies]
    reference = head.string("reference_body", names[0])
    if reference not in names:
        raise head.error("reference_body", f"unknown body {reference!r}; bodies: {', '.join(names)}")
    _check_connected(source, names, links)
    vmin = controller.number("voltage_min_V", 0.0)
    vmax = controller.number("voltage_max_V", 20.0)
    if vmax <= vmin:
        raise controller.error("voltage_max_V", f"must exceed voltage_min_V ({vmin}), got {vmax}")
    brakes = root.sub("brakes", required=False)
    mass = sum(b.mass_kg for b in bodies)
    if brakes.has("max_force_N") and brakes.has("max_deceleration_mps2"):
        raise brakes.error("max_force_N", "give max_force_N or max_deceleration_mps2, not both")
    brake_force = brakes.number("max_force_N", 0.0, nonnegative=True)
    if brakes.has("max_deceleration_mps2"):
        brake_force = mass * brakes.number("max_deceleration_mps2", positive=True)
    return Train(
        name=head.string("name", Path(str(source)).stem),
        bodies=tuple(bodies),
        links=tuple(links),
        motors=tuple(motors),
        vehicles=tuple(vehicles),
        reference_body=reference,
        voltage_min_V=vmin,
        voltage_max_V=vmax,
        gravity_mps2=head.number("gravity_mps2", 9.81, positive=True),
        sign_speed_mps=resistance.number("sign_speed_mps", 0.01, positive=True),
        curving_coefficient_m=resistance.number("curving_coefficient_m", 0.0, nonnegative=True),
        rectifier=controller.boolean("rectifier", False),
        current_max_A=controller.number("current_max_A", positive=True)
        if controller.has("current_max_A")
        else None,
        power_max_W=controller.number("power_max_W", positive=True)
        if controller.has("power_max_W")
        else None,
        brake_max_force_N=brake_force,
        source=str(source),
    )


def _link(lf: _Fields, leading: str, trailing: str, kind: str) -> Link:
    return Link(
        name=f"{leading}-{trailing}",
        leading=leading,
        trailing=trailing,
        k_N_per_m=lf.number("k_N_per_m", positive=True),
        c_Ns_per_m=lf.number("c_Ns_per_m", nonnegative=True),
        k_psi_Nm_per_rad=lf.number("k_psi_Nm_per_rad", 0.0, nonnegative=True),
        c_psi_Nms_per_rad=lf.number("c_psi_Nms_per_rad", 0.0, nonnegative=True),
        kind=kind,
    )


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
    path = _resolve(name_or_path, "route", known_routes())
    return parse_route(_read_toml(path, "route"), path)


def _gradient(fields: _Fields, key: str) -> float:
    value = fields.table.get(key, 0.0)
    if isinstance(value, str):
        try:
            num, den = value.split("/")
            value = float(num) / float(den)
        except (ValueError, ZeroDivisionError):
            raise fields.error(key, f"expected a number or a ratio like '1/60', got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise fields.error(key, f"expected a number or a ratio like '1/60', got {value!r}")
    if abs(value) > 0.2:
        raise fields.error(key, f"gradient {value} is steeper than 1 in 5; give rise over run")
    return float(value)


def _curvature(fields: _Fields, key: str, sign: float) -> float:
    if key not in fields.table:
        return 0.0
    value = fields.table[key]
    if value in ("inf", "infinity"):
        return 0.0
    r = fields.number(key, positive=True)
    return sign / r


def parse_route(data: dict[str, Any], source: Path | str = "<route>") -> Route:
    """Build a :class:`Route` from the parsed TOML of a route file (a list of sections)."""
    root = _Fields(source, data, "")
    head = root.sub("route")
    s = 0.0
    gradients: list[tuple[float, float]] = []
    curvatures: list[tuple[float, float, float]] = []
    sections: list[tuple[str, float, float]] = []
    for i, sec in enumerate(root.array("sections")):
        name = sec.string("name", f"section{i + 1}")
        sign = {"left": 1.0, "right": -1.0}[sec.string("direction", "left", ("left", "right"))]
        if sec.has("radius_m"):
            k0 = k1 = _curvature(sec, "radius_m", sign)
        else:
            k0 = _curvature(sec, "radius_start_m", sign)
            k1 = _curvature(sec, "radius_end_m", sign)
        if sec.has("length_m"):
            length = sec.number("length_m", positive=True)
        elif sec.has("angle_deg"):
            if k0 == 0.0 or k0 != k1:
                raise sec.error("angle_deg", "needs a constant radius_m; give length_m otherwise")
            length = math.radians(sec.number("angle_deg", positive=True)) / abs(k0)
        else:
            raise sec.error("length_m", "missing; expected length_m (or angle_deg with radius_m)")
        gradients.append((s, _gradient(sec, "gradient")))
        curvatures.append((s, k0, k1))
        sections.append((name, s, s + length))
        s += length

    limits = []
    for lf in root.array("speed_limits"):
        limits.append((lf.number("position_m", nonnegative=True), lf.number("speed_mps", positive=True)))
    limits.sort()
    if limits[0][0] != 0.0:
        raise ScenarioError(source, "speed_limits[0].position_m", "the first speed limit must start at 0")

    start = root.sub("start", required=False)
    finish = root.sub("finish", required=False)
    finish_pos: float | None = None
    if finish.has("section"):
        wanted = finish.string("section")
        ends = {n: e for n, _, e in sections}
        if wanted not in ends:
            raise finish.error("section", f"unknown section {wanted!r}; sections: {', '.join(ends)}")
        finish_pos = ends[wanted]
    elif finish.has("position_m"):
        finish_pos = finish.number("position_m", positive=True)
    if finish_pos is not None and finish_pos > s:
        raise finish.error("position_m", f"{finish_pos} lies beyond the route end {s}")

    return Route(
        name=head.string("name", Path(str(source)).stem),
        length_m=s,
        gradients=_merge(gradients),
        curvatures=tuple(curvatures),
        speed_limits_mps=tuple(limits),
        sections=tuple(sections),
        stops_m=(0.0, s),
        smoothing_length_m=head.number("smoothing_length_m", 0.05, positive=True),
        start_rear_position_m=start.number("rear_position_m", 0.0, nonnegative=True),
        finish_position_m=finish_pos,
        finish_body=finish.string("body", "rear", ("rear", "front")),
        source=str(source),
    )


def _merge(profile: list[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Drop breakpoints that do not change the value."""
    out = [profile[0]]
    for pos, value in profile[1:]:
        if value != out[-1][1]:
            out.append((pos, value))
    return tuple(out)
