"""Running a study's runs: one run in a worker, the cache of finished runs, the executors.

* :func:`execute_run` runs one resolved scenario through the project's own pipe
  (:func:`comanip.scenario.run.run_scenario`: no figures, no files) and returns its row: the
  run's index, key and seed, the axes' values, the status, the wall time and every scalar metric
  of :func:`comanip.results.compute_metrics` flattened to dotted names. A run that diverges or
  fails is a row with its status (``comanip.status.RunStatus`` values); a run comanip refuses on
  purpose (a :class:`~comanip.errors.ComanipError` from the build or the controller's reset) is
  a row with status ``refused`` and the message; any other exception (a bug) is a row with
  status ``error``, not cached, so a rerun tries it again.
* :class:`RunCache` keeps the finished rows in small JSON files, one per batch of rows the
  client received (:data:`FLUSH_INTERVAL_S` apart, and at the end or interruption of the
  study), each written atomically (a temporary file renamed into place), so an interrupted
  or extended study only runs what is missing.
* :func:`run_study` runs the missing runs serially (``workers=0``), on a new Dask
  ``LocalCluster`` (one single-threaded worker process each) or on an existing scheduler, with a
  progress bar over completed runs. Dask reschedules a task whose worker died (and ``retries``
  covers a task that raised inside Dask's machinery); the rows are written by the client, as
  they arrive, so a row is never lost or written twice. A task runs a few runs of a large
  study (:func:`batch_size`), strided over the expansion (:func:`batches_of`): the scheduling
  of one task costs about as much as a short run.
* The worker process keeps a :class:`~comanip.scenario.build.BuildCache` for its runs (the
  robots, payload, start, trajectory, true parameters and estimates a study's runs share); a
  serial run runs the scenario the expansion validated (``Run.resolved``), a worker parses the
  plain form it was sent.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from comanip.errors import ComanipError, ConfigError
from comanip.study.expand import Run

if TYPE_CHECKING:
    from comanip.scenario.build import BuildCache
    from comanip.sim import StopRequest

__all__ = [
    "ERROR_STATUS",
    "FLUSH_INTERVAL_S",
    "REFUSED_STATUS",
    "RunCache",
    "StudyRunStats",
    "batch_size",
    "batches_of",
    "execute_batch",
    "execute_run",
    "flatten_metrics",
    "require",
    "run_study",
]

ERROR_STATUS = "error"
"""The status of a run that raised an unexpected exception (a bug, a lost resource): not cached,
so the next sweep tries it again."""

REFUSED_STATUS = "refused"
"""The status of a run that comanip refused on purpose (a :class:`~comanip.errors.ComanipError`
while building or starting it, e.g. a start pose the build cannot reach or start measurements
the controller's reset refuses): a property of the run, cached like any other status."""

# Metrics that are not scalar measures of the run (kept elsewhere in the row, or not at all).
_NOT_METRICS = ("status", "success", "message", "wall_time_s", "controller", "scenario", "events")

# The exact types flatten_metrics keeps as they are (subclasses are checked the slow way).
_LEAF_TYPES = frozenset({float, int, bool, str, type(None)})

# How many times Dask may resubmit a task that failed in its machinery (a worker lost is
# rescheduled by the scheduler on its own, up to distributed.scheduler.allowed-failures times).
TASK_RETRIES = 2


def require(dask: bool) -> None:
    """Refuse a study when its dependencies are missing (the ``study`` extra).

    Raises
    ------
    ConfigError
        Naming what is missing and ``pip install 'comanip[study]'``.
    """
    import importlib.util

    needed = ["pyarrow"] + (["dask", "distributed"] if dask else [])
    missing = [m for m in needed if importlib.util.find_spec(m) is None]
    if missing:
        raise ConfigError(
            f"comanip sweep needs {', '.join(missing)}: install the study extra with "
            "pip install 'comanip[study]'"
        )


def flatten_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The scalar metrics of a run as ``{dotted.name: value}``: nested tables joined with
    ``.``, arrays indexed (``peak_abs_torque[0][2]``), the events counted (``n_events``)."""
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        # The metrics are mostly plain numbers: those first (an isinstance check against the
        # Mapping ABC costs more than the rest of a leaf's handling).
        if type(value) in _LEAF_TYPES:
            out[prefix] = value
        elif isinstance(value, Mapping):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        elif isinstance(value, list | tuple):
            for k, v in enumerate(value):
                walk(f"{prefix}[{k}]", v)
        elif value is None or isinstance(value, bool | int | float | str):
            out[prefix] = value

    walk("", {k: v for k, v in metrics.items() if k not in _NOT_METRICS})
    out["n_events"] = len(metrics.get("events") or [])
    return out


_BUILD_CACHE: list[BuildCache] = []


def _build_cache() -> BuildCache:
    """This process's :class:`~comanip.scenario.build.BuildCache` (a worker's lives as long as
    the worker: a study's runs share their robots, payload, start and estimates)."""
    if not _BUILD_CACHE:
        from comanip.scenario.build import BuildCache

        _BUILD_CACHE.append(BuildCache())
    return _BUILD_CACHE[0]


def execute_run(run: Run, stop: StopRequest | None = None) -> dict[str, Any]:
    """Run one resolved scenario and return its row (module docstring). Runs in a worker.

    ``stop`` (serial runs only) is polled by the loop every control step."""
    from comanip.scenario import build, parse_scenario
    from comanip.scenario.run import run_scenario

    wall0 = time.perf_counter()
    row: dict[str, Any] = {"index": run.index, "run_key": run.key, "seed": run.seed}
    row.update({k: v for k, v in run.axes})
    try:
        sc = run.resolved if run.resolved is not None else parse_scenario(run.scenario)
        # run.scenario is the plain form of sc (the expansion's scenario_to_dict of it, or what
        # the worker parsed sc from): the result records it rather than dumping sc again.
        built = build(sc, _build_cache(), plain=run.scenario)
        result = run_scenario(built, stop=stop, progress=False)
        metrics = result.metrics()
        row["controller"] = metrics["controller"]
        row["status"] = metrics["status"]
        row["message"] = metrics["message"]
        row.update(flatten_metrics(metrics))
    except Exception as exc:  # a run's failure is a row, never the study's end
        row["controller"] = str(run.scenario.get("controller", {}).get("name", ""))
        row["status"] = REFUSED_STATUS if isinstance(exc, ComanipError) else ERROR_STATUS
        row["message"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    row["wall_time_s"] = time.perf_counter() - wall0
    return row


class RunCache:
    """The finished rows of a study, in JSON files in one folder (module docstring).

    Each :meth:`put_many` writes one file, ``DIR/<first run key>-<digest of the batch's
    keys>.json``, holding a JSON list of rows, atomically (a temporary file fsynced and renamed
    into place): one write for a batch of rows, not one per run (a synced write costs about as
    much as a short run). A file holding one row (a JSON object, the format before batches) is
    read too. The folder is read once, at the first :meth:`get`; a file that cannot be read
    or parsed, and a row without a run key, are misses (run again).
    """

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self._rows: dict[str, dict[str, Any]] | None = None

    def _index(self) -> dict[str, dict[str, Any]]:
        if self._rows is None:
            rows: dict[str, dict[str, Any]] = {}
            for path in sorted(self.directory.glob("*.json")):
                try:
                    data = json.loads(path.read_text(encoding="utf-8"))
                except (OSError, ValueError):
                    continue
                for row in data if isinstance(data, list) else [data]:
                    if isinstance(row, dict) and isinstance(row.get("run_key"), str):
                        rows[row["run_key"]] = row
            self._rows = rows
        return self._rows

    def get(self, key: str) -> dict[str, Any] | None:
        """A copy of the cached row of ``key``, or None."""
        row = self._index().get(key)
        return None if row is None else dict(row)

    def keys(self) -> set[str]:
        """The run keys in the cache (as the files say now)."""
        self._rows = None
        return set(self._index())

    def put(self, row: Mapping[str, Any]) -> None:
        """Store one row (:meth:`put_many`)."""
        self.put_many([row])

    def put_many(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Store rows in one file, atomically (readers see the whole file or none)."""
        if not rows:
            return
        self.directory.mkdir(parents=True, exist_ok=True)
        keys = [str(row["run_key"]) for row in rows]
        digest = hashlib.sha256("\n".join(keys).encode("ascii")).hexdigest()[:16]
        final = self.directory / f"{keys[0]}-{digest}.json"
        fd, tmp = tempfile.mkstemp(prefix=f".{keys[0][:16]}-", suffix=".tmp", dir=self.directory)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump([dict(r) for r in rows], fh, allow_nan=True, sort_keys=True)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        index = self._index()
        for key, row in zip(keys, rows, strict=True):
            index[key] = dict(row)


FLUSH_INTERVAL_S = 0.5
"""The client writes the rows it holds to the cache with the first row that arrives this long
after its last write, and when the study ends or is interrupted (Ctrl-C, SIGTERM, an
exception): a client killed outright (SIGKILL) loses only rows that arrived within this time of
a write, at most this much wall time of finished work."""


class _RowWriter:
    """New rows buffered and written to the cache in one file (:data:`FLUSH_INTERVAL_S`)."""

    def __init__(self, cache: RunCache) -> None:
        self.cache = cache
        self.pending: list[dict[str, Any]] = []
        self.last = time.monotonic()

    def add(self, row: dict[str, Any]) -> None:
        self.pending.append(row)
        if time.monotonic() - self.last >= FLUSH_INTERVAL_S:
            self.flush()

    def flush(self) -> None:
        rows, self.pending = self.pending, []
        self.cache.put_many(rows)
        self.last = time.monotonic()


@dataclass
class StudyRunStats:
    """What :func:`run_study` did.

    Attributes
    ----------
    n_runs : int
        Runs asked for.
    n_cached : int
        Of them, found in the cache (not run).
    n_executed : int
        Runs executed now (rows that arrived from an executor).
    wall_time_s : float
        Wall time of the execution (not of the cached part).
    backend : str
        ``serial``, ``local:N`` or ``scheduler:ADDRESS``.
    """

    n_runs: int = 0
    n_cached: int = 0
    n_executed: int = 0
    wall_time_s: float = 0.0
    backend: str = "serial"
    rows: list[dict[str, Any]] = field(default_factory=list)


OnRow = Callable[[dict[str, Any], Any], None]
"""Called with every new row and the Dask client (None when serial), after it is handed to the
cache's writer (on disk with the next batch, :data:`FLUSH_INTERVAL_S`, or when the study
ends)."""


def _progress(total: int, initial: int, enabled: bool, stream: TextIO | None) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="run",
        desc="sweep",
        disable=not enabled,
        file=stream,
        dynamic_ncols=True,
    )


def _serial(missing: Sequence[Run]) -> Iterator[dict[str, Any]]:
    from comanip.interrupts import Interrupted, stop_on_signals
    from comanip.sim import StopRequest

    for run in missing:
        # A Ctrl-C / SIGTERM inside a run ends it at a control step; its partial row is not a
        # result: the study stops there, the finished rows kept in the cache.
        with stop_on_signals(StopRequest()) as stop:
            row = execute_run(run, stop)
        if stop.signal is not None or row.get("status") == "interrupted":
            raise Interrupted(stop.signal if stop.signal is not None else 2)
        yield row


QUIET_WORKERS: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""The Dask configuration of the LocalCluster's workers: their event loop's periodic work made
rare. A run is one long call into a compiled kernel that holds the GIL; the worker's
statistical profiler (every 10 ms), its tick (20 ms), system monitor (0.5 s) and memory monitor
(0.1 s) each want the GIL and then hold it while the run waits. With Dask's defaults a worker's
wall time exceeded its task thread's CPU time by 16-39 ms per 12 s reference run (~0.2 s of
CPU), with these by 4-8 ms (bench/bench_study.py --worker-overhead, three sittings). A study
needs none of the profiler's samples; the monitors only report, and 1-5 s is often enough for
the memory limits. Workers of an existing scheduler (``--scheduler``) keep their own
configuration."""


@contextlib.contextmanager
def _client(workers: int, scheduler: str | None) -> Iterator[tuple[Any, str]]:
    import logging

    import distributed

    dist: Any = distributed  # untyped package

    if scheduler is not None:
        try:
            client = dist.Client(scheduler, set_as_default=False, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        try:
            yield client, f"scheduler:{scheduler}"
        finally:
            client.close()
        return
    import dask

    # The worker processes take this configuration from here (the nanny sends it).
    with dask.config.set(QUIET_WORKERS):
        cluster = dist.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            # No dashboard, and the scheduler's HTTP server (health checks) on a free port:
            # without an address it tries 8787 first and warns when another study has it.
            dashboard_address=":0",
            scheduler_kwargs={"dashboard": False},
            silence_logs=logging.ERROR,
        )
    try:
        client = dist.Client(cluster, set_as_default=False)
        try:
            yield client, f"local:{workers}"
        finally:
            client.close()
    finally:
        cluster.close()


def execute_batch(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """:func:`execute_run` of each run in turn (one Dask task for several short runs)."""
    return [execute_run(run) for run in runs]


MAX_BATCH = 16
"""Most runs in one Dask task."""


def batch_size(n_runs: int, n_workers: int) -> int:
    """Runs per Dask task: about 8 tasks per worker at least (the last ones balance the load),
    at most :data:`MAX_BATCH` runs each (a task's scheduling costs about 10-20 ms of the
    client's, the scheduler's and the worker's time on this machine, as much as a short run; a
    12 s run of the fused loop, 0.1-1.5 s; a run that diverges early, a few ms)."""
    return max(1, min(MAX_BATCH, n_runs // (8 * max(1, n_workers))))


def batches_of(runs: Sequence[Run], size: int) -> list[tuple[Run, ...]]:
    """``runs`` in tasks of at most ``size`` runs, strided: task ``j`` holds runs ``j``,
    ``j + n``, ``j + 2n``, ... of the ``n`` tasks, so that every task mixes the controllers
    and grid points (neighbours in the expansion cost alike: a block of diverging runs takes
    milliseconds, a block of completed ones seconds) and the tasks cost about the same."""
    n = max(1, math.ceil(len(runs) / max(1, size)))
    return [tuple(runs[j::n]) for j in range(n) if runs[j::n]]


def _dask(missing: Sequence[Run], client: Any) -> Iterator[dict[str, Any]]:
    import distributed

    as_completed: Any = distributed.as_completed

    workers = len(client.scheduler_info().get("workers", {})) or 1
    size = batch_size(len(missing), workers)
    # The workers parse the plain scenarios (Run.resolved stays with the client).
    sent = [run.without_resolved() for run in missing]
    batches = batches_of(sent, size)
    futures = {
        client.submit(
            execute_batch,
            batch,
            key=f"comanip-runs-{batch[0].key}-{len(batch)}",
            pure=False,
            retries=TASK_RETRIES,
        ): batch
        for batch in batches
    }
    try:
        for future in as_completed(list(futures), loop=client.loop):
            try:
                rows = future.result()
            except Exception as exc:
                # The task itself failed (its workers died allowed-failures times: KilledWorker;
                # the rows could not be sent back): error rows, not cached, tried again later.
                rows = [_error_row(run, exc) for run in futures[future]]
            yield from rows
    finally:
        for f in futures:
            f.release()


def _error_row(run: Run, exc: BaseException) -> dict[str, Any]:
    row: dict[str, Any] = {"index": run.index, "run_key": run.key, "seed": run.seed}
    row.update({k: v for k, v in run.axes})
    row["status"] = ERROR_STATUS
    row["message"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    return row


def run_study(
    runs: Sequence[Run],
    cache: RunCache,
    *,
    workers: int = 0,
    scheduler: str | None = None,
    progress: bool = False,
    progress_file: TextIO | None = None,
    on_row: OnRow | None = None,
) -> StudyRunStats:
    """Run what is missing of ``runs`` and return every row, in index order.

    Parameters
    ----------
    runs : sequence of Run
    cache : RunCache
        Rows found there are not run again; new rows are stored there in batches
        (:data:`FLUSH_INTERVAL_S`), and every row not yet stored when the study ends or is
        interrupted.
    workers : int
        0: serially in this process, no Dask; N > 0: a LocalCluster of N worker processes.
    scheduler : str, optional
        The address of an existing Dask scheduler (``workers`` is then not used).
    progress, progress_file
        A tqdm bar over completed runs.
    on_row : callable, optional
        Called with every new row (and the Dask client) after it is handed to the cache.

    Returns
    -------
    StudyRunStats
        With ``rows`` sorted by ``index``; every run has exactly one row.
    """
    stats = StudyRunStats(n_runs=len(runs))
    rows: dict[int, dict[str, Any]] = {}
    missing: list[Run] = []
    for run in runs:
        row = cache.get(run.key)
        if row is not None:
            # The same computation under another index (an extended study): relabel it.
            row.update(index=run.index, seed=run.seed, **{k: v for k, v in run.axes})
            rows[run.index] = row
        else:
            missing.append(run)
    stats.n_cached = len(rows)
    by_key = {run.key: run for run in missing}
    bar = _progress(len(runs), len(rows), progress, progress_file)
    writer = _RowWriter(cache)
    wall0 = time.perf_counter()
    try:
        with contextlib.ExitStack() as stack:
            client = None
            if missing and (workers > 0 or scheduler is not None):
                client, stats.backend = stack.enter_context(_client(workers, scheduler))
                stream: Iterator[dict[str, Any]] = _dask(missing, client)
            else:
                stream = _serial(missing)
            for row in stream:
                run = by_key[str(row["run_key"])]
                if run.index in rows:  # cannot happen: one future per run; never twice
                    continue
                if row["status"] != ERROR_STATUS:
                    writer.add(row)
                rows[run.index] = row
                stats.n_executed += 1
                bar.update(1)
                if on_row is not None:
                    on_row(row, client)
    finally:
        # Also when interrupted: every finished row is in the cache.
        writer.flush()
        stats.wall_time_s = time.perf_counter() - wall0
        bar.close()
    stats.rows = [rows[i] for i in sorted(rows)]
    return stats


def finite(x: Any) -> bool:
    """Whether ``x`` is a finite number."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
