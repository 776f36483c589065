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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comanip.control.base import (
    BodyEstimate,
    ControllerDiagnostics,
    MeasurementContract,
    TruthEstimates,
)
from comanip.control.reconfig import GraspActivity
from comanip.control.vdc import PaperVDC, VDCSettings
from comanip.errors import ConfigError, DimensionError
from comanip.payload import Payload
from comanip.rigid_body import N_PARAMETERS
from comanip.robots.description import MobileManipulator
from comanip.signals import Command, Measurement
from comanip.spatial import GRAVITY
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
        self._p_grasp = np.array([g.position for g in payload.grasps], dtype=float)
        self._grasp_yaw = np.array([g.yaw for g in payload.grasps], dtype=float)
        self._fast: tuple[Any, Any] | None = None  # the compiled step's buffers (first use)
        self._last: ControllerDiagnostics | None = None
        self._last_step: tuple[float, FloatArray, FloatArray, FloatArray] | None = None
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
        self._last_step = None
        self._reset_activity()
        self._fast_state()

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
        kernels, p = self._fast_state()
        fr = p.frames[0]
        np.concatenate(m.q, out=fr["q"])
        np.concatenate(m.zeta, out=fr["zeta"])
        p.f["X_o"][:] = m.X_o
        X_d, V_d, _ = self.trajectory.evaluate(t)
        p.f["X_d"][:] = X_d
        p.f["V_d"][:] = V_d
        p.i["flags"][kernels.FLAG_NOMINAL] = self._nominal
        p.i["active"][:] = self._active
        p.i["commanded"][:] = self._commanded
        kernels.pd_step(p.layout, p.ib, p.fb, p.frame_buffers[0])
        tau, ds = fr["tau"], p.i["dof_start"]
        taus = tuple(tau[ds[i] : ds[i + 1]].copy() for i in range(self._N))
        f_share, s = fr["f_d"].copy(), fr["s"].copy()
        # the diagnostics are assembled on demand (diagnostics()), not every step
        self._last = None
        self._last_step = (float(t), f_share, s, np.array(V_d, dtype=float))
        return Command(taus)

    def _fast_state(self) -> tuple[Any, Any]:
        """The kernels module and the packed buffers (:func:`comanip.control._kernels.pack_pd`),
        built on first use: importing the kernels imports numba, which a controller built only
        to be validated need not pay for."""
        if self._fast is None:
            from comanip.control import _kernels

            rows = np.zeros(self._N + 1, dtype=np.int64)
            rows[1:] = np.cumsum([r.n_bodies for r in self.robots])
            st = self.settings
            packed = _kernels.pack_pd(
                self.robots,
                p_grasp=self._p_grasp,
                grasp_yaw=self._grasp_yaw,
                alpha=np.asarray(self._alpha, dtype=float),
                body_theta=np.concatenate(st.body_thetas),
                theta_row=rows,
                weight=float(st.object_theta[0] * st.gravity),
                Kp=st.Kp,
                Kd=st.Kd,
                gravity=st.gravity,
            )
            self._fast = (_kernels, packed)
        return self._fast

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
            if self._last_step is None:
                raise RuntimeError("diagnostics() needs a step first: call step(t, measurement)")
            t, f_share, s, V_d = self._last_step
            st = self.settings
            self._last = ControllerDiagnostics(
                theta_hat_object=st.object_theta.copy(),
                theta_hat_bodies=tuple(th.copy() for th in st.body_thetas),
                V_o_r=V_d,
                f_d=f_share,
                s=s,
                power_flows=tuple(np.zeros((0, 2)) for _ in self.robots),
                zeta_r=(),
                t=t,
            )
        return self._last
