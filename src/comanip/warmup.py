"""``comanip warmup``: compile the numba kernels into their on-disk cache ahead of the first run.

Every kernel is ``@njit(cache=True)``: the first process that calls one with a new type
signature compiles it (about a minute of CPU for the whole set) and writes it to numba's cache
(the ``__pycache__`` folders beside the modules, or ``NUMBA_CACHE_DIR``); every later process
loads it in milliseconds. Without a warm-up that first compile lands in the first ``make run``,
or -- worse -- in every pytest worker at once, each compiling the same kernels at the same time.
The Makefile's install step therefore calls ``comanip warmup`` once.

The kernels are compiled by what uses them, not by hand-written signatures: short closed loops
(:data:`WARM_RUNS`, 5 control steps each) of the built-in scenarios on the paths the command
line takes -- the reference scenario with every controller on the compiled plant (the fused
loop, and the plant and controller kernels the Python loop calls around it), a run with events
(the Python loop over the compiled plant: releases, attaches), and 6-DoF runs (the compiled
6-DoF plant, the default, and the Pinocchio one's kernels, with the 6-DoF controller's) -- so
the signatures are exactly the ones real runs ask for.

The runs fall into groups (:data:`GROUPS`): with ``jobs > 1`` the groups are compiled in
parallel processes, each writing its own cache files. They share only the few small helpers of
the 4-DoF plant kernels that the 6-DoF plant calls (e.g. the dense fallback), which both may
compile (numba replaces a cache file atomically).
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

__all__ = [
    "GROUPS",
    "KERNEL_MODULES",
    "WARM_RUNS",
    "WarmupReport",
    "kernel_dispatchers",
    "warm_up",
]

KERNEL_MODULES = (
    "comanip.compiled._kernels",
    "comanip.compiled._sixdof",
    "comanip.control._kernels",
    "comanip.fused_loop",
    "comanip.control._sixdof_chain",
    "comanip.control._sixdof_kernels",
    "comanip.plant_sixdof_kernels",
)
"""The modules whose ``@njit(cache=True)`` functions are compiled."""

_STEPS = 5
"""Control steps of a warm-up run: enough for the fused loop to run a segment before the Python
loop takes the last step."""

WARM_RUNS: dict[str, tuple[tuple[str, str | None, tuple[str, ...]], ...]] = {
    # The 4-DoF compiled paths: the default `comanip run` / `make run`, `make compare`, and a
    # release (the Python loop over the compiled plant, around the event).
    "4dof": (
        ("brahmi2013", "paper", ()),
        ("brahmi2013", "zhu", ()),
        ("brahmi2013", "fixed", ()),
        ("brahmi2013", "oracle", ()),
        ("brahmi2013", "pd", ()),
        (
            "three_robots_one_fails",
            None,
            ("events[0].time=0.002", "events[0].detection_delay=0.001"),
        ),
    ),
    # The 6-DoF task: the compiled 6-DoF plant (the default engine), the Pinocchio plant with
    # its compiled constraint kernels (plant.engine = "pinocchio"), the 6-DoF VDC.
    "6dof": (("ur5_pair", None, ()), ("ur5_pair", None, ('plant.engine="pinocchio"',))),
}
"""(scenario, controller or None for the scenario's own, extra ``--set`` overrides) of each
warm-up run, by group; every run is cut to :data:`_STEPS` control steps."""

GROUPS = tuple(WARM_RUNS)
"""Groups of :data:`WARM_RUNS` (compiled in parallel with ``jobs > 1``)."""


@dataclass(frozen=True)
class WarmupReport:
    """What a warm-up did.

    Attributes
    ----------
    n_kernels : int
        Kernels (dispatchers) in :data:`KERNEL_MODULES`.
    compiled : int
        Signatures compiled (cache misses): 0 when the cache was already warm.
    loaded : int
        Signatures loaded from the cache.
    wall_time_s : float
    runs : tuple of str
        ``scenario/controller`` of every warm-up run.
    skipped : tuple of str
        Runs that could not be built here, with the reason (a scenario that needs an optional
        extra that is not installed): their kernels compile on first use instead.
    """

    n_kernels: int
    compiled: int
    loaded: int
    wall_time_s: float
    runs: tuple[str, ...]
    skipped: tuple[str, ...] = ()


def kernel_dispatchers() -> list[tuple[str, Any]]:
    """``(module.name, dispatcher)`` of every numba function of :data:`KERNEL_MODULES`."""
    from numba.core.registry import CPUDispatcher

    out = []
    for mod_name in KERNEL_MODULES:
        mod = importlib.import_module(mod_name)
        for name, obj in sorted(vars(mod).items()):
            if isinstance(obj, CPUDispatcher) and getattr(obj, "__module__", None) == mod_name:
                out.append((f"{mod_name}.{name}", obj))
    return out


def _cache_counts() -> tuple[int, int]:
    """(cache misses, cache hits) summed over every kernel of this process."""
    misses = hits = 0
    for _, disp in kernel_dispatchers():
        stats = disp.stats
        misses += sum(stats.cache_misses.values())
        hits += sum(stats.cache_hits.values())
    return misses, hits


def _run_group(group: str) -> tuple[int, int, list[str], list[str]]:
    """Run the warm-up runs of ``group`` in this process; (compiled, loaded, run labels,
    skipped runs with the reason)."""
    from comanip.errors import ComanipError
    from comanip.scenario import build, load_scenario, with_controller
    from comanip.scenario.run import run_scenario

    labels, skipped = [], []
    for scenario, controller, overrides in WARM_RUNS[group]:
        label = f"{scenario}/{controller or 'own controller'}"
        try:
            period = load_scenario(scenario).scenario.control_period
            sc = load_scenario(scenario, [f"scenario.duration={_STEPS * period!r}", *overrides])
            if controller is not None:
                sc, _ = with_controller(sc, controller)
            built = build(sc)
            _ = built.initial_state
        except ComanipError as exc:  # e.g. an optional extra (robots, for ur5_pair) missing
            skipped.append(f"{label}: {exc}")
            continue
        result = run_scenario(built, progress=False)
        if result.n_samples == 0:  # pragma: no cover - a run that cannot start is a bug
            raise RuntimeError(f"warm-up run {label} recorded nothing")
        labels.append(label)
    misses, hits = _cache_counts()
    return misses, hits, labels, skipped


def warm_up(jobs: int = 1, groups: Sequence[str] = GROUPS) -> WarmupReport:
    """Compile (or load) every kernel the warm-up runs use; see the module docstring.

    Parameters
    ----------
    jobs : int
        Processes compiling groups at once (1: all in this process).
    groups : sequence of str
        Which groups of :data:`WARM_RUNS`.

    Raises
    ------
    ValueError
        If ``jobs < 1`` or a group is unknown.
    """
    if jobs < 1:
        raise ValueError(f"jobs: expected an integer >= 1, got {jobs}")
    for g in groups:
        if g not in WARM_RUNS:
            raise ValueError(f"groups: unknown group {g!r} (allowed: {', '.join(GROUPS)})")
    t0 = time.perf_counter()
    workers = min(jobs, len(groups))
    if workers <= 1:
        parts = [_run_group(g) for g in groups]
    else:
        import multiprocessing

        # spawn: each group compiles in a fresh interpreter; nothing is shared but the cache.
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            parts = list(pool.map(_run_group, groups))
    n_kernels = len(kernel_dispatchers())
    return WarmupReport(
        n_kernels=n_kernels,
        compiled=sum(p[0] for p in parts),
        loaded=sum(p[1] for p in parts),
        wall_time_s=time.perf_counter() - t0,
        runs=tuple(label for p in parts for label in p[2]),
        skipped=tuple(reason for p in parts for reason in p[3]),
    )


def main() -> None:  # pragma: no cover - ``python -m comanip.warmup``
    report = warm_up(jobs=max(1, os.cpu_count() or 1))
    print(report)


if __name__ == "__main__":  # pragma: no cover
    main()
