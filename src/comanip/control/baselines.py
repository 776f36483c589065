r"""Baselines: VDC with frozen estimates (``fixed``), with the true parameters (``oracle``), and a
grasp-level PD with gravity compensation (``pd``).

* :func:`make_fixed` -- :class:`~comanip.control.vdc.PaperVDC` with adaptation off, at the
  initial estimates (what adaptation buys is the difference to ``paper``).
* :func:`make_oracle` -- the same with θ̂ = θ_true for every body and the object and adaptation
  off (the best the scheme can do with a perfect model; the rank-11 regressor would let an
  adapting oracle drift along the unexcited directions, so it does not adapt).
* :class:`GraspPD` -- per robot, in task space, with no model of the dynamics beyond gravity::

      u_i = G_i(q_i) + J_i^T (f_share,i + K_p (X_g,d - X_g) + K_d (V_g,d - V_g))

  ``G_i(q)`` compensates the gravity of robot i's own bodies with the ESTIMATED parameters
  (the same θ̂(0) the adaptive controller starts from, by default 0.5 θ_true: the PD has no
  adaptation, so its gravity model stays wrong and the position loop takes up the rest);
  ``f_share = W⁺ (0, 0, m̂_o g, 0)`` carries the object's weight with the estimated mass m̂_o
  = θ̂_o[0]; ``X_g,d = grasp_poses(payload, X_d)`` and ``V_g,d = W_i(X_d)^T V_d`` are the grasp
  poses and velocities of the desired object trajectory (yaw error wrapped); ``X_g`` is the
  measured grasp-frame pose and ``V_g = J_i ζ_i``. The gravity term is computed by the VDC
  backward recursion with every body's net force set to its gravity wrench ``G_B(θ̂)`` (zero
  velocity and acceleration), which is ``Σ_k J_k^T G_k``.

  Reconfiguration (:mod:`comanip.control.reconfig`): an inactive grasp gets no weight share
  (W⁺ over the active grasps), its robot keeps tracking its grasp pose of the desired trajectory
  (the PD already feeds back the grasp pose); a robot not commanded gets zero torques.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from comanip.control._batch import ChainBatch, grasp_kinematics_4dof, load_share_4dof
from comanip.control.base import (
    BodyEstimate,
    ControllerDiagnostics,
    MeasurementContract,
    TruthEstimates,
)
from comanip.control.reconfig import GraspActivity, active_load_share
from comanip.control.vdc import PaperVDC, VDCSettings
from comanip.errors import ConfigError, DimensionError
from comanip.payload import Payload, grasp_poses
from comanip.rigid_body import N_PARAMETERS, gravity_wrench
from comanip.robots.description import MobileManipulator
from comanip.signals import Command, Measurement
from comanip.spatial import GRAVITY, wrap_angle
from comanip.trajectories import Trajectory

__all__ = ["GraspPD", "PDSettings", "make_fixed", "make_oracle"]

FloatArray = NDArray[np.float64]


def make_fixed(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    settings: VDCSettings,
) -> PaperVDC:
    """PaperVDC with adaptation off: every estimate stays at its θ̂(0) (``settings.adapt`` is
    overridden)."""
    return PaperVDC(robots, payload, trajectory, replace(settings, adapt=False))


def make_oracle(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    trajectory: Trajectory,
    settings: VDCSettings,
    true_estimates: TruthEstimates,
) -> PaperVDC:
    """PaperVDC with θ̂ = θ_true everywhere and adaptation off.

    The bounds and gains of ``settings`` are kept; each true θ must lie inside its bounds.

    Raises
    ------
    ConfigError
        If ``true_estimates`` does not match the robots, or a true θ is outside its bounds.
    """
    true_estimates.check_against(robots)

    def swap(est: BodyEstimate, theta: FloatArray, name: str) -> BodyEstimate:
        try:
            return est.with_theta0(theta)
        except ConfigError as exc:
            raise ConfigError(f"oracle: the true θ of {name} is outside its bounds: {exc}") from exc

    obj = swap(settings.object_estimate, true_estimates.theta_object, "the object")
    bodies = tuple(
        tuple(
            swap(est, th, f"robot {i} body {j}")
            for j, (est, th) in enumerate(zip(robot_est, robot_th, strict=True))
        )
        for i, (robot_est, robot_th) in enumerate(
            zip(settings.body_estimates, true_estimates.theta_bodies, strict=True)
        )
    )
    oracle = replace(settings, object_estimate=obj, body_estimates=bodies, adapt=False)
    return PaperVDC(robots, payload, trajectory, oracle)


@dataclass(frozen=True, kw_only=True)
class PDSettings:
    """Settings of :class:`GraspPD`.

    Parameters
    ----------
    period : float
        Control period, s.
    Kp : array_like, shape (k,)
        Diagonal stiffness on the grasp pose error (x, y, z in N/m, yaw in N·m/rad), the same
        for every robot.
    Kd : array_like, shape (k,)
        Diagonal damping on the grasp velocity error (N/(m/s), N·m/(rad/s)).
    object_theta : array_like, shape (13,)
        Estimated object parameters (only the mass θ[0] is used: the object's weight share).
    body_thetas : tuple of array_like
        Per robot, (1 + n, 13): estimated parameters of the platform and links for the gravity
        compensation.
    load_weights : array_like, shape (N,), optional
        Shares α_i of the object's weight (default equal).
    gravity : float
        Gravity acceleration magnitude, m/s².
    """

    period: float = 1e-3
    Kp: FloatArray
    Kd: FloatArray
    object_theta: FloatArray
    body_thetas: tuple[FloatArray, ...]
    load_weights: FloatArray | None = None
    gravity: float = GRAVITY

    def __post_init__(self) -> None:
        if not (np.isfinite(self.period) and self.period > 0.0):
            raise ConfigError(f"period must be > 0 and finite, got {self.period}")
        for name in ("Kp", "Kd"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.ndim != 1 or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
                raise ConfigError(f"{name} must be a 1-D array of finite values >= 0, got {arr}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        th = np.array(self.object_theta, dtype=float)
        if th.shape != (N_PARAMETERS,):
            raise DimensionError(f"object_theta must have shape (13,), got {th.shape}")
        object.__setattr__(self, "object_theta", th)
        bodies = []
        for i, b in enumerate(self.body_thetas):
            arr = np.array(b, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != N_PARAMETERS:
                raise DimensionError(
                    f"body_thetas[{i}] must have shape (n_bodies, 13), got {arr.shape}"
                )
            bodies.append(arr)
        object.__setattr__(self, "body_thetas", tuple(bodies))
        if self.load_weights is not None:
            w = np.array(self.load_weights, dtype=float)
            if w.ndim != 1 or np.any(~np.isfinite(w)) or np.any(w <= 0.0):
                raise ConfigError(f"load_weights must be finite and > 0, got {w}")
            object.__setattr__(self, "load_weights", w)


class GraspPD(MeasurementContract, GraspActivity):
    """Grasp-level PD plus gravity compensation (module docstring).

    Parameters
    ----------
    robots, payload, trajectory
        As for :class:`~comanip.control.vdc.PaperVDC`.
    settings : PDSettings
    """

    def __init__(
        self,
        robots: Sequence[MobileManipulator],
        payload: Payload,
        trajectory: Trajectory,
        settings: PDSettings,
    ) -> None:
        self.robots = tuple(robots)
        self.payload = payload
        self.trajectory = trajectory
        self.settings = settings
        N = len(self.robots)
        k = payload.task_dim
        if k != 4:
            raise ConfigError(f"payload.task_dim = {k}: GraspPD implements the 4-DoF task only")
        if payload.n_grasps != N or N == 0:
            raise ConfigError(
                f"robots: {N} given but the payload has {payload.n_grasps} grasps; one robot per "
                "grasp is required"
            )
        if settings.Kp.shape != (k,) or settings.Kd.shape != (k,):
            raise ConfigError(
                f"Kp and Kd must have shape ({k},), got {settings.Kp.shape} and {settings.Kd.shape}"
            )
        if len(settings.body_thetas) != N:
            raise ConfigError(
                f"body_thetas has {len(settings.body_thetas)} entries, expected one per robot ({N})"
            )
        for i, (th, robot) in enumerate(zip(settings.body_thetas, self.robots, strict=True)):
            if th.shape != (robot.n_bodies, N_PARAMETERS):
                raise ConfigError(
                    f"body_thetas[{i}] must have shape ({robot.n_bodies}, 13), got {th.shape}"
                )
        if settings.load_weights is not None and settings.load_weights.shape != (N,):
            raise ConfigError(
                f"load_weights must have one entry per robot ({N}), got "
                f"{settings.load_weights.shape}"
            )
        self._alpha = (
            np.full(N, 1.0 / N) if settings.load_weights is None else settings.load_weights
        )
        self._N, self._k = N, k
        self._p_grasp = np.array([g.position for g in payload.grasps])
        self._batches = [ChainBatch([robot]) for robot in self.robots]
        self._last: ControllerDiagnostics | None = None
        self._init_activity(N)

    @property
    def period(self) -> float:
        """Control period, s."""
        return self.settings.period

    def reset(self, measurement: Measurement) -> None:
        """Forget the last diagnostics; every grasp active and every robot commanded again
        (checks the number of robots and that the start fits the grasp geometry,
        :meth:`~comanip.control.base.MeasurementContract.check_start`)."""
        if len(measurement.q) != self._N or len(measurement.zeta) != self._N:
            raise DimensionError(
                f"measurement must hold one q and one zeta per robot ({self._N}), got "
                f"{len(measurement.q)} and {len(measurement.zeta)}"
            )
        self.check_start(measurement)
        self._forget_time()
        self._last = None
        self._reset_activity()

    def step(self, t: float, measurement: Measurement) -> Command:
        """The PD command at time t (refuses a time step other than the period unless
        ``adapt_time_step``: a PD has no state to integrate, but a caller at another rate than
        it was tuned for should know)."""
        m = measurement
        if len(m.q) != self._N or len(m.zeta) != self._N:
            raise DimensionError(
                f"measurement must hold one q and one zeta per robot ({self._N}), got "
                f"{len(m.q)} and {len(m.zeta)}"
            )
        self.time_step(t)
        st = self.settings
        g = st.gravity
        X_o = np.asarray(m.X_o, dtype=float)
        X_d, V_d, _ = self.trajectory.evaluate(t)
        _, W = grasp_kinematics_4dof(self._p_grasp, X_o, np.asarray(m.V_o, dtype=float))
        weight = np.array([0.0, 0.0, st.object_theta[0] * g, 0.0])
        if self._nominal:
            f_share = load_share_4dof(W, self._alpha, weight)
        else:
            f_share = active_load_share(W, self._alpha, self._active, weight)
        X_gd = grasp_poses(self.payload, X_d)
        _, W_d = grasp_kinematics_4dof(self._p_grasp, np.asarray(X_d, float), V_d)
        V_gd = np.einsum("nji,j->ni", W_d, V_d)
        taus = []
        s = np.empty((self._N, self._k))
        for i, (robot, batch) in enumerate(zip(self.robots, self._batches, strict=True)):
            q = np.asarray(m.q[i], dtype=float)[None]
            zeta = np.asarray(m.zeta[i], dtype=float)[None]
            batch.kinematics(q, zeta)
            J_i = batch.task_jacobian()[0]
            p_E = batch.p_W[0, -1]
            R_E = batch.R_W[0, -1]
            X_g = np.array([*p_E, np.arctan2(R_E[1, 0], R_E[0, 0])])
            e_x = X_gd[i] - X_g
            e_x[3] = float(wrap_angle(e_x[3]))
            s[i] = V_gd[i] - J_i @ zeta[0]
            tip = f_share[i] + st.Kp * e_x + st.Kd * s[i]
            nb = robot.n_bodies
            G_B = gravity_wrench(st.body_thetas[i], g * batch.R_W[0, :nb, 2, :])
            F_cut = batch.backward(G_B[None], batch.tip_wrench(tip[None]))
            tau = batch.actuator_torques(batch.generalized_forces(F_cut))[0]
            taus.append(tau if self._commanded[i] else np.zeros_like(tau))
        self._last = ControllerDiagnostics(
            theta_hat_object=st.object_theta.copy(),
            theta_hat_bodies=tuple(th.copy() for th in st.body_thetas),
            V_o_r=np.array(V_d, dtype=float),
            f_d=f_share,
            s=s,
            power_flows=tuple(np.zeros((0, 2)) for _ in self.robots),
            zeta_r=(),
            t=float(t),
        )
        return Command(tuple(taus))

    def diagnostics(self, power_flows: bool = True) -> ControllerDiagnostics:
        """The last step's quantities: the estimates used for gravity compensation, ``V_o_r`` =
        the desired object velocity V_d, ``f_d`` = the weight shares, ``s = V_g,d - V_g``; a PD
        has no virtual power flows (empty arrays, whatever ``power_flows`` says).

        Raises
        ------
        RuntimeError
            Before the first step.
        """
        if self._last is None:
            raise RuntimeError("diagnostics() needs a step first: call step(t, measurement)")
        return self._last
