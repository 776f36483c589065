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

each atomically (temporary file in the same directory, then ``os.replace``); :func:`load_result`
reads it back.

metrics.json (a contract other tools read; more keys may be added, none removed)::

    {"success": bool, "message": str, "wall_time_s": float,
     "error": {AXIS: {"rms", "max_abs", "final_abs", "rms_last_2s"}},
        AXIS in x, y, z, beta and position (the Euclidean norm of the x, y, z error)
     "peak_abs_torque": [[τ_R, τ_L, τ_1, ...] per robot],
     "peak_internal_wrench_norm": float,     max over t of |internal part of all grasp wrenches|
     "peak_grasp_wrench_norm": float,        max over t of |all grasp wrenches|
     "max_grasp_residual": float,            max over t, grasps and axes of |residual|
     "theta_hat": {"at_bounds": int,         final θ̂ entries at a projection bound
                   "n_parameters": int, "min": float, "max": float},
     "final_time": float, "n_samples": int, "controller": str, "scenario": str}

Errors are ``e = X_d - X_o`` (β wrapped to [-π, π)). Non-finite samples (the failure step of a
diverged run) are left out of the reductions; a value that cannot be computed is ``null``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import platform
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ConfigError

__all__ = [
    "AXES",
    "FILES",
    "SimResult",
    "axis_metrics",
    "compute_metrics",
    "format_metric_table",
    "load_result",
    "save_result",
    "tracking_error",
    "versions",
]

FloatArray = NDArray[np.float64]

AXES = ("x", "y", "z", "beta")
"""Pose axes of the 4-DoF task, in order."""

FILES = ("result.npz", "meta.json", "metrics.json", "timeseries.csv")
"""Files of a saved result directory."""

FORMAT_VERSION = 1

# An estimate within this (relative to the bound's scale) of a bound counts as at the bound:
# the discrete projection clips exactly, so only rounding separates them.
_BOUND_TOL = 1e-12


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
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def _max_abs(x: FloatArray) -> float:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else math.nan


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


def _at_bounds(theta: FloatArray, lower: FloatArray, upper: FloatArray) -> int:
    scale = np.maximum(np.maximum(np.abs(lower), np.abs(upper)), 1.0)
    tol = _BOUND_TOL * scale
    return int(np.count_nonzero((theta <= lower + tol) | (theta >= upper - tol)))


def _last_finite_row(a: FloatArray) -> FloatArray | None:
    flat = a.reshape(a.shape[0], -1)
    ok = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
    return None if ok.size == 0 else a[int(ok[-1])]


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """The metric dict of the module docstring for ``result``."""
    t, e = result.t, result.error
    axes = AXES if result.task_dim == 4 else ("x", "y", "z", "rx", "ry", "rz")
    error: dict[str, Any] = {
        ax: axis_metrics(t, e[:, j], 2.0) for j, ax in enumerate(axes) if j < e.shape[1]
    }
    error["position"] = axis_metrics(t, np.linalg.norm(e[:, :3], axis=1), 2.0)
    peak_tau = [
        [_finite_or_none(_max_abs(tau[:, j])) for j in range(tau.shape[1])] for tau in result.tau
    ]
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
    return {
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
    }


def _fmt(x: float | None, spec: str = ".3e") -> str:
    return "-" if x is None else format(x, spec)


def format_metric_table(rows: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """A plain-text table, one row per (label, metrics dict): RMS error per axis and of the
    position, the position RMS over the final 2 s, max position error, peak |τ| over every
    actuator, wall time and outcome."""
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
    """Versions of comanip, numpy, Pinocchio and Python (for meta.json)."""
    import comanip

    try:
        import pinocchio as pin

        pin_version = str(pin.__version__)
    except ImportError:  # pragma: no cover - pin is a dependency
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


def _atomic_write(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` through a temporary file in the same directory and ``os.replace`` it, so a
    reader never sees a half-written file."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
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
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in table:
        writer.writerow([repr(float(v)) for v in row])
    return buf.getvalue()


def save_result(result: SimResult, directory: str | os.PathLike[str]) -> Path:
    """Write ``result`` into ``directory`` (created if needed): the files of :data:`FILES`,
    each atomically. Returns the directory."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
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
    return out


def _indexed(data: Mapping[str, FloatArray], name: str) -> tuple[FloatArray, ...]:
    out = []
    i = 0
    while f"{name}_{i}" in data:
        out.append(np.asarray(data[f"{name}_{i}"]))
        i += 1
    return tuple(out)


def load_result(directory: str | os.PathLike[str]) -> SimResult:
    """Read a directory written by :func:`save_result`.

    Raises
    ------
    ConfigError
        If the directory does not hold a result (names the missing file) or a file is not
        readable as one.
    """
    d = Path(directory)
    for name in ("result.npz", "meta.json"):
        if not (d / name).is_file():
            raise ConfigError(f"{d}: not a comanip result directory (missing {name})")
    try:
        meta = json.loads((d / "meta.json").read_text(encoding="utf-8"))
        with np.load(d / "result.npz", allow_pickle=False) as npz:
            data = {k: np.asarray(npz[k]) for k in npz.files}
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{d}: cannot read the result: {exc}") from exc
    if meta.get("format") != "comanip-result":
        raise ConfigError(f"{d}/meta.json: not a comanip result (format {meta.get('format')!r})")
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
        q=_indexed(data, "q"),
        zeta=_indexed(data, "zeta"),
        tau=_indexed(data, "tau"),
        grasp_wrenches=data["grasp_wrenches"],
        internal_wrenches=data["internal_wrenches"],
        grasp_residual=data["grasp_residual"],
        theta_hat_object=data["theta_hat_object"],
        theta_hat_bodies=_indexed(data, "theta_hat_bodies"),
        success=bool(meta.get("success", False)),
        message=str(meta.get("message", "")),
        wall_time_s=float(meta.get("wall_time_s", 0.0)),
        controller=str(meta.get("controller", "")),
        robot_names=tuple(meta.get("robot_names", ())),
        scenario=dict(meta.get("scenario", {})),
        extras=extras,
        meta={k: v for k, v in meta.items() if k not in known},
    )


def command_line() -> list[str]:
    """The command line of this process (for meta.json)."""
    return list(sys.argv)
