"""Desired object trajectories with analytic derivatives.

A trajectory maps time t to ``(X_d, V_d, A_d)``: desired pose, velocity and acceleration in the
task coordinates of the payload (``(x, y, z, β)`` for the 4-DoF task).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError

__all__ = [
    "Hold",
    "PiecewiseQuintic",
    "QuinticSinusoid",
    "Shifted",
    "Trajectory",
    "brahmi2013_trajectory",
    "quintic_blend",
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
        """The held pose with zero velocity and acceleration."""
        X = np.array(self.pose, dtype=float)
        return X, np.zeros_like(X), np.zeros_like(X)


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
