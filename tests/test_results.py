"""Results: metrics on synthetic series (hand-computed), files, atomic writes, figures."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comanip.errors import ResultError
from comanip.plots import FIGURES, plot_comparison, plot_result
from comanip.results import (
    FILES,
    SimResult,
    axis_metrics,
    compute_metrics,
    format_metric_table,
    load_result,
    save_result,
    tracking_error,
)


def _synthetic(n: int = 21, seed: int = 0, **overrides: Any) -> SimResult:
    """A two-robot result with simple, known series (t = 0, 0.5, ..., 10)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.5 * (n - 1), n)
    X_d = np.column_stack([np.ones(n), 1.0 + 0.1 * t, np.ones(n), np.zeros(n)])
    err = np.column_stack([1e-4 * np.ones(n), -2e-4 * np.ones(n), t * 1e-5, np.zeros(n)])
    X_o = X_d - err
    tau = tuple(rng.normal(size=(n, 4)) for _ in range(2))
    f = rng.normal(size=(n, 2, 4))
    fields: dict[str, Any] = {
        "t": t,
        "X_d": X_d,
        "V_d": np.zeros((n, 4)),
        "X_o": X_o,
        "V_o": np.zeros((n, 4)),
        "error": tracking_error(X_d, X_o),
        "q": tuple(rng.normal(size=(n, 5)) for _ in range(2)),
        "zeta": tuple(rng.normal(size=(n, 4)) for _ in range(2)),
        "tau": tau,
        "grasp_wrenches": f,
        "internal_wrenches": 0.5 * f,
        "grasp_residual": rng.normal(scale=1e-12, size=(n, 2, 4)),
        "theta_hat_object": np.tile(np.linspace(0.0, 1.2, 13), (n, 1)),
        "theta_hat_bodies": tuple(rng.normal(size=(n, 3, 13)) for _ in range(2)),
        "success": True,
        "message": "completed",
        "wall_time_s": 1.25,
        "controller": "paper",
        "robot_names": ("robot1", "robot2"),
        "scenario": {"scenario": {"name": "synthetic"}},
        "extras": {
            "theta_lower_object": np.zeros(13),
            "theta_upper_object": np.full(13, 1.0),
            "V_o_r": rng.normal(size=(n, 4)),
        },
        "meta": {"seed": seed},
    }
    fields.update(overrides)
    return SimResult(**fields)


# --------------------------------------------------------------------------- metrics
def test_axis_metrics_hand_computed() -> None:
    t = np.arange(0.0, 10.5, 0.5)  # 21 samples, the final 2 s are t = 8.0 .. 10.0 (5 samples)
    e = np.where(t >= 8.0, 2.0, 1.0)
    e[3] = -4.0
    m = axis_metrics(t, e)
    expected_rms = math.sqrt((15 * 1.0 + 16.0 + 5 * 4.0) / 21)
    assert m["rms"] == pytest.approx(expected_rms, rel=1e-15)
    assert m["max_abs"] == 4.0
    assert m["final_abs"] == 2.0
    assert m["rms_last_2s"] == pytest.approx(2.0, rel=1e-15)


def test_axis_metrics_short_run_and_non_finite() -> None:
    t = np.array([0.0, 0.1, 0.2])
    m = axis_metrics(t, np.array([3.0, -4.0, np.nan]))
    # The non-finite failure sample is left out of the reductions; |e| at the end is unknown.
    assert m["rms"] == pytest.approx(math.sqrt(12.5))
    assert m["max_abs"] == 4.0
    assert m["final_abs"] is None
    assert m["rms_last_2s"] == m["rms"]  # shorter than 2 s: the whole run
    assert axis_metrics(np.array([]), np.array([]))["rms"] is None


@pytest.mark.parametrize("n", [0, 1, 7, 300, 9001])
def test_the_metrics_of_all_columns_at_once_are_axis_metrics_to_the_last_bit(n: int) -> None:
    """compute_metrics takes every error axis and torque at once (results._rows_metrics,
    results._column_peaks): the same floats as axis_metrics and _max_abs column by column, for
    finite series, a failed run's non-finite end, and scattered or whole-column NaN and inf."""
    from comanip.results import _column_peaks, _max_abs, _rows_metrics

    rng = np.random.default_rng(n)
    t = 0.001 * np.arange(n)
    base = rng.standard_normal((n, 5)) * np.array([1e-6, 1e-3, 1.0, 1e3, 1e150])
    cases = [base.copy() for _ in range(5)]
    if n:
        cases[1][2 * n // 3 :] = np.nan  # a diverged run: every column ends non-finite
        cases[2][n // 2 :, 1] = np.inf  # one column ends non-finite
        cases[3][rng.integers(0, n, 4), rng.integers(0, 5, 4)] = np.nan
        cases[4][:, 0] = np.nan  # a column without any finite sample
    for e in cases:
        got = _rows_metrics(t, e.T, 2.0)
        peaks = _column_peaks(e)
        for j in range(e.shape[1]):
            assert got[j] == axis_metrics(t, e[:, j], 2.0)
            ref = _max_abs(e[:, j])
            assert peaks[j] == (ref if math.isfinite(ref) else None)


def test_tracking_error_wraps_yaw() -> None:
    X_d = np.array([[0.0, 0.0, 0.0, np.pi - 0.01]])
    X_o = np.array([[0.0, 0.0, 0.0, -np.pi + 0.01]])
    np.testing.assert_allclose(tracking_error(X_d, X_o)[0, 3], -0.02, atol=1e-15)


def test_tracking_error_6dof_is_the_rotation_vector() -> None:
    from comanip.spatial import axis_angle

    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    Ro = axis_angle([0.0, 0.0, 1.0], 0.3)
    Rd = axis_angle(axis, 0.2) @ Ro
    X_d = np.concatenate([[1.0, 2.0, 3.0], Rd.ravel()])[None]
    X_o = np.concatenate([[0.5, 2.0, 3.5], Ro.ravel()])[None]
    e = tracking_error(X_d, X_o, 6)[0]
    np.testing.assert_allclose(e[:3], [0.5, 0.0, -0.5])
    np.testing.assert_allclose(e[3:], 0.2 * axis, atol=1e-14)


def test_compute_metrics_on_a_synthetic_result() -> None:
    r = _synthetic()
    m = compute_metrics(r)
    assert m["success"] is True and m["message"] == "completed" and m["wall_time_s"] == 1.25
    assert set(m["error"]) == {"x", "y", "z", "beta", "position"}
    assert m["error"]["x"]["rms"] == pytest.approx(1e-4)
    assert m["error"]["y"]["max_abs"] == pytest.approx(2e-4)
    assert m["error"]["z"]["final_abs"] == pytest.approx(1e-4)
    pos = np.sqrt(1e-8 + 4e-8 + (r.t * 1e-5) ** 2)
    assert m["error"]["position"]["rms"] == pytest.approx(float(np.sqrt(np.mean(pos**2))))
    assert m["error"]["position"]["rms_last_2s"] == pytest.approx(
        float(np.sqrt(np.mean(pos[r.t >= 8.0] ** 2)))
    )
    expected_tau = [np.max(np.abs(tau), axis=0).tolist() for tau in r.tau]
    assert m["peak_abs_torque"] == expected_tau
    n = r.n_samples
    assert m["peak_internal_wrench_norm"] == pytest.approx(
        float(np.max(np.linalg.norm(r.internal_wrenches.reshape(n, -1), axis=1)))
    )
    assert m["max_grasp_residual"] == float(np.max(np.abs(r.grasp_residual)))
    # θ̂_o = linspace(0, 1.2, 13) against bounds [0, 1]: 0 is at the lower bound and the three
    # entries 1.0, 1.1, 1.2 are at or beyond the upper one; the bodies have no bounds here.
    assert m["theta_hat"]["at_bounds"] == 4
    assert m["theta_hat"]["n_parameters"] == 13 * 7
    assert m["final_time"] == 10.0 and m["n_samples"] == 21
    assert m["controller"] == "paper" and m["scenario"] == "synthetic"


def test_metric_table_has_one_row_per_run() -> None:
    ok = compute_metrics(_synthetic())
    bad = compute_metrics(_synthetic(success=False, message="diverged"))
    table = format_metric_table([("paper", ok), ("fixed", bad)])
    lines = table.splitlines()
    assert len(lines) == 4
    assert lines[0].split()[0] == "controller"
    assert lines[2].startswith("paper") and lines[2].rstrip().endswith("ok")
    assert lines[3].startswith("fixed") and lines[3].rstrip().endswith("FAILED")
    assert "1.000e-04" in lines[2]  # rms x


# --------------------------------------------------------------------------- files
def _strict_json(path: Path) -> Any:
    def refuse(name: str) -> None:
        raise AssertionError(f"{path.name} holds the non-JSON constant {name}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    r = _synthetic()
    out = save_result(r, tmp_path / "res")
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    back = load_result(out)
    for name in (
        "t",
        "X_d",
        "V_d",
        "X_o",
        "V_o",
        "error",
        "grasp_wrenches",
        "internal_wrenches",
        "grasp_residual",
        "theta_hat_object",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    for name in ("q", "zeta", "tau", "theta_hat_bodies"):
        for a, b in zip(getattr(back, name), getattr(r, name), strict=True):
            np.testing.assert_array_equal(a, b)
    assert set(back.extras) == set(r.extras)
    for key, value in r.extras.items():
        np.testing.assert_array_equal(back.extras[key], value)
    assert (back.success, back.message, back.controller) == (True, "completed", "paper")
    assert back.robot_names == ("robot1", "robot2")
    assert back.scenario == r.scenario
    assert back.meta["seed"] == 0
    assert compute_metrics(back) == compute_metrics(r)
    meta = _strict_json(out / "meta.json")
    assert set(meta["versions"]) >= {"comanip", "numpy", "pinocchio", "python"}


def test_metrics_json_is_strict_json_with_nulls(tmp_path: Path) -> None:
    r = _synthetic()
    e = r.error.copy()
    e[-1] = np.nan
    out = save_result(r.__class__(**{**r.__dict__, "error": e}), tmp_path / "nan")
    m = _strict_json(out / "metrics.json")
    assert m["error"]["x"]["final_abs"] is None
    assert m["error"]["x"]["rms"] == pytest.approx(1e-4)
    for key in (
        "success",
        "message",
        "wall_time_s",
        "error",
        "peak_abs_torque",
        "peak_internal_wrench_norm",
        "max_grasp_residual",
        "theta_hat",
    ):
        assert key in m
    assert set(m["error"]["position"]) == {"rms", "max_abs", "final_abs", "rms_last_2s"}
    assert isinstance(m["theta_hat"]["at_bounds"], int)


def test_csv_has_a_header_and_every_sample(tmp_path: Path) -> None:
    r = _synthetic()
    out = save_result(r, tmp_path / "csv")
    with (out / "timeseries.csv").open(encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[:5] == ["t", "x_d", "y_d", "z_d", "beta_d"]
    assert "e_z" in header and "robot2.tau_2" in header
    assert len(rows) == r.n_samples + 1
    col = header.index("robot1.tau_L")
    assert [float(row[col]) for row in rows[1:]] == r.tau[0][:, 1].tolist()
    assert [float(row[header.index("e_y")]) for row in rows[1:]] == r.error[:, 1].tolist()


def test_writes_are_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = save_result(_synthetic(seed=1), tmp_path / "atomic")
    before = (out / "metrics.json").read_bytes()

    def broken_replace(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="No space left"):
        save_result(_synthetic(seed=2, wall_time_s=9.0), out)
    # The earlier files are intact and no temporary file or staging folder is left behind.
    assert (out / "metrics.json").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atomic"]


def test_a_save_replaces_an_earlier_result_as_a_whole(tmp_path: Path) -> None:
    out = save_result(_synthetic(seed=1), tmp_path / "again")
    (out / "figures").mkdir()
    (out / "figures" / "stale.png").write_bytes(b"old figure")
    (out / "notes.txt").write_text("from the first run")
    save_result(_synthetic(seed=2, wall_time_s=9.0), out)
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    assert load_result(out).wall_time_s == 9.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again"]
    assert (out.stat().st_mode & 0o777) == 0o777 & ~_umask()


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


def test_load_result_refuses_a_directory_without_a_result(tmp_path: Path) -> None:
    with pytest.raises(ResultError, match=r"missing result\.npz"):
        load_result(tmp_path)


# --------------------------------------------------------------------------- figures
def test_plot_result_writes_every_figure(tmp_path: Path) -> None:
    r = _synthetic()
    paths = plot_result(r, tmp_path, formats=("png",))
    assert len(paths) == len(FIGURES)
    for p in paths:
        assert p.parent == tmp_path / "figures"
        assert p.stat().st_size > 1000
        assert p.read_bytes().startswith(b"\x89PNG")
    (pdf,) = plot_result(r, tmp_path, formats=("pdf",), names=["fig3_path"])
    assert pdf.name == "fig3_path.pdf" and pdf.read_bytes().startswith(b"%PDF")


def test_plot_result_in_worker_processes_writes_the_same_files(tmp_path: Path) -> None:
    """Drawing in 2 worker processes (forked with the result in memory) gives byte-identical
    files to drawing here, in figure order; PNG is the default format; a bad ``jobs`` or name
    is refused."""
    r = _synthetic()
    save_result(r, tmp_path / "r")
    here = plot_result(r, tmp_path / "here", names=["fig4_tracking", "errors_log", "torques"])
    there = plot_result(r, tmp_path / "r", names=["fig4_tracking", "errors_log", "torques"], jobs=2)
    assert [p.name for p in there] == [p.name for p in here]
    assert [p.name for p in here] == ["fig4_tracking.png", "errors_log.png", "torques.png"]
    for a, b in zip(here, there, strict=True):
        assert a.read_bytes() == b.read_bytes()
    with pytest.raises(ValueError, match="jobs"):
        plot_result(r, tmp_path / "r", jobs=0)
    with pytest.raises(ValueError, match="unknown figure 'nope'"):
        plot_result(r, tmp_path / "r", names=["nope"])


def test_plot_comparison_and_empty_result(tmp_path: Path) -> None:
    runs = {"paper": _synthetic(seed=1), "fixed": _synthetic(seed=2, success=False)}
    paths = plot_comparison(runs, tmp_path, formats=("png",))
    assert [p.name for p in paths] == ["compare_errors.png"]
    empty = _synthetic(n=0)
    assert plot_result(empty, tmp_path / "empty") == []


def test_saved_files_get_the_ordinary_file_mode(tmp_path: Path) -> None:
    """Atomic writes go through mkstemp (mode 0600); the saved file must have the mode a plain
    open() would give (0666 less the umask), so others can read shared results."""
    from comanip.results import _atomic_write, default_file_mode

    target = tmp_path / "x.json"
    _atomic_write(target, lambda fh: fh.write(b"{}"))
    assert target.read_bytes() == b"{}"
    assert (target.stat().st_mode & 0o777) == default_file_mode()
    old = os.umask(0o022)
    try:
        assert default_file_mode() == 0o644
    finally:
        os.umask(old)
