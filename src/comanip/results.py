"""Simulation results: the recorded series, the metrics of DESIGN §6, and their files.

A :class:`SimResult` holds one run's time series, sampled at the recording instants ``t_k`` (the
control instants, every ``scenario.record_every``-th one): the desired and actual object pose and
velocity, the tracking error, each robot's q, ζ and applied torques (the saturated command held
over ``[t_k, t_k + T)``), the grasp wrenches at ``t_k`` under that command and their internal
part, the grasp-constraint residual, and the parameter estimates θ̂ of every body.

:func:`save_result` writes a directory::

    result.npz      every array (names: SimResult fields; per-robot arrays get a suffix _i)
    meta.json       resolved scenario, controller, seed, versions, command line, start time
    metrics.json    the metric contract below
    timeseries.csv  t, desired and actual pose, error, every robot's torques (header row)

as a whole: the files are written into a temporary sibling directory that then takes the
directory's place (an earlier result there is replaced entirely, a failed save leaves it as it
was). :func:`check_output_dir` checks before a run that a directory can take a result, and
:func:`safe_folder_name` makes a scenario name a safe folder name. :func:`load_result` reads a
result back, refusing a damaged folder with a one-line :class:`~comanip.errors.ResultError`.

metrics.json (a contract other tools read; more keys may be added, none removed)::

    {"status": str (comanip.status.RunStatus value), "success": bool, "message": str,
     "wall_time_s": float,
     "error": {AXIS: {"rms", "max_abs", "final_abs", "rms_last_2s"}},
        AXIS in x, y, z, beta and position (the Euclidean norm of the x, y, z error); for the
        6-DoF task x, y, z, rx, ry, rz (the world-aligned rotation vector of R_d R_oᵀ), position
        and orientation (the angle of R_dᵀ R_o, rad)
     "peak_abs_torque": [[τ_R, τ_L, τ_1, ...] per robot],
     "peak_internal_wrench_norm": float,     max over t of |internal part of all grasp wrenches|
                                             (f − W⁺ W f, Moore-Penrose W⁺: docs/own_simulator.md)
     "peak_grasp_wrench_norm": float,        max over t of |all grasp wrenches|
     "max_grasp_residual": float,            max over t, grasps and axes of |residual|
     "theta_hat": {"at_bounds": int,         final θ̂ entries at a projection bound
                   "n_parameters": int, "min": float, "max": float},
     "final_time": float, "n_samples": int, "controller": str, "scenario": str,
     "events": [EVENT, ...],                 one entry per applied event (empty without events)
     "wheel_slip": {"lateral_max", "lateral_rms", "longitudinal_max"},   m/s, MuJoCo plant only
     "weld_residual": {"distance_max", "angle_max"}}                     m, rad, MuJoCo plant only

    EVENT = {"kind": str, "time": float, "robot": int | null,
             "detection_time": float | null,    when the controller was told (release/attach)
             "before": {"rms", "max_abs"},       |e_pos| over [0, t_e)
             "after": {"rms", "max_abs", "rms_last_2s"},   |e_pos| over [t_e, end]
             "peak_after": float,                max |e_pos| over [t_e, end]
             "transient_peak": float, "transient_peak_time_s": float,
                                                 max |e_pos| over [t_e, t_e + 1 s], and when
                                                 (seconds after t_e)
             "time_to_1mm_s": float | null,      from t_e until |e_pos| stays below 1 mm to the
                                                 end (0: never reached 1 mm; null: still above)
             "pre_event_level": float | null,    max |e_pos| over the 1 s before t_e
             "recovery_time_s": float | null,    from t_e until |e_pos|, after the transient
                                                 peak, is back under 2 × pre_event_level (0: the
                                                 peak stayed under it; null: never back)
             "vertical_force_before": [f_z per robot],    means over the 0.5 s before t_e
             "vertical_force_after": [f_z per robot],     ... over the last 0.5 s before the next
                                                 event (or the end)
             "vertical_share_before", "vertical_share_after": [f_z,i / Σ f_z],
             "desired_vertical_share_after": [the controller's f_d,z,i / Σ f_d,z],
             "equal_share_deviation_after": float | null}
                                                 max over the attached grasps of
                                                 |f_i − (W⁺ W f)_i| / |(W⁺ W f)_i| (equal-sharing
                                                 W⁺ over the attached grasps) in that window

Errors are ``e = X_d - X_o`` (β wrapped to [-π, π)); ``e_pos`` is its x, y, z part. Non-finite
samples (the failure step of a diverged run) are left out of the reductions; a value that cannot
be computed is ``null``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import errno
import functools
import io
import json
import math
import os
import platform
import re
import shutil
import stat
import sys
import tempfile
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ConfigError, ResultError

__all__ = [
    "AXES",
    "AXES_6D",
    "FILES",
    "SimResult",
    "axis_metrics",
    "check_output_dir",
    "compute_metrics",
    "event_metrics",
    "format_event_table",
    "format_metric_table",
    "load_result",
    "orientation_error",
    "safe_folder_name",
    "save_result",
    "tracking_error",
    "versions",
]

FloatArray = NDArray[np.float64]

AXES = ("x", "y", "z", "beta")
"""Pose axes of the 4-DoF task, in order."""

AXES_6D = ("x", "y", "z", "rx", "ry", "rz")
"""Error axes of the 6-DoF task: position and the world-aligned rotation vector of R_d R_oᵀ."""

FILES = ("result.npz", "meta.json", "metrics.json", "timeseries.csv")
"""Files of a saved result directory."""

FORMAT_VERSION = 1

# An estimate within this (relative to the bound's scale) of a bound counts as at the bound:
# the discrete projection clips exactly, so only rounding separates them.
_BOUND_TOL = 1e-12

# Event metrics: the settling threshold asked for (1 mm); the window before an event that sets
# its "pre-event level" and the window after it that holds its transient (both long against the
# 20 ms detection delay and the ~0.1 s transients, short against the 4-20 s between events and
# the trajectory's own slow changes of the error); the factor over the pre-event level that counts
# as recovered (the error of a moving trajectory drifts by tens of % over a second by itself);
# the window over which grasp forces are averaged (long against an attach's impact transient).
EVENT_THRESHOLD = 1e-3
PRE_EVENT_WINDOW = 1.0
TRANSIENT_WINDOW = 1.0
RECOVERY_FACTOR = 2.0
LOAD_WINDOW = 0.5


def tracking_error(X_d: FloatArray, X_o: FloatArray, task_dim: int = 4) -> FloatArray:
    """``e = X_d - X_o`` per sample, the yaw difference wrapped to [-π, π) (4-DoF task).

    For the 6-DoF task (12-number poses) the position rows are differenced and the rotation
    error is the rotation vector of ``R_d R_o^T`` (world-aligned), giving 6 columns.
    """
    X_d = np.asarray(X_d, dtype=float)
    X_o = np.asarray(X_o, dtype=float)
    if task_dim == 4:
        e = X_d - X_o
        e[..., 3] = (e[..., 3] + np.pi) % (2.0 * np.pi) - np.pi
        return e
    Rd = X_d[..., 3:].reshape(*X_d.shape[:-1], 3, 3)
    Ro = X_o[..., 3:].reshape(*X_o.shape[:-1], 3, 3)
    Re = Rd @ np.swapaxes(Ro, -1, -2)
    w = np.stack(
        [
            Re[..., 2, 1] - Re[..., 1, 2],
            Re[..., 0, 2] - Re[..., 2, 0],
            Re[..., 1, 0] - Re[..., 0, 1],
        ],
        axis=-1,
    )
    s = 0.5 * np.linalg.norm(w, axis=-1)
    c = 0.5 * (np.trace(Re, axis1=-2, axis2=-1) - 1.0)
    angle = np.arctan2(s, c)
    scale = np.where(s > 1e-12, angle / np.maximum(2.0 * s, 1e-300), 0.5)
    return np.concatenate([X_d[..., :3] - X_o[..., :3], w * scale[..., None]], axis=-1)


def orientation_error(error: FloatArray) -> FloatArray:
    """The orientation error angle of 6-DoF tracking errors: ``|(rx, ry, rz)|``, the angle of
    ``R_dᵀ R_o`` (equal to that of ``R_d R_oᵀ``, whose rotation vector :func:`tracking_error`
    gives), in [0, π] rad."""
    e = np.asarray(error, dtype=float)
    return np.asarray(np.linalg.norm(e[..., 3:6], axis=-1), dtype=float)


@dataclasses.dataclass(frozen=True)
class SimResult:
    """One run: recorded series (first axis: sample) and its outcome.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Recording instants, s.
    X_d, V_d, X_o, V_o : ndarray, shape (n, p) and (n, k)
        Desired and actual object pose (p = 4 or 12) and world-aligned velocity (k = 4 or 6).
    error : ndarray, shape (n, k)
        ``X_d - X_o`` (see :func:`tracking_error`).
    q, zeta, tau : tuple of ndarray
        Per robot: configuration (n, 3 + n_j), reduced velocity (n, 2 + n_j) and the applied
        (saturated) torques (n, 2 + n_j), ``(τ_R, τ_L, τ_1..n)``.
    grasp_wrenches, internal_wrenches : ndarray, shape (n, N, k)
        What each robot applies to the object (world-aligned, at the grasp point) and its
        internal part ``f - W⁺ W f``.
    grasp_residual : ndarray, shape (n, N, k)
        Grasp-frame pose minus the payload's grasp pose (yaw wrapped).
    theta_hat_object : ndarray, shape (n, 13)
    theta_hat_bodies : tuple of ndarray
        Per robot, shape (n, n_bodies, 13): platform, link 1..n.
    success : bool
    message : str
    wall_time_s : float
    controller : str
    robot_names : tuple of str
    scenario : dict
        The resolved scenario (plain values).
    extras : dict of ndarray
        Further arrays: ``V_o_r`` (n, k), ``f_d`` and ``s`` (n, N, k), ``tau_command_i``
        (unsaturated), ``theta_lower_object``/``theta_upper_object`` (13,),
        ``theta_lower_bodies_i``/``theta_upper_bodies_i`` (n_bodies, 13),
        ``theta_true_object`` (13,), ``theta_true_bodies_i`` (n_bodies, 13), ...
    meta : dict
        Seed, versions, command line, start time and whatever the runner adds.
    """

    t: FloatArray
    X_d: FloatArray
    V_d: FloatArray
    X_o: FloatArray
    V_o: FloatArray
    error: FloatArray
    q: tuple[FloatArray, ...]
    zeta: tuple[FloatArray, ...]
    tau: tuple[FloatArray, ...]
    grasp_wrenches: FloatArray
    internal_wrenches: FloatArray
    grasp_residual: FloatArray
    theta_hat_object: FloatArray
    theta_hat_bodies: tuple[FloatArray, ...]
    success: bool
    message: str
    wall_time_s: float = 0.0
    controller: str = ""
    robot_names: tuple[str, ...] = ()
    scenario: dict[str, Any] = dataclasses.field(default_factory=dict)
    extras: dict[str, FloatArray] = dataclasses.field(default_factory=dict)
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.q)

    @property
    def n_samples(self) -> int:
        """Number of recorded samples."""
        return int(self.t.shape[0])

    @property
    def task_dim(self) -> int:
        """Task dimension k (4 or 6)."""
        return int(self.V_o.shape[1])

    @property
    def name(self) -> str:
        """The scenario's name (or "result")."""
        return str(self.scenario.get("scenario", {}).get("name", "result"))

    @property
    def status(self) -> str:
        """How the run ended: a :class:`comanip.status.RunStatus` value (``"completed"``,
        ``"diverged"``, ``"plant_singular"``, ``"controller_singular"``, ``"event_failed"``,
        ``"interrupted"``), from ``meta["outcome"]``; for a result saved before the status
        existed, from its success and failure kind."""
        outcome = self.meta.get("outcome")
        if isinstance(outcome, Mapping) and isinstance(outcome.get("status"), str):
            return str(outcome["status"])
        if self.success:
            return "completed"
        failure = self.meta.get("failure")
        kind = failure.get("kind") if isinstance(failure, Mapping) else None
        legacy = {"diverged": "diverged", "singular": "plant_singular", "event": "event_failed"}
        return legacy.get(str(kind), "interrupted" if kind == "interrupted" else "diverged")

    def metrics(self) -> dict[str, Any]:
        """The metrics of the module docstring (:func:`compute_metrics`)."""
        return compute_metrics(self)

    def with_outcome(self, success: bool, message: str, wall_time_s: float) -> SimResult:
        """A copy with another outcome."""
        return dataclasses.replace(self, success=success, message=message, wall_time_s=wall_time_s)


# --------------------------------------------------------------------------- metrics
def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _rms(x: FloatArray) -> float:
    # (a run that failed has its non-finite samples at its end: the mask at once then)
    if x.size and math.isfinite(x.flat[-1]):
        # A finite mean of x² means every x was finite (a NaN or an inf would propagate into
        # it): then it is the answer, computed as below without the mask (x * x is a new
        # contiguous array either way: the same sum, to the last bit).
        mean = float(np.mean(x * x))
        if math.isfinite(mean):
            return math.sqrt(mean)
    finite = np.isfinite(x)
    if not finite.all():
        x = x[finite]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _max_abs(x: FloatArray) -> float:
    # A maximum is exact whatever the order: masking only when something is not finite (the
    # mask's copy is most of the cost on a long run) gives the same value; and a finite
    # maximum means nothing was NaN or inf (either would be the maximum).
    a = np.abs(x)
    if a.size and math.isfinite(a.flat[-1]):
        peak = float(np.max(a))
        if math.isfinite(peak):
            return peak
    finite = np.isfinite(a)
    if not finite.all():
        a = a[finite]
    return float(np.max(a)) if a.size else math.nan


def axis_metrics(t: FloatArray, e: FloatArray, last: float = 2.0) -> dict[str, float | None]:
    """RMS, max |e|, |e| at the end, and RMS over the final ``last`` seconds of one series.

    The final window is ``t >= t[-1] - last`` (the whole run if it is shorter); samples are
    weighted equally (they are uniformly spaced). Non-finite samples are left out; a value that
    cannot be computed is None.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    if t.size == 0:
        return {"rms": None, "max_abs": None, "final_abs": None, "rms_last_2s": None}
    # A relative slack so that a window boundary falling on a sample includes it despite rounding.
    window = t >= t[-1] - last - 1e-9 * max(1.0, abs(float(t[-1])))
    return {
        "rms": _finite_or_none(_rms(e)),
        "max_abs": _finite_or_none(_max_abs(e)),
        "final_abs": _finite_or_none(abs(float(e[-1]))),
        "rms_last_2s": _finite_or_none(_rms(e[window])),
    }


def _row_rms(rows: FloatArray) -> list[float]:
    """:func:`_rms` of every row of ``rows`` (m, n), to the last bit.

    :func:`_rms` is the RMS of a series' finite samples (its unmasked branch is a shortcut to
    the same value). numpy sums each row of a C-contiguous array as it sums that row alone
    (the same pairwise summation): first, as :func:`_rms` does, without a mask (a finite mean
    of x² means every x was finite); else, when every row has the same finite samples (those
    before a failed run's non-finite end), one masked copy serves all rows; rows that differ
    in which samples are finite go through :func:`_rms` one by one."""
    m, n = rows.shape
    if n == 0:
        return [math.nan] * m
    rows = np.ascontiguousarray(rows)  # (a copy only if it is not)
    if bool(np.isfinite(rows[:, -1]).all()):
        mean = np.mean(rows * rows, axis=1)
        if bool(np.isfinite(mean).all()):
            return [math.sqrt(float(v)) for v in mean]
    finite = np.isfinite(rows)
    mask = finite[0]
    if not bool((finite == mask).all()):
        return [_rms(row) for row in rows]
    # (a boolean index along the rows gives a Fortran-ordered copy: made C-contiguous)
    kept = rows if bool(mask.all()) else np.ascontiguousarray(rows[:, mask])
    if kept.shape[1] == 0:
        return [math.nan] * m
    return [math.sqrt(float(v)) for v in np.mean(kept * kept, axis=1)]


def _row_peaks(rows: FloatArray) -> list[float]:
    """:func:`_max_abs` of every row of ``rows`` (m, n), to the last bit: the maximum of the
    finite ``|x|`` (a maximum is exact in any order; a finite one means nothing was NaN or
    inf, so the mask is made only otherwise), NaN for a row without any."""
    m, n = rows.shape
    if n == 0:
        return [math.nan] * m
    a = np.abs(rows)
    peak = np.max(a, axis=1)
    if not bool(np.isfinite(peak).all()):
        peak = np.max(np.where(np.isfinite(a), a, -np.inf), axis=1)
    return [float(p) if p >= 0.0 else math.nan for p in peak]


def _rows_metrics(
    t: FloatArray, rows: FloatArray, last: float = 2.0
) -> list[dict[str, float | None]]:
    """:func:`axis_metrics` of every row of ``rows`` (m, n: a series per row), to the last bit,
    with a few numpy calls for all the series rather than a dozen per series (the metrics of a
    short run were mostly numpy's per-call overhead on a handful of series):
    :func:`_row_rms` and :func:`_row_peaks`."""
    t = np.asarray(t, dtype=float)
    m = rows.shape[0]
    if t.size == 0:
        return [axis_metrics(t, rows[j], last) for j in range(m)]
    rows = np.ascontiguousarray(rows, dtype=float)
    window = t >= t[-1] - last - 1e-9 * max(1.0, abs(float(t[-1])))
    inside = np.flatnonzero(window)
    if inside.size and int(inside[-1]) - int(inside[0]) + 1 == inside.size:
        tail = rows[:, int(inside[0]) : int(inside[-1]) + 1]  # the usual final window
    else:
        tail = rows[:, window]
    rms = _row_rms(rows)
    peak = _row_peaks(rows)
    rms_tail = _row_rms(np.ascontiguousarray(tail))
    return [
        {
            "rms": _finite_or_none(rms[j]),
            "max_abs": _finite_or_none(peak[j]),
            "final_abs": _finite_or_none(abs(float(rows[j, -1]))),
            "rms_last_2s": _finite_or_none(rms_tail[j]),
        }
        for j in range(m)
    ]


def _column_peaks(x: FloatArray) -> list[float | None]:
    """:func:`_max_abs` of every column of ``x`` (n, m), to the last bit (:func:`_row_peaks`)."""
    # (each column a contiguous row: a maximum along a strided axis is many short loops)
    rows = np.ascontiguousarray(np.asarray(x, dtype=float).T)
    return [_finite_or_none(p) for p in _row_peaks(rows)]


def _at_bounds(theta: FloatArray, lower: FloatArray, upper: FloatArray) -> int:
    scale = np.maximum(np.maximum(np.abs(lower), np.abs(upper)), 1.0)
    tol = _BOUND_TOL * scale
    return int(np.count_nonzero((theta <= lower + tol) | (theta >= upper - tol)))


def _last_finite_row(a: FloatArray) -> FloatArray | None:
    if a.shape[0] and bool(np.all(np.isfinite(a[-1]))):
        return np.asarray(a[-1])  # the common case, without checking every row
    flat = a.reshape(a.shape[0], -1)
    ok = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    return None if ok.size == 0 else a[int(ok[-1])]


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """The metric dict of the module docstring for ``result``."""
    t, e = result.t, result.error
    axes = AXES if result.task_dim == 4 else AXES_6D
    names = [ax for j, ax in enumerate(axes) if j < e.shape[1]]
    n_axes = len(names)
    names.append("position")
    six = result.task_dim == 6 and e.shape[1] >= 6
    if six:
        names.append("orientation")
    # One series per row (the axes, the position error's norm, the orientation's angle).
    rows = np.empty((len(names), e.shape[0]))
    rows[:n_axes] = e[:, :n_axes].T
    rows[n_axes] = np.linalg.norm(e[:, :3], axis=1)
    if six:
        # The angle of R_dᵀ R_o: the norm of the rotation-vector error (rx, ry, rz above).
        rows[n_axes + 1] = orientation_error(e)
    error: dict[str, Any] = dict(zip(names, _rows_metrics(t, rows, 2.0), strict=True))
    peak_tau = [_column_peaks(tau) for tau in result.tau]
    n = result.n_samples
    f_int = np.linalg.norm(result.internal_wrenches.reshape(n, -1), axis=1)
    f_all = np.linalg.norm(result.grasp_wrenches.reshape(n, -1), axis=1)
    theta_metrics: dict[str, Any] = {"at_bounds": 0, "n_parameters": 0, "min": None, "max": None}
    finals: list[tuple[FloatArray, str]] = []
    obj = _last_finite_row(result.theta_hat_object) if n else None
    if obj is not None:
        finals.append((obj, "object"))
    for i, th in enumerate(result.theta_hat_bodies):
        row = _last_finite_row(th) if n else None
        if row is not None:
            finals.append((row, f"bodies_{i}"))
    at_bounds = 0
    n_par = 0
    lo_all: list[float] = []
    for theta, key in finals:
        if theta.size == 0:
            continue  # a controller without estimates (e.g. a PD baseline)
        n_par += theta.size
        lo_all.extend([float(np.min(theta)), float(np.max(theta))])
        lower = result.extras.get(f"theta_lower_{key}")
        upper = result.extras.get(f"theta_upper_{key}")
        if lower is not None and upper is not None:
            at_bounds += _at_bounds(theta, lower, upper)
    theta_metrics.update(
        at_bounds=at_bounds,
        n_parameters=n_par,
        min=min(lo_all) if lo_all else None,
        max=max(lo_all) if lo_all else None,
    )
    metrics: dict[str, Any] = {
        "status": result.status,
        "success": bool(result.success),
        "message": result.message,
        "wall_time_s": float(result.wall_time_s),
        "error": error,
        "peak_abs_torque": peak_tau,
        "peak_internal_wrench_norm": _finite_or_none(_max_abs(f_int)),
        "peak_grasp_wrench_norm": _finite_or_none(_max_abs(f_all)),
        "max_grasp_residual": _finite_or_none(_max_abs(result.grasp_residual)),
        "theta_hat": theta_metrics,
        "final_time": float(t[-1]) if n else None,
        "n_samples": n,
        "controller": result.controller,
        "scenario": result.name,
        "events": event_metrics(result),
    }
    metrics.update(_plant_metrics(result.extras))
    return metrics


def _plant_metrics(extras: dict[str, FloatArray]) -> dict[str, Any]:
    """Metrics of the series only some plants record (the MuJoCo plant: wheel slip, welds)."""
    out: dict[str, Any] = {}
    slip = extras.get("wheel_slip")
    if slip is not None and slip.ndim == 4:
        out["wheel_slip"] = {
            "lateral_max": _finite_or_none(_max_abs(slip[..., 1])),
            "lateral_rms": _finite_or_none(_rms(slip[..., 1])),
            "longitudinal_max": _finite_or_none(_max_abs(slip[..., 0])),
        }
    weld = extras.get("weld_residual")
    if weld is not None and weld.ndim == 3:
        out["weld_residual"] = {
            "distance_max": _finite_or_none(_max_abs(weld[..., 0])),
            "angle_max": _finite_or_none(_max_abs(weld[..., 1])),
        }
    return out


def _settling_time(t: FloatArray, e: FloatArray, t_e: float, level: float) -> float | None:
    """Seconds after ``t_e`` from which ``e`` stays below ``level`` to the end of the series
    (0 if it never reaches it; None if the last finite sample is at or above it)."""
    above = np.flatnonzero(np.isfinite(e) & (e >= level))
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    finite = np.flatnonzero(np.isfinite(e))
    if last == int(finite[-1]):
        return None
    return float(t[last + 1] - t_e)


def _window_mean(x: FloatArray, mask: NDArray[np.bool_]) -> FloatArray | None:
    rows = x[mask]
    rows = rows[np.all(np.isfinite(rows.reshape(rows.shape[0], -1)), axis=1)]
    return None if rows.shape[0] == 0 else np.asarray(np.mean(rows, axis=0))


def _shares(fz: FloatArray | None) -> list[float | None] | None:
    if fz is None:
        return None
    total = float(np.sum(fz))
    if not (math.isfinite(total) and abs(total) > 0.0):
        return None
    return [_finite_or_none(float(v) / total) for v in fz]


def _as_list(x: FloatArray | None) -> list[float | None] | None:
    return None if x is None else [_finite_or_none(float(v)) for v in x]


def event_metrics(result: SimResult) -> list[dict[str, Any]]:
    """The ``"events"`` entries of the metrics (module docstring), one per applied event.

    The events are those the runner applied (``meta["events"]``, in time order), the detection
    times those it reported (``meta["detections"]``). Grasp forces are the plant's measured
    grasp wrenches; the equal-share comparison uses the recorded internal part (over the grasps
    attached at each sample) -- ``f - internal`` is the equal-sharing ``W⁺ W f``.
    """
    events = [e for e in result.meta.get("events", []) or [] if isinstance(e, Mapping)]
    if not events or result.n_samples == 0:
        return []
    t = np.asarray(result.t, dtype=float)
    e_pos = np.linalg.norm(result.error[:, :3], axis=1)
    f = np.asarray(result.grasp_wrenches, dtype=float)
    f_int = np.asarray(result.internal_wrenches, dtype=float)
    f_d = result.extras.get("f_d")
    detections = [d for d in result.meta.get("detections", []) or [] if isinstance(d, Mapping)]
    times = sorted(float(e["time"]) for e in events)
    slack = 1e-9 * max(1.0, abs(float(t[-1])))
    out: list[dict[str, Any]] = []
    for ev in sorted(events, key=lambda e: float(e["time"])):
        t_e = float(ev["time"])
        robot = ev.get("robot")
        later = [x for x in times if x > t_e + slack]
        t_next = later[0] if later else math.inf
        before = t < t_e - slack
        after = t >= t_e - slack
        detected = [
            float(d["time"])
            for d in detections
            if d.get("kind") == ev.get("kind")
            and d.get("robot") == robot
            and float(d["time"]) >= t_e - slack
        ]
        pre = before & (t >= t_e - PRE_EVENT_WINDOW - slack)
        pre_level = _max_abs(e_pos[pre]) if pre.any() else math.nan
        seg = after & (t < t_next - slack)
        t_seg_end = float(t[seg][-1]) if seg.any() else t_e
        load_before = before & (t >= t_e - LOAD_WINDOW - slack)
        load_after = seg & (t >= t_seg_end - LOAD_WINDOW - slack)
        fz_before = _window_mean(f[:, :, 2], load_before)
        fz_after = _window_mean(f[:, :, 2], load_after)
        fd_after = None if f_d is None else _window_mean(np.asarray(f_d)[:, :, 2], load_after)
        deviation: float | None = None
        f_mean = _window_mean(f, load_after)
        int_mean = _window_mean(f_int, load_after)
        if f_mean is not None and int_mean is not None:
            equal = f_mean - int_mean
            norms = np.linalg.norm(equal, axis=1)
            held = norms > 0.0  # an open grasp has neither a wrench nor a share
            if held.any():
                deviation = _finite_or_none(
                    float(np.max(np.linalg.norm(int_mean[held], axis=1) / norms[held]))
                )
        e_after = e_pos[after]
        t_after = t[after]
        peak = _max_abs(e_after)
        window = np.isfinite(e_after) & (t_after <= t_e + TRANSIENT_WINDOW + slack)
        peak_time = math.nan
        transient = math.nan
        recovery: float | None = None
        if window.any():
            j = int(np.flatnonzero(window)[np.argmax(e_after[window])])
            transient, peak_time = float(e_after[j]), float(t_after[j] - t_e)
            if math.isfinite(pre_level):
                level = RECOVERY_FACTOR * pre_level
                back = np.flatnonzero(np.isfinite(e_after[j:]) & (e_after[j:] <= level))
                if transient <= level:
                    recovery = 0.0
                elif back.size:
                    recovery = float(t_after[j + int(back[0])] - t_e)
        out.append(
            {
                "kind": str(ev.get("kind", "")),
                "time": t_e,
                "robot": None if robot is None else int(robot),
                "detection_time": detected[0] if detected else None,
                "before": {
                    "rms": _finite_or_none(_rms(e_pos[before])),
                    "max_abs": _finite_or_none(_max_abs(e_pos[before])),
                },
                "after": {
                    k: v
                    for k, v in axis_metrics(t_after, e_after, 2.0).items()
                    if k in ("rms", "max_abs", "rms_last_2s")
                },
                "peak_after": _finite_or_none(peak),
                "transient_peak": _finite_or_none(transient),
                "transient_peak_time_s": _finite_or_none(peak_time),
                "time_to_1mm_s": _settling_time(t_after, e_after, t_e, EVENT_THRESHOLD)
                if e_after.size
                else None,
                "pre_event_level": _finite_or_none(pre_level),
                "recovery_time_s": recovery,
                "vertical_force_before": _as_list(fz_before),
                "vertical_force_after": _as_list(fz_after),
                "vertical_share_before": _shares(fz_before),
                "vertical_share_after": _shares(fz_after),
                "desired_vertical_share_after": _shares(fd_after),
                "equal_share_deviation_after": deviation,
            }
        )
    return out


def format_event_table(rows: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """A plain-text table of the event metrics, one line per (label, event) of every
    (label, metrics dict); empty when no run has events."""
    header = (
        "controller",
        "event",
        "rms pos before",
        "rms pos after",
        "peak ≤1 s after [m]",
        "at [s]",
        "to < 1 mm [s]",
        "recovery [s]",
        "f_z shares after",
    )
    body = []
    for label, m in rows:
        for ev in m.get("events", []) or []:
            robot = "" if ev.get("robot") is None else f" robots[{ev['robot']}]"
            shares = ev.get("vertical_share_after")
            shown = "-" if not shares else " ".join(_fmt(x, ".3f") for x in shares)
            body.append(
                (
                    label,
                    f"{ev.get('kind')}{robot} @ {ev.get('time', 0.0):g} s",
                    _fmt(ev.get("before", {}).get("rms")),
                    _fmt(ev.get("after", {}).get("rms")),
                    _fmt(ev.get("transient_peak")),
                    _fmt(ev.get("transient_peak_time_s"), ".3f"),
                    _fmt(ev.get("time_to_1mm_s"), ".3f"),
                    _fmt(ev.get("recovery_time_s"), ".3f"),
                    shown,
                )
            )
    if not body:
        return ""
    widths = [max(len(r[j]) for r in (header, *body)) for j in range(len(header))]
    lines = [
        "  ".join(
            c.ljust(w) if j < 2 else c.rjust(w)
            for j, (c, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in (header, *body)
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _fmt(x: float | None, spec: str = ".3e") -> str:
    return "-" if x is None else format(x, spec)


def _format_6d_rows(
    rows: Sequence[tuple[str, Mapping[str, Any]]],
) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    """Header and rows of the 6-DoF table: position and orientation error side by side."""
    header: tuple[str, ...] = (
        "controller",
        "rms pos [m]",
        "rms pos last 2s",
        "max pos [m]",
        "rms ang [rad]",
        "rms ang last 2s",
        "max ang [rad]",
        "peak |τ| [N·m]",
        "wall [s]",
        "status",
    )
    body: list[tuple[str, ...]] = []
    for label, m in rows:
        err = m.get("error", {})
        pos, ang = err.get("position", {}), err.get("orientation", {})
        peaks = [v for robot in m.get("peak_abs_torque", []) for v in robot if v is not None]
        body.append(
            (
                label,
                _fmt(pos.get("rms")),
                _fmt(pos.get("rms_last_2s")),
                _fmt(pos.get("max_abs")),
                _fmt(ang.get("rms")),
                _fmt(ang.get("rms_last_2s")),
                _fmt(ang.get("max_abs")),
                _fmt(max(peaks) if peaks else None, ".4g"),
                _fmt(m.get("wall_time_s"), ".2f"),
                "ok" if m.get("success") else "FAILED",
            )
        )
    return header, body


def format_metric_table(rows: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """A plain-text table, one row per (label, metrics dict): RMS error per axis and of the
    position, the position RMS over the final 2 s, max position error, peak |τ| over every
    actuator, wall time and outcome. Rows of 6-DoF runs (an ``orientation`` error entry) get
    the position and orientation errors (RMS, RMS over the final 2 s, max) instead of the
    per-axis columns."""
    if rows and all("orientation" in m.get("error", {}) for _, m in rows):
        header6, body6 = _format_6d_rows(rows)
        return _layout(header6, body6)
    header = (
        "controller",
        "rms x [m]",
        "rms y [m]",
        "rms z [m]",
        "rms β [rad]",
        "rms pos [m]",
        "rms pos last 2s",
        "max pos [m]",
        "peak |τ| [N·m]",
        "wall [s]",
        "status",
    )
    body = []
    for label, m in rows:
        err = m.get("error", {})
        peaks = [v for robot in m.get("peak_abs_torque", []) for v in robot if v is not None]
        body.append(
            (
                label,
                _fmt(err.get("x", {}).get("rms")),
                _fmt(err.get("y", {}).get("rms")),
                _fmt(err.get("z", {}).get("rms")),
                _fmt(err.get("beta", {}).get("rms")),
                _fmt(err.get("position", {}).get("rms")),
                _fmt(err.get("position", {}).get("rms_last_2s")),
                _fmt(err.get("position", {}).get("max_abs")),
                _fmt(max(peaks) if peaks else None, ".4g"),
                _fmt(m.get("wall_time_s"), ".2f"),
                "ok" if m.get("success") else "FAILED",
            )
        )
    return _layout(header, body)


def _layout(header: tuple[str, ...], body: Sequence[tuple[str, ...]]) -> str:
    """Columns padded to their widest cell, the first left-aligned, a rule under the header."""
    widths = [max(len(r[j]) for r in (header, *body)) for j in range(len(header))]
    lines = [
        "  ".join(
            c.ljust(w) if j == 0 else c.rjust(w)
            for j, (c, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in (header, *body)
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


# --------------------------------------------------------------------------- files
def versions() -> dict[str, str]:
    """Versions of comanip, numpy, Pinocchio and Python (for meta.json), a fresh dict each call.

    Pinocchio's is its installed distribution's (``pin``), read without importing it: a run on
    the compiled backend never loads Pinocchio. Read once per process (the installed packages
    do not change under a running process; reading a distribution's metadata parses its
    METADATA file, about 1 ms, which every run of a study would pay)."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:
    from importlib import metadata

    import comanip

    try:
        pin_version = metadata.version("pin")
    except metadata.PackageNotFoundError:  # pragma: no cover - pin is a dependency
        pin_version = "unavailable"
    return {
        "comanip": comanip.__version__,
        "numpy": np.__version__,
        "pinocchio": pin_version,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def _json_safe(value: Any) -> Any:
    """Plain JSON values: non-finite floats become null (strict JSON has no NaN/inf), tuples
    and arrays lists."""
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def default_file_mode() -> int:
    """0o666 less the process umask: the mode ``open(path, "w")`` would create a file with."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` through a temporary file in the same directory and ``os.replace`` it, so a
    reader never sees a half-written file."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600; a result file gets the mode an ordinary open() would give.
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _text_writer(text: str) -> Callable[[IO[bytes]], None]:
    def write(fh: IO[bytes]) -> None:
        fh.write(text.encode("utf-8"))

    return write


def _arrays(result: SimResult) -> dict[str, FloatArray]:
    out: dict[str, FloatArray] = {}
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
        out[name] = np.asarray(getattr(result, name))
    for name in ("q", "zeta", "tau", "theta_hat_bodies"):
        for i, arr in enumerate(getattr(result, name)):
            out[f"{name}_{i}"] = np.asarray(arr)
    for name, arr in result.extras.items():
        out[f"extra__{name}"] = np.asarray(arr)
    return out


def _csv_text(result: SimResult) -> str:
    pose_names = (
        list(AXES)
        if result.X_o.shape[1] == 4
        else ["x", "y", "z", *(f"R{i}{j}" for i in range(3) for j in range(3))]
    )
    err_names = list(AXES) if result.task_dim == 4 else ["x", "y", "z", "rx", "ry", "rz"]
    header = ["t"]
    header += [f"{a}_d" for a in pose_names]
    header += list(pose_names)
    header += [f"e_{a}" for a in err_names]
    cols: list[FloatArray] = [result.t[:, None], result.X_d, result.X_o, result.error]
    for i, tau in enumerate(result.tau):
        robot = result.robot_names[i] if i < len(result.robot_names) else f"robot{i + 1}"
        names = ["tau_R", "tau_L", *(f"tau_{j + 1}" for j in range(tau.shape[1] - 2))]
        header += [f"{robot}.{nm}" for nm in names]
        cols.append(tau)
    table = np.concatenate(cols, axis=1)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(header)  # quotes a name that needs it
    # Every value as repr(float): the shortest text that reads back as the same double. One
    # %-format per row does the 12000 x 21 reprs of the reference run in C, about twice as
    # fast as a csv.writer fed a list per row (the text is the same).
    row_format = ",".join(["%r"] * table.shape[1]) + "\n"
    buf.write("".join([row_format % tuple(row) for row in table.tolist()]))
    return buf.getvalue()


def safe_folder_name(name: str, default: str = "result") -> str:
    """``name`` as one safe folder name: no path separators, no ``..``, no leading dot, no
    control or shell-special characters, at most 100 characters (``"../../x"`` → ``"x"``,
    ``"/etc"`` → ``"etc"``); ``default`` if nothing is left."""
    kept = "".join(c if (c.isalnum() or c in "-_.+") and c.isprintable() else "_" for c in name)
    kept = re.sub(r"\.{2,}", "_", kept)
    kept = re.sub(r"_+", "_", kept).strip("._ ")
    return kept[:100].rstrip("._ ") or default


def _is_result_dir(path: Path) -> bool:
    """Whether ``path`` is an empty directory or holds a comanip result (replacing it as a
    whole then loses nothing else)."""
    try:
        entries = os.listdir(path)
    except OSError:
        return False
    if not entries:
        return True
    meta = path / "meta.json"
    try:
        with meta.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return b'"comanip-result"' in head


def _too_long(out: Path, what: str) -> str:
    """The message for a path the file system refuses as too long: its longest name."""
    longest = max(out.parts, key=lambda p: len(os.fsencode(p)))
    size = len(os.fsencode(longest))
    if size > 255:
        shown = longest if len(longest) <= 40 else f"{longest[:37]}..."
        return f"{what} {shown}: name too long ({size} bytes; the file system allows 255)"
    return f"{what} {out}: path too long ({len(os.fsencode(str(out)))} bytes)"


def check_output_dir(
    directory: str | os.PathLike[str], what: str = "--out", replace: bool = True
) -> Path:
    """Check, before a run, that a result can be written to ``directory``; nothing is created.

    The directory may exist (an empty one or an earlier result, which a save replaces as a
    whole) or not (its missing parents are created by the save). The deepest existing ancestor
    must be a writable directory (tried by creating and removing a temporary directory in it),
    and every name to be created must fit the file system's limits. With ``replace = False``
    (a folder that files are added to, e.g. a comparison's figures) an existing directory may
    hold anything.

    Returns
    -------
    Path
        The absolute directory.

    Raises
    ------
    ConfigError
        One line starting with ``what`` and the directory: an existing file; a path under a
        file; a directory that holds something other than a comanip result; a name too long;
        a read-only or unwritable place.
    """
    raw = os.fspath(directory)
    label = f"{what} {raw}"
    if not raw or "\x00" in raw:
        raise ConfigError(f"{what} {raw!r}: not a usable directory name")
    out = Path(os.path.abspath(raw))
    ancestor = out
    missing: list[str] = []
    while True:
        try:
            st = os.stat(ancestor)
        except FileNotFoundError:
            missing.append(ancestor.name)
            ancestor = ancestor.parent
            continue
        except NotADirectoryError:
            ancestor = ancestor.parent
            missing.clear()
            continue
        except OSError as exc:
            if exc.errno == errno.ENAMETOOLONG:
                raise ConfigError(_too_long(out, what)) from None
            raise ConfigError(f"{label}: cannot use {ancestor}: {exc.strerror}") from None
        break
    if not stat.S_ISDIR(st.st_mode):
        if ancestor == out:
            raise ConfigError(f"{label}: exists and is not a directory")
        raise ConfigError(f"{label}: {ancestor} is a file, not a directory")
    if replace and ancestor == out and not _is_result_dir(out):
        raise ConfigError(
            f"{label}: exists and holds files that are not a comanip result (a run replaces "
            "its output folder as a whole); choose another output directory"
        )
    try:
        name_max = os.pathconf(ancestor, "PC_NAME_MAX")
        path_max = os.pathconf(ancestor, "PC_PATH_MAX")
    except (OSError, ValueError):  # pragma: no cover - not every platform has pathconf
        name_max, path_max = 255, 4096
    for part in missing:
        if len(os.fsencode(part)) > name_max:
            shown = part if len(part) <= 40 else f"{part[:37]}..."
            raise ConfigError(
                f"{what} {shown}: name too long ({len(os.fsencode(part))} bytes; the file "
                f"system allows {name_max})"
            )
    # The longest file a save writes: <out>/figures/<figure>.<fmt> (about 40 characters).
    if len(os.fsencode(str(out))) + 48 > path_max:
        raise ConfigError(f"{label}: path too long ({len(os.fsencode(str(out)))} bytes)")
    # A result folder is staged in a sibling directory, so the parent must take new entries.
    probe_in = out.parent if ancestor == out and replace else ancestor
    try:
        probe = tempfile.mkdtemp(prefix=".comanip-probe-", dir=probe_in)
        os.rmdir(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(f"{label}: cannot write in {probe_in}: {reason}") from None
    return out


def save_result(result: SimResult, directory: str | os.PathLike[str]) -> Path:
    """Write ``result`` into ``directory`` (parents created if needed): the files of
    :data:`FILES`. Returns the directory.

    The files are written into a temporary sibling directory which then takes the place of
    ``directory``; an earlier result there is replaced as a whole (no stale file of an earlier
    run remains), and a failed save leaves it untouched.

    Raises
    ------
    OSError
        If the files cannot be written (disk full, read-only, ...); nothing is left behind.
    """
    out = Path(directory)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".comanip-tmp-", dir=out.parent))
    try:
        _write_files(result, stage)
        os.chmod(stage, 0o777 & ~_umask())
        _swap_in(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return out


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _swap_in(stage: Path, out: Path) -> None:
    """Rename ``stage`` to ``out``, an existing ``out`` moved aside first and removed after."""
    try:
        os.rename(stage, out)  # out absent (or an empty directory)
        return
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
            raise
    old = Path(tempfile.mkdtemp(prefix=".comanip-old-", dir=out.parent))
    os.rmdir(old)
    os.rename(out, old)
    try:
        os.rename(stage, out)
    except BaseException:
        os.rename(old, out)
        raise
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old, ignore_errors=True)
    else:
        old.unlink()


def _write_files(result: SimResult, out: Path) -> None:
    """The files of :data:`FILES` in ``out`` (an existing directory)."""
    arrays = _arrays(result)

    def write_npz(fh: IO[bytes]) -> None:
        np.savez(fh, **arrays)  # type: ignore[arg-type]

    _atomic_write(out / "result.npz", write_npz)
    meta = {
        "format": "comanip-result",
        "format_version": FORMAT_VERSION,
        "success": bool(result.success),
        "message": result.message,
        "wall_time_s": float(result.wall_time_s),
        "controller": result.controller,
        "robot_names": list(result.robot_names),
        "n_robots": result.n_robots,
        "arrays": sorted(arrays),
        **{k: v for k, v in result.meta.items() if k not in ("scenario",)},
        "scenario": result.scenario,
    }
    meta.setdefault("versions", versions())
    _atomic_write(out / "meta.json", _text_writer(json.dumps(_json_safe(meta), indent=2) + "\n"))
    metrics = _json_safe(compute_metrics(result))
    _atomic_write(out / "metrics.json", _text_writer(json.dumps(metrics, indent=2) + "\n"))
    _atomic_write(out / "timeseries.csv", _text_writer(_csv_text(result)))


def _indexed(data: Mapping[str, FloatArray], name: str, n: int) -> tuple[FloatArray, ...]:
    return tuple(np.asarray(data[f"{name}_{i}"]) for i in range(n))


MAX_META_BYTES = 64 * 1024 * 1024
"""Largest meta.json read by :func:`load_result`."""

# Arrays of every result: name -> (number of dimensions, the trailing sizes allowed or None).
_ARRAYS: dict[str, tuple[int, tuple[int, ...] | None]] = {
    "t": (1, None),
    "X_d": (2, (4, 12)),
    "X_o": (2, (4, 12)),
    "V_d": (2, (4, 6)),
    "V_o": (2, (4, 6)),
    "error": (2, (4, 6)),
    "grasp_wrenches": (3, (4, 6)),
    "internal_wrenches": (3, (4, 6)),
    "grasp_residual": (3, (4, 6)),
    "theta_hat_object": (2, None),
}
_PER_ROBOT: dict[str, int] = {"q": 2, "zeta": 2, "tau": 2, "theta_hat_bodies": 3}

# meta.json keys every result has, and their JSON types.
_META_TYPES: dict[str, tuple[type, ...]] = {
    "format": (str,),
    "format_version": (int,),
    "success": (bool,),
    "message": (str,),
    "wall_time_s": (int, float),
    "controller": (str,),
    "robot_names": (list,),
    "n_robots": (int,),
    "scenario": (dict,),
}


def _read_meta(path: Path) -> dict[str, Any]:
    """meta.json of a result, its form checked (one ResultError line naming the file)."""
    try:
        size = path.stat().st_size
        if size > MAX_META_BYTES:
            raise ResultError(f"{path}: too large ({size} bytes; at most {MAX_META_BYTES})")
        data = path.read_bytes()
    except OSError as exc:
        raise ResultError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if not data.strip():
        raise ResultError(f"{path}: empty file (not a comanip result)")
    try:
        meta = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ResultError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise ResultError(f"{path}: not valid JSON: nested too deeply") from None
    except ValueError as exc:
        raise ResultError(f"{path}: not valid JSON: {str(exc).split(';')[0]}") from None
    if not isinstance(meta, dict):
        raise ResultError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != "comanip-result":
        shown = repr(meta.get("format"))[:40]
        raise ResultError(f"{path}: not a comanip result (format {shown})")
    for key, types in _META_TYPES.items():
        if key not in meta:
            raise ResultError(f"{path}: missing key {key!r}")
        value = meta[key]
        if not isinstance(value, types) or (bool not in types and isinstance(value, bool)):
            allowed = " or ".join(_JSON_NAMES[t] for t in types)
            raise ResultError(
                f"{path}: {key}: expected {allowed}, got {_JSON_NAMES.get(type(value), 'null')}"
            )
    if meta["format_version"] > FORMAT_VERSION or meta["format_version"] < 1:
        raise ResultError(
            f"{path}: format_version {meta['format_version']} is not supported (this comanip "
            f"reads 1..{FORMAT_VERSION})"
        )
    if meta["n_robots"] < 0 or meta["n_robots"] > 10_000:
        raise ResultError(f"{path}: n_robots: expected a count >= 0, got {meta['n_robots']}")
    if not all(isinstance(n, str) for n in meta["robot_names"]):
        raise ResultError(f"{path}: robot_names: expected an array of strings")
    if not math.isfinite(float(meta["wall_time_s"])):
        raise ResultError(f"{path}: wall_time_s: expected a finite number")
    return meta


_JSON_NAMES: dict[type, str] = {
    str: "a string",
    int: "an integer",
    float: "a number",
    bool: "a boolean",
    list: "an array",
    dict: "an object",
}


def _read_arrays(path: Path) -> dict[str, NDArray[Any]]:
    """Every array of result.npz (never unpickling anything)."""
    try:
        if path.stat().st_size == 0:
            raise ResultError(f"{path}: empty file (not an .npz archive)")
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ResultError(f"{path}: not an .npz archive (a single array)")
        with loaded as npz:
            data: dict[str, NDArray[Any]] = {}
            for k in npz.files:
                try:
                    data[k] = np.asarray(npz[k])
                except ValueError as exc:
                    if "pickle" in str(exc) or "Object arrays" in str(exc):
                        raise ResultError(
                            f"{path}: array {k!r} holds Python objects (refused: loading it "
                            "would run code)"
                        ) from None
                    raise
    except ResultError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        if isinstance(exc, ValueError) and "pickle" in str(exc):
            reason = "not an .npz archive (pickled data, refused)"
        elif isinstance(exc, zipfile.BadZipFile | EOFError):
            reason = f"damaged or truncated .npz archive ({exc})"
        else:
            reason = f"{type(exc).__name__}: {str(exc).split(';')[0]}"
        raise ResultError(f"{path}: cannot be read: {reason}") from None
    return data


def _check_arrays(path: Path, data: Mapping[str, NDArray[Any]], n_robots: int) -> None:
    """Names, types and shapes of a result's arrays (one ResultError naming the array)."""
    for name, arr in data.items():
        if arr.dtype.kind not in "fiub":
            raise ResultError(f"{path}: array {name!r} has dtype {arr.dtype} (expected numbers)")
    for name in (*_ARRAYS, *(f"{p}_{i}" for p in _PER_ROBOT for i in range(n_robots))):
        if name not in data:
            raise ResultError(f"{path}: missing array {name!r}")
        if data[name].dtype.kind != "f":
            raise ResultError(
                f"{path}: array {name!r} has dtype {data[name].dtype} (expected float)"
            )
    t = data["t"]
    n = t.shape[0] if t.ndim == 1 else -1
    if t.ndim != 1:
        raise ResultError(f"{path}: array 't' has shape {t.shape} (expected (n,))")
    if n and not np.all(np.isfinite(t)):
        raise ResultError(f"{path}: array 't' holds non-finite times")
    if n > 1 and not np.all(np.diff(t) > 0.0):
        raise ResultError(f"{path}: array 't' is not increasing")
    expected: dict[str, tuple[int, tuple[int, ...] | None]] = {
        **_ARRAYS,
        **{f"{p}_{i}": (nd, None) for p, nd in _PER_ROBOT.items() for i in range(n_robots)},
    }
    for name, (ndim, last) in expected.items():
        a = data[name]
        ok = a.ndim == ndim and a.shape[0] == n and (last is None or a.shape[-1] in last)
        if ok and ndim == 3 and name in _ARRAYS:
            ok = a.shape[1] == n_robots
        if not ok:
            want = (
                "n",
                *(["N"] if ndim == 3 else []),
                *([f"{'|'.join(map(str, last))}"] if last else ["m"] * (ndim - 1)),
            )
            raise ResultError(
                f"{path}: array {name!r} has shape {a.shape} (expected ({', '.join(want)}) "
                f"with n = {n} samples, N = {n_robots} robots)"
            )
    k = data["V_o"].shape[1]
    for name in ("V_d", "error", "grasp_wrenches", "internal_wrenches", "grasp_residual"):
        if data[name].shape[-1] != k:
            raise ResultError(
                f"{path}: array {name!r} has shape {data[name].shape}, inconsistent with "
                f"V_o {data['V_o'].shape}"
            )
    if data["X_o"].shape[1] != (4 if k == 4 else 12) or data["X_d"].shape != data["X_o"].shape:
        raise ResultError(
            f"{path}: poses X_d {data['X_d'].shape} / X_o {data['X_o'].shape} do not match the "
            f"velocities' task dimension {k}"
        )
    for i in range(n_robots):
        if data[f"tau_{i}"].shape != data[f"zeta_{i}"].shape:
            raise ResultError(
                f"{path}: array 'tau_{i}' has shape {data[f'tau_{i}'].shape} (expected that of "
                f"zeta_{i}, {data[f'zeta_{i}'].shape})"
            )


def load_result(directory: str | os.PathLike[str]) -> SimResult:
    """Read a directory written by :func:`save_result`, checking what it reads.

    Raises
    ------
    ResultError
        One line naming the file and the problem: the directory does not hold a result (the
        missing file), result.npz is empty, truncated, not an archive, holds object arrays
        (never unpickled), misses an array or has one of the wrong shape or type; meta.json is
        not JSON, not an object, misses a key or has one of the wrong type.
    """
    d = Path(directory)
    if not d.is_dir():
        what = "no such directory" if not d.exists() else "not a directory"
        raise ResultError(f"{d}: not a comanip result directory ({what})")
    for name in ("result.npz", "meta.json"):
        if not (d / name).is_file():
            raise ResultError(f"{d}: not a comanip result directory (missing {name})")
    meta = _read_meta(d / "meta.json")
    data = _read_arrays(d / "result.npz")
    n_robots = int(meta["n_robots"])
    _check_arrays(d / "result.npz", data, n_robots)
    extras = {k[len("extra__") :]: v for k, v in data.items() if k.startswith("extra__")}
    known = {
        "success",
        "message",
        "wall_time_s",
        "controller",
        "robot_names",
        "scenario",
        "arrays",
        "format",
        "format_version",
        "n_robots",
    }
    return SimResult(
        t=data["t"],
        X_d=data["X_d"],
        V_d=data["V_d"],
        X_o=data["X_o"],
        V_o=data["V_o"],
        error=data["error"],
        q=_indexed(data, "q", n_robots),
        zeta=_indexed(data, "zeta", n_robots),
        tau=_indexed(data, "tau", n_robots),
        grasp_wrenches=data["grasp_wrenches"],
        internal_wrenches=data["internal_wrenches"],
        grasp_residual=data["grasp_residual"],
        theta_hat_object=data["theta_hat_object"],
        theta_hat_bodies=_indexed(data, "theta_hat_bodies", n_robots),
        success=bool(meta["success"]),
        message=str(meta["message"]),
        wall_time_s=float(meta["wall_time_s"]),
        controller=str(meta["controller"]),
        robot_names=tuple(meta["robot_names"]),
        scenario=dict(meta["scenario"]),
        extras=extras,
        meta={k: v for k, v in meta.items() if k not in known},
    )


def command_line() -> list[str]:
    """The command line of this process (for meta.json)."""
    return list(sys.argv)
