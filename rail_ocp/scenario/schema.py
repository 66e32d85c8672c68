"""The shapes of the scenario files, as pydantic models: one declaration per field.

:mod:`rail_ocp.scenario.loader` (train and route TOML) and
:mod:`rail_ocp.scenario.ttobench` (TTOBench JSON) validate a parsed file with
:func:`validate` and then build the frozen dataclasses of :mod:`rail_ocp.scenario.types`
from the validated model; the checks that relate several fields (a body named in a link
exists, speed limits lie on the route, ...) are made there.

Rules every file follows:

* an unknown key is an error that names it and suggests the nearest known key
  (``curent_max_A``: did you mean ``current_max_A``?);
* numbers are finite, and strict: a string or a boolean is not a number, a float is not
  an integer (``count = 2.7`` is refused, not rounded);
* no quantity exceeds :data:`MAX_QUANTITY` (1e15 in its SI unit); a few have tighter,
  physical bounds: :data:`MAX_GRAVITY_MPS2`, :data:`MIN_RADIUS_M`,
  :data:`MAX_ROUTE_LENGTH_M`, :data:`MAX_GRADIENT`, and a train has at most
  :data:`MAX_BODIES` bodies;
* every error is one :class:`~rail_ocp.scenario.types.ScenarioError` naming the file and
  the field's dotted location, e.g. ``test.toml: field 'sections[1].length_m': expected a
  positive number, got -5.0``.
"""

from __future__ import annotations

import math
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from rail_ocp.scenario.names import SAFE_NAME, did_you_mean
from rail_ocp.scenario.types import ScenarioError

__all__ = [
    "MAX_BODIES",
    "MAX_GRADIENT",
    "MAX_GRAVITY_MPS2",
    "MAX_QUANTITY",
    "MAX_ROUTE_LENGTH_M",
    "MIN_RADIUS_M",
    "RouteFile",
    "TrackFile",
    "TrainFile",
    "validate",
]

MAX_QUANTITY = 1e15
"""Upper bound of every number in a scenario file, in its SI unit (a body of 1e15 kg, a
stiffness of 1e15 N/m): far above anything real, far below where sums overflow."""

MAX_GRAVITY_MPS2 = 30.0
"""Largest gravitational acceleration accepted (Jupiter's is 24.8 m/s2)."""

MIN_RADIUS_M = 0.5
"""Smallest curve radius accepted, in metres: below the tightest G-scale track (LGB R1,
0.6 m; the paper's curve is 0.92 m), far below any real railway curve."""

MAX_ROUTE_LENGTH_M = 1.0e7
"""Longest route accepted (10 000 km; the Trans-Siberian line is 9 289 km)."""

MAX_GRADIENT = 0.2
"""Steepest gradient accepted, rise over run (1 in 5, 200 permil)."""

MAX_BODIES = 2000
"""Most bodies a train may have. The 40-wagon multibody freight train has 129 bodies
(522 states); 2000 bodies are about 8000 states, whose model takes some 7 s to build.
A train beyond it (``--wagons 100000``) is refused before anything is built."""

# --------------------------------------------------------------------------- field types


def _ratio(value: Any) -> Any:
    """A gradient may be written as a ratio string, ``"1/60"``."""
    if isinstance(value, str):
        try:
            num, den = value.split("/")
            return float(num) / float(den)
        except (ValueError, ZeroDivisionError):
            raise ValueError(f"expected a number or a ratio like '1/60', got {value!r}") from None
    return value


def _not_steeper(value: float) -> float:
    if abs(value) > MAX_GRADIENT:
        raise ValueError(f"gradient {value:g} is steeper than 1 in 5; give rise over run")
    return value


def _straight(value: Any) -> Any:
    """``"inf"`` or ``"infinity"`` (any case) is the radius of straight track."""
    if isinstance(value, str) and value.strip().lower() in ("inf", "infinity", "+inf", "+infinity"):
        return math.inf
    return value


def _radius_magnitude(value: float) -> float:
    if math.isnan(value) or value == 0.0 or abs(value) < MIN_RADIUS_M:
        raise ValueError(f"expected a radius of at least {MIN_RADIUS_M} m (or 'infinity'), got {value!r}")
    return value


def _as_tuple(value: Any) -> Any:
    """A TOML or JSON array where a fixed-length row is expected."""
    return tuple(value) if isinstance(value, list) else value


Quantity = Annotated[float, Field(ge=-MAX_QUANTITY, le=MAX_QUANTITY)]
Positive = Annotated[float, Field(gt=0.0, le=MAX_QUANTITY)]
NonNegative = Annotated[float, Field(ge=0.0, le=MAX_QUANTITY)]
Length = Annotated[float, Field(gt=0.0, le=MAX_ROUTE_LENGTH_M)]
Chainage = Annotated[float, Field(ge=0.0, le=MAX_ROUTE_LENGTH_M)]
Gradient = Annotated[float, BeforeValidator(_ratio), AfterValidator(_not_steeper)]


def _positive(value: float) -> float:
    if value < 0:
        raise ValueError(f"expected a positive radius (the turn's side is 'direction'), got {value!r}")
    return value


Radius = Annotated[
    float,
    Field(allow_inf_nan=True),
    BeforeValidator(_straight),
    AfterValidator(_radius_magnitude),
    AfterValidator(_positive),
]
Text = Annotated[str, Field(min_length=1, max_length=1000)]
SafeName = Annotated[str, Field(pattern=SAFE_NAME.pattern)]


class _Table(BaseModel):
    """Common configuration: unknown keys refused, strict types, finite numbers. Each
    model's validator is built when it first validates (``defer_build``), not at import:
    a command that reads no TOML train or route builds none (0.1 s of the import)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True, defer_build=True)


# --------------------------------------------------------------------------- train TOML


class TrainHead(_Table):
    name: SafeName | None = None
    description: Text | None = None
    source: Text | None = None
    reference_body: Text | None = None
    gravity_mps2: Annotated[float, Field(gt=0.0, le=MAX_GRAVITY_MPS2)] = 9.81


class Controller(_Table):
    voltage_min_V: Quantity = 0.0
    voltage_max_V: Quantity = 20.0
    rectifier: bool = False
    current_max_A: Positive | None = None
    power_max_W: Positive | None = None


class Brakes(_Table):
    max_force_N: NonNegative | None = None
    max_deceleration_mps2: Positive | None = None


class Resistance(_Table):
    sign_speed_mps: Positive = 0.01
    curving_coefficient_m: NonNegative = 0.0


class Coupler(_Table):
    k_N_per_m: Positive | None = None
    c_Ns_per_m: NonNegative | None = None
    gap_m: NonNegative = 0.0
    max_force_N: Positive | None = None  # |tension or compression| limit (rail_ocp.ocp.limits)


class AdhesionTable(_Table):
    """The wheel-rail adhesion law; a file without the table has no adhesion limit."""

    law: Literal["curtius_kniffler"] = "curtius_kniffler"
    wet_rail_factor: Annotated[float, Field(gt=0.0, le=1.0)]


class TractionLimits(_Table):
    """Published figures of a locomotive, read by ``bench/tractive_effort.py`` to compare
    the model's steady states with them; the model itself does not read them."""

    engine_power_W: Positive
    generator_power_max_W: Positive
    max_speed_mps: Positive
    continuous_points_kmh_N: list[Annotated[tuple[Positive, Positive], BeforeValidator(_as_tuple)]] = []


class Davis(_Table):
    a_N: NonNegative
    b_Ns_per_m: NonNegative
    c_Ns2_per_m2: NonNegative


class BodyEntry(_Table):
    name: Text
    kind: Literal["wheelset", "bogie", "carbody"]
    mass_kg: Positive
    yaw_inertia_kgm2: Positive
    position_m: NonNegative
    guided: bool | None = None  # default: True for a wheelset


class LinkEntry(_Table):
    bodies: Annotated[tuple[Text, Text], BeforeValidator(_as_tuple)]
    k_N_per_m: Positive
    c_Ns_per_m: NonNegative
    k_psi_Nm_per_rad: NonNegative = 0.0
    c_psi_Nms_per_rad: NonNegative = 0.0


class MotorEntry(_Table):
    name: Text
    wheelsets: Annotated[list[Text], Field(min_length=1)]
    resistance_ohm: Positive
    inductance_H: Positive
    back_emf_V_per_rad_per_s: Positive
    torque_Nm_per_A: Positive
    gear_ratio: Positive
    wheel_diameter_m: Positive


class VehicleType(_Table):
    description: Text | None = None
    length_m: Positive
    front_body: Text
    rear_body: Text
    davis: Davis
    bodies: Annotated[list[BodyEntry], Field(min_length=1)]
    links: list[LinkEntry] = []
    motors: list[MotorEntry] = []


class ConsistEntry(_Table):
    vehicle: Text
    name: Text | None = None
    count: Annotated[int, Field(ge=1, le=10**9)] = 1  # the train's size is checked as a whole
    wagon: bool = False  # read by rail_ocp.scenario.consist.load_consist


class TrainFile(_Table):
    """A train TOML file (see ``scenarios/trains/*.toml``)."""

    train: TrainHead
    controller: Controller = Field(default_factory=Controller)
    brakes: Brakes = Field(default_factory=Brakes)
    resistance: Resistance = Field(default_factory=Resistance)
    coupler: Coupler = Field(default_factory=Coupler)
    adhesion: AdhesionTable | None = None
    loads: dict[Text, Text] = {}  # read by rail_ocp.scenario.consist.load_consist
    traction_limits: TractionLimits | None = None
    vehicles: Annotated[dict[Text, VehicleType], Field(min_length=1)]
    consist: Annotated[list[ConsistEntry], Field(min_length=1)]


# --------------------------------------------------------------------------- route TOML


class RouteHead(_Table):
    name: SafeName | None = None
    description: Text | None = None
    source: Text | None = None
    smoothing_length_m: Length = 0.05


class Section(_Table):
    name: Text | None = None
    length_m: Length | None = None
    angle_deg: Annotated[float, Field(gt=0.0, le=3600.0)] | None = None
    radius_m: Radius | None = None
    radius_start_m: Radius | None = None
    radius_end_m: Radius | None = None
    direction: Literal["left", "right"] = "left"
    gradient: Gradient = 0.0


class SpeedLimit(_Table):
    position_m: Chainage
    speed_mps: Annotated[float, Field(gt=0.0, le=1000.0)]


class Start(_Table):
    rear_position_m: Chainage = 0.0


class Finish(_Table):
    body: Literal["rear", "front"] = "rear"
    section: Text | None = None
    position_m: Length | None = None


class RouteFile(_Table):
    """A route TOML file (see ``scenarios/routes/test.toml``)."""

    route: RouteHead
    sections: Annotated[list[Section], Field(min_length=1, max_length=100_000)]
    speed_limits: Annotated[list[SpeedLimit], Field(min_length=1, max_length=100_000)]
    start: Start = Field(default_factory=Start)
    finish: Finish = Field(default_factory=Finish)


# --------------------------------------------------------------------------- TTOBench JSON


def _bare_altitude(value: Any) -> Any:
    """A bare number is an altitude in metres."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return {"value": value}
    return value


LengthUnit = Literal["m", "km"]
TrackValue = Annotated[float, Field(ge=-MAX_QUANTITY, le=MAX_QUANTITY)]
Rows2 = Annotated[
    list[Annotated[tuple[TrackValue, TrackValue], BeforeValidator(_as_tuple)]],
    Field(min_length=1, max_length=1_000_000),
]


class TrackMetadata(_Table):
    id: Annotated[str, Field(pattern=SAFE_NAME.pattern)]
    description: str | None = None
    created_by: str | None = Field(None, alias="created by")
    library_version: str | None = Field(None, alias="library version")
    license: str | None = None


class Altitude(_Table):
    unit: LengthUnit = "m"
    value: TrackValue


class Stops(_Table):
    unit: LengthUnit = "m"
    values: Annotated[list[TrackValue], Field(min_length=2, max_length=1_000_000)]


class SpeedUnits(_Table):
    position: LengthUnit = "m"
    velocity: Literal["km/h", "m/s"] = "km/h"


class SlopeUnits(_Table):
    position: LengthUnit = "m"
    slope: Literal["permil", "‰", "percent", "%"] = "permil"


class RadiusUnits(_Table):
    position: LengthUnit = "m"
    radius_at_start: LengthUnit = Field("m", alias="radius at start")
    radius_at_end: LengthUnit = Field("m", alias="radius at end")


TrackRadius = Annotated[
    float, Field(allow_inf_nan=True), BeforeValidator(_straight), AfterValidator(_radius_magnitude)
]


class SpeedLimits(_Table):
    units: SpeedUnits = Field(default_factory=SpeedUnits)
    values: Rows2


class Gradients(_Table):
    units: SlopeUnits = Field(default_factory=SlopeUnits)
    values: Rows2


class Curvatures(_Table):
    units: RadiusUnits = Field(default_factory=RadiusUnits)
    values: Annotated[
        list[Annotated[tuple[TrackValue, TrackRadius, TrackRadius], BeforeValidator(_as_tuple)]],
        Field(min_length=1, max_length=1_000_000),
    ]


class TrackFile(_Table):
    """A TTOBench track (see ``scenarios/ttobench/README.md``)."""

    metadata: TrackMetadata
    altitude: Annotated[Altitude | None, BeforeValidator(_bare_altitude)] = None
    stops: Stops
    speed_limits: SpeedLimits = Field(alias="speed limits")
    gradients: Gradients | None = None
    curvatures: Curvatures | None = None


# --------------------------------------------------------------------------- validation

M = typing.TypeVar("M", bound=BaseModel)


def validate(model: type[M], data: Any, source: str | Path, kind: str) -> M:
    """Validate parsed file content against ``model``.

    Parameters
    ----------
    model
        :class:`TrainFile`, :class:`RouteFile` or :class:`TrackFile`.
    data
        The parsed TOML or JSON.
    source
        The file, for the message.
    kind
        ``"train"`` or ``"route"``: the field named when the whole document is wrong.

    Raises
    ------
    ScenarioError
        For the first error pydantic reports, naming the field's dotted location.
    """
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        # An unknown key first: a typo also leaves the key it meant missing.
        errors = sorted(exc.errors(include_url=False), key=lambda e: e["type"] != "extra_forbidden")
        first = errors[0]
        loc = tuple(first["loc"])
        message = _message(model, first)
        if len(errors) > 1:
            message += f" (and {len(errors) - 1} more error{'s' if len(errors) > 2 else ''})"
        raise ScenarioError(source, _dotted(loc) or kind, message) from None
    except RecursionError:
        raise ScenarioError(source, kind, "nested too deeply") from None


def _dotted(loc: tuple[Any, ...]) -> str:
    """``('sections', 1, 'length_m')`` -> ``'sections[1].length_m'``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _plain(annotation: Any) -> Any:
    """The type inside ``Annotated[...]`` and ``X | None``."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
            annotation = args[0]
        else:
            return annotation


def _model_at(model: type[BaseModel], path: tuple[Any, ...]) -> type[BaseModel] | None:
    """The model class found at ``path`` inside ``model``, if any."""
    current: Any = model
    for part in path:
        current = _plain(current)
        if isinstance(current, type) and issubclass(current, BaseModel):
            fields = {f.alias or name: f for name, f in current.model_fields.items()}
            if part not in fields:
                return None
            current = fields[part].annotation
        else:
            args = typing.get_args(current)
            origin = typing.get_origin(current)
            if origin is dict:
                current = args[1]
            elif origin is tuple and isinstance(part, int) and part < len(args):
                current = args[part]
            elif args:
                current = args[0]
            else:
                return None
    current = _plain(current)
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _message(model: type[BaseModel], error: Any) -> str:
    """One readable clause for a pydantic error."""
    kind = error["type"]
    ctx = error.get("ctx", {})
    got = _show(error.get("input"))
    loc = tuple(error["loc"])
    if kind == "extra_forbidden":
        parent = _model_at(model, loc[:-1])
        known = [f.alias or name for name, f in parent.model_fields.items()] if parent else []
        return f"unknown key {loc[-1]!r}" + did_you_mean(str(loc[-1]), known)
    if kind == "missing":
        return "missing; the row is too short" if isinstance(loc[-1], int) else "missing"
    if kind in ("float_type", "float_parsing"):
        return f"expected a number, got {got}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return f"expected an integer, got {got}"
    if kind == "finite_number":
        return f"expected a finite number, got {got}"
    if kind == "greater_than":
        return (
            f"expected a positive number, got {got}"
            if ctx.get("gt") == 0
            else f"expected a number > {ctx.get('gt')}, got {got}"
        )
    if kind == "greater_than_equal":
        return f"expected a number >= {ctx.get('ge'):g}, got {got}"
    if kind in ("less_than_equal", "less_than"):
        return f"expected a number <= {ctx.get('le', ctx.get('lt')):g}, got {got}"
    if kind == "string_type":
        return f"expected a string, got {got}"
    if kind == "bool_type":
        return f"expected true or false, got {got}"
    if kind == "literal_error":
        return f"expected one of {ctx.get('expected')}, got {got}"
    if kind == "string_pattern_mismatch":
        return (
            f"{got} is not a safe name: use 1-64 letters, digits, '_' and '-', "
            "starting with a letter or digit"
        )
    if kind in ("too_short", "too_long"):
        return f"{error['msg'].lower()}, got {got}"
    if kind in ("list_type", "tuple_type"):
        return f"expected an array, got {got}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"expected a table, got {got}"
    if kind == "value_error":
        return str(ctx.get("error", error["msg"]))
    return f"{error['msg']}, got {got}"
