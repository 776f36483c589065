"""A small strict schema for TOML tables: typed fields, ranges, defaults and docs.

A section of a scenario file is a frozen, keyword-only dataclass whose fields carry a
:class:`Kind` (what values are allowed) and a one-line doc in their metadata (see :func:`spec`).
:func:`parse_table` turns a raw TOML table into such a dataclass and refuses unknown keys, missing
required keys, wrong types and out-of-range values with a :class:`~comanip.errors.ConfigError`
whose message starts with the dotted key path, e.g.::

    robots[1].heading: expected a number, got "north"
    controller.Gama: unknown key for controller 'paper' (allowed: name, lam, Gamma, ...)

:func:`dump_table` is the inverse: a dataclass back to plain TOML-able values (``None`` fields are
left out, as TOML has no null), so that ``parse_table(cls, dump_table(x)) == x``.

A dataclass may define ``__validate__(self, path) -> Self`` for checks across its fields; it runs
after the fields are parsed and may return a completed copy (derived defaults filled in).
"""

from __future__ import annotations

import abc
import dataclasses
import json
import math
from collections.abc import Callable, Collection, Mapping
from typing import Any, TypeVar

from comanip.errors import ConfigError

__all__ = [
    "REQUIRED",
    "Array",
    "Boolean",
    "Inertia",
    "Integer",
    "Kind",
    "Number",
    "Numeric",
    "RawTable",
    "String",
    "Table",
    "TableArray",
    "Tagged",
    "dump_table",
    "fail",
    "field_docs",
    "join_path",
    "parse_table",
    "show",
    "spec",
]

T = TypeVar("T")


class _Required:
    """Marker of a field without a default."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


def fail(path: str, message: str) -> ConfigError:
    """The error for ``path`` (a dotted key path); the caller raises it."""
    return ConfigError(f"{path}: {message}" if path else message)


def join_path(path: str, key: str) -> str:
    """``join_path("a", "b") == "a.b"``; ``join_path("", "b") == "b"``."""
    return f"{path}.{key}" if path else key


def show(value: object, limit: int = 60) -> str:
    """A value as it would be written in TOML, shortened to ``limit`` characters."""
    if isinstance(value, str):
        text = json.dumps(value, ensure_ascii=False)
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        text = repr(value) if math.isfinite(value) else text
    elif isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k} = {show(v, limit)}" for k, v in value.items()) + "}"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(show(v, limit) for v in value) + "]"
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: object) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, list | tuple):
        return "an array"
    return type(value).__name__


class Kind(abc.ABC):
    """What values a field accepts; subclasses implement :meth:`parse` and :meth:`describe`
    (and :meth:`dump` when the stored form is not plain TOML)."""

    @abc.abstractmethod
    def parse(self, value: object, path: str) -> Any:
        """Check ``value`` (raw TOML) and return the stored form, or raise ConfigError."""

    def dump(self, value: Any) -> Any:
        """The stored form back to plain TOML-able values."""
        return value

    @abc.abstractmethod
    def describe(self) -> str:
        """What is allowed, for error messages and docs."""


class Number(Kind):
    """A real number (TOML integer or float, never a boolean), finite unless ``finite=False``,
    within optional bounds (``gt``/``ge`` below, ``lt``/``le`` above)."""

    def __init__(
        self,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
        finite: bool = True,
    ) -> None:
        self.gt, self.ge, self.lt, self.le, self.finite = gt, ge, lt, le, finite

    def _range(self) -> str:
        parts = []
        if self.gt is not None:
            parts.append(f"> {self.gt:g}")
        if self.ge is not None:
            parts.append(f">= {self.ge:g}")
        if self.lt is not None:
            parts.append(f"< {self.lt:g}")
        if self.le is not None:
            parts.append(f"<= {self.le:g}")
        return " and ".join(parts)

    def describe(self) -> str:
        rng = self._range()
        base = "a finite number" if self.finite else "a number"
        return f"{base} {rng}" if rng else base

    def parse(self, value: object, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        x = float(value)
        if math.isnan(x) or (self.finite and math.isinf(x)):
            raise fail(path, f"expected {self.describe()}, got {show(x)}")
        ok = (
            (self.gt is None or x > self.gt)
            and (self.ge is None or x >= self.ge)
            and (self.lt is None or x < self.lt)
            and (self.le is None or x <= self.le)
        )
        if not ok:
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        return x


class Integer(Kind):
    """A TOML integer (not a float, not a boolean) within optional inclusive bounds."""

    def __init__(self, *, ge: int | None = None, le: int | None = None) -> None:
        self.ge, self.le = ge, le

    def describe(self) -> str:
        parts = []
        if self.ge is not None:
            parts.append(f">= {self.ge}")
        if self.le is not None:
            parts.append(f"<= {self.le}")
        return "an integer" + (" " + " and ".join(parts) if parts else "")

    def parse(self, value: object, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        if (self.ge is not None and value < self.ge) or (self.le is not None and value > self.le):
            raise fail(path, f"expected {self.describe()}, got {value}")
        return int(value)


class Boolean(Kind):
    """``true`` or ``false``."""

    def describe(self) -> str:
        return "true or false"

    def parse(self, value: object, path: str) -> bool:
        if not isinstance(value, bool):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        return value


class String(Kind):
    """A string, optionally one of ``choices`` (a collection, or a callable giving one, so that
    choices that come from another module are looked up only when a file is parsed)."""

    def __init__(
        self,
        choices: Collection[str] | Callable[[], Collection[str]] | None = None,
        *,
        nonempty: bool = True,
    ) -> None:
        self._choices = choices
        self.nonempty = nonempty

    def choices(self) -> list[str] | None:
        """The allowed values, sorted, or None when any string is allowed."""
        c = self._choices
        if c is None:
            return None
        return sorted(c() if callable(c) else c)

    def describe(self) -> str:
        c = self.choices()
        if c is None:
            return "a non-empty string" if self.nonempty else "a string"
        return "one of " + ", ".join(json.dumps(x) for x in c)

    def parse(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        c = self.choices()
        if c is not None and value not in c:
            raise fail(path, f"unknown value {show(value)} (allowed: {', '.join(c)})")
        if self.nonempty and not value.strip():
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        return value


class Array(Kind):
    """A TOML array of elements of one kind, stored as a tuple; ``length`` fixes its length,
    ``min_length`` bounds it below."""

    def __init__(
        self, element: Kind | None = None, *, length: int | None = None, min_length: int = 0
    ) -> None:
        self.element: Kind = element if element is not None else Number()
        self.length, self.min_length = length, min_length

    def describe(self) -> str:
        el = self.element.describe()
        for single, plural in (
            ("a finite number", "finite numbers"),
            ("a number", "numbers"),
            ("an integer", "integers"),
            ("an array", "arrays"),
        ):
            if el.startswith(single):
                el = plural + el[len(single) :]
                break
        else:
            el = f"elements ({el})"
        if self.length is not None:
            return f"an array of {self.length} {el}"
        if self.min_length:
            return f"an array of at least {self.min_length} {el}"
        return f"an array of {el}"

    def parse(self, value: object, path: str) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        n = len(value)
        if (self.length is not None and n != self.length) or n < self.min_length:
            raise fail(path, f"expected {self.describe()}, got {n} elements: {show(value)}")
        return tuple(self.element.parse(v, f"{path}[{k}]") for k, v in enumerate(value))

    def dump(self, value: Any) -> Any:
        return [self.element.dump(v) for v in value]


class Numeric(Kind):
    """A finite number or a (possibly nested) array of finite numbers; the consumer checks the
    shape (e.g. a gain that may be one number, k numbers, or N lists of k)."""

    def describe(self) -> str:
        return "a finite number or an array of finite numbers"

    def parse(self, value: object, path: str) -> Any:
        if isinstance(value, list | tuple):
            if not value:
                raise fail(path, f"expected {self.describe()}, got an empty array")
            return tuple(self.parse(v, f"{path}[{k}]") for k, v in enumerate(value))
        return Number().parse(value, path)

    def dump(self, value: Any) -> Any:
        return _plain(value)


class Inertia(Kind):
    """A 3×3 inertia tensor about the mass centre, kg·m²: three numbers (the diagonal) or a
    symmetric 3×3 array. Stored as a 3×3 tuple; physical validity (positive definite, triangle
    inequality) is checked when the body is built."""

    def describe(self) -> str:
        return "3 positive numbers (the diagonal) or a symmetric 3×3 array of numbers"

    def parse(self, value: object, path: str) -> tuple[tuple[float, ...], ...]:
        if not isinstance(value, list | tuple):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        if len(value) == 3 and all(not isinstance(v, list | tuple) for v in value):
            d = Array(Number(gt=0.0), length=3).parse(value, path)
            return tuple(tuple(d[i] if i == j else 0.0 for j in range(3)) for i in range(3))
        rows = Array(Array(Number(), length=3), length=3).parse(value, path)
        for i in range(3):
            for j in range(i):
                if rows[i][j] != rows[j][i]:
                    raise fail(
                        f"{path}[{i}][{j}]",
                        f"the inertia tensor must be symmetric, got {rows[i][j]!r} "
                        f"but [{j}][{i}] = {rows[j][i]!r}",
                    )
        return tuple(tuple(r) for r in rows)

    def dump(self, value: Any) -> Any:
        return [list(r) for r in value]


class RawTable(Kind):
    """A TOML table whose keys are checked later by the owner (e.g. keyword arguments of a
    preset, or controller gains). Stored as a dict of raw values."""

    def describe(self) -> str:
        return "a table"

    def parse(self, value: object, path: str) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        return dict(value)

    def dump(self, value: Any) -> Any:
        return {k: _plain(v) for k, v in value.items()}


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


class Table(Kind):
    """A sub-table parsed into the dataclass ``cls``."""

    def __init__(self, cls: type[Any]) -> None:
        self.cls = cls

    def describe(self) -> str:
        return "a table"

    def parse(self, value: object, path: str) -> Any:
        return parse_table(self.cls, value, path)

    def dump(self, value: Any) -> Any:
        return dump_table(value)


class TableArray(Kind):
    """An array of tables (``[[name]]`` in TOML), each parsed into ``cls``."""

    def __init__(self, cls: type[Any], *, min_length: int = 0) -> None:
        self.cls, self.min_length = cls, min_length

    def describe(self) -> str:
        if self.min_length:
            return f"an array of at least {self.min_length} tables"
        return "an array of tables"

    def parse(self, value: object, path: str) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple) or not all(isinstance(v, Mapping) for v in value):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        if len(value) < self.min_length:
            raise fail(path, f"expected {self.describe()}, got {len(value)}")
        return tuple(parse_table(self.cls, v, f"{path}[{k}]") for k, v in enumerate(value))

    def dump(self, value: Any) -> Any:
        return [dump_table(v) for v in value]


class Tagged(Kind):
    """A table whose ``tag`` key (e.g. ``kind``) selects the dataclass it is parsed into; each
    variant's dataclass has the tag as its first field."""

    def __init__(self, variants: Mapping[str, type[Any]], tag: str = "kind") -> None:
        self.variants, self.tag = dict(variants), tag

    def describe(self) -> str:
        return f"a table with {self.tag} = " + " | ".join(json.dumps(v) for v in self.variants)

    def parse(self, value: object, path: str) -> Any:
        if not isinstance(value, Mapping):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        if self.tag not in value:
            raise fail(
                join_path(path, self.tag),
                f"missing required key (allowed: {', '.join(self.variants)})",
            )
        tag = String(self.variants.keys()).parse(value[self.tag], join_path(path, self.tag))
        return parse_table(self.variants[tag], value, path)

    def dump(self, value: Any) -> Any:
        return dump_table(value)


def spec(
    kind: Kind, doc: str, default: Any = REQUIRED, *, factory: Callable[[], Any] | None = None
) -> Any:
    """A dataclass field with its kind, one-line doc and default (REQUIRED: no default;
    ``factory`` for a mutable default)."""
    meta = {"kind": kind, "doc": doc}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _fields(cls: type[Any]) -> tuple[dataclasses.Field[Any], ...]:
    return tuple(f for f in dataclasses.fields(cls) if "kind" in f.metadata)


def parse_table(cls: type[T], raw: object, path: str = "") -> T:
    """Parse the raw TOML table ``raw`` into the dataclass ``cls``.

    Raises
    ------
    ConfigError
        For a value that is not a table, an unknown key (listing the allowed ones), a missing
        required key, or a field value that its kind refuses; the message starts with the dotted
        key path.
    """
    if not isinstance(raw, Mapping):
        raise fail(path, f"expected a table, got {show(raw)}")
    fields = _fields(cls)
    names = [f.name for f in fields]
    for key in raw:
        if key not in names:
            raise fail(join_path(path, str(key)), f"unknown key (allowed: {', '.join(names)})")
    values: dict[str, Any] = {}
    for f in fields:
        key_path = join_path(path, f.name)
        if f.name in raw:
            values[f.name] = f.metadata["kind"].parse(raw[f.name], key_path)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise fail(key_path, f"missing required key ({f.metadata['doc']})")
    obj = cls(**values)
    validate = getattr(obj, "__validate__", None)
    if validate is not None:
        obj = validate(path)
    return obj


def dump_table(obj: Any) -> dict[str, Any]:
    """A parsed dataclass back to plain TOML-able values (None fields left out)."""
    out: dict[str, Any] = {}
    for f in _fields(type(obj)):
        value = getattr(obj, f.name)
        if value is None:
            continue
        out[f.name] = f.metadata["kind"].dump(value)
    return out


def field_docs(cls: type[Any]) -> list[tuple[str, str, str, str]]:
    """``(key, allowed values, default, doc)`` for every field of ``cls``, for documentation."""
    rows = []
    for f in _fields(cls):
        if f.default_factory is not dataclasses.MISSING:
            default = show(f.metadata["kind"].dump(f.default_factory()))
        elif f.default is dataclasses.MISSING:
            default = "required"
        elif f.default is None:
            default = "optional"
        else:
            default = show(f.metadata["kind"].dump(f.default))
        rows.append((f.name, f.metadata["kind"].describe(), default, f.metadata["doc"]))
    return rows
