"""The shapes of the TTOBench v1.5 train, journey and track files, as pydantic models.

The rules are those of TTOBench's own validators (``utils/validate_trains.py``,
``utils/validate_journeys.py``, ``utils/validate_tracks.py`` of v1.5) and of its READMEs
(shipped in ``scenarios/ttobench/``), in the style of :mod:`rail_ocp.scenario.schema`:
unknown keys refused with a did-you-mean, strict finite numbers, one
:class:`~rail_ocp.scenario.types.ScenarioError` naming the field's dotted location.

Every train quantity is a ``{"unit": ..., "value": ...}`` table whose unit is one of the
validator's units for that field; :meth:`Quantity.si` converts its value to SI with the
factors of :data:`UNIT_FACTORS`. Values are strictly positive, except ``rho``,
``max pn braking force``, ``rolling resistance r1`` and the ETCS ``v_uncertainty``
(non-negative); fractions (efficiencies, ``v_uncertainty``) are at most 1 (or 100 %).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BeforeValidator, Field, StrictInt, model_validator

from rail_ocp.scenario.names import SAFE_NAME
from rail_ocp.scenario.schema import MAX_QUANTITY, TrackFile, _as_tuple, _Table

__all__ = [
    "UNIT_FACTORS",
    "JourneyFile",
    "TrackFileV15",
    "TrainJsonFile",
]

KMH = 1.0 / 3.6
"""One km/h in m/s."""

UNIT_FACTORS: dict[str, float] = {
    "-": 1.0,
    "%": 0.01,
    "m": 1.0,
    "km": 1000.0,
    "kg": 1.0,
    "t": 1000.0,
    "m/s": 1.0,
    "km/h": KMH,
    "W": 1.0,
    "kW": 1e3,
    "MW": 1e6,
    "N": 1.0,
    "kN": 1e3,
    "m/s^2": 1.0,
    "s": 1.0,
    "m^2": 1.0,
    "N/(m/s)": 1.0,
    "kN/(m/s)": 1e3,
    "kN/(km/h)": 1e3 / KMH,  # 3600 N/(m/s)
    "N/(m/s)^2": 1.0,
    "kN/(m/s)^2": 1e3,
    "kN/(km/h)^2": 1e3 / KMH**2,  # 12960 N/(m/s)^2
    "kg/m": 1.0,  # kg/m = N s^2/m^2
}
"""Factor from each unit the TTOBench validators accept to its SI unit."""

Number = Annotated[float, Field(ge=-MAX_QUANTITY, le=MAX_QUANTITY)]
PositiveNumber = Annotated[float, Field(gt=0.0, le=MAX_QUANTITY)]
NonNegativeNumber = Annotated[float, Field(ge=0.0, le=MAX_QUANTITY)]


class Quantity(_Table):
    """A ``{"unit", "value"}`` table; subclasses fix the units and the sign."""

    unit: str
    value: float

    def si(self) -> float:
        """The value in SI units."""
        return UNIT_FACTORS[self.unit] * self.value


class _Fraction(Quantity):
    """A fraction, at most 1 (``-``) or 100 (``%``)."""

    @model_validator(mode="after")
    def _at_most_one(self) -> _Fraction:
        if self.si() > 1.0:
            raise ValueError(
                f"expected at most {1 if self.unit == '-' else 100} {self.unit}, got {self.value!r}"
            )
        return self


def _q(units: tuple[str, ...], value: Any, base: type[Quantity] = Quantity) -> type[Quantity]:
    """A quantity model with these units and this value type (positive by default)."""
    unit_type = Literal[units]  # type: ignore[valid-type]
    namespace = {"__annotations__": {"unit": unit_type, "value": value}, "__module__": __name__}
    return type(f"Quantity_{'_'.join(units)}", (base,), namespace)


_Count = _q(("-",), Annotated[StrictInt, Field(gt=0, le=10**9)])
_Length = _q(("m", "km"), PositiveNumber)
_Mass = _q(("kg", "t"), PositiveNumber)
_Ratio = _q(("-", "%"), NonNegativeNumber)
_Speed = _q(("m/s", "km/h"), PositiveNumber)
_Power = _q(("W", "kW", "MW"), PositiveNumber)
_Force = _q(("N", "kN"), PositiveNumber)
_ForceOrZero = _q(("N", "kN"), NonNegativeNumber)
_Accel = _q(("m/s^2",), PositiveNumber)
_R0 = _q(("N", "kN"), PositiveNumber)
_R1 = _q(("N/(m/s)", "kN/(m/s)", "kN/(km/h)"), NonNegativeNumber)
_R2 = _q(("N/(m/s)^2", "kN/(m/s)^2", "kN/(km/h)^2"), PositiveNumber)
_Efficiency = _q(("-", "%"), PositiveNumber, _Fraction)
_Uncertainty = _q(("-", "%"), NonNegativeNumber, _Fraction)
_Factor = _q(("-",), PositiveNumber)
_Time = _q(("s",), PositiveNumber)


class _Metadata(_Table):
    id: Annotated[str, Field(pattern=SAFE_NAME.pattern)]
    library_version: str = Field(alias="library version")
    description: str | None = None
    created_by: str | None = Field(None, alias="created by")
    license: str | None = None


# --------------------------------------------------------------------------- trains


class TunnelUnits(_Table):
    cross_section: Literal["m^2"] = Field(alias="cross section")
    coefficient: Literal["N/(m/s)^2", "kN/(km/h)^2", "kg/m"]


class TunnelResistance(_Table):
    units: TunnelUnits
    values: list[Annotated[tuple[PositiveNumber, PositiveNumber], BeforeValidator(_as_tuple)]]

    def rows_si(self) -> tuple[tuple[float, float], ...]:
        """``(cross_section_m2, coefficient_Ns2_per_m2)`` rows."""
        factor = UNIT_FACTORS[self.units.coefficient]
        return tuple((area, factor * coef) for area, coef in self.values)


class CurveUnits(_Table):
    velocity: Literal["m/s", "km/h"]
    deceleration: Literal["m/s^2"]


def _increasing_speeds(rows: list[tuple[float, float]]) -> list[tuple[float, float]]:
    for i in range(1, len(rows)):
        if not rows[i][0] > rows[i - 1][0]:
            raise ValueError(
                f"velocities must be strictly increasing; {rows[i][0]!r} follows {rows[i - 1][0]!r} (row {i})"
            )
    return rows


class BrakingCurve(_Table):
    units: CurveUnits
    values: Annotated[
        list[Annotated[tuple[NonNegativeNumber, PositiveNumber], BeforeValidator(_as_tuple)]],
        Field(min_length=1, max_length=100_000),
        AfterValidator(_increasing_speeds),
    ]

    def rows_si(self) -> tuple[tuple[float, float], ...]:
        """``(speed_mps, deceleration_mps2)`` rows."""
        factor = UNIT_FACTORS[self.units.velocity]
        return tuple((factor * v, a) for v, a in self.values)


class EtcsTrain(_Table):
    A_brake_emergency: BrakingCurve
    A_brake_service: BrakingCurve
    K_dry_rst: _Factor  # type: ignore[valid-type]
    K_wet_rst: _Factor  # type: ignore[valid-type]
    T_traction: _Time  # type: ignore[valid-type]
    T_be: _Time  # type: ignore[valid-type]
    T_bs: _Time  # type: ignore[valid-type]
    v_uncertainty: _Uncertainty  # type: ignore[valid-type]


class TrainJsonFile(_Table):
    """A TTOBench train (see ``scenarios/ttobench/trains/README.md``)."""

    metadata: _Metadata
    mass: _Mass  # type: ignore[valid-type]
    max_speed: _Speed = Field(alias="max speed")  # type: ignore[valid-type]
    max_traction_power: _Power = Field(alias="max traction power")  # type: ignore[valid-type]
    max_reg_braking_power: _Power = Field(alias="max reg braking power")  # type: ignore[valid-type]
    max_traction_force: _Force = Field(alias="max traction force")  # type: ignore[valid-type]
    max_reg_braking_force: _Force = Field(alias="max reg braking force")  # type: ignore[valid-type]
    rolling_resistance_r0: _R0 = Field(alias="rolling resistance r0")  # type: ignore[valid-type]
    rolling_resistance_r1: _R1 = Field(alias="rolling resistance r1")  # type: ignore[valid-type]
    rolling_resistance_r2: _R2 = Field(alias="rolling resistance r2")  # type: ignore[valid-type]
    rho: _Ratio | None = None  # type: ignore[valid-type]
    num_seats: _Count | None = Field(None, alias="num seats")  # type: ignore[valid-type]
    num_coaches: _Count | None = Field(None, alias="num coaches")  # type: ignore[valid-type]
    length: _Length | None = None  # type: ignore[valid-type]
    max_pn_braking_force: _ForceOrZero | None = Field(None, alias="max pn braking force")  # type: ignore[valid-type]
    max_acceleration: _Accel | None = Field(None, alias="max acceleration")  # type: ignore[valid-type]
    max_deceleration: _Accel | None = Field(None, alias="max deceleration")  # type: ignore[valid-type]
    efficiency_traction: _Efficiency | None = Field(None, alias="efficiency traction")  # type: ignore[valid-type]
    efficiency_reg_brake: _Efficiency | None = Field(None, alias="efficiency reg brake")  # type: ignore[valid-type]
    tunnel_resistance: TunnelResistance | None = Field(None, alias="tunnel resistance")
    etcs_braking_data: EtcsTrain | None = Field(None, alias="ETCS braking data")


# --------------------------------------------------------------------------- tracks (v1.5 additions)


class TunnelRowUnits(_Table):
    position: Literal["m", "km"] = "m"
    length: Literal["m", "km"] = "m"
    cross_section: Literal["m^2"] = Field("m^2", alias="cross section")


class Tunnels(_Table):
    units: TunnelRowUnits = Field(default_factory=TunnelRowUnits)
    values: Annotated[
        list[
            Annotated[
                tuple[NonNegativeNumber, NonNegativeNumber, NonNegativeNumber], BeforeValidator(_as_tuple)
            ]
        ],
        Field(max_length=1_000_000),
    ]


class EtcsTrack(_Table):
    M_NVAVADH: _Ratio  # type: ignore[valid-type]
    Kt_int: _Factor  # type: ignore[valid-type]


class TrackFileV15(TrackFile):
    """A TTOBench v1.5 track: :class:`~rail_ocp.scenario.schema.TrackFile` with the
    optional ``tunnels`` and ``ETCS braking data`` of v1.5."""

    tunnels: Tunnels | None = None
    etcs_braking_data: EtcsTrack | None = Field(None, alias="ETCS braking data")


# --------------------------------------------------------------------------- journeys


class JourneyMetadata(_Metadata):
    associated_track: Annotated[str, Field(pattern=SAFE_NAME.pattern)] = Field(alias="associated track")


class TimingUnits(_Table):
    position: Literal["m", "km"]
    lower_time_constraint: Literal["s"] = Field(alias="lower time constraint")
    upper_time_constraint: Literal["s"] = Field(alias="upper time constraint")
    lower_speed_constraint: Literal["km/h", "m/s"] = Field(alias="lower speed constraint")
    upper_speed_constraint: Literal["km/h", "m/s"] = Field(alias="upper speed constraint")


Bound = NonNegativeNumber | None


class TimingPoints(_Table):
    units: TimingUnits
    values: Annotated[
        list[Annotated[tuple[NonNegativeNumber, Bound, Bound, Bound, Bound], BeforeValidator(_as_tuple)]],
        Field(min_length=2, max_length=100_000),
    ]


class JourneyFile(_Table):
    """A TTOBench journey (see ``scenarios/ttobench/journeys/README.md``)."""

    metadata: JourneyMetadata
    timing_points: TimingPoints = Field(alias="timing points")
