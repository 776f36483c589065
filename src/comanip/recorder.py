"""Recording of a run's series, in memory that grows with the run.

A :class:`Recorder` keeps named arrays of samples in fixed-size chunks allocated as the run
reaches them, so that nothing proportional to the scenario's duration is reserved before the
first step (a 600 s scenario starts like a 1 s one) and a run that stops early (divergence,
singularity, Ctrl-C) holds exactly the prefix it recorded. Unfilled entries of a row (a name first
seen at a later row, or the command columns of a failure sample) are NaN, never stale numbers.

A writer that produces many rows at once in its own arrays (the compiled loop,
:mod:`comanip.fused_loop`) can lend the recorder a series' storage (:meth:`Recorder.provide`:
one chunk, e.g. a column block of the writer's packed output) and then only say which rows it
wrote there (:meth:`Recorder.wrote_rows`): those rows are never copied, and the series taken
from the recorder is a view of that storage.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Recorder"]

FloatArray = NDArray[np.float64]

CHUNK_ROWS = 1024
"""Default rows per chunk: about 1.5 KB × 1024 of memory per chunk of every series for the
reference scenario, and few enough chunks that the final concatenation is cheap. A chunk is
allocated uninitialised (the memory is committed as rows are written), so
:func:`comanip.sim.simulate` asks for chunks as long as a run's record (up to a cap): a run's
series are then single chunks, handed out by :meth:`Recorder.pop` without a copy."""


class _Series:
    """One named series: a list of (chunk_rows, *shape) chunks; rows below ``filled`` hold
    their value or NaN, the rest is uninitialised memory (NaN is written into a gap only when
    a later row is written or the series is taken, so each entry is written once)."""

    __slots__ = ("chunks", "filled", "shape")

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = shape
        self.chunks: list[FloatArray] = []
        self.filled = 0

    def _reach(self, end: int, chunk_rows: int) -> None:
        """Chunks up to row ``end`` (excluded) exist and rows below ``end`` are defined (NaN
        where nothing was written)."""
        while len(self.chunks) * chunk_rows < end:
            self.chunks.append(np.empty((chunk_rows, *self.shape)))
        while self.filled < end:
            c, r = divmod(self.filled, chunk_rows)
            n = min(chunk_rows - r, end - self.filled)
            self.chunks[c][r : r + n] = np.nan
            self.filled += n

    def put(self, row: int, value: FloatArray, chunk_rows: int) -> None:
        self._reach(row, chunk_rows)
        c, r = divmod(row, chunk_rows)
        if c >= len(self.chunks):
            self.chunks.append(np.empty((chunk_rows, *self.shape)))
        self.chunks[c][r] = value
        self.filled = max(self.filled, row + 1)

    def wrote_rows(self, row: int, n: int, chunk_rows: int) -> None:
        """Rows ``row .. row + n - 1`` were written into the (provided) chunk in place."""
        self._reach(row, chunk_rows)
        if (row + n - 1) // chunk_rows >= len(self.chunks):
            raise ValueError(
                f"rows up to {row + n - 1} written in place, beyond the series' storage "
                f"({len(self.chunks) * chunk_rows} rows)"
            )
        self.filled = max(self.filled, row + n)

    def put_rows(self, row: int, values: FloatArray, chunk_rows: int) -> None:
        self._reach(row, chunk_rows)
        done = 0
        while done < len(values):
            chunk, r = divmod(row + done, chunk_rows)
            if chunk >= len(self.chunks):
                self.chunks.append(np.empty((chunk_rows, *self.shape)))
            n = min(chunk_rows - r, len(values) - done)
            self.chunks[chunk][r : r + n] = values[done : done + n]
            done += n
        self.filled = max(self.filled, row + len(values))

    def take(self, rows: int, chunk_rows: int, *, view: bool = False) -> FloatArray:
        """The first ``rows`` rows: a copy, or (``view``, one chunk) a view into the chunk."""
        self._reach(rows, chunk_rows)
        if view and len(self.chunks) == 1:
            return self.chunks[0][:rows]
        out = np.empty((rows, *self.shape))
        for c, chunk in enumerate(self.chunks):
            lo = c * chunk_rows
            if lo >= rows:
                break
            n = min(chunk_rows, rows - lo)
            out[lo : lo + n] = chunk[:n]
        return out


class Recorder:
    """Named series of samples; rows are filled in increasing order, a row at a time.

    Parameters
    ----------
    chunk_rows : int
        Rows per allocated chunk (default :data:`CHUNK_ROWS`).
    """

    def __init__(self, chunk_rows: int = CHUNK_ROWS) -> None:
        if chunk_rows < 1:
            raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
        self.chunk_rows = chunk_rows
        self._series: dict[str, _Series] = {}
        self._provided: dict[str, FloatArray] = {}
        self.rows = 0
        """Number of complete rows (those :meth:`close_row` was called for)."""

    def __contains__(self, name: str) -> bool:
        return name in self._series

    def provide(self, name: str, storage: FloatArray) -> None:
        """Lend series ``name`` its storage: one chunk of shape ``(chunk_rows, *shape)``,
        possibly a strided view into the caller's array (module docstring). The series still
        comes into being at its first value (:meth:`put`, :meth:`put_rows`,
        :meth:`wrote_rows`); from then on its rows live in ``storage``.

        Raises
        ------
        ValueError
            If ``storage`` does not hold ``chunk_rows`` rows, or ``name`` is already recorded.
        """
        if storage.dtype != np.float64 or storage.ndim < 1 or storage.shape[0] != self.chunk_rows:
            raise ValueError(
                f"storage of {name!r} must be float64 with {self.chunk_rows} rows, got "
                f"{storage.dtype} {storage.shape}"
            )
        if name in self._series:
            raise ValueError(f"series {name!r} is already recorded: too late to provide it")
        self._provided[name] = storage

    def _series_of(self, name: str, shape: tuple[int, ...]) -> _Series:
        series = self._series.get(name)
        if series is None:
            series = _Series(shape)
            storage = self._provided.pop(name, None)
            if storage is not None:
                if storage.shape[1:] != shape:
                    raise ValueError(
                        f"series {name!r} has shape {shape}, its storage {storage.shape[1:]}"
                    )
                series.chunks.append(storage)
            self._series[name] = series
        return series

    def put(self, row: int, name: str, value: Any) -> None:
        """Set sample ``row`` of series ``name`` (created, NaN-filled, at its first value)."""
        v = np.asarray(value, dtype=float)
        self._series_of(name, v.shape).put(row, v, self.chunk_rows)

    def put_rows(self, row: int, name: str, values: Any) -> None:
        """Set samples ``row, row + 1, ...`` of series ``name`` from the rows of ``values``
        (a block of rows at once: the compiled loop's segments)."""
        v = np.asarray(values, dtype=float)
        self._series_of(name, v.shape[1:]).put_rows(row, v, self.chunk_rows)

    def wrote_rows(self, row: int, name: str, n: int) -> None:
        """Samples ``row .. row + n - 1`` of series ``name`` were written in place into the
        storage :meth:`provide` lent it (nothing is copied; rows skipped before ``row`` become
        NaN as for :meth:`put`).

        Raises
        ------
        ValueError
            If ``name`` was given no storage, or the rows lie beyond it.
        """
        series = self._series.get(name)
        if series is None:
            storage = self._provided.get(name)
            if storage is None:
                raise ValueError(f"series {name!r} has no provided storage to have written to")
            series = self._series_of(name, storage.shape[1:])
        series.wrote_rows(row, n, self.chunk_rows)

    def close_row(self, row: int) -> None:
        """Mark rows up to ``row`` as recorded."""
        self.rows = max(self.rows, row + 1)

    def get(self, name: str, shape: tuple[int, ...]) -> FloatArray:
        """The recorded rows of ``name`` as one array (NaN of ``shape`` if never recorded)."""
        series = self._series.get(name)
        if series is None:
            return np.full((self.rows, *shape), np.nan)
        return series.take(self.rows, self.chunk_rows)

    def pop(self, name: str, shape: tuple[int, ...]) -> FloatArray:
        """:meth:`get`, releasing the series' chunks (assembling a long run's result then needs
        the memory of one series more, not of the whole record twice)."""
        series = self._series.pop(name, None)
        if series is None:
            return np.full((self.rows, *shape), np.nan)
        # the series leaves the recorder: its only chunk can be handed out without a copy
        return series.take(self.rows, self.chunk_rows, view=True)

    @property
    def nbytes(self) -> int:
        """Memory held by the chunks, bytes."""
        return sum(c.nbytes for s in self._series.values() for c in s.chunks)
