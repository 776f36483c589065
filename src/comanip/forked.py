"""Work done by processes forked from this one once its data is in memory: the figures of a run
(:class:`comanip.plots.FigureDrawing`) and of a study (:func:`comanip.study.figures.plot_study`).

:class:`ForkedMap` computes ``fn(shared, item)`` for every item. With more than one job the
items go to worker processes forked from this one (the ``fork`` start method): the workers
inherit ``shared`` -- a run's result, a study's table -- and every module already imported
(matplotlib), copy-on-write, so nothing is pickled but the items and the results and no worker
imports or reads anything. With one job, one item, or where ``fork`` is not available, the
items are computed here, on demand, by the same ``fn``: the results are the same whatever the
number of jobs.
"""

from __future__ import annotations

import multiprocessing
import signal
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Generic, TypeVar

__all__ = ["ForkedMap"]

Item = TypeVar("Item")
Out = TypeVar("Out")

# What the workers of the pool being started compute from: set just before the fork,
# inherited by the workers, never pickled; cleared in this process right after.
_SHARED: Any = None


def _worker_init() -> None:
    # Ctrl-C goes to the whole process group: the parent handles it (and ends the pool); a
    # worker neither prints a traceback nor outlives it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _call(fn: Callable[[Any, Any], Any], item: Any) -> Any:
    """A worker's task: ``fn`` on the inherited data."""
    return fn(_SHARED, item)


class ForkedMap(Generic[Item, Out]):
    """``fn(shared, item)`` for each of ``items``, started at construction (module docstring).

    Parameters
    ----------
    fn : callable
        A module-level function (or a ``functools.partial`` of one): it is sent to the workers.
    shared
        The data every call reads; inherited by forked workers.
    items : sequence
    jobs : int
        Worker processes at most (one per item at most); 1 computes here.
    first : sequence of int, optional
        Indices of the items to start first (e.g. the slowest): the order of submission, not
        of the results.
    """

    def __init__(
        self,
        fn: Callable[[Any, Item], Out],
        shared: Any,
        items: Sequence[Item],
        jobs: int,
        first: Sequence[int] = (),
    ) -> None:
        global _SHARED
        self._fn = fn
        self._shared = shared
        self._items = list(items)
        self._pool: ProcessPoolExecutor | None = None
        self._pending: dict[int, Future[Out]] = {}
        workers = min(jobs, len(self._items))
        self._forked = workers > 1 and "fork" in multiprocessing.get_all_start_methods()
        if not self._forked:
            return
        order = list(dict.fromkeys([*first, *range(len(self._items))]))
        _SHARED = shared
        try:
            # With "fork" the pool forks all its workers at the first submit, before it starts
            # its manager thread: no thread of the pool is copied half-way. The other threads
            # of this process are idle when this runs: OpenBLAS's workers (which have fork
            # handlers), a finished progress bar's monitor, after a Dask study distributed's
            # offload thread; a worker uses none of them, so Python >= 3.12's warning about
            # threads at a fork does not apply.
            with warnings.catch_warnings():
                warnings.filterwarnings(
                    "ignore", r".*fork\(\) may lead to deadlocks", DeprecationWarning
                )
                self._pool = ProcessPoolExecutor(
                    workers,
                    mp_context=multiprocessing.get_context("fork"),
                    initializer=_worker_init,
                )
                self._pending = {k: self._pool.submit(_call, fn, self._items[k]) for k in order}
        except BaseException:
            self.cancel()
            raise
        finally:
            _SHARED = None  # the workers have their copy; this process needs none

    def result(self, k: int) -> Out:
        """The result of item ``k`` (waits for its worker; computed here without workers).

        Raises
        ------
        concurrent.futures.CancelledError
            If the workers were stopped (:meth:`cancel`) before item ``k`` was computed.
        """
        if not self._forked:
            return self._fn(self._shared, self._items[k])
        return self._pending[k].result()

    def results(self) -> list[Out]:
        """Every result, in the order of the items; the workers are stopped after (also on an
        error)."""
        try:
            return [self.result(k) for k in range(len(self._items))]
        finally:
            self.cancel()

    def cancel(self) -> None:
        """Stop the workers: items not started are dropped, those being computed finished and
        dropped. Idempotent."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
