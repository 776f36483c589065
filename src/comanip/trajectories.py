"""Desired object trajectories with analytic derivatives.

A trajectory maps time t to ``(X_d, V_d, A_d)``: desired pose, velocity and acceleration in the
task coordinates of the payload (``(x, y, z, β)`` for the 4-DoF task). For the 6-DoF task the pose
is ``(x, y, z, R_WO row by row)`` (12 numbers) and the velocity and acceleration are world-aligned
``(v; ω)`` and ``(dv/dt; dω/dt)`` (6 numbers each; :class:`PoseWaypoints`, :class:`Hold`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError
from comanip.spatial import axis_angle, rot_x, rot_y, rot_z, unskew

__all__ = [
    "Hold",
    "PiecewiseQuintic",
    "PoseWaypoints",
    "QuinticSinusoid",
    "Shifted",
    "Trajectory",
    "brahmi2013_trajectory",
    "quintic_blend",
    "rotation_log",
    "rpy_matrix",
]

FloatArray = NDArray[np.float64]


class Trajectory(Protocol):
    """Desired object motion."""

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired pose, velocity and acceleration at time t."""
        ...


def quintic_blend(tau: float) -> tuple[float, float, float]:
    """``s(τ) = 10τ³ - 15τ⁴ + 6τ⁵`` and its first two derivatives in τ, τ clamped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    s = tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


@dataclass(frozen=True)
class QuinticSinusoid:
    """A quintic ramp from ``start`` to ``end`` over ``duration`` with a sinusoid on one axis.

    ``X_d(t) = start + (end - start) s(t/T) + amplitude · sin(2π cycles s(t/T)) e_axis``; after T
    it holds ``end``. This is the paper's trajectory (DESIGN §6) with amplitude 0.2 m along x.
    """

    start: FloatArray
    end: FloatArray
    duration: float
    amplitude: float = 0.0
    axis: int = 0
    cycles: float = 1.0

    def __post_init__(self) -> None:
        a = np.array(self.start, dtype=float)
        b = np.array(self.end, dtype=float)
        if a.shape != b.shape or a.ndim != 1:
            raise ConfigError(
                f"trajectory.start and .end must be equal-length vectors, got {a.shape}, {b.shape}"
            )
        if not (np.isfinite(self.duration) and self.duration > 0.0):
            raise ConfigError(f"trajectory.duration must be > 0, got {self.duration}")
        if not 0 <= self.axis < a.size:
            raise ConfigError(f"trajectory.axis must be in [0, {a.size - 1}], got {self.axis}")
        a.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "start", a)
        object.__setattr__(self, "end", b)

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired pose, velocity and acceleration at time t (analytic)."""
        T = self.duration
        s, ds, dds = quintic_blend(t / T)
        ds, dds = ds / T, dds / T**2
        delta = self.end - self.start
        X = self.start + delta * s
        V = delta * ds
        A = delta * dds
        if self.amplitude != 0.0:
            k = 2.0 * np.pi * self.cycles
            X[self.axis] += self.amplitude * np.sin(k * s)
            V[self.axis] += self.amplitude * k * np.cos(k * s) * ds
            A[self.axis] += self.amplitude * (
                k * np.cos(k * s) * dds - k * k * np.sin(k * s) * ds * ds
            )
        return X, V, A


@dataclass(frozen=True)
class Shifted:
    """Another trajectory started at ``start_time``: ``evaluate(t) = inner.evaluate(t −
    start_time)`` (with a :class:`QuinticSinusoid` or :class:`PiecewiseQuintic` inside, it holds
    its start pose before then). For a controller told to go at ``start_time``
    (:meth:`comanip.control.base.MeasurementContract.set_trajectory`)."""

    inner: Trajectory
    start_time: float

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The inner trajectory at ``t − start_time``."""
        return self.inner.evaluate(t - self.start_time)


@dataclass(frozen=True)
class Hold:
    """Stay at a pose."""

    pose: FloatArray

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The held pose with zero velocity and acceleration (6 numbers for a 12-number pose)."""
        X = np.array(self.pose, dtype=float)
        k = 6 if X.size == 12 else X.size
        return X, np.zeros(k), np.zeros(k)


def brahmi2013_trajectory(
    start: ArrayLike = (1.0, 1.1, 1.0, 0.0),
    end: ArrayLike = (1.0, 5.0, 1.2, 0.0),
    duration: float = 10.0,
    amplitude: float = 0.2,
) -> QuinticSinusoid:
    """The reference trajectory of DESIGN §6: (1.0, 1.1, 1.0, 0) → (1.0, 5.0, 1.2, 0) in 10 s with a
    0.2 m sinusoid along x (one period over the ramp)."""
    return QuinticSinusoid(
        np.asarray(start, float), np.asarray(end, float), duration, amplitude, 0, 1.0
    )


@dataclass(frozen=True)
class PiecewiseQuintic:
    """Rest-to-rest quintic segments through waypoints.

    Between ``times[j]`` and ``times[j+1]`` the pose moves from ``waypoints[j]`` to
    ``waypoints[j+1]`` along ``s((t - t_j)/(t_{j+1} - t_j))`` with the quintic blend ``s`` of
    :func:`quintic_blend`, so velocity and acceleration are zero at every waypoint: the motion is
    C² (it stops at each waypoint; it is not an interpolating spline that passes through them at
    speed). Before the first time it holds the first waypoint, after the last the last. Angles are
    interpolated as given (no wrapping). Derivatives are analytic.
    """

    waypoints: FloatArray
    times: FloatArray

    def __post_init__(self) -> None:
        W = np.array(self.waypoints, dtype=float)
        T = np.array(self.times, dtype=float)
        if W.ndim != 2 or W.shape[0] < 2:
            raise ConfigError(
                "trajectory.waypoints must be at least 2 poses of equal length, "
                f"got shape {W.shape}"
            )
        if T.shape != (W.shape[0],):
            raise ConfigError(
                f"trajectory.times must hold one time per waypoint ({W.shape[0]}), got {T.shape}"
            )
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(T))):
            raise ConfigError("trajectory.waypoints and .times must be finite")
        if np.any(np.diff(T) <= 0.0):
            raise ConfigError(f"trajectory.times must be strictly increasing, got {T.tolist()}")
        W.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "waypoints", W)
        object.__setattr__(self, "times", T)

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired pose, velocity and acceleration at time t (analytic)."""
        W, T = self.waypoints, self.times
        if t <= T[0]:
            return W[0].copy(), np.zeros(W.shape[1]), np.zeros(W.shape[1])
        if t >= T[-1]:
            return W[-1].copy(), np.zeros(W.shape[1]), np.zeros(W.shape[1])
        j = int(np.searchsorted(T, t, side="right")) - 1
        h = float(T[j + 1] - T[j])
        s, ds, dds = quintic_blend((t - float(T[j])) / h)
        delta = W[j + 1] - W[j]
        return W[j] + delta * s, delta * (ds / h), delta * (dds / (h * h))


def rpy_matrix(rpy: ArrayLike) -> FloatArray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` of ``rpy = (roll, pitch, yaw)`` (the scenario's and
    URDF's convention)."""
    r, p, y = (float(a) for a in np.asarray(rpy, dtype=float))
    return np.asarray(rot_z(y) @ rot_y(p) @ rot_x(r))


def rotation_log(R: ArrayLike) -> FloatArray:
    """The rotation vector φ (axis times angle, angle in [0, π]) with ``exp(S(φ)) = R``.

    Uses ``angle = atan2(|vee(R - Rᵀ)| / 2, (tr R - 1) / 2)`` (accurate at small angles); near
    π the axis comes from ``R + I`` (the sine term vanishes there).
    """
    M = np.asarray(R, dtype=float)
    w = 0.5 * unskew(M - M.T)
    s = float(np.linalg.norm(w))
    c = 0.5 * (float(np.trace(M)) - 1.0)
    angle = float(np.arctan2(s, c))
    if angle < 1e-12:
        return np.asarray(w, dtype=float)
    if np.pi - angle > 1e-6:
        return np.asarray(w * (angle / s), dtype=float)
    B = 0.5 * (M + np.eye(3))  # = a aᵀ at angle π
    k = int(np.argmax(np.diag(B)))
    a = B[:, k] / np.sqrt(max(B[k, k], 1e-300))
    if s > 0.0 and float(a @ w) < 0.0:
        a = -a
    return np.asarray(a * angle, dtype=float)


@dataclass(frozen=True)
class PoseWaypoints:
    """Rest-to-rest 6-D motion through pose waypoints (the 6-DoF task's trajectory).

    Waypoint j is ``(x, y, z, roll, pitch, yaw)`` with ``R_j = Rz(yaw) Ry(pitch) Rx(roll)``.
    Between ``times[j]`` and ``times[j+1]``, with ``s`` the quintic blend of
    :func:`quintic_blend` of ``τ = (t - t_j) / h_j``::

        p(t) = p_j + (p_{j+1} - p_j) s,     R(t) = R_j exp(S(φ_j) s),   φ_j = log(R_jᵀ R_{j+1})

    i.e. the position along the straight segment and the orientation along the geodesic of
    SO(3). Since ``exp(S(φ) s) φ = φ``, the world angular velocity and acceleration are exactly
    ``ω = R_j φ_j ṡ`` and ``dω/dt = R_j φ_j s̈`` (no further terms), ``ṡ = s'(τ)/h``,
    ``s̈ = s''(τ)/h²``. The pose is returned as 12 numbers ``(p, R row by row)``, the velocity
    and acceleration as world-aligned ``(v; ω)`` and ``(dv/dt; dω/dt)``. Before the first time
    the first waypoint is held, after the last the last. Consecutive orientations must differ
    by less than π (a geodesic is then unique).
    """

    waypoints: FloatArray
    times: FloatArray

    def __post_init__(self) -> None:
        W = np.array(self.waypoints, dtype=float)
        T = np.array(self.times, dtype=float)
        if W.ndim != 2 or W.shape[0] < 2 or W.shape[1] != 6:
            raise ConfigError(
                "trajectory.waypoints must be at least 2 poses (x, y, z, roll, pitch, yaw), "
                f"got shape {W.shape}"
            )
        if T.shape != (W.shape[0],):
            raise ConfigError(
                f"trajectory.times must hold one time per waypoint ({W.shape[0]}), got {T.shape}"
            )
        if not (np.all(np.isfinite(W)) and np.all(np.isfinite(T))):
            raise ConfigError("trajectory.waypoints and .times must be finite")
        if np.any(np.diff(T) <= 0.0):
            raise ConfigError(f"trajectory.times must be strictly increasing, got {T.tolist()}")
        Rs = [rpy_matrix(w[3:]) for w in W]
        for j in range(len(Rs) - 1):
            angle = float(np.linalg.norm(rotation_log(Rs[j].T @ Rs[j + 1])))
            if angle > np.pi - 1e-6:
                raise ConfigError(
                    f"trajectory.waypoints[{j + 1}]: turns {np.degrees(angle):.6g} degrees from "
                    "the previous waypoint; at most 180 degrees less a margin (split the turn)"
                )
        W.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "waypoints", W)
        object.__setattr__(self, "times", T)

    def _rotation(self, j: int) -> tuple[FloatArray, FloatArray]:
        R_j = rpy_matrix(self.waypoints[j, 3:])
        R_next = rpy_matrix(self.waypoints[j + 1, 3:])
        return R_j, rotation_log(R_j.T @ R_next)

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired pose (12), velocity (6) and acceleration (6) at time t (analytic)."""
        W, T = self.waypoints, self.times
        if t <= T[0] or t >= T[-1]:
            w = W[0] if t <= T[0] else W[-1]
            X = np.concatenate([w[:3], rpy_matrix(w[3:]).reshape(9)])
            return X, np.zeros(6), np.zeros(6)
        j = int(np.searchsorted(T, t, side="right")) - 1
        h = float(T[j + 1] - T[j])
        s, ds, dds = quintic_blend((t - float(T[j])) / h)
        ds, dds = ds / h, dds / (h * h)
        dp = W[j + 1, :3] - W[j, :3]
        R_j, phi = self._rotation(j)
        angle = float(np.linalg.norm(phi))
        R = R_j if angle == 0.0 else R_j @ axis_angle(phi / angle, angle * s)
        axis_w = R_j @ phi
        X = np.concatenate([W[j, :3] + dp * s, R.reshape(9)])
        V = np.concatenate([dp * ds, axis_w * ds])
        A = np.concatenate([dp * dds, axis_w * dds])
        return X, V, A
