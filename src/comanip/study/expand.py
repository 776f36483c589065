"""A study expanded into runs: every run a resolved, validated scenario with its own seed.

Order of the runs (their ``index``): controllers, then the grid axes in file order (the last
varies fastest), then the random draws, then the repeats.

Seeds (one root, ``numpy.random.SeedSequence(study.seed)``; a spawn key names a descendant of
the root, so the streams never overlap):

* random draw ``d`` draws every random axis, in file order, from the descendant at spawn key
  ``(1, d)``: the same draws at every grid point and for every controller (paired comparisons),
  and an extended ``count`` keeps the earlier draws;
* the run's ``scenario.seed`` (and so its noise and faults) comes from the descendant at spawn
  key ``(0, c, g_1, ..., g_k, d, r)``: controller, grid value indices, draw and repeat; distinct
  for every run, and unchanged when values are appended to an axis;
* ``--limit N`` runs the first N of a permutation of all runs drawn from spawn key ``(2,)``
  (a larger limit runs a superset).

The run key is the SHA-256 of the canonical JSON (sorted keys, no spaces) of the resolved
scenario (:func:`comanip.scenario.scenario_to_dict`), the row format and the comanip version:
two runs with the same key are the same computation.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import comanip
from comanip.errors import ConfigError
from comanip.study.model import (
    MAX_RUNS,
    ChoiceAxis,
    LogUniformAxis,
    NormalAxis,
    Study,
    UniformAxis,
    parse_study,
)

if TYPE_CHECKING:
    from comanip.scenario.model import Scenario

__all__ = [
    "ROW_FORMAT",
    "SEED_LIMIT",
    "Run",
    "StudyPlan",
    "builtin_studies",
    "expand_study",
    "load_study",
    "run_key",
    "subset",
]

ROW_FORMAT = 1
"""Version of the row a run gives (part of the run key: a new format recomputes every run)."""

SEED_LIMIT = 10**18
"""``scenario.seed`` is at most this (the scenario model's bound)."""

_BUILTIN_PACKAGE = "comanip.studies"
_CONTROLLER_AXIS = "controller.name"


@dataclass(frozen=True)
class Run:
    """One run of a study.

    Attributes
    ----------
    index : int
        Its place in the expansion (the row order of the table).
    key : str
        The run key (module docstring), hex.
    seed : int
        Its ``scenario.seed``.
    axes : tuple of (str, value)
        The axes' values by scenario key, the controller first (as ``controller``).
    scenario : dict
        The resolved scenario in plain form (``scenario_to_dict``), what a Dask worker parses
        and runs.
    resolved : Scenario or None
        The same scenario as the expansion validated it (what a serial run runs, without
        parsing it again); not sent to Dask workers (:meth:`without_resolved`), not compared.
    """

    index: int
    key: str
    seed: int
    axes: tuple[tuple[str, Any], ...]
    scenario: dict[str, Any]
    resolved: Scenario | None = dataclasses.field(default=None, compare=False, repr=False)

    def without_resolved(self) -> Run:
        """This run without :attr:`resolved` (smaller to send; the worker parses
        :attr:`scenario`)."""
        return self if self.resolved is None else dataclasses.replace(self, resolved=None)


@dataclass(frozen=True)
class StudyPlan:
    """A loaded study and its runs.

    Attributes
    ----------
    study : Study
    label : str
        Where it came from (a file or a built-in name), for messages.
    source_dir : Path or None
        The folder a file base scenario is relative to (None for a built-in study).
    axis_keys : tuple of str
        The axis columns, in order (``controller`` first).
    runs : tuple of Run
    """

    study: Study
    label: str
    source_dir: Path | None
    axis_keys: tuple[str, ...]
    runs: tuple[Run, ...]


def builtin_studies() -> dict[str, str]:
    """Built-in study names and their one-line descriptions (``[study].description``)."""
    import tomllib

    out: dict[str, str] = {}
    for entry in sorted(resources.files(_BUILTIN_PACKAGE).iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            raw = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[: -len(".toml")]] = str(raw.get("study", {}).get("description", ""))
    return out


def _read(source: str | Path) -> tuple[dict[str, Any], str, Path | None]:
    """The raw table of a study file or built-in study, its label and its folder."""
    # The scenario loader's reading (size limit, UTF-8, nesting, one-line parse errors).
    from comanip.scenario import _parse_text, _read_file, check_nesting

    path = Path(source)
    if path.exists() or path.is_symlink():
        text, label, folder = _read_file(path), str(path), path.resolve().parent
    else:
        name = str(source)
        entry = resources.files(_BUILTIN_PACKAGE).joinpath(f"{name}.toml")
        if path.suffix or "/" in name or "\\" in name or not entry.is_file():
            known = ", ".join(builtin_studies())
            raise ConfigError(
                f"{source}: no such study file, and not a built-in study (built-in: {known})"
            )
        text, label, folder = entry.read_text(encoding="utf-8"), name, None
    raw = _parse_text(text, label, False)
    check_nesting(raw, label)
    return raw, label, folder


def load_study(source: str | Path, overrides: Iterable[str] = ()) -> tuple[Study, str, Path | None]:
    """Read and validate a study file or built-in study.

    Parameters
    ----------
    source : str or Path
    overrides : iterable of str
        ``key.path=value`` settings of the base scenario, added to the study's ``[set]``
        (``--set scenario.duration=1.0``).

    Returns
    -------
    (Study, label, folder of the file or None)

    Raises
    ------
    ConfigError
        One line naming the file and the key.
    """
    from comanip.scenario import apply_overrides

    raw, label, folder = _read(source)
    overrides = list(overrides)
    if overrides:
        base_set = raw.get("set", {})
        if not isinstance(base_set, dict):
            raise ConfigError(f"{label}: set: expected a table, got {base_set!r}")
        raw = {**raw, "set": apply_overrides(base_set, overrides)}
    return parse_study(raw, label), label, folder


def _merge(base: dict[str, Any], patch: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``patch`` merged in: tables merged key by key, anything else replaced."""
    out = dict(base)
    for k, v in patch.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _copy_plain(value: Any) -> Any:
    """A copy of a raw (TOML-read) table: its tables and arrays copied, the values in them
    (numbers, strings, dates: immutable) shared. What ``copy.deepcopy`` gives for such a table,
    several times faster (a study copies its base for every run)."""
    if isinstance(value, dict):
        return {k: _copy_plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy_plain(v) for v in value]
    if isinstance(value, tuple):
        return tuple(_copy_plain(v) for v in value)
    if isinstance(value, bool | int | float | str | None):
        return value
    return copy.deepcopy(value)


_SEGMENTS: dict[str, list[str | int]] = {}


def _key_segments(key: str) -> list[str | int]:
    """The parsed segments of a dotted key path, parsed once per key (a study sets the same
    few keys in every run)."""
    from comanip.scenario import _segments

    if key not in _SEGMENTS:
        _SEGMENTS[key] = _segments(key)
    return _SEGMENTS[key]


def _set_key(raw: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted key (tables created as needed) in a raw scenario table."""
    segs = _key_segments(key)
    node: Any = raw
    for seg, nxt in itertools.pairwise(segs):
        if isinstance(seg, int):
            if not isinstance(node, list) or seg >= len(node):
                raise ConfigError(f"{key}: index {seg} out of range")
            node = node[seg]
            continue
        if not isinstance(node, dict):
            raise ConfigError(f"{key}: not a table")
        if seg not in node:
            node[seg] = [] if isinstance(nxt, int) else {}
        node = node[seg]
    last = segs[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ConfigError(f"{key}: index {last} out of range")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ConfigError(f"{key}: not a table")


def _seed_of(spawn_key: Sequence[int], root: int) -> int:
    """The scenario seed of the SeedSequence descendant at ``spawn_key``."""
    words = np.random.SeedSequence(root, spawn_key=tuple(spawn_key)).generate_state(2, np.uint32)
    return (int(words[0]) << 32 | int(words[1])) % (SEED_LIMIT + 1)


def _draw(axis: Any, rng: np.random.Generator) -> Any:
    """One value of a random axis."""
    if isinstance(axis, UniformAxis):
        if axis.integer:
            return int(rng.integers(int(axis.low), int(axis.high), endpoint=True))
        return float(rng.uniform(axis.low, axis.high))
    if isinstance(axis, LogUniformAxis):
        return float(math.exp(rng.uniform(math.log(axis.low), math.log(axis.high))))
    if isinstance(axis, NormalAxis):
        return float(rng.normal(axis.mean, axis.std))
    assert isinstance(axis, ChoiceAxis)
    return axis.values[int(rng.integers(len(axis.values)))]


def random_draws(study: Study) -> list[tuple[Any, ...]]:
    """The ``count`` joint draws of the random axes (module docstring)."""
    if study.random is None:
        return [()]
    out = []
    for d in range(study.random.count):
        rng = np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(study.study.seed, spawn_key=(1, d)))
        )
        out.append(tuple(_draw(axis, rng) for axis in study.random.axes))
    return out


def run_key(scenario: Mapping[str, Any]) -> str:
    """The run key of a resolved scenario's plain form (module docstring)."""
    text = json.dumps(
        {"format": ROW_FORMAT, "comanip": comanip.__version__, "scenario": scenario},
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=True,
        allow_nan=True,
    )
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _base_raw(study: Study, label: str, folder: Path | None) -> dict[str, Any]:
    from comanip.scenario import read_raw

    base = study.study.base
    candidate = Path(base)
    if folder is not None and not candidate.is_absolute() and (folder / candidate).exists():
        candidate = folder / candidate
    try:
        raw, _ = read_raw(candidate if candidate.exists() else base)
    except ConfigError as exc:
        raise ConfigError(f"{label}: study.base: {exc}") from None
    return raw


def _controller_tables(
    study: Study, raw: dict[str, Any], label: str
) -> list[tuple[str, dict[str, Any]]]:
    """Each controller's resolved ``[controller]`` table on the base (the options the base
    sets and the controller accepts are kept, as ``comanip run --controller``)."""
    from comanip.scenario import parse_scenario, scenario_to_dict, with_controller

    try:
        base_sc = parse_scenario(raw)
    except ConfigError as exc:
        raise ConfigError(f"{label}: set: {exc}") from None
    names = list(study.study.controllers) or [base_sc.controller.name]
    for axis in study.grid:
        if axis.key == _CONTROLLER_AXIS:  # the controller as a grid axis
            names = [str(v) for v in axis.points()]
    out = []
    for name in names:
        try:
            sc, _ = with_controller(base_sc, name)
        except ConfigError as exc:
            raise ConfigError(f"{label}: study.controllers: {exc}") from None
        out.append((name, scenario_to_dict(sc)["controller"]))
    return out


def _axis_error(label: str, path: str, key: str, value: Any, exc: ConfigError) -> ConfigError:
    """The refusal of an axis: its key is not a scenario key, or a value is not allowed."""
    from comanip.config.kinds import show

    text = str(exc)
    if "unknown key" in text or "not a table" in text or "out of range" in text:
        return ConfigError(f"{label}: {path}.key: {key!r} is not a scenario key ({text})")
    return ConfigError(f"{label}: {path}: {key} = {show(value)} is not allowed: {text}")


def expand_study(study: Study, label: str, folder: Path | None) -> StudyPlan:
    """Every run of a study, each a resolved scenario validated by the scenario model.

    Every axis value is first checked on the base alone, so that a key that is not a scenario
    key, or a value it does not allow, is refused naming the axis (``grid[1].key: ...``); then
    every run is resolved. Nothing runs here.

    Raises
    ------
    ConfigError
        One line: the study, the axis (or the run's axis values) and the scenario's message.
    """
    from comanip.scenario import parse_scenario, scenario_to_dict

    base = _merge(_base_raw(study, label, folder), study.set)
    controllers = _controller_tables(study, base, label)
    grid = [a for a in study.grid if a.key != _CONTROLLER_AXIS]
    grid_paths = [f"grid[{k}]" for k, a in enumerate(study.grid) if a.key != _CONTROLLER_AXIS]
    random_axes = list(study.random.axes) if study.random is not None else []
    draws = random_draws(study)
    grid_values = [a.points() for a in grid]
    n_runs = len(controllers) * len(draws) * study.study.repeats * math.prod(map(len, grid_values))
    if n_runs > MAX_RUNS:
        raise ConfigError(f"{label}: {n_runs} runs; a study may have at most {MAX_RUNS}")
    first_raw = {**base, "controller": controllers[0][1]}
    # Each axis alone on the base: its key and every value it takes.
    checks: list[tuple[str, str, list[Any]]] = [
        (p, a.key, list(v)) for p, a, v in zip(grid_paths, grid, grid_values, strict=True)
    ]
    checks += [
        (f"random.axes[{k}]", a.key, sorted({repr(d[k]): d[k] for d in draws}.values(), key=repr))
        for k, a in enumerate(random_axes)
    ]
    for path, key, values in checks:
        for value in values:
            trial = copy.deepcopy(first_raw)
            try:
                _set_key(trial, key, value)
                parse_scenario(trial)
            except ConfigError as exc:
                raise _axis_error(label, path, key, value, exc) from None
    axis_keys = ("controller", *(a.key for a in grid), *(a.key for a in random_axes))
    runs: list[Run] = []
    index = 0
    grid_points = list(itertools.product(*(range(len(v)) for v in grid_values)))
    for c, (name, ctrl_table) in enumerate(controllers):
        for g in grid_points:
            for d, draw in enumerate(draws):
                for r in range(study.study.repeats):
                    seed = _seed_of((0, c, *g, d, r), study.study.seed)
                    raw = _copy_plain(base)
                    raw["controller"] = _copy_plain(ctrl_table)
                    shown_axes: list[tuple[str, Any]] = [("controller", name)]
                    for g_axis, gi, vals in zip(grid, g, grid_values, strict=True):
                        _set_key(raw, g_axis.key, vals[gi])
                        shown_axes.append((g_axis.key, vals[gi]))
                    for r_axis, value in zip(random_axes, draw, strict=True):
                        _set_key(raw, r_axis.key, value)
                        shown_axes.append((r_axis.key, value))
                    raw.setdefault("scenario", {})
                    raw["scenario"]["seed"] = seed
                    try:
                        sc = parse_scenario(raw)
                    except ConfigError as exc:
                        shown = ", ".join(f"{k} = {v!r}" for k, v in shown_axes)
                        raise ConfigError(f"{label}: run {index} ({shown}): {exc}") from None
                    plain = scenario_to_dict(sc)
                    runs.append(Run(index, run_key(plain), seed, tuple(shown_axes), plain, sc))
                    index += 1
    return StudyPlan(study, label, folder, axis_keys, tuple(runs))


def subset(plan: StudyPlan, limit: int | None) -> tuple[Run, ...]:
    """The runs of ``--limit N`` (module docstring), in index order; all for None."""
    if limit is None or limit >= len(plan.runs):
        return plan.runs
    rng = np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(plan.study.study.seed, spawn_key=(2,)))
    )
    chosen = np.sort(rng.permutation(len(plan.runs))[:limit])
    return tuple(plan.runs[int(i)] for i in chosen)
