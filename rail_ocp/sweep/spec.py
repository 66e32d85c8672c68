"""The sweep specification: a TOML file validated with pydantic.

A spec names a command and its scenarios::

    [sweep]                     # the command and the defaults of every scenario
    command = "feedback"
    route = "test"
    train = "br232_gondola"

    [grid]                      # the product of these axes
    gain = [100, 200, 500, 1000]
    "loco.carbody mass [kg]" = [2.5, 2.8, 3.1]

    [[cases]]                   # scenarios listed one by one
    gain = 300
    wagons = 2

    [random]                    # samples from stated distributions, for every grid point
    seed = 1
    samples = 20
    "wagon.container mass [kg]" = { distribution = "uniform", low = 2.0, high = 3.0 }

The scenarios, in this order, are the ``[[cases]]``, then every point of the ``[grid]``
product (the last axis varying fastest) combined with every ``[random]`` sample; a spec
without axes is the one scenario of its defaults. An axis
is a setting of the command (``gain``, ``voltage``, ``sigma``, ...), a model key (``route``,
``train``, ``wagons``, ``load``, ``fidelity``) or a model parameter by its name in the
parameter vector (:attr:`rail_ocp.model.train_model.TrainModel.parameter_names`; every
name ends in its unit in brackets). A ``*`` in a parameter name matches any text, so that
``"loco.motor* L [H]"`` sets the inductance of every motor of the locomotive.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from rail_ocp.errors import RailOcpError
from rail_ocp.sweep.commands import COMMANDS, controller_parameters, model_key, parameter_pattern
from rail_ocp.sweep.keys import SETTING_TYPES, is_parameter

__all__ = ["Scenario", "SpecError", "SweepSpec", "load_spec", "parse_spec"]

Scalar = bool | int | float | str

# Keys of [sweep] that describe the sweep itself, not a scenario.
SWEEP_KEYS = ("command", "name", "plot", "save")


class SpecError(RailOcpError, ValueError):
    """A sweep spec is malformed: the message names the file and the field."""

    def __init__(self, source: str | Path, field_name: str, message: str) -> None:
        self.source = str(source)
        self.field = field_name
        super().__init__(f"{source}: field '{field_name}': {message}")


class PlotSpec(BaseModel):
    """``[sweep.plot]``: which summary figures ``--plot`` draws, and levels to mark.

    ``x`` draws each figure against another column of the results (an axis or a summary
    figure, such as ``trip_time_s``) instead of against the swept axes, with a line per
    value of the axis ``lines`` and a panel per value of the axis ``panels`` (both
    optional).
    """

    model_config = ConfigDict(extra="forbid")
    figures: list[str] | None = None
    contours: dict[str, list[float]] = Field(default_factory=dict)
    x: str | None = None
    lines: str | None = None
    panels: str | None = None


class Uniform(BaseModel):
    model_config = ConfigDict(extra="forbid")
    distribution: Literal["uniform"]
    low: float
    high: float

    def sample(self, rng: np.random.Generator, n: int) -> list[float]:
        return rng.uniform(self.low, self.high, n).tolist()


class LogUniform(BaseModel):
    model_config = ConfigDict(extra="forbid")
    distribution: Literal["loguniform"]
    low: Annotated[float, Field(gt=0)]
    high: Annotated[float, Field(gt=0)]

    def sample(self, rng: np.random.Generator, n: int) -> list[float]:
        return np.exp(rng.uniform(np.log(self.low), np.log(self.high), n)).tolist()


class Normal(BaseModel):
    model_config = ConfigDict(extra="forbid")
    distribution: Literal["normal"]
    mean: float
    std: Annotated[float, Field(ge=0)]

    def sample(self, rng: np.random.Generator, n: int) -> list[float]:
        return rng.normal(self.mean, self.std, n).tolist()


class Choice(BaseModel):
    model_config = ConfigDict(extra="forbid")
    distribution: Literal["choice"]
    values: Annotated[list[Scalar], Field(min_length=1)]

    def sample(self, rng: np.random.Generator, n: int) -> list[Scalar]:
        return [self.values[i] for i in rng.integers(0, len(self.values), n)]


Distribution = Annotated[Uniform | LogUniform | Normal | Choice, Field(discriminator="distribution")]


class RandomSpec(BaseModel):
    """``[random]``: ``samples`` draws of every axis from its distribution, seeded."""

    model_config = ConfigDict(extra="forbid")
    seed: int
    samples: Annotated[int, Field(ge=1)]
    axes: dict[str, Distribution]

    @model_validator(mode="before")
    @classmethod
    def _collect_axes(cls, data: Any) -> Any:
        if isinstance(data, dict) and "axes" not in data:
            data = dict(data)
            data["axes"] = {k: data.pop(k) for k in list(data) if k not in ("seed", "samples")}
        return data

    def draws(self) -> list[dict[str, Scalar]]:
        """The samples in order, axis by axis from one generator (same seed, same draws)."""
        rng = np.random.default_rng(self.seed)
        columns = {name: dist.sample(rng, self.samples) for name, dist in self.axes.items()}
        return [{name: col[i] for name, col in columns.items()} for i in range(self.samples)]


class SweepSpec(BaseModel):
    """A validated sweep: the command, the defaults and the scenarios' axes.

    Attributes
    ----------
    command
        A command of :data:`rail_ocp.sweep.commands.COMMANDS`.
    name
        The study's name (default: the file's stem).
    defaults
        The other keys of ``[sweep]``: settings every scenario starts from.
    grid, cases, random
        The axes, as described in the module docstring.
    plot
        What ``--plot`` draws.
    save
        ``"summary"``: each run's directory keeps its summary; ``"solution"``: also its
        time series (the table ``railocp <command>`` writes).
    source
        The file the spec came from (for error messages).
    """

    model_config = ConfigDict(extra="forbid")
    command: str
    name: str = "sweep"
    defaults: dict[str, Scalar] = Field(default_factory=dict)
    grid: dict[str, Annotated[list[Scalar], Field(min_length=1)]] = Field(default_factory=dict)
    cases: list[dict[str, Scalar]] = Field(default_factory=list)
    random: RandomSpec | None = None
    plot: PlotSpec = Field(default_factory=PlotSpec)
    save: Literal["summary", "solution"] = "summary"
    source: str = "<spec>"

    @property
    def axes(self) -> list[str]:
        """Every swept key, in the order the spec names them (cases, grid, random)."""
        keys = [k for case in self.cases for k in case] + list(self.grid)
        keys += list(self.random.axes) if self.random else []
        return list(dict.fromkeys(keys))

    def scenarios(self) -> list[Scenario]:
        """Every scenario in the spec's order (see the module docstring)."""
        points: list[dict[str, Scalar]] = [dict(c) for c in self.cases]
        draws = self.random.draws() if self.random else [{}]
        if self.grid or self.random:
            for values in itertools.product(*self.grid.values()):
                for draw in draws:
                    points.append(dict(zip(self.grid, values, strict=True)) | draw)
        points = points or [{}]  # no axes: the one scenario of the defaults
        return [Scenario(self.command, self.defaults | point, tuple(point)) for point in points]


class Scenario:
    """One run: the command and its complete settings (defaults merged with the axes).

    Parameters
    ----------
    command
        The command's name.
    settings
        Every setting of the run, model parameters included.
    swept
        The keys that came from an axis (the rest are the spec's defaults).
    """

    def __init__(self, command: str, settings: dict[str, Scalar], swept: tuple[str, ...] = ()) -> None:
        self.command = command
        self.settings = dict(settings)
        self.swept = swept

    @functools.cached_property
    def id(self) -> str:
        """A digest of the command and settings: the same scenario always has the same id
        (computed once: a sweep asks for it a dozen times per scenario, and its settings are
        a copy nothing changes)."""
        text = json.dumps({"command": self.command, **self.settings}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def parameters(self) -> dict[str, float]:
        """The model-parameter settings, by parameter-vector name (or pattern)."""
        return {k: float(v) for k, v in self.settings.items() if is_parameter(k)}

    def __repr__(self) -> str:
        return f"Scenario({self.command!r}, {self.settings!r})"


def _field(loc: tuple[Any, ...], section: str) -> str:
    parts = [section] + [str(p) for p in loc if p not in ("axes",)]
    return ".".join(parts) if len(parts) < 2 else parts[0] + "." + ".".join(parts[1:])


def _check_value(source: str, field_name: str, key: str, value: Any) -> None:
    if is_parameter(key):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SpecError(source, field_name, f"a model parameter takes a number, got {value!r}")
        return
    kind = SETTING_TYPES[key]
    ok = {
        str: isinstance(value, str),
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, int | float) and not isinstance(value, bool),
    }[kind]
    if not ok:
        raise SpecError(source, field_name, f"expected {kind.__name__}, got {value!r}")


def parse_spec(data: dict[str, Any], source: str | Path = "<spec>") -> SweepSpec:
    """Validate a spec given as a dictionary (the TOML file's content).

    Raises
    ------
    SpecError
        An unknown section, command or axis, a value of the wrong type, an empty axis.
    """
    source = str(source)
    unknown = set(data) - {"sweep", "grid", "cases", "random"}
    if unknown:
        raise SpecError(source, sorted(unknown)[0], "unknown section; expected sweep, grid, cases, random")
    head = data.get("sweep")
    if not isinstance(head, dict) or "command" not in head:
        raise SpecError(source, "sweep.command", "missing: the spec needs [sweep] with a command")
    command = head["command"]
    if command not in COMMANDS:
        raise SpecError(
            source, "sweep.command", f"unknown command {command!r}; known: {', '.join(sorted(COMMANDS))}"
        )
    fields = {
        "command": command,
        "name": head.get("name", Path(source).stem if source != "<spec>" else "sweep"),
        "defaults": {k: v for k, v in head.items() if k not in SWEEP_KEYS},
        "grid": data.get("grid", {}),
        "cases": data.get("cases", []),
        "random": data.get("random"),
        "plot": head.get("plot", {}),
        "save": head.get("save", "summary"),
        "source": source,
    }
    try:
        spec = SweepSpec.model_validate(fields)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = err["loc"]
        section = {"defaults": "sweep", "plot": "sweep.plot"}.get(str(loc[0]), str(loc[0]))
        raise SpecError(source, _field(loc[1:], section), err["msg"]) from None
    for role in ("lines", "panels"):
        axis = getattr(spec.plot, role)
        if axis is not None and axis not in spec.axes:
            raise SpecError(
                source, f"sweep.plot.{role}", f"{axis!r} is none of the spec's axes ({', '.join(spec.axes)})"
            )
    if (spec.plot.lines or spec.plot.panels) and spec.plot.x is None:
        raise SpecError(source, "sweep.plot.x", "lines and panels need the column to plot against")
    accepted = COMMANDS[command].settings
    where: list[tuple[str, str, Any]] = [(f"sweep.{k}", k, v) for k, v in spec.defaults.items()]
    where += [(f"grid.{k}[{i}]", k, v) for k, vs in spec.grid.items() for i, v in enumerate(vs)]
    where += [(f"cases[{i}].{k}", k, v) for i, c in enumerate(spec.cases) for k, v in c.items()]
    if spec.random:
        for k, dist in spec.random.axes.items():
            if isinstance(dist, Choice):
                where += [(f"random.{k}", k, v) for v in dist.values]
            else:  # a continuous distribution draws floats
                where.append((f"random.{k}", k, 0.0))
    for field_name, key, value in where:
        if not (is_parameter(key) or key in accepted):
            known = ", ".join(sorted(accepted))
            raise SpecError(
                source,
                field_name,
                f"the {command} command takes no setting {key!r}; it takes {known}, "
                "and model parameters by name ('loco.carbody mass [kg]')",
            )
        _check_value(source, field_name, key, value)
    _check_scenarios(spec)
    return spec


def _location(spec: SweepSpec, key: str) -> str:
    """The field a scenario's setting comes from: an axis, or else the default."""
    if key in spec.grid:
        return f"grid.{key}"
    if spec.random and key in spec.random.axes:
        return f"random.{key}"
    case = next((i for i, c in enumerate(spec.cases) if key in c), None)
    return f"sweep.{key}" if case is None else f"cases[{case}].{key}"


def _controller_parameters(key: tuple[Any, ...]) -> tuple[str, dict[str, tuple[str, str]]] | None:
    """The train's name and :func:`controller_parameters`; ``None`` if the train does not
    load (its scenarios fail with the loader's message)."""
    from rail_ocp.scenario.consist import load_consist

    _, train, wagons, load, fidelity = key
    try:
        consist = load_consist(train, wagons=wagons, load=load, fidelity=fidelity)
    except (RailOcpError, OSError, ValueError):
        return None
    return consist.name, controller_parameters(consist)


def _check_scenarios(spec: SweepSpec) -> None:
    """What a scenario's settings must satisfy together: the command's ``one_of``, no
    model parameters for a command that takes none, and none that the feedback
    controller's limits are computed from (see :func:`controller_parameters`)."""
    cmd = COMMANDS[spec.command]
    trains: dict[tuple[Any, ...], tuple[str, dict[str, tuple[str, str]]] | None] = {}
    for scenario in spec.scenarios():
        s = scenario.settings
        names = [k for k in s if is_parameter(k)]
        if names and not cmd.accepts_parameters:
            raise SpecError(
                spec.source,
                _location(spec, names[0]),
                f"the {spec.command} command takes no model parameters",
            )
        given = [k for k in cmd.one_of if s.get(k) not in (None, False)]
        if cmd.one_of and len(given) != 1:
            raise SpecError(
                spec.source,
                _location(spec, given[-1] if given else cmd.one_of[0]),
                f"each {spec.command} scenario takes exactly one of {', '.join(cmd.one_of)}; "
                f"the scenario {s} gives {' and '.join(given) or 'none'}",
            )
        used = cmd.uses(s)
        if not names or not used:
            continue
        key = model_key(s, cmd)
        if key not in trains:
            trains[key] = _controller_parameters(key)
        if trains[key] is None:
            continue
        train, uses = trains[key]
        for name in names:
            pattern = parameter_pattern(name)
            hit = next((p for p, (use, _) in uses.items() if use in used and pattern.fullmatch(p)), None)
            if hit is not None:
                raise SpecError(
                    spec.source,
                    _location(spec, name),
                    f"the {spec.command} command takes the {uses[hit][1]} of train {train!r} from the "
                    f"train file, not from the parameter vector, so it would not follow {name!r} "
                    f"({hit!r}); sweep it with another command, or not at all",
                )


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec from a TOML file (a file that cannot be read or is
    not TOML raises :class:`rail_ocp.scenario.ScenarioError`, a bad spec :class:`SpecError`)."""
    from rail_ocp.scenario.loader import read_toml

    path = Path(path)
    return parse_spec(read_toml(path, "sweep"), path)
