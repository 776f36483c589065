"""Strict value kinds for pydantic v2 models of TOML tables, and one-line configuration errors.

A section of a scenario file is a frozen pydantic model (:class:`Section`: unknown keys
forbidden). Its scalar and array fields are annotated with a *kind* (``Annotated[float,
Real(gt=0.0, le=1e5)]``): a small object that validates the raw TOML value itself, strictly (a
boolean is never a number, a float is never an integer, a string is never a number, ``nan`` and
``inf`` only where a kind allows them), describes what it allows (for messages, the format
reference and the JSON Schema) and turns the value into its stored form (numbers into floats,
arrays into tuples). The kinds replace pydantic's own lax or strict coercion because TOML arrays
arrive as lists while the frozen models store tuples, and because a message must name what is
allowed in full ("a finite number > 0 and <= 1e+05"), not only the bound that was crossed.

:func:`config_error` turns a pydantic :class:`~pydantic.ValidationError` into one
:class:`~comanip.errors.ConfigError` line that starts with the dotted key path, e.g.::

    robots[1].heading: expected a finite number >= -1000 and <= 1000, got "north"
    controller.Gama: unknown key for controller 'paper' (allowed: name, lam, Gamma, ...)

A check across fields raises :func:`refuse` inside a model validator, naming the key it is about
relative to the model (``refuse("plant_step", "must divide ...")``).
"""

from __future__ import annotations

import abc
import json
import math
import types
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic.fields import FieldInfo
from pydantic_core import CoreSchema, PydanticCustomError, PydanticUndefined, core_schema

from comanip.errors import ConfigError

__all__ = [
    "DATACLASS_CONFIG",
    "Boolean",
    "Choice",
    "Gain",
    "Inertia",
    "Integer",
    "Kind",
    "Real",
    "Section",
    "Text",
    "Vector",
    "config_error",
    "fail",
    "field_docs",
    "join_path",
    "kind_of",
    "refuse",
    "section_fields",
    "show",
]

_ERROR_TYPE = "comanip_config"


def fail(path: str, message: str) -> ConfigError:
    """The error for ``path`` (a dotted key path); the caller raises it."""
    return ConfigError(f"{path}: {message}" if path else message)


def join_path(path: str, key: str) -> str:
    """``join_path("a", "b") == "a.b"``; ``join_path("", "b") == "b"``; ``join_path("a",
    "[1]") == "a[1]"``."""
    if not path or not key:
        return path or key
    return f"{path}{key}" if key.startswith("[") else f"{path}.{key}"


def show(value: object, limit: int = 60) -> str:
    """A value as it would be written in TOML, shortened to ``limit`` characters."""
    if isinstance(value, str):
        text = json.dumps(value[: 2 * limit], ensure_ascii=False)
    elif isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        text = repr(value) if math.isfinite(value) else text
    elif isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k} = {show(v, limit)}" for k, v in value.items()) + "}"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(show(v, limit) for v in value[:limit]) + "]"
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def refuse(key: str, message: str) -> PydanticCustomError:
    """The error of a kind or a model validator about ``key`` (relative to the value or model
    being validated: ``""``, ``"[2]"``, ``"plant_step"``, ``"times[1]"``); the caller raises it
    and :func:`config_error` prefixes the dotted path of the value."""
    return PydanticCustomError(_ERROR_TYPE, "{message}", {"message": message, "key": key})


def _g(x: float) -> str:
    """A bound as a reader writes it: 1e6, 1e-6, 0.5, 1000."""
    return f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


# --------------------------------------------------------------------------- kinds
class Kind(abc.ABC):
    """What values a field accepts. Subclasses implement :meth:`check` (raw TOML value → stored
    form, or :func:`refuse`), :meth:`describe` (what is allowed) and :meth:`json_schema`; a kind
    is used as ``Annotated`` metadata of a pydantic field, and :meth:`dump` gives the stored
    form back as plain TOML-able values."""

    @abc.abstractmethod
    def check(self, value: object) -> Any:
        """Check ``value`` and return its stored form; raise :func:`refuse` if not allowed."""

    @abc.abstractmethod
    def describe(self) -> str:
        """What is allowed, for messages and the format reference."""

    @abc.abstractmethod
    def json_schema(self) -> dict[str, Any]:
        """The JSON Schema of the allowed values."""

    def dump(self, value: Any) -> Any:
        """The stored form back to plain TOML-able values."""
        return _plain(value)

    def bad(self, value: object, key: str = "") -> PydanticCustomError:
        """The standard refusal: expected <describe>, got <value>."""
        return refuse(key, f"expected {self.describe()}, got {show(value)}")

    def __get_pydantic_core_schema__(
        self, source: Any, handler: GetCoreSchemaHandler
    ) -> CoreSchema:
        return core_schema.no_info_plain_validator_function(self.check)

    def __get_pydantic_json_schema__(
        self, schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> dict[str, Any]:
        return self.json_schema()


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class Real(Kind):
    """A real number (a TOML integer or float, never a boolean or a string), stored as a float;
    finite, within the optional bounds (``gt``/``ge`` below, ``lt``/``le`` above). With
    ``infinite_ok`` the value ``inf`` is allowed too (e.g. a torque limit: inf means none)."""

    def __init__(
        self,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
        infinite_ok: bool = False,
    ) -> None:
        self.gt, self.ge, self.lt, self.le, self.infinite_ok = gt, ge, lt, le, infinite_ok

    def _range(self) -> str:
        parts = []
        if self.gt is not None:
            parts.append(f"> {_g(self.gt)}")
        if self.ge is not None:
            parts.append(f">= {_g(self.ge)}")
        if self.lt is not None:
            parts.append(f"< {_g(self.lt)}")
        if self.le is not None:
            parts.append(f"<= {_g(self.le)}")
        return " and ".join(parts)

    def describe(self) -> str:
        rng = self._range()
        text = f"a finite number {rng}" if rng else "a finite number"
        return text + " (or inf: none)" if self.infinite_ok else text

    def within(self, x: float) -> bool:
        """Whether the float ``x`` is allowed."""
        if math.isnan(x):
            return False
        if math.isinf(x):
            return self.infinite_ok and x > 0
        return (
            (self.gt is None or x > self.gt)
            and (self.ge is None or x >= self.ge)
            and (self.lt is None or x < self.lt)
            and (self.le is None or x <= self.le)
        )

    def check(self, value: object) -> float:
        if not _is_number(value):
            raise self.bad(value)
        try:
            x = float(value)  # type: ignore[arg-type]
        except OverflowError:  # a TOML integer beyond the float range
            raise self.bad(value) from None
        if not self.within(x):
            raise self.bad(value)
        return x

    def json_schema(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "number"}
        for key, bound in (
            ("exclusiveMinimum", self.gt),
            ("minimum", self.ge),
            ("exclusiveMaximum", self.lt),
            ("maximum", self.le),
        ):
            if bound is not None and not self.infinite_ok:
                out[key] = bound
        return out


def _int_text(n: int) -> str:
    """1000000 → 1e6 (powers of ten from a million on), else the digits."""
    text = str(n)
    if n >= 10**6 and text.strip("0") == "1":
        return f"1e{len(text) - 1}"
    return text


class Integer(Kind):
    """A TOML integer (never a float such as ``1.0``, never a boolean) within inclusive bounds."""

    def __init__(self, *, ge: int | None = None, le: int | None = None) -> None:
        self.ge, self.le = ge, le

    def describe(self) -> str:
        parts = []
        if self.ge is not None:
            parts.append(f">= {self.ge}")
        if self.le is not None:
            parts.append(f"<= {_int_text(self.le)}")
        return "an integer" + (" " + " and ".join(parts) if parts else "")

    def check(self, value: object) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.bad(value)
        if (self.ge is not None and value < self.ge) or (self.le is not None and value > self.le):
            raise self.bad(value)
        return int(value)

    def json_schema(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "integer"}
        if self.ge is not None:
            out["minimum"] = self.ge
        if self.le is not None:
            out["maximum"] = self.le
        return out


class Boolean(Kind):
    """``true`` or ``false`` (never a number)."""

    def describe(self) -> str:
        return "true or false"

    def check(self, value: object) -> bool:
        if not isinstance(value, bool):
            raise self.bad(value)
        return value

    def json_schema(self) -> dict[str, Any]:
        return {"type": "boolean"}


class Text(Kind):
    """A string (non-empty unless ``nonempty=False``) of at most ``max_length`` characters."""

    def __init__(self, *, nonempty: bool = True, max_length: int = 1000) -> None:
        self.nonempty, self.max_length = nonempty, max_length

    def describe(self) -> str:
        what = "a non-empty string" if self.nonempty else "a string"
        return f"{what} of at most {self.max_length} characters"

    def check(self, value: object) -> str:
        if not isinstance(value, str):
            raise self.bad(value)
        if (self.nonempty and not value.strip()) or len(value) > self.max_length:
            raise self.bad(value)
        return value

    def json_schema(self) -> dict[str, Any]:
        return {
            "type": "string",
            "minLength": 1 if self.nonempty else 0,
            "maxLength": self.max_length,
        }


class Choice(Kind):
    """One of a set of strings (a collection, or a callable giving one, so that choices that
    come from another module are looked up only when a value is checked)."""

    def __init__(self, choices: Collection[str] | Callable[[], Collection[str]]) -> None:
        self._choices = choices

    def choices(self) -> list[str]:
        """The allowed values, sorted."""
        c = self._choices
        return sorted(c() if callable(c) else c)

    def describe(self) -> str:
        return "one of " + ", ".join(json.dumps(x) for x in self.choices())

    def check(self, value: object) -> str:
        if not isinstance(value, str):
            raise self.bad(value)
        if value not in self.choices():
            raise refuse("", f"unknown value {show(value)} (allowed: {', '.join(self.choices())})")
        return value

    def json_schema(self) -> dict[str, Any]:
        return {"type": "string", "enum": self.choices()}


def _plural(description: str) -> str:
    for single, plural in (
        ("a finite number", "finite numbers"),
        ("an integer", "integers"),
        ("an array", "arrays"),
    ):
        if description.startswith(single):
            return plural + description[len(single) :]
    return f"elements ({description})"


class Vector(Kind):
    """A TOML array of elements of one kind (default: finite numbers within ±``bound``), stored
    as a tuple; ``length`` fixes its length, ``min_length``/``max_length`` bound it."""

    def __init__(
        self,
        element: Kind | None = None,
        *,
        length: int | None = None,
        min_length: int = 0,
        max_length: int = 10_000,
    ) -> None:
        self.element: Kind = element if element is not None else Real()
        self.length, self.min_length, self.max_length = length, min_length, max_length

    def describe(self) -> str:
        el = _plural(self.element.describe())
        if self.length is not None:
            return f"an array of {self.length} {el}"
        if self.min_length:
            return f"an array of at least {self.min_length} {el}"
        return f"an array of {el}"

    def check(self, value: object) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple):
            raise self.bad(value)
        n = len(value)
        if (self.length is not None and n != self.length) or not (
            self.min_length <= n <= self.max_length
        ):
            raise refuse("", f"expected {self.describe()}, got {n} elements: {show(value)}")
        out = []
        for k, v in enumerate(value):
            try:
                out.append(self.element.check(v))
            except PydanticCustomError as exc:
                ctx = exc.context or {}
                raise refuse(f"[{k}]{ctx.get('key', '')}", str(ctx.get("message", exc))) from None
        return tuple(out)

    def json_schema(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "array", "items": self.element.json_schema()}
        if self.length is not None:
            out["minItems"] = out["maxItems"] = self.length
        else:
            if self.min_length:
                out["minItems"] = self.min_length
            out["maxItems"] = self.max_length
        return out


class Inertia(Kind):
    """A 3×3 inertia tensor about the mass centre, kg·m²: three numbers in (0, ``bound``] (the
    diagonal) or a symmetric 3×3 array of numbers within ±``bound``. Stored as a 3×3 tuple;
    physical validity (positive definite, triangle inequality) is checked when the body is
    built."""

    def __init__(self, bound: float) -> None:
        self.bound = bound
        self._diagonal = Vector(Real(gt=0.0, le=bound), length=3)
        self._full = Vector(Vector(Real(ge=-bound, le=bound), length=3), length=3)

    def describe(self) -> str:
        b = _g(self.bound)
        return f"3 numbers in (0, {b}] (the diagonal) or a symmetric 3×3 array within ±{b}"

    def check(self, value: object) -> tuple[tuple[float, ...], ...]:
        if not isinstance(value, list | tuple):
            raise self.bad(value)
        if len(value) == 3 and all(not isinstance(v, list | tuple) for v in value):
            d = self._diagonal.check(value)
            return tuple(tuple(d[i] if i == j else 0.0 for j in range(3)) for i in range(3))
        rows = self._full.check(value)
        for i in range(3):
            for j in range(i):
                if rows[i][j] != rows[j][i]:
                    raise refuse(
                        f"[{i}][{j}]",
                        f"the inertia tensor must be symmetric, got {rows[i][j]!r} "
                        f"but [{j}][{i}] = {rows[j][i]!r}",
                    )
        return tuple(tuple(r) for r in rows)

    def json_schema(self) -> dict[str, Any]:
        return {"anyOf": [self._diagonal.json_schema(), self._full.json_schema()]}


class Gain(Kind):
    """A gain: one number, an array of numbers, or an array of equal-length arrays of numbers
    (e.g. one value for everything, k values for every robot, or N lists of k), every number
    within ``element``'s range. The lengths that depend on the robots and the task are checked
    where those are known; ``lengths`` (when given) are the lengths a flat array may have."""

    def __init__(self, element: Real, *, lengths: Sequence[int] | None = None) -> None:
        self.element = element
        self.lengths = tuple(lengths) if lengths is not None else None

    def describe(self) -> str:
        el = _plural(self.element.describe())
        if self.lengths is not None:
            sizes = " or ".join(str(n) for n in self.lengths)
            return f"{self.element.describe()}, or an array of {sizes} {el}"
        return f"{self.element.describe()}, an array of them, or an array of equal-length arrays"

    def check(self, value: object) -> float | tuple[Any, ...]:
        if _is_number(value):
            try:
                return self.element.check(value)
            except PydanticCustomError:
                raise self.bad(value) from None
        if not isinstance(value, list | tuple) or not value:
            raise self.bad(value)
        nested = [isinstance(v, list | tuple) for v in value]
        if all(nested) and self.lengths is None:
            widths = {len(v) for v in value}
            if len(widths) != 1 or 0 in widths:
                raise self.bad(value)
            row = Vector(self.element, length=widths.pop())
            return tuple(self._at(k, row, v) for k, v in enumerate(value))
        if any(nested):
            raise self.bad(value)
        if self.lengths is not None and len(value) not in self.lengths:
            raise refuse("", f"expected {self.describe()}, got {len(value)} elements")
        return tuple(self._at(k, self.element, v) for k, v in enumerate(value))

    def _at(self, k: int, kind: Kind, value: object) -> Any:
        try:
            return kind.check(value)
        except PydanticCustomError as exc:
            ctx = exc.context or {}
            raise refuse(f"[{k}]{ctx.get('key', '')}", str(ctx.get("message", exc))) from None

    def json_schema(self) -> dict[str, Any]:
        number = self.element.json_schema()
        flat: dict[str, Any] = {"type": "array", "items": number, "minItems": 1}
        options: list[dict[str, Any]] = [number, flat]
        if self.lengths is None:
            options.append({"type": "array", "items": flat, "minItems": 1})
        return {"anyOf": options}


def kind_of(info: FieldInfo) -> Kind | None:
    """The kind in a field's metadata (None for a table or an array of tables)."""
    for meta in info.metadata:
        if isinstance(meta, Kind):
            return meta
    return None


# --------------------------------------------------------------------------- sections
DATACLASS_CONFIG = ConfigDict(extra="forbid", validate_default=False)
"""Configuration of a section that is a frozen pydantic *dataclass* rather than a model (for
tables whose consumers treat them as dataclasses, e.g. ``dataclasses.asdict`` of an event in
the run's log): ``@dataclass(config=DATACLASS_CONFIG, frozen=True, kw_only=True)``."""
_SECTION_CONFIG = ConfigDict(extra="forbid", frozen=True, validate_default=False)


class Section(BaseModel):
    """Base of every scenario table: frozen, unknown keys refused, defaults validated.

    The models are not pydantic-``strict``: the field kinds are, and tables inside arrays of
    tables arrive as lists that the frozen models store as tuples."""

    model_config = _SECTION_CONFIG


def section_fields(tp: Any) -> dict[str, FieldInfo] | None:
    """The fields of a section type (a :class:`Section` model or a pydantic dataclass),
    or None for any other type."""
    if isinstance(tp, type):
        if issubclass(tp, BaseModel):
            return dict(tp.model_fields)
        fields = getattr(tp, "__pydantic_fields__", None)
        if isinstance(fields, dict):
            return fields
    return None


def _is_section(tp: Any) -> bool:
    return section_fields(tp) is not None


def _strip(tp: Any) -> Any:
    """``Annotated[X, ...]`` → X and ``X | None`` → X."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            members = [a for a in get_args(tp) if a is not type(None)]
            if len(members) != 1:
                return tp
            tp = members[0]
        else:
            return tp


def _variant(tp: Any, raw: object) -> Any:
    """The model a raw table is validated as: ``tp`` itself, or the member of a tagged union
    (``Literal`` tag field) whose tag matches the raw table."""
    tp = _strip(tp)
    if get_origin(tp) not in (Union, types.UnionType):
        return tp
    for member in get_args(tp):
        member = _strip(member)
        if not _is_section(member) or not isinstance(raw, Mapping):
            continue
        for name, info in _fields(member).items():
            if get_origin(info.annotation) is Literal and raw.get(name) in get_args(
                info.annotation
            ):
                return member
    return None


def _element(tp: Any) -> Any:
    """The element type of ``tuple[X, ...]``."""
    tp = _strip(tp)
    if get_origin(tp) is tuple:
        return get_args(tp)[0]
    return None


def _fields(tp: Any) -> dict[str, FieldInfo]:
    return section_fields(tp) or {}


def _table_keys(model: type[Any], raw: object) -> str:
    keys = ", ".join(_fields(model))
    name_field = _fields(model).get("name")
    if (
        isinstance(raw, Mapping)
        and name_field is not None
        and get_origin(name_field.annotation) is Literal
    ):
        return f"for controller {raw['name']!r} (allowed: {keys})"
    return f"(allowed: {keys})"


# pydantic's error types for an unknown and a missing key (models, dataclasses).
_UNKNOWN_KEY = ("extra_forbidden", "unexpected_keyword_argument")
_MISSING_KEY = ("missing", "missing_keyword_only_argument")
_KEY_ERRORS = _UNKNOWN_KEY + _MISSING_KEY


def config_error(exc: Any, raw: object, root: type[Any], prefix: str = "") -> ConfigError:
    """One :class:`ConfigError` line for the first error of a pydantic ``ValidationError``.

    Parameters
    ----------
    exc : pydantic.ValidationError
    raw : object
        The raw input that was validated (to tell table keys from union tags in ``loc`` and to
        show the offending value).
    root : type
        The section that was validated (for field docs and allowed keys).
    prefix : str
        The dotted key path of ``raw`` itself.
    """
    err = exc.errors(include_url=False)[0]
    loc: tuple[int | str, ...] = tuple(err["loc"])
    path, node, model = prefix, raw, root
    tp: Any = root
    parent_model: type[Any] | None = None
    for i, step in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(step, int) and isinstance(node, list | tuple):
            path = f"{path}[{step}]"
            node = node[step] if step < len(node) else None
            tp = _element(tp)
        elif isinstance(node, Mapping) and (step in node or (last and err["type"] in _KEY_ERRORS)):
            current = _variant(tp, node)
            parent_model = current if _is_section(current) else None
            path = join_path(path, str(step))
            info = _fields(parent_model).get(str(step))
            tp = info.annotation if info is not None else None
            if info is not None and info.metadata:
                tp = Annotated[(tp, *info.metadata)] if tp is not None else None
            node = node.get(step)
        # else: a union tag (e.g. "hold" in ("trajectory", "hold", "pose")) or a validator's
        # name: not part of the key path.
    model = parent_model if parent_model is not None else root
    kind = err["type"]
    ctx = err.get("ctx") or {}
    value = node
    if kind == _ERROR_TYPE:
        return fail(join_path(path, str(ctx.get("key", ""))), str(ctx["message"]))
    if kind in _UNKNOWN_KEY:
        return fail(path, f"unknown key {_table_keys(model, _container(raw, loc))}")
    if kind in _MISSING_KEY:
        key = str(loc[-1]) if loc else ""
        info = _fields(model).get(key)
        doc = info.description if info is not None and info.description else "required"
        return fail(path, f"missing required key ({doc.split(';')[0]})")
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tag = str(ctx.get("discriminator", "kind")).strip("'\"")
        allowed = ", ".join(_tags(tp, tag))
        where = join_path(path, tag)
        if kind == "union_tag_not_found":
            return fail(where, f"missing required key (allowed: {allowed})")
        return fail(where, f"unknown value {show(ctx.get('tag'))} (allowed: {allowed})")
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return fail(path, f"expected a table, got {show(value)}")
    if kind in ("tuple_type", "list_type", "iterable_type"):
        return fail(path, f"expected an array of tables, got {show(value)}")
    if kind == "too_short":
        return fail(path, f"expected at least {ctx.get('min_length')} entries, got {show(value)}")
    return fail(path, f"{err['msg']}, got {show(value)}")  # pragma: no cover - a safety net


def _tags(tp: Any, tag: str) -> list[str]:
    """The tag values of the members of a tagged union, sorted."""
    out: list[str] = []
    for member in get_args(_strip(tp)):
        member = _strip(member)
        if tag in _fields(member):
            out += [str(a) for a in get_args(_fields(member)[tag].annotation)]
    return sorted(out)


def _container(raw: object, loc: tuple[int | str, ...]) -> object:
    """The raw table that holds the last key of ``loc`` (tags skipped)."""
    node = raw
    for step in loc[:-1]:
        if isinstance(node, list | tuple):
            if isinstance(step, int) and step < len(node):
                node = node[step]
        elif isinstance(node, Mapping) and step in node:
            node = node[step]
    return node


def field_docs(model: type[Any]) -> list[tuple[str, str, str, str]]:
    """``(key, allowed values, default, doc)`` for every field of ``model``, for the format
    reference."""
    rows = []
    for name, info in _fields(model).items():
        kind = kind_of(info)
        tp = _strip(info.annotation)
        if kind is not None:
            allowed = kind.describe()
        elif get_origin(tp) is Literal:
            allowed = " | ".join(json.dumps(a) for a in get_args(tp))
        elif _element(tp) is not None:
            allowed = "an array of tables"
        else:
            allowed = "a table"
        if info.is_required():
            default = "required"
        else:
            value = info.get_default(call_default_factory=True)
            if value is None:
                default = "optional"
            elif isinstance(value, BaseModel):
                default = show(_plain(value.model_dump(exclude_none=True)))
            elif value is PydanticUndefined:  # pragma: no cover
                default = "required"
            else:
                default = show(kind.dump(value) if kind is not None else _plain(value))
        rows.append((name, allowed, default, info.description or ""))
    return rows
