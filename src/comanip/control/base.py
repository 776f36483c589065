r"""The controller protocol, its diagnostics, and the parameter estimates a controller starts from.

A controller is driven only through :class:`Controller`: ``reset(measurement)`` once, then
``step(t, measurement) -> Command`` at its control period (zero-order hold), with
``diagnostics()`` describing the last step. It keeps its own state (the estimates θ̂) and reads
nothing global, so any simulator or robot can drive it.

A VDC controller knows the geometry of the robots and of the payload (their descriptions) and
nothing of their true inertias: the initial estimates, the bounds and the adaptation gains are
given explicitly as :class:`BodyEstimate` s. :func:`default_estimates` builds DESIGN §5's choices
(θ̂(0) = 0.5 θ, bounds ``[min(0.1θ, 3θ) - 0.05, max(0.1θ, 3θ) + 0.05]``, ρ = 10) from the true
inertias -- a helper for scenario builders and tests, never called by a controller.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.adaptation import ParameterBounds, parameter_bounds
from comanip.errors import ConfigError, DimensionError
from comanip.interfaces import Controller, ReconfigurableController
from comanip.payload import Payload, grasp_poses
from comanip.rigid_body import N_PARAMETERS
from comanip.robots.description import MobileManipulator
from comanip.robots.kinematics import grasp_pose
from comanip.signals import ControllerDiagnostics, Measurement
from comanip.spatial import wrap_angle
from comanip.trajectories import Trajectory

__all__ = [
    "DEFAULT_START_TOLERANCE",
    "BodyEstimate",
    "Controller",
    "ControllerDiagnostics",
    "MeasurementContract",
    "ReconfigurableController",
    "TruthEstimates",
    "default_estimates",
    "estimates_from_truth",
]

FloatArray = NDArray[np.float64]

DEFAULT_START_TOLERANCE = 1e-3
"""Largest distance (m) and yaw error (rad) between a robot's measured grasp frame and its grasp
on the measured object that :meth:`MeasurementContract.check_start` accepts."""


def _float_array(value: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{name} must be numeric, got {value!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class BodyEstimate:
    """Initial estimate, bounds and adaptation gain of one body's 13 parameters (DESIGN §2).

    Parameters
    ----------
    theta0 : array_like, shape (13,)
        Initial estimate θ̂(0), inside ``bounds``.
    bounds : ParameterBounds
        Element-wise projection bounds (13 entries); the true θ must lie inside them for the
        stability argument.
    rho : float or array_like, shape (13,)
        Adaptation gains ρ >= 0 (0: this body does not adapt).

    Raises
    ------
    ConfigError, DimensionError
        If a value has the wrong shape, is not finite, or θ̂(0) lies outside the bounds.
    """

    theta0: FloatArray
    bounds: ParameterBounds
    rho: float | FloatArray = 10.0

    def __post_init__(self) -> None:
        th = _float_array(self.theta0, "BodyEstimate.theta0")
        if th.shape != (N_PARAMETERS,):
            raise DimensionError(f"BodyEstimate.theta0 must have shape (13,), got {th.shape}")
        if not isinstance(self.bounds, ParameterBounds):
            raise ConfigError(
                f"BodyEstimate.bounds must be a ParameterBounds, got {type(self.bounds).__name__}"
            )
        if self.bounds.lower.shape != (N_PARAMETERS,):
            raise DimensionError(
                f"BodyEstimate.bounds must have 13 entries, got {self.bounds.lower.shape}"
            )
        outside = np.flatnonzero((th < self.bounds.lower) | (th > self.bounds.upper))
        if outside.size:
            j = int(outside[0])
            raise ConfigError(
                f"BodyEstimate.theta0[{j}] = {th[j]:.6g} lies outside its bounds "
                f"[{self.bounds.lower[j]:.6g}, {self.bounds.upper[j]:.6g}]"
            )
        rho = _float_array(self.rho, "BodyEstimate.rho")
        if rho.shape not in ((), (N_PARAMETERS,)):
            raise DimensionError(
                f"BodyEstimate.rho must be a scalar or have shape (13,), got {rho.shape}"
            )
        if np.any(rho < 0.0):
            raise ConfigError(f"BodyEstimate.rho must be >= 0, got {rho.tolist()}")
        th.setflags(write=False)
        object.__setattr__(self, "theta0", th)
        if rho.shape == ():
            object.__setattr__(self, "rho", float(rho))
        else:
            rho.setflags(write=False)
            object.__setattr__(self, "rho", rho)

    def rho_vector(self) -> FloatArray:
        """ρ as a (13,) array."""
        # (np.full and a copy: the values broadcast_to(...).copy() gives, at a third of its
        # cost, seven times per controller)
        if isinstance(self.rho, float):
            return np.full(N_PARAMETERS, self.rho)
        return np.broadcast_to(np.asarray(self.rho, dtype=float), (N_PARAMETERS,)).copy()

    def with_rho(self, rho: float | ArrayLike) -> BodyEstimate:
        """The same estimate with another adaptation gain."""
        value: float | FloatArray = rho if isinstance(rho, float) else np.asarray(rho, float)
        return BodyEstimate(self.theta0, self.bounds, value)

    def with_theta0(self, theta0: ArrayLike) -> BodyEstimate:
        """The same bounds and gain from another initial estimate."""
        return BodyEstimate(np.asarray(theta0, dtype=float), self.bounds, self.rho)


@dataclass(frozen=True)
class TruthEstimates:
    """The true parameter vectors, for ``default_estimates`` and the ``oracle`` baseline only.

    Attributes
    ----------
    theta_object : ndarray, shape (13,)
    theta_bodies : tuple of ndarray
        Per robot, shape (1 + n, 13): platform, links 1..n.
    """

    theta_object: FloatArray
    theta_bodies: tuple[FloatArray, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        tho = _float_array(self.theta_object, "TruthEstimates.theta_object")
        if tho.shape != (N_PARAMETERS,):
            raise DimensionError(
                f"TruthEstimates.theta_object must have shape (13,), got {tho.shape}"
            )
        bodies = []
        for i, th in enumerate(self.theta_bodies):
            arr = _float_array(th, f"TruthEstimates.theta_bodies[{i}]")
            if arr.ndim != 2 or arr.shape[1] != N_PARAMETERS:
                raise DimensionError(
                    f"TruthEstimates.theta_bodies[{i}] must have shape (n_bodies, 13), "
                    f"got {arr.shape}"
                )
            arr.setflags(write=False)
            bodies.append(arr)
        tho.setflags(write=False)
        object.__setattr__(self, "theta_object", tho)
        object.__setattr__(self, "theta_bodies", tuple(bodies))

    @staticmethod
    def from_models(robots: Sequence[MobileManipulator], payload: Payload) -> TruthEstimates:
        """Read the true θ of every body from the descriptions (scenario builders, tests)."""
        return TruthEstimates(
            payload.inertia.theta(),
            tuple(np.array([b.theta() for b in r.body_inertias()]) for r in robots),
        )

    def check_against(self, robots: Sequence[MobileManipulator]) -> None:
        """Raise ConfigError unless there is one (1 + n, 13) array per robot."""
        if len(self.theta_bodies) != len(robots):
            raise ConfigError(
                f"truth: theta_bodies has {len(self.theta_bodies)} entries, "
                f"expected one per robot ({len(robots)})"
            )
        for i, (th, robot) in enumerate(zip(self.theta_bodies, robots, strict=True)):
            if th.shape != (robot.n_bodies, N_PARAMETERS):
                raise ConfigError(
                    f"truth: theta_bodies[{i}] has shape {th.shape}, robot {robot.name!r} "
                    f"needs ({robot.n_bodies}, 13)"
                )


def _estimate(
    theta: FloatArray, factor: float, rho: float, low: float, high: float, margin: float
) -> BodyEstimate:
    bounds = parameter_bounds(theta, low, high, margin)
    return BodyEstimate(factor * theta, bounds, rho)


def estimates_from_truth(
    truth: TruthEstimates,
    initial_factor: float = 0.5,
    rho: float = 10.0,
    low: float = 0.1,
    high: float = 3.0,
    margin: float = 0.05,
) -> tuple[BodyEstimate, tuple[tuple[BodyEstimate, ...], ...]]:
    """DESIGN §5's estimates from the true parameter vectors (see :func:`default_estimates`)."""
    if not (np.isfinite(initial_factor) and low <= initial_factor <= high):
        raise ConfigError(
            f"initial_factor must lie in [low, high] = [{low}, {high}] so that θ̂(0) is inside "
            f"the bounds, got {initial_factor}"
        )
    if not (np.isfinite(rho) and rho >= 0.0):
        raise ConfigError(f"rho must be >= 0 and finite, got {rho}")
    obj = _estimate(truth.theta_object, initial_factor, rho, low, high, margin)
    bodies = tuple(
        tuple(_estimate(th, initial_factor, rho, low, high, margin) for th in robot_theta)
        for robot_theta in truth.theta_bodies
    )
    return obj, bodies


def default_estimates(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    initial_factor: float = 0.5,
    rho: float = 10.0,
    low: float = 0.1,
    high: float = 3.0,
    margin: float = 0.05,
) -> tuple[BodyEstimate, tuple[tuple[BodyEstimate, ...], ...]]:
    """DESIGN §5's choices built from the TRUE inertias (for scenario builders, not controllers).

    For the object and every body (platform, links) of every robot: ``θ̂(0) = initial_factor θ``,
    bounds ``[min(low θ, high θ) - margin, max(low θ, high θ) + margin]`` element-wise
    (:func:`comanip.adaptation.parameter_bounds`), adaptation gain ``ρ = rho``.

    Returns
    -------
    (BodyEstimate, tuple of tuple of BodyEstimate)
        The object's estimate, and per robot the estimates of (platform, link 1, ..., link n).

    Raises
    ------
    ConfigError
        If ``initial_factor`` is outside [low, high] (θ̂(0) would leave the bounds), ρ < 0, or
        the bound factors are invalid.
    """
    return estimates_from_truth(
        TruthEstimates.from_models(robots, payload), initial_factor, rho, low, high, margin
    )


class MeasurementContract:
    """What every built-in controller checks of the measurements it is driven with.

    * :meth:`check_start` (called by ``reset``): every robot's grasp frame, computed from its
      measured ``q`` with the controller's own kinematics, lies within :attr:`start_tolerance`
      (m, and rad for the yaw) of its grasp on the measured object -- robots given in another
      order than the payload's grasps, or a start that does not fit the grasp geometry, are
      refused with a :class:`~comanip.errors.ConfigError` naming the robot and the distance.
      Robots whose grasp the caller will open (``set_grasp_active(i, False)`` after ``reset``)
      must stand at their grasp too, or be listed in :attr:`open_at_start`.
    * :meth:`time_step` (called by ``step``): consecutive steps are one control period apart
      (to 1e-6 of it); another interval is refused unless :attr:`adapt_time_step` is True, in
      which case the controller integrates over the actual interval.
    * :meth:`set_trajectory`: the desired trajectory may be replaced between steps (hold a pose
      while another simulator settles, then go).

    Attributes
    ----------
    start_tolerance : float
        See :meth:`check_start` (default :data:`DEFAULT_START_TOLERANCE`).
    adapt_time_step : bool
        Accept steps at any positive interval (default False: refuse).
    open_at_start : frozenset of int
        Robots exempt from the start check (their grasp is open at the start).
    """

    robots: tuple[MobileManipulator, ...]
    payload: Payload
    trajectory: Trajectory
    start_tolerance: float = DEFAULT_START_TOLERANCE
    adapt_time_step: bool = False
    open_at_start: frozenset[int] = frozenset()
    _last_step_t: float | None = None

    @property
    def period(self) -> float:  # pragma: no cover - every controller overrides it
        """Control period, s."""
        raise NotImplementedError

    def check_start(self, measurement: Measurement) -> None:
        """Refuse a start that does not fit the grasp geometry (class docstring).

        Raises
        ------
        ConfigError
            Naming the first robot whose grasp frame is farther than ``start_tolerance`` from its
            grasp, the distance, and the grasp it is closest to when that is another one.
        """
        tol = float(self.start_tolerance)
        X_o = np.asarray(measurement.X_o, dtype=float)
        targets = grasp_poses(self.payload, X_o)
        k = self.payload.task_dim
        for i, robot in enumerate(self.robots):
            if i in self.open_at_start:
                continue
            pose = grasp_pose(robot, np.asarray(measurement.q[i], dtype=float), k)
            distance = float(np.linalg.norm(pose[:3] - targets[i, :3]))
            if k == 4:
                yaw_error = abs(float(wrap_angle(pose[3] - targets[i, 3])))
            else:  # the angle of the rotation between the grasp frame and its grasp
                R_err = pose[3:].reshape(3, 3).T @ targets[i, 3:].reshape(3, 3)
                yaw_error = float(np.arccos(np.clip(0.5 * (np.trace(R_err) - 1.0), -1.0, 1.0)))
            if distance <= tol and yaw_error <= tol:
                continue
            gaps = np.linalg.norm(targets[:, :3] - pose[:3], axis=1)
            nearest = int(np.argmin(gaps))
            hint = (
                f"; it is {gaps[nearest]:.3g} m from grasp {nearest} (robots in another order "
                "than the payload's grasps?)"
                if nearest != i and gaps[nearest] <= tol
                else ""
            )
            raise ConfigError(
                f"reset: robot {i} ({robot.name!r}): its grasp frame is {distance:.3g} m and "
                f"{yaw_error:.3g} rad from grasp {i} of the measured object; allowed "
                f"start_tolerance {tol:g}{hint}"
            )

    def time_step(self, t: float) -> float:
        """The interval since the previous step (the period at the first step after ``reset``).

        Raises
        ------
        ConfigError
            If the interval is not one period (to 1e-6 of it) and ``adapt_time_step`` is False,
            or if t does not advance.
        """
        T = float(self.period)
        last = self._last_step_t
        self._last_step_t = float(t)
        if last is None:
            return T
        dt = float(t) - last
        if self.adapt_time_step and dt > 0.0:
            return dt
        if abs(dt - T) > 1e-6 * T:
            self._last_step_t = last  # a refused step leaves the controller as it was
            raise ConfigError(
                f"step: t = {t:.9g} s is {dt:.6g} s after the previous step, but the control "
                f"period is {T:g} s; call step once per period, or set adapt_time_step = True "
                "to integrate over the actual interval"
            )
        return T

    def _forget_time(self) -> None:
        self._last_step_t = None

    def set_trajectory(self, trajectory: Trajectory) -> None:
        """Replace the desired object trajectory; the next step follows it (no other state
        changes: estimates, grasp activity and the time check carry on).

        Raises
        ------
        ConfigError
            If ``trajectory`` has no ``evaluate(t)`` giving pose, velocity and acceleration of
            the task's dimension.
        """
        evaluate = getattr(trajectory, "evaluate", None)
        if not callable(evaluate):
            raise ConfigError(
                f"set_trajectory: trajectory must have evaluate(t), got {type(trajectory).__name__}"
            )
        t = 0.0 if self._last_step_t is None else self._last_step_t
        k = self.payload.task_dim
        values = evaluate(t)
        shapes = [np.shape(v) for v in values]
        if len(values) != 3 or shapes[0] not in ((k,), (12,)) or shapes[1] != (k,):
            raise ConfigError(
                f"set_trajectory: evaluate(t) must return (pose, velocity, acceleration) of the "
                f"{k}-D task, got shapes {shapes}"
            )
        self.trajectory = trajectory
