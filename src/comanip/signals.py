"""Plain data exchanged between a plant (simulated or real) and a controller.

A controller sees only a :class:`Measurement` and returns a :class:`Command`; nothing else passes
between them, so a controller can be driven by comanip's plant, another simulator or a robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Command", "ControllerDiagnostics", "Measurement"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Measurement:
    """What a controller may measure at time t: the contract every comanip controller assumes.

    Whatever produces it (comanip's Pinocchio or MuJoCo plant, another simulator, a robot's
    state estimator) must follow these conventions; docs/own_simulator.md has a worked example.

    * Units: SI (m, rad, s, m/s, rad/s, N, N·m). World frame W: z up, gravity along −z.
    * Robots in the order of the payload's grasps (robot i holds grasp i); ``reset`` refuses a
      start whose grasp frames do not fit the object's grasps.
    * ``q[i] = (x, y, heading, q_1..n)``: (x, y) the world position of the platform frame P's
      origin, the axle midpoint (not the mass centre); heading the yaw of P's x axis (forward),
      in rad; it may be wrapped to (−π, π] or continuous, the controllers use only its sine and
      cosine. ``q_1..n`` the arm joint positions, with the signs of the description's axes
      (for the reference arm: joint 1 about the vertical, positive counter-clockwise seen from
      above; joint 2 positive raises the tip).
    * ``zeta[i] = (v, ω, q̇_1..n)``: v the velocity of P's origin along P's x axis (forward
      speed, m/s), ω the world-z angular velocity of the platform (rad/s), the joint rates. These
      are the platform's own velocities (from odometry or the state estimate), not the wheel
      rates; a lateral slip, if any, is not part of the measurement (the controllers assume none).
    * Wheel order of the command: ``(τ_R, τ_L, τ_1..n)``, right wheel first (the wheel at −y of
      P), positive torque drives forward; ``F_v = (τ_R + τ_L)/r``, ``M_ω = b (τ_R − τ_L)/r``.
    * ``X_o = (x, y, z, β)``: the object's mass centre in W and its yaw (4-DoF task; wrapping is
      fine, errors are wrapped); ``V_o = (ẋ, ẏ, ż, β̇)``: world-aligned linear velocity of the
      mass centre and the yaw rate.
    * ``t`` is the time of the measurement; ``step(t, measurement)`` is called once per control
      period with t advancing by exactly the period (or ``adapt_time_step`` is set).

    Attributes
    ----------
    t : float
        Time, s.
    q : tuple of ndarray
        Per robot, ``(x, y, heading, q_1..n)``.
    zeta : tuple of ndarray
        Per robot, the reduced velocity ``(v, ω, q̇_1..n)``.
    X_o : ndarray
        Object pose (``(x, y, z, β)`` for the 4-DoF task).
    V_o : ndarray
        World-aligned object velocity (``(ẋ, ẏ, ż, β̇)`` for the 4-DoF task).
    grasp_wrenches : ndarray or None
        Optional measured grasp wrenches, shape (N, k): what each robot applies to the object,
        world-aligned at the grasp point, ``(f_x, f_y, f_z, m_z)``.
    """

    t: float
    q: tuple[FloatArray, ...]
    zeta: tuple[FloatArray, ...]
    X_o: FloatArray
    V_o: FloatArray
    grasp_wrenches: FloatArray | None = None


@dataclass(frozen=True)
class Command:
    """Actuator commands: per robot ``(τ_R, τ_L, τ_1..n)`` (wheel torques, then joint torques)."""

    tau: tuple[FloatArray, ...]


@dataclass(frozen=True)
class ControllerDiagnostics:
    """Internal quantities of one control step.

    Attributes
    ----------
    theta_hat_object : ndarray, shape (13,)
        Object estimate θ̂_o USED for this step's command (the adaptation update made at the end
        of the step shows in the next step's diagnostics).
    theta_hat_bodies : tuple of ndarray
        Per robot, shape (1 + n, 13): platform, links 1..n; the estimates used for this step.
    V_o_r : ndarray, shape (k,)
        Required object velocity (paper eq. 9), world-aligned.
    f_d : ndarray, shape (N, k)
        Desired grasp wrenches ``W⁺ F_o_r + f_int`` (paper eq. 8): what each robot is to apply
        to the object, world-aligned at the grasp point.
    s : ndarray, shape (N, k)
        Grasp velocity errors ``s_i = W_i^T V_o_r - J_i ζ_i``.
    power_flows : tuple of ndarray
        Per robot, shape (n + 2, 2): the virtual power ``(V_r - V)^T (F_r - F)`` (DESIGN §2) at
        every cut -- row 0 the wheels/ground cut of the platform, rows 1..n the joints, row n + 1
        the grasp -- seen from the parent (column 0) and from the child (column 1) side. See
        :func:`comanip.control.recursion.cut_power_flows` for the exact definition and for how
        the actual cut forces F are reconstructed at run time. Empty arrays for a controller that
        has no VDC recursion.
    zeta_r : tuple of ndarray
        Per robot, the required reduced velocity ζ_r (empty for a non-VDC controller).
    t : float
        Time of the step, s.
    """

    theta_hat_object: FloatArray
    theta_hat_bodies: tuple[FloatArray, ...]
    V_o_r: FloatArray
    f_d: FloatArray
    s: FloatArray
    power_flows: tuple[FloatArray, ...]
    zeta_r: tuple[FloatArray, ...] = ()
    t: float = float("nan")
