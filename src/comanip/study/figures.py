"""The study's figures (matplotlib, PNG).

* ``quantiles_<axis>.png`` for every axis but the controller: per controller, the median, 90 %
  quantile and maximum of the figure metric (``[figures] metric``, default
  ``error.position.rms``) over every run at each value of the axis (every other axis, draw and
  repeat pooled), and below it the fraction of runs that did not complete. A run that did not
  complete counts as +inf in the quantiles (a quantile that is infinite is not drawn: the line
  stops where more than 10 % of the runs, or any run for the maximum, fail). A random axis is
  cut into at most 8 bins of equal counts (its values at the bins' medians).
* ``divergence_<a>__<b>.png`` for every pair of grid axes with at least two values each: per
  controller, a map of the fraction of runs that did not complete at each (a, b) cell (every
  other axis pooled).

:func:`plot_study` draws them in ``jobs`` worker processes forked from this one once the table
is in memory (``comanip sweep --jobs``, default one per core; :class:`comanip.forked.ForkedMap`,
which draws ``comanip run``'s figures too): each figure is drawn the same way whatever the
number of jobs, so the files are byte-identical. matplotlib is imported only when figures
are drawn.
"""

from __future__ import annotations

import functools
import io
import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comanip.forked import ForkedMap

__all__ = ["QUANTILES", "plot_study"]

QUANTILES = (("median", 0.5, "-"), ("90 %", 0.9, "--"), ("max", 1.0, ":"))
"""The error quantiles drawn: label, level, line style."""

MAX_BINS = 8


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", key)


def _quantile(values: np.ndarray, q: float) -> float:
    """The q-quantile of values that may hold +inf (numpy's 'linear' method; inf if the
    quantile falls among the infinite ones)."""
    if values.size == 0:
        return math.nan
    v = np.sort(values)
    pos = q * (v.size - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    if not (math.isfinite(v[lo]) and math.isfinite(v[hi])):
        return math.inf
    return float(v[lo] + (v[hi] - v[lo]) * (pos - lo))


def _groups(x: Sequence[Any], numeric: bool, grid: bool) -> tuple[list[Any], np.ndarray]:
    """The group labels (x positions) and each run's group index."""
    if grid or not numeric:
        labels = list(dict.fromkeys(x))
        if numeric:
            labels.sort()
        return labels, np.array([labels.index(v) for v in x])
    xs = np.asarray(x, dtype=float)
    n_bins = min(MAX_BINS, len(np.unique(xs)))
    edges = np.quantile(xs, np.linspace(0.0, 1.0, n_bins + 1))
    idx = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, n_bins - 1)
    centers = [
        float(np.median(xs[idx == b])) if np.any(idx == b) else math.nan for b in range(n_bins)
    ]
    return centers, idx


@dataclass(frozen=True)
class _Data:
    """What every figure of one table reads, computed once (before a fork: workers inherit it)."""

    cols: dict[str, list[Any]]
    ok: np.ndarray
    """Whether each run completed."""
    value: np.ndarray
    """The metric of each run, +inf for a run that did not complete."""
    controllers: list[str]
    ctrl: np.ndarray
    metric: str


def _data(table: Any, metric: str) -> _Data:
    cols = table.to_pydict()
    ok = np.array([s == "completed" for s in cols["status"]])
    raw_metric = cols.get(metric, [None] * len(ok))
    value = np.array([float(v) if v is not None else math.inf for v in raw_metric])
    value[~ok] = math.inf
    controllers = list(dict.fromkeys(cols["controller"]))
    return _Data(cols, ok, value, controllers, np.array(cols["controller"]), metric)


def _png(fig: Any) -> bytes:
    """The PNG file of ``fig`` (closed). No timestamp in a PNG's metadata: the same figure
    gives the same bytes."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _draw_quantiles(data: _Data, key: str, grid: bool) -> tuple[str, bytes]:
    """``quantiles_<key>.png`` (module docstring): its file name and content."""
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    metric, ok, value, ctrl = data.metric, data.ok, data.value, data.ctrl
    x = data.cols[key]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in x)
    labels, group = _groups(x, numeric, grid)
    positions = np.asarray(labels, dtype=float) if numeric else np.arange(len(labels))
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(9.0, 6.0), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    for k, name in enumerate(data.controllers):
        color = f"C{k}"
        for label, q, style in QUANTILES:
            ys = [_quantile(value[(ctrl == name) & (group == g)], q) for g in range(len(labels))]
            ys = [y if math.isfinite(y) else math.nan for y in ys]
            top.plot(positions, ys, style, color=color, marker="o", ms=3, label=f"{name} {label}")
        rate = [
            float(np.mean(~ok[(ctrl == name) & (group == g)]))
            if np.any((ctrl == name) & (group == g))
            else math.nan
            for g in range(len(labels))
        ]
        bottom.plot(positions, rate, "-o", color=color, ms=3, label=name)
    top.set_yscale("log")
    top.set_ylabel(metric)
    top.set_title(f"{metric} against {key}" + ("" if grid else " (binned random axis)"))
    top.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    top.grid(True, which="both", alpha=0.3)
    bottom.set_ylabel("not completed")
    bottom.set_ylim(-0.05, 1.05)
    bottom.set_xlabel(key)
    bottom.grid(True, alpha=0.3)
    if numeric and min(positions) > 0 and max(positions) / min(positions) > 10:
        bottom.set_xscale("log")
    if not numeric:
        bottom.set_xticks(positions, [str(v) for v in labels])
    elif grid:  # the grid's own values as ticks (a log axis would show powers of ten)
        bottom.set_xticks(positions, [f"{v:g}" for v in labels])
        bottom.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    fig.tight_layout()
    return f"quantiles_{_slug(key)}.png", _png(fig)


def _draw_divergence(data: _Data, a: str, b: str) -> tuple[str, bytes]:
    """``divergence_<a>__<b>.png`` (module docstring): its file name and content."""
    import matplotlib.pyplot as plt

    cols, ok, ctrl, controllers = data.cols, data.ok, data.ctrl, data.controllers
    va = sorted(set(cols[a]), key=_sort_key)
    vb = sorted(set(cols[b]), key=_sort_key)
    ia = np.array([va.index(v) for v in cols[a]])
    ib = np.array([vb.index(v) for v in cols[b]])
    fig, panels = plt.subplots(
        1, len(controllers), figsize=(3.2 * len(controllers) + 1.0, 3.4), squeeze=False
    )
    image = None
    for panel, name in zip(panels[0], controllers, strict=True):
        cells = np.full((len(vb), len(va)), math.nan)
        for i, j in itertools.product(range(len(va)), range(len(vb))):
            sel = (ctrl == name) & (ia == i) & (ib == j)
            if np.any(sel):
                cells[j, i] = float(np.mean(~ok[sel]))
        image = panel.imshow(
            cells, origin="lower", vmin=0.0, vmax=1.0, cmap="magma_r", aspect="auto"
        )
        panel.set_xticks(
            range(len(va)),
            [f"{v:g}" if isinstance(v, float) else str(v) for v in va],
            fontsize=7,
        )
        panel.set_yticks(
            range(len(vb)),
            [f"{v:g}" if isinstance(v, float) else str(v) for v in vb],
            fontsize=7,
        )
        panel.set_xlabel(a, fontsize=8)
        panel.set_title(name, fontsize=9)
    panels[0][0].set_ylabel(b, fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=panels[0].tolist(), label="fraction not completed")
    return f"divergence_{_slug(a)}__{_slug(b)}.png", _png(fig)


_Drawing = Callable[[_Data], tuple[str, bytes]]
"""One figure to draw: a picklable partial of ``_draw_quantiles`` / ``_draw_divergence`` that
names the figure's axes (the data is passed, never pickled)."""


def _draw(data: _Data, drawing: _Drawing) -> tuple[str, bytes]:
    """A task of :class:`comanip.forked.ForkedMap`: one figure of the table's data."""
    return drawing(data)


def _drawings(data: _Data, axes: Sequence[tuple[str, bool]]) -> list[_Drawing]:
    """The figures of the module docstring, in file order."""
    out: list[_Drawing] = [functools.partial(_draw_quantiles, key=k, grid=g) for k, g in axes]
    grid_keys = [k for k, g in axes if g and len(set(data.cols[k])) >= 2]
    out += [
        functools.partial(_draw_divergence, a=a, b=b)
        for a, b in itertools.combinations(grid_keys, 2)
    ]
    return out


def plot_study(
    table: Any, axes: Sequence[tuple[str, bool]], metric: str, directory: Path, jobs: int = 1
) -> list[Path]:
    """Draw the figures (module docstring) of a study table in ``directory``.

    Parameters
    ----------
    table : pyarrow.Table
    axes : sequence of (key, is_grid_axis)
        The study's axes except the controller.
    metric : str
        The column of the quantiles.
    directory : Path
    jobs : int
        Processes drawing the figures (1: this one; more: workers forked from this one once
        the table is in memory, at most one per figure). Each figure is drawn the same way
        whatever ``jobs``, so the files are the same.

    Returns
    -------
    list of Path
        The files written: the quantile figures in the order of ``axes``, then the divergence
        maps.

    Raises
    ------
    ValueError
        If ``jobs < 1``.
    """
    if jobs < 1:
        raise ValueError(f"jobs: expected an integer >= 1, got {jobs}")
    import matplotlib

    matplotlib.use("Agg")
    # Imported here, before any fork: the workers inherit pyplot and import nothing.
    import matplotlib.pyplot

    from comanip.plots import _write_atomic

    directory.mkdir(parents=True, exist_ok=True)
    if not table.num_rows:
        return []
    data = _data(table, metric)
    paths: list[Path] = []
    for name, png in ForkedMap(_draw, data, _drawings(data, axes), jobs).results():
        path = directory / name
        _write_atomic(path, png)
        paths.append(path)
    return paths


def _sort_key(v: Any) -> tuple[int, Any]:
    return (0, v) if isinstance(v, int | float) and not isinstance(v, bool) else (1, str(v))
