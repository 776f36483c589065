"""Scenario files: a strict TOML schema, its loader, overrides and the built-in scenarios.

A scenario file (format: ``docs/scenario_format.md``) describes a whole run: the robots, the
payload and its grasps, the desired trajectory, the controller and its gains, the initial
estimates and bounds, the timing and integrator, measurement noise and timed events.

* :func:`load_scenario` reads a file or a built-in scenario by name, applies ``--set``-style
  overrides and returns the resolved :class:`Scenario` (every default filled in);
* :func:`build` turns it into robots, payload, trajectory, plant, initial state and controller
  options, refusing an unreachable start before any run;
* :func:`scenario_to_dict` is its plain form (meta.json); parsing that dict gives the same
  scenario back.

Errors are :class:`~comanip.errors.ConfigError` with one line naming the dotted key path, the
value and what is allowed, e.g. ``robots[1].heading: expected a number, got "north"``.
"""

from __future__ import annotations

import copy
import itertools
import json
import re
import stat
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from comanip.errors import ConfigError
from comanip.scenario.build import BuiltScenario, build
from comanip.scenario.model import (
    EVENT_SPECS,
    INTEGRATORS,
    Scenario,
    controller_names,
    controller_option_defaults,
    parse_scenario,
    scenario_json_schema,
    scenario_to_dict,
)
from comanip.scenario.schema import show

__all__ = [
    "EVENT_SPECS",
    "INTEGRATORS",
    "BuiltScenario",
    "Scenario",
    "apply_overrides",
    "build",
    "builtin_scenarios",
    "controller_names",
    "controller_option_defaults",
    "load_scenario",
    "parse_override",
    "parse_scenario",
    "read_raw",
    "scenario_json_schema",
    "scenario_to_dict",
    "schema_reference",
    "with_controller",
]

_BUILTIN_PACKAGE = "comanip.scenarios"


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names and their one-line descriptions (``[scenario].description``)."""
    out: dict[str, str] = {}
    for entry in sorted(resources.files(_BUILTIN_PACKAGE).iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            raw = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[: -len(".toml")]] = str(raw.get("scenario", {}).get("description", ""))
    return out


MAX_SCENARIO_BYTES = 256 * 1024
"""Largest scenario file read (bytes); a larger file is refused before it is read. The built-in
scenarios hold under 10 KB; TOML parsing costs up to about 2 µs per byte, so this keeps the
refusal (or acceptance) of any file well under a second."""

MAX_NESTING = 32
"""Deepest nesting of arrays and tables in a scenario (the format itself needs fewer than 8)."""


def _decode(data: bytes, label: str) -> str:
    """UTF-8 text of a file's bytes. A UTF-8 byte-order mark is accepted and stripped (editors
    on Windows write one); UTF-16/32 files and bytes that are not UTF-8 are refused with the
    position of the first bad byte."""
    if data.startswith((b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff")):
        raise ConfigError(
            f"{label}: the file is UTF-32 encoded (byte-order mark); save it as UTF-8"
        )
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(
            f"{label}: the file is UTF-16 encoded (byte-order mark); save it as UTF-8"
        )
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\x00" in data:
        line = data.count(b"\n", 0, data.index(b"\x00")) + 1
        raise ConfigError(
            f"{label}: not a UTF-8 text file: NUL byte at line {line} "
            "(UTF-16 without a byte-order mark, or a binary file?); save it as UTF-8"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ConfigError(
            f"{label}: not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, column "
            f"{column} cannot be decoded ({exc.reason}); save the file as UTF-8"
        ) from None


def _read_file(path: Path) -> str:
    """The text of a scenario file, its size checked before it is read.

    Raises
    ------
    ConfigError
        If it is not a regular file, cannot be read, is larger than :data:`MAX_SCENARIO_BYTES`
        or is not UTF-8 text; one line naming the file.
    """
    label = str(path)
    try:
        st = path.stat()
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(f"{label}: is a directory, not a scenario file")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(f"{label}: not a regular file (a scenario is a TOML or JSON file)")
        if st.st_size > MAX_SCENARIO_BYTES:
            raise ConfigError(
                f"{label}: file too large ({st.st_size} bytes; a scenario file may hold at most "
                f"{MAX_SCENARIO_BYTES} bytes)"
            )
        with path.open("rb") as fh:
            data = fh.read(MAX_SCENARIO_BYTES + 1)
    except PermissionError:
        raise ConfigError(f"{label}: cannot read the file: permission denied") from None
    except OSError as exc:
        raise ConfigError(
            f"{label}: cannot read the file: {exc.strerror or type(exc).__name__}"
        ) from None
    if len(data) > MAX_SCENARIO_BYTES:  # it grew since stat()
        raise ConfigError(
            f"{label}: file too large (more than {MAX_SCENARIO_BYTES} bytes, the limit)"
        )
    return _decode(data, label)


# A dotted key of more than MAX_NESTING parts (bare or quoted); the TOML parser's time grows
# with the square of a dotted key's length, so such keys are refused before parsing.
_DOT_SPACES = re.compile(r"[ \t]*+\.[ \t]*+")

# Matches start only at the beginning of a dotted key and never backtrack into a part
# (possessive quantifiers); only lines with that many dots are searched (a key is on one line).
_LONG_DOTTED_KEY = re.compile(
    r"(?<![A-Za-z0-9_\-\"'.])"
    rf"(?:(?:[A-Za-z0-9_-]++|\"[^\"\n]*+\"|'[^'\n]*+')\.){{{MAX_NESTING}}}"
)


def _long_dotted_key(text: str) -> int | None:
    """The line number of the first dotted key of more than :data:`MAX_NESTING` parts."""
    if text.count(".") < MAX_NESTING:
        return None
    for number, line in enumerate(text.split("\n"), 1):
        if line.count(".") < MAX_NESTING:
            continue
        if " ." in line or ". " in line or "\t" in line:
            line = _DOT_SPACES.sub(".", line)
        if _LONG_DOTTED_KEY.search(line):
            return number
    return None


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's pairs as a dict, a repeated key refused (TOML refuses them too)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _parse_text(text: str, label: str, json_form: bool) -> Any:
    """TOML (or JSON) text to plain values; every parser failure is one ConfigError line."""
    fmt = "JSON" if json_form else "TOML"
    line = None if json_form else _long_dotted_key(text)
    if line is not None:
        raise ConfigError(
            f"{label}: line {line}: a dotted key of more than {MAX_NESTING} parts (tables nested "
            f"at most {MAX_NESTING} levels deep)"
        )
    try:
        if json_form:
            return json.loads(text, object_pairs_hook=_no_duplicates)
        return tomllib.loads(text)
    except RecursionError:
        raise ConfigError(
            f"{label}: not valid {fmt}: arrays or tables nested too deeply "
            f"(at most {MAX_NESTING} levels)"
        ) from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{label}: not valid {fmt}: {exc}") from None
    except ValueError as exc:  # an integer of thousands of digits, a duplicate JSON key
        raise ConfigError(f"{label}: not valid {fmt}: {str(exc).split(';')[0]}") from None


def check_nesting(raw: Any, label: str, limit: int = MAX_NESTING) -> None:
    """Refuse arrays/tables nested deeper than ``limit`` (without recursion, so any depth is
    checked in linear time).

    Raises
    ------
    ConfigError
        Naming the key path where the limit is passed.
    """
    stack: list[tuple[Any, str, int]] = [(raw, "", 0)]
    while stack:
        node, path, depth = stack.pop()
        if isinstance(node, dict | list) and depth > limit:
            shown = path if len(path) <= 80 else f"{path[:77]}..."
            raise ConfigError(
                f"{label}: {shown or 'the top level'}: arrays or tables nested more than "
                f"{limit} levels deep"
            )
        if isinstance(node, dict):
            stack.extend((v, f"{path}.{k}".lstrip("."), depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{path}[{i}]", depth + 1) for i, v in enumerate(node))


def read_raw(source: str | Path) -> tuple[dict[str, Any], str]:
    """The raw table of a scenario file (TOML, or JSON as written in meta.json) or of a built-in
    scenario, and a label for messages.

    ``source`` is a path to an existing file, or the name of a built-in scenario. A file must be
    UTF-8 text (a UTF-8 byte-order mark is accepted and ignored) of at most
    :data:`MAX_SCENARIO_BYTES` bytes (checked before reading), with arrays and tables nested at
    most :data:`MAX_NESTING` levels deep.

    Raises
    ------
    ConfigError
        One line naming the file: it does not exist and no built-in scenario has that name; it is
        a directory, unreadable (permission), too large, not UTF-8 (UTF-16, binary), not valid
        TOML/JSON (with the parser's line and column), or nested too deeply.
    """
    path = Path(source)
    if "\x00" in str(source):
        raise ConfigError(f"{str(source)!r}: a file name cannot hold a NUL character")
    try:
        present = path.exists() or path.is_symlink()
    except OSError:  # e.g. a name too long for the file system: _read_file says so
        present = True
    if present:
        text = _read_file(path)
        label = str(path)
    else:
        name = str(source)
        entry = resources.files(_BUILTIN_PACKAGE).joinpath(f"{name}.toml")
        if path.suffix or "/" in name or "\\" in name or not entry.is_file():
            known = ", ".join(builtin_scenarios())
            raise ConfigError(
                f"{source}: no such scenario file, and not a built-in scenario (built-in: {known})"
            )
        text = entry.read_text(encoding="utf-8")
        label = name
        path = Path(f"{name}.toml")
    raw = _parse_text(text, label, path.suffix == ".json")
    # A meta.json of a saved result holds the scenario under "scenario".
    if path.suffix == ".json" and isinstance(raw, dict) and raw.get("format") == "comanip-result":
        raw = raw.get("scenario", {})
    check_nesting(raw, label)  # first: show() below recurses
    if not isinstance(raw, dict):
        raise ConfigError(f"{label}: expected a table at the top level, got {show(raw)}")
    return raw, label


# An override path: dotted names, each optionally indexed, e.g. robots[1].heading.
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d{1,9}\])*)$")


def _segments(path: str) -> list[str | int]:
    out: list[str | int] = []
    for part in path.split("."):
        m = _SEGMENT.match(part)
        if not m:
            raise ConfigError(
                f"--set {path}: bad key path segment {part!r} (expected name or name[index], "
                "e.g. robots[1].heading)"
            )
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def parse_override(text: str) -> tuple[str, Any]:
    """``"key.path=value"`` → (key path, value). The value is read as a TOML value (``1e-3``,
    ``[1, 2]``, ``"x"``, ``true``); a bare word that is not valid TOML is taken as a string, so
    ``controller.name=zhu`` works without quotes.

    Raises
    ------
    ConfigError
        If there is no ``=`` or the key path is empty.
    """
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value (e.g. scenario.duration=2.0)")
    key, value = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    except RecursionError:
        raise ConfigError(
            f"--set {key}: arrays or tables nested too deeply (at most {MAX_NESTING} levels)"
        ) from None
    except ValueError as exc:  # an integer of thousands of digits
        raise ConfigError(f"--set {key}: cannot read the value: {str(exc).split(';')[0]}") from None
    check_nesting(parsed, f"--set {key}", MAX_NESTING - key.count(".") - key.count("[") - 1)
    return key, parsed


def apply_overrides(raw: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """A deep copy of ``raw`` with each ``key=value`` override set (tables created as needed;
    array entries must exist). The result is validated like a file by :func:`parse_scenario`.

    Raises
    ------
    ConfigError
        For a malformed override or an index that does not exist.
    """
    out = copy.deepcopy(dict(raw))
    for text in overrides:
        key, value = parse_override(text)
        segs = _segments(key)
        node: Any = out
        walked = ""  # the path down to node, for messages
        for seg, nxt in itertools.pairwise(segs):
            node = _descend(node, seg, nxt, key, walked)
            walked = f"{walked}[{seg}]" if isinstance(seg, int) else f"{walked}.{seg}".lstrip(".")
        last = segs[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ConfigError(f"--set {key}: index {last} out of range ({size} entries)")
            node[last] = value
        else:
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {walked} is a value, not a table")
            node[last] = value
    return out


def _descend(node: Any, seg: str | int, nxt: str | int, key: str, walked: str) -> Any:
    """One step of an override path (tables are created as needed; array entries must exist)."""
    if isinstance(seg, int):
        if not isinstance(node, list) or seg >= len(node):
            size = len(node) if isinstance(node, list) else 0
            raise ConfigError(f"--set {key}: index {seg} out of range ({size} entries)")
        return node[seg]
    if not isinstance(node, dict):
        raise ConfigError(f"--set {key}: {walked} is a value, not a table")
    if seg not in node:
        node[seg] = [] if isinstance(nxt, int) else {}
    return node[seg]


def load_scenario(source: str | Path, overrides: Iterable[str] = ()) -> Scenario:
    """Read, override and validate a scenario file or built-in scenario.

    Parameters
    ----------
    source : str or Path
        A TOML (or JSON) file, or the name of a built-in scenario (see :func:`builtin_scenarios`).
    overrides : iterable of str
        ``key.path=value`` settings applied before validation (the same dotted paths as the
        error messages).

    Raises
    ------
    ConfigError
        One line: the source, the dotted key path, the value and what is allowed.
    """
    raw, label = read_raw(source)
    raw = apply_overrides(raw, overrides)
    _check_counts(raw, label)
    _anchor_urdf_paths(raw, Path(label))
    if "scenario" in raw and isinstance(raw["scenario"], dict) and "name" not in raw["scenario"]:
        # A file without a name is named after itself.
        raw["scenario"]["name"] = Path(label).stem
    try:
        return parse_scenario(raw)
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from exc
    except (ArithmeticError, RecursionError, ValueError, TypeError) as exc:
        # A value the schema let through but could not handle (e.g. an overflow in a check).
        raise ConfigError(
            f"{label}: cannot be used: {type(exc).__name__}: {str(exc).split(';')[0]}"
        ) from exc


def _anchor_urdf_paths(raw: Mapping[str, Any], source: Path) -> None:
    """Make a relative ``robots[i].urdf`` file path relative to the scenario file's folder
    (in place; packaged names ``example-robot-data:NAME`` and absolute paths are kept)."""
    robots = raw.get("robots")
    if not source.is_file() or not isinstance(robots, list):
        return
    for robot in robots:
        urdf = robot.get("urdf") if isinstance(robot, dict) else None
        if not isinstance(urdf, str) or ":" in urdf.split("/")[0] or Path(urdf).is_absolute():
            continue
        robot["urdf"] = str(source.resolve().parent / urdf)


def _check_counts(raw: Mapping[str, Any], label: str) -> None:
    """Refuse more robots, grasps or joints than a run may have before the schema reads them
    (reading thousands of robot tables alone takes a second)."""
    from comanip.scenario.build import MAX_JOINTS, MAX_ROBOTS

    robots = raw.get("robots")
    if isinstance(robots, list):
        if len(robots) > MAX_ROBOTS:
            raise ConfigError(
                f"{label}: robots: {len(robots)} robots; at most {MAX_ROBOTS} are allowed"
            )
        for i, r in enumerate(robots):
            desc = r.get("description") if isinstance(r, dict) else None
            joints = desc.get("joints") if isinstance(desc, dict) else None
            if isinstance(joints, list) and len(joints) > MAX_JOINTS:
                raise ConfigError(
                    f"{label}: robots[{i}].description.joints: {len(joints)} joints; at most "
                    f"{MAX_JOINTS} are allowed"
                )
    payload = raw.get("payload")
    grasps = payload.get("grasps") if isinstance(payload, dict) else None
    if isinstance(grasps, list) and len(grasps) > MAX_ROBOTS:
        raise ConfigError(
            f"{label}: payload.grasps: {len(grasps)} grasps; at most {MAX_ROBOTS} are allowed "
            "(one per robot)"
        )


def with_controller(sc: Scenario, name: str) -> tuple[Scenario, list[str]]:
    """The scenario run with another controller: the options the new controller also accepts are
    kept (e.g. λ), the others dropped (returned, so a caller can say so), the rest defaulted.

    Raises
    ------
    ConfigError
        If ``name`` is not a controller.
    """
    raw = scenario_to_dict(sc)
    if name == sc.controller.name:
        return sc, []
    if name not in controller_names():
        raise ConfigError(
            f"--controller: unknown value {show(name)} (allowed: {', '.join(controller_names())})"
        )
    accepted = controller_option_defaults(name)
    old_defaults = controller_option_defaults(sc.controller.name)
    # Only the options the scenario set away from the old controller's defaults carry over: a
    # resolved default of one controller (e.g. adapt = true) must not override another's.
    changed = {
        k: v
        for k, v in sc.controller.options.items()
        if k not in old_defaults or not _same(v, old_defaults[k])
    }
    kept = {k: raw["controller"][k] for k in changed if k in accepted and k in raw["controller"]}
    dropped = sorted(k for k in changed if k not in accepted)
    raw["controller"] = {"name": name, **kept}
    return parse_scenario(raw), dropped


def _same(a: Any, b: Any) -> bool:
    """Equality of option values that may be tuples, lists or arrays."""
    try:
        import numpy as np

        return bool(np.array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object)))
    except (TypeError, ValueError):
        return bool(a == b)


def schema_reference(controllers: bool = True) -> str:
    """The key reference of the scenario format, as Markdown tables (one per section), generated
    from the models themselves (``docs/scenario_format.md`` includes it); with ``controllers``
    also every controller's options model."""
    from comanip.config.controllers import CONTROLLER_OPTION_MODELS
    from comanip.config.kinds import field_docs
    from comanip.scenario import model

    sections: list[tuple[str, Any]] = list(model._reference_sections())
    if controllers:
        sections += [
            (f'[controller] name = "{name}"', CONTROLLER_OPTION_MODELS[name])
            for name in controller_names()
        ]
    out: list[str] = []
    for title, cls in sections:
        out += [f"#### `{title}`", "", "| key | allowed | default | meaning |", "|---|---|---|---|"]
        for key, allowed, default, doc in field_docs(cls):
            plain = default in ("required", "optional")
            cells = [f"`{key}`", allowed, default if plain else f"`{default}`"]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in [*cells, doc]) + " |")
        out.append("")
    return "\n".join(out)
