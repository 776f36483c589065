"""The study file: a strict pydantic model of its TOML tables (``docs/robustness.md``).

A study names a base scenario, the controllers, grid axes, random axes and the seeds::

    [study]
    name = "my_study"
    base = "brahmi2013"            # a built-in scenario or a file (relative to the study file)
    seed = 1                       # the root of every run's seed and every random draw
    controllers = ["paper", "zhu"] # default: the base scenario's controller
    repeats = 1                    # runs (with distinct seeds) per point of the axes

    [set.scenario]                 # a partial scenario merged into the base for every run
    duration = 1.0

    [[grid]]                       # Cartesian product of every grid axis
    key = "estimates.initial_factor"
    values = [0.5, 1.0, 2.0]       # or: low, high, num (and spacing = "linear" | "log")

    [random]                       # count joint draws of every random axis
    count = 10

    [[random.axes]]
    key = "noise.q"
    distribution = "loguniform"    # uniform | loguniform (low, high) | normal (mean, std)
    low = 1e-6                     # | choice (values)
    high = 1e-3

Unknown keys are refused naming the key and the allowed ones; every range, distribution and
count is checked here, and that an axis key is a scenario key when the study is expanded
(:mod:`comanip.study.expand`), before anything runs.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Field, TypeAdapter, ValidationError, model_validator

from comanip.config.kinds import (
    Boolean,
    Choice,
    Integer,
    Kind,
    Real,
    Section,
    Text,
    Vector,
    config_error,
    refuse,
    show,
)
from comanip.errors import ConfigError

__all__ = [
    "DISTRIBUTIONS",
    "ChoiceAxis",
    "FiguresSpec",
    "GridAxis",
    "LogUniformAxis",
    "NormalAxis",
    "RandomAxis",
    "RandomSpec",
    "Study",
    "StudySpec",
    "UniformAxis",
    "parse_study",
    "study_reference",
]

DISTRIBUTIONS = ("choice", "loguniform", "normal", "uniform")
"""The distributions of a random axis."""

MAX_AXIS_VALUES = 10_000
"""Most values of one grid axis, draws of the random axes and repeats."""

MAX_RUNS = 1_000_000
"""Most runs of one study (the product of controllers, grid values, draws and repeats)."""

_KEY = Text(max_length=300)
_NAME = Text(max_length=200)


def _doc(text: str) -> Any:
    return Field(description=text)


class AxisValue(Kind):
    """One value an axis gives a scenario key: a number, a string or a boolean (what a
    ``--set`` value can be; the scenario model checks it against the key's own kind)."""

    def describe(self) -> str:
        return "a scalar: a finite number, string or boolean"

    def check(self, value: object) -> Any:
        if isinstance(value, bool | str):
            return value
        if isinstance(value, int):
            return int(value)
        if isinstance(value, float) and math.isfinite(value):
            return float(value)
        raise self.bad(value)

    def json_schema(self) -> dict[str, Any]:
        return {"type": ["number", "string", "boolean"]}


_VALUES = Vector(AxisValue(), max_length=MAX_AXIS_VALUES)
_FINITE = Real(ge=-1e18, le=1e18)


def _controller_names() -> list[str]:
    from comanip.scenario.model import controller_names

    return list(controller_names())


class StudySpec(Section):
    """``[study]``: name, base scenario, controllers, seed and repeats."""

    name: Annotated[str, _NAME, _doc("study name (the default output folder results/<name>)")]
    description: Annotated[str, Text(nonempty=False), _doc("one line shown by `comanip list`")] = ""
    base: Annotated[
        str,
        Text(max_length=1000),
        _doc("base scenario: a built-in name or a TOML file (relative to the study file)"),
    ]
    seed: Annotated[
        int, Integer(ge=0, le=2**63 - 1), _doc("root of the runs' seeds (numpy SeedSequence)")
    ] = 0
    controllers: Annotated[
        tuple[str, ...],
        Vector(Choice(_controller_names), min_length=1, max_length=100),
        _doc("controllers run at every point (default: the base scenario's)"),
    ] = ()
    repeats: Annotated[
        int,
        Integer(ge=1, le=MAX_AXIS_VALUES),
        _doc("runs with distinct seeds at every point of the axes"),
    ] = 1

    @model_validator(mode="after")
    def _distinct_controllers(self) -> StudySpec:
        for k, name in enumerate(self.controllers):
            if name in self.controllers[:k]:
                raise refuse(f"controllers[{k}]", f"controller {name!r} is listed twice")
        return self


class GridAxis(Section):
    """``[[grid]]``: one grid axis, its values listed or a range ``low``..``high`` in ``num``
    steps."""

    key: Annotated[str, _KEY, _doc("dotted scenario key, e.g. estimates.initial_factor")]
    values: Annotated[
        tuple[Any, ...] | None, _VALUES, _doc("the values (numbers, strings or booleans)")
    ] = None
    low: Annotated[float | None, _FINITE, _doc("first value of a range")] = None
    high: Annotated[float | None, _FINITE, _doc("last value of a range (>= low)")] = None
    num: Annotated[
        int | None, Integer(ge=1, le=MAX_AXIS_VALUES), _doc("number of values of a range")
    ] = None
    spacing: Annotated[
        str, Choice(("linear", "log")), _doc("spacing of a range (log: low > 0)")
    ] = "linear"

    @model_validator(mode="after")
    def _one_form(self) -> GridAxis:
        ranged = (self.low, self.high, self.num)
        if self.values is not None:
            if any(v is not None for v in ranged):
                raise refuse("values", "give either values or low, high and num, not both")
            if not self.values:
                raise refuse("values", "empty range: expected at least one value")
            for k, v in enumerate(self.values):
                if v in self.values[:k]:
                    raise refuse(f"values[{k}]", f"value {show(v)} is listed twice")
            return self
        for name, v in zip(("low", "high", "num"), ranged, strict=True):
            if v is None:
                raise refuse(name, "missing required key (give values, or low, high and num)")
        assert self.low is not None and self.high is not None
        if self.high < self.low or (self.high == self.low and self.num != 1):
            raise refuse(
                "high",
                f"empty range: expected high > low (or num = 1 with high = low), got low = "
                f"{self.low:g}, high = {self.high:g}",
            )
        if self.spacing == "log" and self.low <= 0.0:
            raise refuse("low", f"a log range needs low > 0, got {self.low:g}")
        return self

    def points(self) -> tuple[Any, ...]:
        """The axis's values, in order."""
        if self.values is not None:
            return self.values
        assert self.low is not None and self.high is not None and self.num is not None
        import numpy as np

        if self.spacing == "log":
            pts = np.geomspace(self.low, self.high, self.num)
        else:
            pts = np.linspace(self.low, self.high, self.num)
        return tuple(float(x) for x in pts)


class UniformAxis(Section):
    """A random axis drawn uniformly in [low, high] (integers with ``integer = true``)."""

    key: Annotated[str, _KEY, _doc("dotted scenario key")]
    distribution: Annotated[Literal["uniform"], _doc("the distribution")]
    low: Annotated[float, _FINITE, _doc("lower end")]
    high: Annotated[float, _FINITE, _doc("upper end (> low)")]
    integer: Annotated[
        bool, Boolean(), _doc("draw integers in [low, high] (both ends included)")
    ] = False

    @model_validator(mode="after")
    def _ordered(self) -> UniformAxis:
        if not self.high > self.low:
            raise refuse(
                "high", f"empty range: expected high > low = {self.low:g}, got {self.high:g}"
            )
        if self.integer and not (self.low.is_integer() and self.high.is_integer()):
            raise refuse("low", "integer draws need whole-number low and high")
        return self


class LogUniformAxis(Section):
    """A random axis whose logarithm is uniform in [log low, log high] (0 < low < high)."""

    key: Annotated[str, _KEY, _doc("dotted scenario key")]
    distribution: Annotated[Literal["loguniform"], _doc("the distribution")]
    low: Annotated[float, Real(gt=0.0, le=1e18), _doc("lower end (> 0)")]
    high: Annotated[float, Real(gt=0.0, le=1e18), _doc("upper end (> low)")]

    @model_validator(mode="after")
    def _ordered(self) -> LogUniformAxis:
        if not self.high > self.low:
            raise refuse(
                "high", f"empty range: expected high > low = {self.low:g}, got {self.high:g}"
            )
        return self


class NormalAxis(Section):
    """A random axis drawn from a normal distribution N(mean, std²)."""

    key: Annotated[str, _KEY, _doc("dotted scenario key")]
    distribution: Annotated[Literal["normal"], _doc("the distribution")]
    mean: Annotated[float, _FINITE, _doc("mean")]
    std: Annotated[float, Real(gt=0.0, le=1e18), _doc("standard deviation (> 0)")]


class ChoiceAxis(Section):
    """A random axis drawn uniformly among ``values``."""

    key: Annotated[str, _KEY, _doc("dotted scenario key")]
    distribution: Annotated[Literal["choice"], _doc("the distribution")]
    values: Annotated[tuple[Any, ...], _VALUES, _doc("the values to choose from")]

    @model_validator(mode="after")
    def _nonempty(self) -> ChoiceAxis:
        if not self.values:
            raise refuse("values", "empty range: expected at least one value")
        return self


RandomAxis = Annotated[
    UniformAxis | LogUniformAxis | NormalAxis | ChoiceAxis, Field(discriminator="distribution")
]


class RandomSpec(Section):
    """``[random]``: ``count`` joint draws of every random axis (the same draws at every grid
    point and for every controller: paired comparisons)."""

    count: Annotated[int, Integer(ge=1, le=MAX_AXIS_VALUES), _doc("number of draws (>= 1)")]
    axes: Annotated[
        tuple[RandomAxis, ...],
        Field(min_length=1, max_length=100, description="the random axes"),
    ]


class FiguresSpec(Section):
    """``[figures]``: what the study's figures show."""

    metric: Annotated[
        str,
        Text(max_length=200),
        _doc("the row column of the error quantiles (a diverged run counts as +inf)"),
    ] = "error.position.rms"


class Study(Section):
    """A whole study file."""

    study: Annotated[StudySpec, _doc("name, base, controllers, seed")]
    set: Annotated[
        dict[str, Any], _doc("a partial scenario merged into the base for every run")
    ] = Field(default_factory=dict)
    grid: Annotated[tuple[GridAxis, ...], Field(max_length=100, description="grid axes")] = ()
    random: Annotated[RandomSpec | None, _doc("random axes")] = None
    figures: Annotated[FiguresSpec, _doc("figure options")] = FiguresSpec()

    @model_validator(mode="after")
    def _distinct_keys(self) -> Study:
        seen: dict[str, str] = {}
        where = [(f"grid[{k}].key", a.key) for k, a in enumerate(self.grid)]
        if self.random is not None:
            where += [(f"random.axes[{k}].key", a.key) for k, a in enumerate(self.random.axes)]
        for path, key in where:
            if key in seen:
                raise refuse(path, f"{key!r} is already an axis ({seen[key]})")
            if key == "scenario.seed":
                raise refuse(path, "scenario.seed is set per run from study.seed")
            if key == "controller.name" and self.study.controllers:
                raise refuse(path, "controller.name is an axis already (study.controllers)")
            seen[key] = path
        return self


_ADAPTER: TypeAdapter[Study] = TypeAdapter(Study)


def parse_study(raw: Any, label: str = "") -> Study:
    """Validate a raw study table (as read from TOML).

    Raises
    ------
    ConfigError
        One line: ``label: dotted.key: what is wrong (what is allowed)``.
    """
    prefix = f"{label}: " if label else ""
    if not isinstance(raw, dict):
        raise ConfigError(f"{prefix}expected a table at the top level, got {show(raw)}")
    try:
        return _ADAPTER.validate_python(raw)
    except ValidationError as exc:
        raise ConfigError(f"{prefix}{config_error(exc, raw, Study)}") from None


def study_reference() -> str:
    """The key reference of the study format as Markdown tables, generated from the models
    (``docs/robustness.md`` includes it; a test checks that it is current)."""
    from comanip.config.kinds import field_docs

    sections: list[tuple[str, type[Any]]] = [
        ("[study]", StudySpec),
        ("[[grid]]", GridAxis),
        ("[random]", RandomSpec),
        *(
            (f'[[random.axes]] distribution = "{cls.__name__[:-4].lower()}"', cls)
            for cls in (UniformAxis, LogUniformAxis, NormalAxis, ChoiceAxis)
        ),
        ("[figures]", FiguresSpec),
    ]
    out: list[str] = []
    for title, cls in sections:
        out += [f"#### `{title}`", "", "| key | allowed | default | meaning |", "|---|---|---|---|"]
        for key, allowed, default, doc in field_docs(cls):
            plain = default in ("required", "optional")
            cells = [f"`{key}`", allowed, default if plain else f"`{default}`", doc]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)
