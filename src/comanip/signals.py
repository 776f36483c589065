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
    """What a controller may measure at time t.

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
        Optional measured grasp wrenches, shape (N, k): what each robot applies to the object.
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
