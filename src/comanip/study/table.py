"""The study's table: one row per run, as Parquet and CSV (pyarrow), and the resolved study.

Columns, in order: ``index``, ``run_key``, ``seed``, ``controller``, the other axes (named by
their scenario keys), ``status``, ``message``, ``wall_time_s``, then every
scalar metric (dotted names, sorted). A column's type is the one its values share: booleans,
64-bit integers, 64-bit floats (an integer column with a float value is a float column) or
strings; a value a row does not have is null. Rows are sorted by ``index``, so the same study
gives the same table whatever ran it; ``wall_time_s`` is the one column that differs between
two executions of the same runs.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "LEADING",
    "TIMING_COLUMNS",
    "read_csv",
    "read_parquet",
    "rows_to_table",
    "study_to_toml",
    "write_tables",
]

LEADING = ("index", "run_key", "seed", "controller")
"""The first columns of every table."""

TIMING_COLUMNS = ("wall_time_s",)
"""Columns that depend on the machine and its load, not on the runs (left out of identity
checks)."""

_STATUS = ("status", "message", "wall_time_s")


def _column_order(rows: Sequence[Mapping[str, Any]], axis_keys: Sequence[str]) -> list[str]:
    seen: set[str] = set()
    for row in rows:
        seen.update(row)
    head = [c for c in (*LEADING, *axis_keys, *_STATUS) if c in seen or c in LEADING]
    head = list(dict.fromkeys(head))
    return head + sorted(seen.difference(head))


def _arrow_type(values: Sequence[Any]) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    if not present:
        return pa.float64()
    return pa.string()


def _cell(value: Any, kind: Any) -> Any:
    import pyarrow as pa

    if value is None:
        return None
    if kind == pa.float64():
        return float(value)
    if kind == pa.string():
        return value if isinstance(value, str) else json.dumps(value)
    return value


def rows_to_table(rows: Sequence[Mapping[str, Any]], axis_keys: Sequence[str] = ()) -> Any:
    """The rows as a ``pyarrow.Table`` (module docstring), sorted by ``index``."""
    import pyarrow as pa

    ordered = sorted(rows, key=lambda r: int(r["index"]))
    arrays = {}
    for col in _column_order(ordered, axis_keys):
        values = [r.get(col) for r in ordered]
        kind = _arrow_type(values)
        arrays[col] = pa.array([_cell(v, kind) for v in values], type=kind)
    return pa.table(arrays)


def write_tables(table: Any, directory: Path) -> tuple[Path, Path]:
    """Write ``runs.parquet`` and ``runs.csv`` in ``directory`` (each atomically)."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    parquet, csv = directory / "runs.parquet", directory / "runs.csv"
    for path in (parquet, csv):
        tmp = path.with_name(f".{path.name}.tmp")
        if path is parquet:
            pq.write_table(table, str(tmp))
        else:
            pacsv.write_csv(table, str(tmp))
        os.replace(tmp, path)
    return parquet, csv


def read_parquet(path: str | os.PathLike[str]) -> Any:
    """A table written by :func:`write_tables`."""
    import pyarrow.parquet as pq

    return pq.read_table(path)


def read_csv(path: str | os.PathLike[str], schema: Any) -> Any:
    """``runs.csv`` read back with the column types of ``schema`` (the Parquet file's)."""
    import pyarrow.csv as pacsv

    options = pacsv.ConvertOptions(
        column_types={f.name: f.type for f in schema},
        strings_can_be_null=True,
        quoted_strings_can_be_null=False,
    )
    return pacsv.read_csv(path, convert_options=options)


# --------------------------------------------------------------------------- resolved study
def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _toml_key(key: str) -> str:
    bare = key.replace("_", "").replace("-", "").isalnum() and key.isascii()
    return key if bare else json.dumps(key)


def _is_table_array(value: Any) -> bool:
    return (
        isinstance(value, list | tuple)
        and bool(value)
        and all(isinstance(v, Mapping) for v in value)
    )


def _emit(table: Mapping[str, Any], path: str, out: list[str]) -> None:
    scalars = [
        (k, v)
        for k, v in table.items()
        if v is not None and not isinstance(v, Mapping) and not _is_table_array(v)
    ]
    for k, v in scalars:
        out.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in table.items():
        sub = f"{path}.{_toml_key(k)}" if path else _toml_key(k)
        if isinstance(v, Mapping):
            out += ["", f"[{sub}]"]
            _emit(v, sub, out)
        elif _is_table_array(v):
            for item in v:
                out += ["", f"[[{sub}]]"]
                _emit(item, sub, out)


def study_to_toml(plain: Mapping[str, Any], header: str = "") -> str:
    """A plain study table (``Study.model_dump``) as TOML text (``tomllib`` reads it back)."""
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    _emit(plain, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
