r"""The safe stop of a robot that has let go of the object (a failure, or a release event).

A released robot is no longer part of the closed chain and must not be driven by the team
controller's law any more (its required motion assumes a grasp it does not have). Its own
low-level law takes over, in generalized forces dual to ``ζ = (v, ω, q̇_1..n)``::

    u = G(q; θ̂) + [ -k_v v,  -k_ω ω,  K_p (q_hold - q_arm) - K_d q̇_arm ]
    τ = (τ_R, τ_L, τ_1..n) with τ_R,L = (r/2)(F_v ± M_ω/b)

* the platform brakes: viscous braking on the forward speed and the yaw rate;
* the arm holds the configuration it had when the stop began (``q_hold``), with a PD about it;
* ``G(q; θ̂)`` compensates gravity with the ESTIMATED parameters of the robot's bodies (those of
  the controller at the moment the stop began, never the plant's truth), computed by the VDC
  backward recursion with every body's net force set to its gravity wrench and no tip load
  (``Σ_k J_kᵀ G_k``, as in :class:`comanip.control.GraspPD`).

Default gains (:class:`SafeStopSettings`), for the reference robot of DESIGN §3 (about 8 kg and
30 kg·m² about the axle; link 2 has 1.25 kg·m² about joint 2, joint 1 about 2.3 kg·m²):
``k_v = 50 N/(m/s)`` and ``k_ω = 100 N·m/(rad/s)`` stop the platform with time constants of about
0.16 s and 0.3 s; ``K_p = 200 N·m/rad`` turns the gravity-model error of θ̂(0) = 0.5 θ (about
2.5 N·m on joint 2) into a droop of about 0.01 rad; ``K_d = 30 N·m/(rad/s)`` damps link 2 almost
critically (ζ ≈ 0.95) and keeps ``K_d T / I ≈ 0.02`` at T = 1 ms, far inside the zero-order-hold
limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError, DimensionError
from comanip.rigid_body import N_PARAMETERS
from comanip.robots.description import MobileManipulator
from comanip.spatial import GRAVITY

__all__ = ["SafeStop", "SafeStopSettings"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class SafeStopSettings:
    """Gains of :class:`SafeStop` (module docstring for the defaults).

    Parameters
    ----------
    k_v : float
        Braking on the forward speed, N/(m/s).
    k_omega : float
        Braking on the yaw rate, N·m/(rad/s).
    Kp : float
        Stiffness about the held arm configuration, N·m/rad (N/m for a prismatic joint).
    Kd : float
        Damping of the arm joints, N·m/(rad/s) (N/(m/s) for a prismatic joint).
    """

    k_v: float = 50.0
    k_omega: float = 100.0
    Kp: float = 200.0
    Kd: float = 30.0

    def __post_init__(self) -> None:
        for name in ("k_v", "k_omega", "Kp", "Kd"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (np.isfinite(v) and v >= 0.0):
                raise ConfigError(f"SafeStopSettings.{name} must be finite and >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))


class SafeStop:
    """Brake the platform and hold the arm of one robot (module docstring).

    Parameters
    ----------
    robot : MobileManipulator
        The robot (geometry only is used).
    body_thetas : array_like, shape (1 + n, 13)
        ESTIMATED parameters of its platform and links (for the gravity compensation).
    q_hold : array_like, shape (3 + n,)
        The configuration when the stop began; its arm part is held.
    settings : SafeStopSettings, optional
    gravity : float
        Gravity acceleration magnitude the estimates assume, m/s².

    Raises
    ------
    DimensionError
        If ``body_thetas`` or ``q_hold`` has the wrong shape.
    ConfigError
        If a value is not finite.
    """

    def __init__(
        self,
        robot: MobileManipulator,
        body_thetas: ArrayLike,
        q_hold: ArrayLike,
        settings: SafeStopSettings | None = None,
        gravity: float = GRAVITY,
    ) -> None:
        th = np.array(body_thetas, dtype=float)
        if th.shape != (robot.n_bodies, N_PARAMETERS):
            raise DimensionError(
                f"body_thetas must have shape ({robot.n_bodies}, 13) for robot {robot.name!r}, "
                f"got {th.shape}"
            )
        q = np.array(q_hold, dtype=float)
        if q.shape != (robot.nq,):
            raise DimensionError(f"q_hold must have shape ({robot.nq},), got {q.shape}")
        if not (np.all(np.isfinite(th)) and np.all(np.isfinite(q)) and np.isfinite(gravity)):
            raise ConfigError("SafeStop: body_thetas, q_hold and gravity must be finite")
        self.robot = robot
        self.settings = settings if settings is not None else SafeStopSettings()
        self.gravity = float(gravity)
        self._theta = th
        self._q_arm_hold = q[3:].copy()
        self._nb = robot.n_bodies
        self._fast: tuple[Any, ...] | None = None  # the kernel's arrays, built on first use

    @property
    def q_hold(self) -> FloatArray:
        """The held arm configuration (q_1..n)."""
        return self._q_arm_hold.copy()

    def _run(self, q: ArrayLike, zeta: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(u, τ) of the stop law at the measured (q, ζ), one kernel call."""
        if self._fast is None:
            from comanip.control import _kernels  # numba: imported on use (fast start)

            st = self.settings
            packed = _kernels.pack_safe_stop(
                self.robot,
                body_theta=self._theta,
                q_hold=self._q_arm_hold,
                gravity=self.gravity,
                k_v=st.k_v,
                k_omega=st.k_omega,
                Kp=st.Kp,
                Kd=st.Kd,
            )
            self._fast = (_kernels, packed)
        kernels, p = self._fast
        fr = p.frames[0]
        fr["q"][:] = np.asarray(q, dtype=float).reshape(self.robot.nq)
        fr["zeta"][:] = np.asarray(zeta, dtype=float).reshape(self.robot.n_dof)
        kernels.safe_stop_command(p.layout, p.ib, p.fb, p.frame_buffers[0])
        return fr["u"].copy(), fr["tau"].copy()

    def generalized_forces(self, q: ArrayLike, zeta: ArrayLike) -> FloatArray:
        """``u = (F_v, M_ω, τ_1..n)`` of the stop law at the measured (q, ζ)."""
        return self._run(q, zeta)[0]

    def command(self, q: ArrayLike, zeta: ArrayLike) -> FloatArray:
        """Actuator torques ``(τ_R, τ_L, τ_1..n)`` at the measured (q, ζ)."""
        return self._run(q, zeta)[1]
