"""The plant's data types: its state, the solution of its dynamics at a state, its energy, and
the defaults of its constraint stabilisation.

They live apart from :mod:`comanip.plant` (which re-exports them) because every plant backend
and every stage uses them, while :mod:`comanip.plant` imports Pinocchio and SciPy's LAPACK: a
run on the compiled backend then starts without loading either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_BAUMGARTE",
    "DEFAULT_SINGULARITY_TOLERANCE",
    "Energy",
    "PlantAccelerations",
    "PlantState",
]

FloatArray = NDArray[np.float64]

DEFAULT_BAUMGARTE: tuple[float, float] = (20.0, 20.0)
"""Default Baumgarte gains (α, β) of ``ë + 2 α ė + β² e = 0``, 1/s."""

DEFAULT_SINGULARITY_TOLERANCE: float = 1e-12
"""Default lower bound on the reciprocal condition number of the Jacobi-scaled G = A H⁻¹ Aᵀ."""


@dataclass(frozen=True)
class PlantState:
    """The explicit state of the plant, which is also what a controller may measure.

    Attributes
    ----------
    t : float
        Time, s.
    q : tuple of ndarray
        Per robot ``(x, y, heading, q_1..n)``.
    zeta : tuple of ndarray
        Per robot the reduced velocity ``(v, ω, q̇_1..n)``.
    X_o : ndarray, shape (4,)
        Object pose ``(x, y, z, β)`` of its mass centre.
    V_o : ndarray, shape (4,)
        World-aligned object velocity ``(ẋ, ẏ, ż, β̇)``.
    attached : tuple of bool
        Which grasps are currently held.
    """

    t: float
    q: tuple[FloatArray, ...]
    zeta: tuple[FloatArray, ...]
    X_o: FloatArray
    V_o: FloatArray
    attached: tuple[bool, ...]


@dataclass(frozen=True)
class PlantAccelerations:
    """The solution of the KKT system at one state.

    Attributes
    ----------
    dzeta : tuple of ndarray
        Per robot ζ̇.
    dV_o : ndarray, shape (4,)
        Object acceleration (world-aligned).
    grasp_wrenches : ndarray, shape (N, 4)
        Wrench robot i applies to the object, world-aligned at the grasp point
        ``(f_x, f_y, f_z, m_z)``; zero rows for released grasps.
    """

    dzeta: tuple[FloatArray, ...]
    dV_o: FloatArray
    grasp_wrenches: FloatArray


@dataclass(frozen=True)
class Energy:
    """Mechanical energy of the whole system (robots and object), J."""

    kinetic: float
    potential: float

    @property
    def total(self) -> float:
        """Kinetic plus potential energy."""
        return self.kinetic + self.potential
