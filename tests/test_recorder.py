"""The recorder's chunks: uninitialised memory never leaks into a series (every entry is its
value or NaN), whether a series is one chunk (handed out by pop without a copy) or many."""

from __future__ import annotations

import numpy as np
import pytest

from comanip.recorder import Recorder


@pytest.mark.parametrize("chunk_rows", [3, 64])
def test_unwritten_entries_are_nan_in_one_chunk_and_in_many(chunk_rows: int) -> None:
    rec = Recorder(chunk_rows=chunk_rows)
    x = np.arange(20.0).reshape(10, 2)
    rec.put_rows(0, "x", x[:4])
    rec.put_rows(4, "x", x[4:])
    rec.put_rows(5, "late", np.ones((3, 2)))  # a series first seen at row 5, then stopped
    for row in range(10):
        rec.put(row, "single", float(row) if row % 2 else np.nan)
        if row >= 7:
            rec.put(row, "from7", [row, row])
        rec.close_row(row)
    rec.put(10, "x", [1.0, 1.0])  # a failure sample's state columns: row 10, only x
    rec.close_row(10)
    got = {name: rec.pop(name, (2,)) for name in ("x", "late", "from7")}
    np.testing.assert_array_equal(got["x"][:10], x)
    np.testing.assert_array_equal(got["x"][10], [1.0, 1.0])
    late = got["late"]
    assert late.shape == (11, 2)
    assert np.all(np.isnan(late[:5])) and np.all(late[5:8] == 1.0) and np.all(np.isnan(late[8:]))
    assert np.all(np.isnan(got["from7"][:7])) and np.all(np.isnan(got["from7"][10]))
    np.testing.assert_array_equal(got["from7"][7:10, 0], [7.0, 8.0, 9.0])
    single = rec.get("single", ())
    odd = np.arange(1, 10, 2)
    np.testing.assert_array_equal(single[odd], odd.astype(float))
    assert np.all(np.isnan(single[::2]))  # row 10 never written, rows 0, 2, .. NaN written
    assert rec.pop("never", (3,)).shape == (11, 3)


def test_a_popped_single_chunk_is_not_changed_by_later_writes_of_other_series() -> None:
    rec = Recorder(chunk_rows=8)
    rec.put_rows(0, "a", np.arange(4.0))
    rec.close_row(3)
    a = rec.pop("a", ())
    rec.put_rows(0, "a", -np.ones(6))  # a new series of that name: its own chunks
    np.testing.assert_array_equal(a, np.arange(4.0))
    assert "a" in rec


def test_lent_storage_is_written_in_place_and_handed_out_as_a_view() -> None:
    """A series given storage (the compiled loop's packed output, a column block of a larger
    array) keeps its rows there: rows written in place are only marked, rows put by the
    Python loop go into the same block, skipped rows and rows past the last marked one are
    NaN (stale numbers written there by the writer never show), the popped series is a view
    of the block, and a series that is never written does not exist."""
    rows = 8
    rec = Recorder(chunk_rows=rows)
    block = np.full((rows, 5), 7.0)  # stale numbers everywhere
    rec.provide("a", block[:, 0:2])
    rec.provide("b", block[:, 2])
    rec.provide("unused", block[:, 3:5])
    assert "a" not in rec
    block[0:3, 0:3] = np.arange(9.0).reshape(3, 3)  # the writer's rows 0..2
    rec.wrote_rows(0, "a", 3)
    rec.wrote_rows(0, "b", 3)
    rec.close_row(2)
    rec.put(3, "a", [-1.0, -2.0])  # a Python step's row, only of "a"
    rec.close_row(3)
    block[4:6, 0:3] = 100.0  # the writer's rows 4, 5; only row 5 marked for "b"
    rec.wrote_rows(4, "a", 2)
    rec.wrote_rows(5, "b", 1)
    rec.close_row(6)  # row 6: a stopping sample that wrote neither
    assert "a" in rec and "b" in rec and "unused" not in rec
    a = rec.pop("a", (2,))
    b = rec.pop("b", ())
    assert a.shape == (7, 2) and b.shape == (7,)
    np.testing.assert_array_equal(a[:3], [[0.0, 1.0], [3.0, 4.0], [6.0, 7.0]])
    np.testing.assert_array_equal(a[3], [-1.0, -2.0])
    np.testing.assert_array_equal(a[4:6], 100.0)
    assert np.all(np.isnan(a[6]))
    np.testing.assert_array_equal(b[:3], [2.0, 5.0, 8.0])
    assert np.all(np.isnan(b[3:5])) and b[5] == 100.0 and np.isnan(b[6])
    assert np.shares_memory(a, block) and np.shares_memory(b, block)
    assert np.all(np.isnan(rec.pop("unused", (2,))))  # never written: NaN, not the block


def test_lent_storage_refusals() -> None:
    rec = Recorder(chunk_rows=4)
    with pytest.raises(ValueError, match="4 rows"):
        rec.provide("x", np.zeros((3, 2)))
    rec.put(0, "y", 1.0)
    with pytest.raises(ValueError, match="already recorded"):
        rec.provide("y", np.zeros(4))
    with pytest.raises(ValueError, match="no provided storage"):
        rec.wrote_rows(0, "z", 1)
    rec.provide("w", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="beyond"):
        rec.wrote_rows(3, "w", 2)
    rec.provide("v", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="has shape"):
        rec.put(0, "v", [1.0, 2.0, 3.0])
