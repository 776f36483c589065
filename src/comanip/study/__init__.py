"""Studies: many runs of one scenario over grid and random axes (``comanip sweep``).

A study file (:mod:`comanip.study.model`) names a base scenario, the controllers, grid axes,
random axes and the seeds; :func:`~comanip.study.expand.expand_study` makes every run a resolved
scenario with its own seed (checked before anything runs);
:func:`~comanip.study.execute.run_study` runs what the cache does not hold, serially or on Dask
distributed; :func:`sweep` does it all and writes, in the output folder::

    runs.parquet, runs.csv   one row per run (comanip.study.table)
    study.resolved.toml      the study with every default filled in (reads back to the same)
    cache/                   the finished rows (JSON files, one per batch of rows written)
    figures/                 error quantiles against each axis, divergence maps (PNG), drawn
                             by ``jobs`` forked processes (comanip.study.figures)

Dask and pyarrow are the ``study`` extra (``pip install 'comanip[study]'``); they are imported
only when a study runs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from comanip.errors import ConfigError
from comanip.study.execute import RunCache, StudyRunStats, run_study
from comanip.study.expand import Run, StudyPlan, builtin_studies, expand_study, load_study, subset
from comanip.study.model import Study, parse_study

__all__ = [
    "Run",
    "RunCache",
    "Study",
    "StudyPlan",
    "SweepReport",
    "builtin_studies",
    "check_study_dir",
    "expand_study",
    "load_study",
    "parse_study",
    "plan_study",
    "run_study",
    "subset",
    "sweep",
]

_MARKER = "study.resolved.toml"


@dataclass(frozen=True)
class SweepReport:
    """What :func:`sweep` did and wrote."""

    out: Path
    plan: StudyPlan
    stats: StudyRunStats
    figures: tuple[Path, ...]
    statuses: dict[str, int]


def plan_study(source: str | Path, overrides: list[str] | None = None) -> StudyPlan:
    """Load a study file (or built-in study) and expand it; nothing runs."""
    study, label, folder = load_study(source, overrides or [])
    return expand_study(study, label, folder)


def check_study_dir(out: Path, what: str) -> None:
    """Refuse an output folder that holds anything but an earlier study (whose cache is then
    reused).

    Raises
    ------
    ConfigError
        Naming ``what`` (``--out``) and the folder.
    """
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{what} {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / _MARKER).is_file():
        raise ConfigError(
            f"{what} {out}: the directory holds files but no study ({_MARKER}); choose an "
            "empty or new folder, or the folder of an earlier run of a study"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".comanip-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{what} {out}: cannot write there: {exc.strerror or exc}") from None


def _resolved_text(plan: StudyPlan, n_runs: int) -> str:
    from comanip import __version__
    from comanip.study.table import study_to_toml

    plain = plan.study.model_dump(mode="python")
    base = Path(plan.study.study.base)
    if plan.source_dir is not None and not base.is_absolute() and (plan.source_dir / base).exists():
        plain["study"]["base"] = str((plan.source_dir / base).resolve())
    header = (
        f"The study {plan.label!r} resolved by comanip {__version__}: every default filled in.\n"
        f"{len(plan.runs)} runs in the expansion, {n_runs} asked for."
    )
    return study_to_toml(plain, header)


def sweep(
    source: str | Path,
    *,
    overrides: list[str] | None = None,
    out: Path | None = None,
    workers: int = 0,
    scheduler: str | None = None,
    limit: int | None = None,
    plots: bool = True,
    progress: bool = False,
    progress_file: TextIO | None = None,
    jobs: int = 1,
) -> SweepReport:
    """Load, expand, run (what is missing) and write a study (module docstring).

    Every input is checked before anything runs: the study, every run's scenario, the output
    folder and the dependencies.

    ``jobs`` processes draw the figures once the runs are done (1: this one; more: workers
    forked from this one, see :func:`comanip.study.figures.plot_study`); the files are the same
    whatever ``jobs``.

    Raises
    ------
    ValueError
        If ``jobs < 1``.
    """
    from comanip.results import safe_folder_name
    from comanip.study.execute import require
    from comanip.study.table import rows_to_table, write_tables

    if jobs < 1:  # checked here too: not after the runs, in plot_study
        raise ValueError(f"jobs: expected an integer >= 1, got {jobs}")
    require(dask=workers > 0 or scheduler is not None)
    plan = plan_study(source, overrides)
    runs = subset(plan, limit)
    where = (
        out
        if out is not None
        else Path("results") / safe_folder_name(plan.study.study.name, "study")
    )
    check_study_dir(where, "--out" if out is not None else "output directory")
    tmp = where / f".{_MARKER}.tmp"
    tmp.write_text(_resolved_text(plan, len(runs)), encoding="utf-8")
    os.replace(tmp, where / _MARKER)
    stats = run_study(
        runs,
        RunCache(where / "cache"),
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        progress_file=progress_file,
    )
    table = rows_to_table(stats.rows, plan.axis_keys)
    write_tables(table, where)
    figures: tuple[Path, ...] = ()
    if plots:
        from comanip.study.figures import plot_study

        axes = [(a.key, True) for a in plan.study.grid if a.key != "controller.name"]
        if plan.study.random is not None:
            axes += [(a.key, False) for a in plan.study.random.axes]
        figures = tuple(
            plot_study(table, axes, plan.study.figures.metric, where / "figures", jobs=jobs)
        )
    statuses: dict[str, int] = {}
    for row in stats.rows:
        statuses[str(row["status"])] = statuses.get(str(row["status"]), 0) + 1
    return SweepReport(where, plan, stats, figures, statuses)
