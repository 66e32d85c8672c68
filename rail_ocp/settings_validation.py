"""Settings dataclasses validated by pydantic, whose errors are one :class:`SettingsError`.

:func:`settings_dataclass` makes a frozen dataclass whose fields are checked when it is built (and
so by :func:`dataclasses.replace`), each constraint declared once, on its field::

    @settings_dataclass
    class FeedbackSettings:
        gain_V_per_mps: PositiveFloat = 500.0
        clip: bool = True

Every class follows the rules of the scenario files (:mod:`rail_ocp.scenario.schema`):
types are strict (a string or a boolean is not a number, a float is not an integer; an
integer is a number), numbers are finite, unknown keywords are refused. The result is an
ordinary frozen dataclass: :func:`dataclasses.fields`, :func:`dataclasses.replace`,
equality, hashing and pickling work as for :func:`dataclasses.dataclass`. A bad value
raises one :class:`~rail_ocp.errors.SettingsError` naming the class, the field and what
it expects::

    FeedbackSettings.gain_V_per_mps: expected a finite number > 0, got 0.0
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import types
import typing
from typing import Annotated, Any, Literal, TypeVar, dataclass_transform

import annotated_types
import pydantic
import pydantic.dataclasses
from pydantic import ConfigDict, Field, ValidationError

from rail_ocp.errors import SettingsError

__all__ = [
    "NonNegativeFloat",
    "PositiveFloat",
    "PositiveInt",
    "UnitInterval",
    "settings_dataclass",
]

PositiveFloat = Annotated[float, Field(gt=0)]
"""A finite number > 0."""
NonNegativeFloat = Annotated[float, Field(ge=0)]
"""A finite number >= 0."""
UnitInterval = Annotated[float, Field(gt=0, le=1)]
"""A fraction in (0, 1]."""
PositiveInt = Annotated[int, Field(ge=1)]
"""An integer >= 1."""

_CONFIG = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False)

T = TypeVar("T")


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, pydantic.Field))
def settings_dataclass(cls: type[T]) -> type[T]:
    """Turn ``cls`` into a frozen dataclass validated on construction.

    Parameters
    ----------
    cls
        A class with annotated fields, as for :func:`dataclasses.dataclass`.

    Returns
    -------
    type
        The frozen pydantic dataclass, whose ``__init__`` raises
        :class:`~rail_ocp.errors.SettingsError` instead of :class:`pydantic.ValidationError`.
    """
    validated = pydantic.dataclasses.dataclass(frozen=True, config=_CONFIG)(cls)
    init = validated.__init__

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        try:
            init(self, *args, **kwargs)
        except ValidationError as exc:
            raise SettingsError(_message(validated, exc)) from None

    validated.__init__ = __init__  # type: ignore[misc]
    return validated


# --------------------------------------------------------------------------- messages


def _message(cls: type, exc: ValidationError) -> str:
    """One line: each failing field, what it expects and the value it got."""
    hints = typing.get_type_hints(cls, include_extras=True)
    names = [f.name for f in dataclasses.fields(cls)]
    parts = []
    seen = set()
    for err in exc.errors():
        name = str(err["loc"][0]) if err["loc"] else ""
        if name in seen:
            continue  # a union reports each member's failure: the field is named once
        seen.add(name)
        if err["type"] == "unexpected_keyword_argument":
            near = [n for n in names if n.startswith(name)] or difflib.get_close_matches(name, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            parts.append(f"{cls.__name__}: unknown setting {name!r}{hint}")
        elif name in hints:
            got = err.get("input")
            parts.append(f"{cls.__name__}.{name}: expected {_describe(hints[name])}, got {got!r}")
        else:
            parts.append(f"{cls.__name__}: {err['msg'].lower()}, got {err.get('input')!r}")
    return "; ".join(parts)


def _describe(annotation: Any) -> str:
    """What a field's annotation accepts, in words: ``a finite number > 0 or None``."""
    alternatives = _alternatives(annotation)
    if len(alternatives) == 1:
        return alternatives[0]
    return ", ".join(alternatives[:-1]) + " or " + alternatives[-1]


def _alternatives(annotation: Any) -> list[str]:
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        base, *meta = typing.get_args(annotation)
        return [_alternatives(base)[0] + _bounds(meta)]
    if origin is typing.Union or origin is types.UnionType:
        return [a for arg in typing.get_args(annotation) for a in _alternatives(arg)]
    if origin is Literal:
        return [repr(a) for a in typing.get_args(annotation)]
    if annotation is type(None):
        return ["None"]
    if annotation is float:
        return ["a finite number"]
    if annotation is bool:
        return ["True or False"]
    if annotation is int:
        return ["an integer"]
    if annotation is str:
        return ["a string"]
    if origin is dict or annotation is dict:
        return ["a dict"]
    return [f"a {getattr(annotation, '__name__', annotation)}"]


def _bounds(meta: list[Any]) -> str:
    """The bounds among a field's ``Field(...)`` metadata, as `` > 0`` or `` in (0, 1]``."""
    lower = upper = None
    for item in meta:
        for bound in getattr(item, "metadata", [item]):
            if isinstance(bound, annotated_types.Gt):
                lower = ("(", bound.gt)
            elif isinstance(bound, annotated_types.Ge):
                lower = ("[", bound.ge)
            elif isinstance(bound, annotated_types.Lt):
                upper = (")", bound.lt)
            elif isinstance(bound, annotated_types.Le):
                upper = ("]", bound.le)
    if lower and upper:
        return f" in {lower[0]}{lower[1]}, {upper[1]}{upper[0]}"
    if lower:
        return f" {'>' if lower[0] == '(' else '>='} {lower[1]}"
    if upper:
        return f" {'<' if upper[0] == ')' else '<='} {upper[1]}"
    return ""
