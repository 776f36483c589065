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
