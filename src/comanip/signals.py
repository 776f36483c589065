"""Plain data exchanged between a plant (simulated or real) and a controller.

A controller sees only a :class:`Measurement` and returns a :class:`Command`; nothing else passes
between them, so a controller can be driven by comanip's plant, another simulator or a robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Command", "Measurement"]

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
