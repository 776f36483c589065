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


def read_raw(source: str | Path) -> tuple[dict[str, Any], str]:
    """The raw table of a scenario file (TOML, or JSON as written in meta.json) or of a built-in
    scenario, and a label for messages.

    ``source`` is a path to an existing file, or the name of a built-in scenario.

    Raises
    ------
    ConfigError
        If the file does not exist and no built-in scenario has that name, or it is not valid
        TOML/JSON (with the parser's line and column).
    """
    path = Path(source)
    if path.is_file():
        text = path.read_text(encoding="utf-8")
        label = str(path)
    else:
        name = str(source)
        entry = resources.files(_BUILTIN_PACKAGE).joinpath(f"{name}.toml")
        if path.suffix or not entry.is_file():
            known = ", ".join(builtin_scenarios())
            raise ConfigError(
                f"{source}: no such scenario file, and not a built-in scenario (built-in: {known})"
            )
        text = entry.read_text(encoding="utf-8")
        label = name
        path = Path(f"{name}.toml")
    try:
        if path.suffix == ".json":
            raw = json.loads(text)
            # A meta.json of a saved result holds the scenario under "scenario".
            if isinstance(raw, dict) and raw.get("format") == "comanip-result":
                raw = raw.get("scenario", {})
        else:
            raw = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{label}: not valid {path.suffix[1:].upper() or 'TOML'}: {exc}") from exc
    if not isinstance(raw, dict):
        raise ConfigError(f"{label}: expected a table at the top level, got {show(raw)}")
    return raw, label


# An override path: dotted names, each optionally indexed, e.g. robots[1].heading.
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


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
    if "scenario" in raw and isinstance(raw["scenario"], dict) and "name" not in raw["scenario"]:
        # A file without a name is named after itself.
        raw["scenario"]["name"] = Path(label).stem
    try:
        return parse_scenario(raw)
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from exc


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
