r"""Spatial algebra in the notation of Zhu's Virtual Decomposition Control.

Conventions (used everywhere in comanip; see ``docs/notation.md``)
------------------------------------------------------------------
* SI units, radians. World frame W has z up; gravity acceleration is (0, 0, -9.81).
* A 6-D velocity of frame A is ``V_A = [v; ω]`` -- linear part first -- with components
  expressed in A, v being the velocity of A's origin. A force/moment vector is ``F_A = [f; m]``,
  the moment taken about A's origin, components in A.
* Zhu's transform from frame B to frame A (eq. 15 of Brahmi et al. 2013)::

      U_AB = [[R_AB,            0   ],
              [skew(r_AB) R_AB, R_AB]]

  with R_AB the orientation of B in A and r_AB the origin of B in A. Forces map as
  ``F_A = U_AB F_B``; velocities of rigidly connected frames as ``V_B = U_AB^T V_A``. Power is
  invariant: ``V_B^T F_B = V_A^T F_A``.
* Across a 1-DoF joint with unit axis ``a`` expressed in the child frame B:
  ``V_B = U_AB^T V_A + z q̇`` with ``z = [0; a]`` (revolute) or ``[a; 0]`` (prismatic). The joint
  torque (force) carried by the cut force F_B is ``z^T F_B``.
* Time derivatives of 6-D vectors are derivatives of their body-frame components.

Every function here is pure (no state) and accepts a leading batch axis where noted.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import DimensionError

__all__ = [
    "GRAVITY",
    "axis_angle",
    "force_transform",
    "joint_motion_vector",
    "rot_x",
    "rot_y",
    "rot_z",
    "skew",
    "unskew",
    "velocity_transform",
    "velocity_transform_rate",
    "wrap_angle",
    "yaw_of",
]

FloatArray = NDArray[np.float64]

GRAVITY: float = 9.81
"""Magnitude of the gravity acceleration, m/s² (world gravity is (0, 0, -GRAVITY))."""


def _as_vec3(v: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(v, dtype=float)
    if arr.shape[-1:] != (3,):
        raise DimensionError(f"{name} must have shape (..., 3), got {arr.shape}")
    return arr


def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix S(v) with ``S(v) @ x == cross(v, x)``.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    a = _as_vec3(v, "v")
    S = np.zeros((*a.shape[:-1], 3, 3))
    S[..., 0, 1] = -a[..., 2]
    S[..., 0, 2] = a[..., 1]
    S[..., 1, 0] = a[..., 2]
    S[..., 1, 2] = -a[..., 0]
    S[..., 2, 0] = -a[..., 1]
    S[..., 2, 1] = a[..., 0]
    return S


def unskew(S: ArrayLike) -> FloatArray:
    """Vector of a skew-symmetric matrix (the inverse of :func:`skew`).

    The antisymmetric part is used, so ``unskew(skew(v)) == v`` exactly and a slightly
    non-skew input is projected.
    """
    M = np.asarray(S, dtype=float)
    if M.shape[-2:] != (3, 3):
        raise DimensionError(f"S must have shape (..., 3, 3), got {M.shape}")
    return 0.5 * np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]],
        axis=-1,
    )


def rot_x(angle: float) -> FloatArray:
    """Rotation matrix about the x axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> FloatArray:
    """Rotation matrix about the y axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> FloatArray:
    """Rotation matrix about the z axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def axis_angle(axis: ArrayLike, angle: float) -> FloatArray:
    """Rotation by ``angle`` about the unit vector ``axis`` (Rodrigues' formula).

    The axis is normalised; a zero axis raises :class:`DimensionError`.
    """
    a = _as_vec3(axis, "axis")
    if a.shape != (3,):
        raise DimensionError(f"axis must have shape (3,), got {a.shape}")
    n = float(np.linalg.norm(a))
    if not n > 0.0:
        raise DimensionError(f"axis must be non-zero, got {a.tolist()}")
    K = skew(a / n)
    return np.asarray(np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K))


def force_transform(R_AB: ArrayLike, r_AB: ArrayLike) -> FloatArray:
    """Zhu's force/moment transform U_AB from frame B to frame A (paper eq. 15).

    ``F_A = U_AB @ F_B`` with ``U_AB = [[R_AB, 0], [skew(r_AB) R_AB, R_AB]]``.

    Parameters
    ----------
    R_AB : array_like, shape (..., 3, 3)
        Orientation of B in A.
    r_AB : array_like, shape (..., 3)
        Origin of B in A.

    Returns
    -------
    ndarray, shape (..., 6, 6)
    """
    R = np.asarray(R_AB, dtype=float)
    r = _as_vec3(r_AB, "r_AB")
    if R.shape[-2:] != (3, 3):
        raise DimensionError(f"R_AB must have shape (..., 3, 3), got {R.shape}")
    batch = np.broadcast_shapes(R.shape[:-2], r.shape[:-1])
    U = np.zeros((*batch, 6, 6))
    U[..., :3, :3] = R
    U[..., 3:, 3:] = R
    U[..., 3:, :3] = skew(r) @ R
    return U


def velocity_transform(R_AB: ArrayLike, r_AB: ArrayLike) -> FloatArray:
    """The velocity transform ``U_AB^T``: ``V_B = U_AB^T @ V_A`` for rigidly connected frames."""
    return np.swapaxes(force_transform(R_AB, r_AB), -1, -2)


def velocity_transform_rate(
    R_AB: ArrayLike,
    r_AB: ArrayLike,
    omega_rel: ArrayLike,
    v_rel: ArrayLike | None = None,
) -> FloatArray:
    """Time derivative of ``U_AB^T`` when B moves relative to A.

    B rotates relative to A with angular velocity ``omega_rel`` and its origin moves with
    velocity ``v_rel``, both expressed in B (for a revolute joint of axis a: ``omega_rel = a q̇``,
    ``v_rel = 0``; for a prismatic joint: ``omega_rel = 0``, ``v_rel = a q̇``). With
    ``Ṙ_AB = R_AB S(ω_rel)`` and ``ṙ_AB = R_AB v_rel``::

        U_AB^T      = [[R^T, -R^T S(r)], [0, R^T]]
        d/dt U_AB^T = [[Ṙ^T, -(Ṙ^T S(r) + R^T S(ṙ))], [0, Ṙ^T]],   Ṙ^T = -S(ω) R^T

    It is what the forward recursion of required accelerations needs:
    ``dV_B = U_AB^T dV_A + (d/dt U_AB^T) V_A + z q̈``.
    """
    R = np.asarray(R_AB, dtype=float)
    r = _as_vec3(r_AB, "r_AB")
    w = _as_vec3(omega_rel, "omega_rel")
    v = np.zeros(3) if v_rel is None else _as_vec3(v_rel, "v_rel")
    Rt = np.swapaxes(R, -1, -2)
    Sw = skew(w)
    dRt = -Sw @ Rt  # d/dt R^T = (R S(ω))^T = -S(ω) R^T
    r_dot = (R @ v[..., None])[..., 0]
    batch = np.broadcast_shapes(R.shape[:-2], r.shape[:-1], w.shape[:-1], v.shape[:-1])
    D = np.zeros((*batch, 6, 6))
    D[..., :3, :3] = dRt
    D[..., 3:, 3:] = dRt
    # U^T upper-right block is -R^T S(r); its derivative is -(dR^T S(r) + R^T S(ṙ)).
    D[..., :3, 3:] = -(dRt @ skew(r) + Rt @ skew(r_dot))
    return D


def joint_motion_vector(axis: ArrayLike, prismatic: bool) -> FloatArray:
    """The joint's 6-D motion vector z: ``[0; a]`` (revolute) or ``[a; 0]`` (prismatic)."""
    a = _as_vec3(axis, "axis")
    z = np.zeros(6)
    if prismatic:
        z[:3] = a
    else:
        z[3:] = a
    return z


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap an angle (or array of angles) to [-π, π)."""
    a = np.asarray(angle, dtype=float)
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    # Just below -π the modulo rounds up to 2π, which would give +π: fold it back.
    return np.asarray(np.where(w >= np.pi, w - 2.0 * np.pi, w), dtype=float)


def yaw_of(R: ArrayLike) -> float:
    """Yaw of a frame about world z: ``atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])``.

    For ``R = rot_z(ψ) @ P`` with P a pitch (rotation about a horizontal axis of the yawed frame,
    as produced by a yaw joint followed by pitch joints, like the reference arm) this returns ψ
    for every pitch short of ±π, and its rate is the world-z angular velocity. The plain yaw of
    the x axis, ``atan2(R[1, 0], R[0, 0])``, would jump by π once the pitch passes the vertical.
    """
    M = np.asarray(R, dtype=float)
    return float(np.arctan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1]))
