r"""Array kernels of the controllers' step, batched over robots and bodies.

The controllers' hot path works on stacked arrays (robots with the same number of joints form
one group) with every per-robot constant cached at construction, so that one control step costs
a fixed number of numpy calls whatever N. Each kernel is the same mathematics as a reference
function elsewhere in comanip and is tested against it:

* :class:`ChainBatch` -- :func:`comanip.robots.kinematics.chain_motion` (poses, body Jacobians,
  velocities; the drift ``dJ ζ_r`` along the measured motion) and
  :func:`comanip.control.recursion.backward_recursion` / ``generalized_forces`` /
  ``actuator_torques``;
* :func:`regressor_batch` -- :func:`comanip.rigid_body.regressor`;
* :func:`grasp_kinematics_4dof` and :func:`load_share_4dof` -- the 4-DoF grasp map, its drift and
  the weighted right inverse of :mod:`comanip.payload`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from comanip.rigid_body import N_PARAMETERS, regressor
from comanip.robots.description import MobileManipulator
from comanip.spatial import skew

__all__ = [
    "ChainBatch",
    "grasp_kinematics_4dof",
    "load_share_4dof",
    "regressor_batch",
]

FloatArray = NDArray[np.float64]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.cross`` over the last axis (broadcasting), written out: 3x faster on small stacks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


# --------------------------------------------------------------------------------------------
# regressor
# --------------------------------------------------------------------------------------------


def _regressor_tensor() -> FloatArray:
    """T with ``Y(dV, V, ω, g).ravel() = φ @ T``, ``φ = [dV, vec(ω ⊗ V), g]`` (27 features).

    Y is linear in dV and in g and bilinear in (ω, V) (M dV + C(ω) V + G, DESIGN §2), so probing
    it with unit vectors recovers its coefficients exactly (they are small integers).
    """
    T = np.zeros((27, 6 * N_PARAMETERS))
    z6, z3 = np.zeros(6), np.zeros(3)
    eye6, eye3 = np.eye(6), np.eye(3)
    for a in range(6):
        T[a] = regressor(eye6[a], z6, z3, z3).ravel()
    for a in range(3):
        for c in range(6):
            T[6 + 6 * a + c] = regressor(z6, eye6[c], eye3[a], z3).ravel()
    for a in range(3):
        T[24 + a] = regressor(z6, z6, z3, eye3[a]).ravel()
    T.setflags(write=False)
    return T


_T_REGRESSOR = _regressor_tensor()


def regressor_batch(
    dV_r: FloatArray, V_r: FloatArray, omega: FloatArray, g: FloatArray
) -> FloatArray:
    """:func:`comanip.rigid_body.regressor` for a stack of B bodies, as one matrix product.

    Parameters
    ----------
    dV_r, V_r : ndarray, shape (B, 6)
    omega, g : ndarray, shape (B, 3)

    Returns
    -------
    ndarray, shape (B, 6, 13)
    """
    B = dV_r.shape[0]
    phi = np.empty((B, 27))
    phi[:, :6] = dV_r
    phi[:, 6:24] = (omega[:, :, None] * V_r[:, None, :]).reshape(B, 18)
    phi[:, 24:] = g
    return (phi @ _T_REGRESSOR).reshape(B, 6, N_PARAMETERS)


# --------------------------------------------------------------------------------------------
# payload, 4-DoF task
# --------------------------------------------------------------------------------------------


def grasp_kinematics_4dof(
    p_grasp: FloatArray, X_o: FloatArray, V_o: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Lever arms and grasp-map blocks of the 4-DoF task (payload.grasp_map_blocks).

    Parameters
    ----------
    p_grasp : ndarray, shape (N, 3)
        Grasp points in O.
    X_o, V_o : ndarray, shape (4,)

    Returns
    -------
    r : ndarray, shape (N, 3)
        World-aligned vectors from the mass centre to each grasp, ``R_WO p_i``.
    W : ndarray, shape (N, 4, 4)
        ``W_i = [[I, 0], [(-r_y, r_x, 0), 1]]``: ``F_o = Σ W_i f_i``, grasp velocity ``W_i^T V_o``.
    """
    c, s = np.cos(X_o[3]), np.sin(X_o[3])
    r = np.empty_like(p_grasp)
    r[:, 0] = c * p_grasp[:, 0] - s * p_grasp[:, 1]
    r[:, 1] = s * p_grasp[:, 0] + c * p_grasp[:, 1]
    r[:, 2] = p_grasp[:, 2]
    N = p_grasp.shape[0]
    W = np.zeros((N, 4, 4))
    W[:, 0, 0] = W[:, 1, 1] = W[:, 2, 2] = W[:, 3, 3] = 1.0
    W[:, 3, 0] = -r[:, 1]
    W[:, 3, 1] = r[:, 0]
    return r, W


def load_share_4dof(W: FloatArray, alpha: FloatArray, F_o: FloatArray) -> FloatArray:
    """``W⁺ F_o`` with the weighted right inverse ``Λ W^T (W Λ W^T)^{-1}``, ``Λ = diag(α_i I)``.

    The same inverse as :func:`comanip.payload.load_distribution`, applied without forming it.

    Returns
    -------
    ndarray, shape (N, 4)
    """
    G = np.einsum("n,nij,nkj->ik", alpha, W, W)
    y = np.linalg.solve(G, F_o)
    return np.asarray(alpha[:, None] * np.einsum("nji,j->ni", W, y))


# --------------------------------------------------------------------------------------------
# robot chains
# --------------------------------------------------------------------------------------------


class ChainBatch:
    """Kinematics and force recursion of G robots with the same number n of joints, stacked.

    Index conventions as :mod:`comanip.robots.kinematics`: bodies 0 = P, 1..n links, n + 1 = E;
    ``Ut[:, k]`` (k = 1..n+1) is ``U_{k-1,k}^T`` (entry 0 unused).

    After :meth:`kinematics` the attributes ``R_rel, r_rel, R_W, Ut, J, V`` hold the measured
    state; :meth:`task_jacobian` gives J_i, :meth:`required_motion` V_r and ``dJ ζ_r``.
    """

    def __init__(self, robots: Sequence[MobileManipulator]) -> None:
        robots = tuple(robots)
        n = robots[0].n_joints
        if any(r.n_joints != n for r in robots):
            raise ValueError("ChainBatch needs robots with the same number of joints")
        G = len(robots)
        self.G, self.n, self.nd = G, n, n + 2
        R0 = np.empty((G, n, 3, 3))
        p0 = np.empty((G, n, 3))
        axis = np.empty((G, n, 3))
        pris = np.zeros((G, n), dtype=bool)
        for g_, robot in enumerate(robots):
            for j, joint in enumerate(robot.arm.joints):
                R_, p_ = joint.origin.R, joint.origin.p
                if j == 0:  # the mount is folded into the first joint's fixed transform
                    R_, p_ = robot.mount.R @ R_, robot.mount.p + robot.mount.R @ p_
                R0[g_, j], p0[g_, j], axis[g_, j] = R_, p_, joint.axis
                pris[g_, j] = joint.prismatic
        self._R0, self._p0, self._axis, self._pris = R0, p0, axis, pris
        self._any_pris = bool(pris.any())
        self._K = skew(axis)
        self._K2 = self._K @ self._K
        z = np.zeros((G, n, 6))
        z[..., :3] = np.where(pris[..., None], axis, 0.0)
        z[..., 3:] = np.where(pris[..., None], 0.0, axis)
        self.z = z
        self._tipR = np.array([r.arm.tip.R for r in robots])
        self._tipp = np.array([r.arm.tip.p for r in robots])
        self._wheel_r = np.array([r.platform.wheel_radius for r in robots])
        self._wheel_b = np.array([r.platform.half_track for r in robots])
        nb = n + 2
        self.R_rel = np.zeros((G, nb, 3, 3))
        self.r_rel = np.zeros((G, nb, 3))
        self.R_W = np.zeros((G, nb, 3, 3))
        self.p_W = np.zeros((G, nb, 3))
        self.Ut = np.zeros((G, nb, 6, 6))
        self.J = np.zeros((G, nb, 6, n + 2))
        self.V = np.zeros((G, nb, 6))
        self._qd = np.zeros((G, n))
        self.R_rel[:, n + 1] = self._tipR
        self.r_rel[:, n + 1] = self._tipp
        self.r_rel[:, 1 : n + 1] = p0
        # S(r_rel) of every joint and the tip: constant unless a joint is prismatic.
        self._S_r = skew(self.r_rel[:, 1:])

    def kinematics(self, q: FloatArray, zeta: FloatArray, positions: bool = True) -> None:
        """Poses, velocity transforms, body Jacobians and velocities at (q, ζ), shapes (G, ·).

        ``positions=False`` skips the world positions p_W (the VDC step does not need them)."""
        n = self.n
        qa = q[:, 3:]
        s = np.sin(qa)[..., None, None]
        c = np.cos(qa)[..., None, None]
        Rq = np.eye(3) + s * self._K + (1.0 - c) * self._K2
        if self._any_pris:
            Rq = np.where(self._pris[..., None, None], np.eye(3), Rq)
            shift = np.where(
                self._pris[..., None],
                np.einsum("gjab,gjb->gja", self._R0, self._axis * qa[..., None]),
                0.0,
            )
            self.r_rel[:, 1 : n + 1] = self._p0 + shift
            self._S_r = skew(self.r_rel[:, 1:])
        self.R_rel[:, 1 : n + 1] = self._R0 @ Rq
        ct, st = np.cos(q[:, 2]), np.sin(q[:, 2])
        R_P = self.R_rel[:, 0]
        R_P[:, 0, 0] = ct
        R_P[:, 0, 1] = -st
        R_P[:, 1, 0] = st
        R_P[:, 1, 1] = ct
        R_P[:, 2, 2] = 1.0
        self.r_rel[:, 0, :2] = q[:, :2]
        self.R_W[:, 0] = R_P
        for k in range(1, n + 2):
            self.R_W[:, k] = self.R_W[:, k - 1] @ self.R_rel[:, k]
        if positions:
            self.p_W[:, 0] = self.r_rel[:, 0]
            for k in range(1, n + 2):
                self.p_W[:, k] = self.p_W[:, k - 1] + np.einsum(
                    "gab,gb->ga", self.R_W[:, k - 1], self.r_rel[:, k]
                )
        Rt = np.swapaxes(self.R_rel[:, 1:], -1, -2)
        Ut = self.Ut[:, 1:]
        Ut[..., :3, :3] = Rt
        Ut[..., 3:, 3:] = Rt
        Ut[..., :3, 3:] = -Rt @ self._S_r
        J = self.J
        J[:, 0, 0, 0] = 1.0
        J[:, 0, 5, 1] = 1.0
        for k in range(1, n + 2):
            J[:, k] = self.Ut[:, k] @ J[:, k - 1]
            if k <= n:
                J[:, k, :, 1 + k] += self.z[:, k - 1]
        self.V = np.einsum("gkij,gj->gki", J, zeta)
        self._qd = zeta[:, 2:]

    def task_jacobian(self) -> FloatArray:
        """J_i of the 4-DoF task, shape (G, 4, n + 2): rows x, y, z, ω_z, world-aligned."""
        R = self.R_W[:, -1]
        J_E = self.J[:, -1]
        J_i = np.empty((self.G, 4, self.nd))
        J_i[:, :3] = R @ J_E[:, :3]
        J_i[:, 3] = np.einsum("ga,gaj->gj", R[:, 2], J_E[:, 3:])
        return J_i

    def drift(self, V_r: FloatArray) -> FloatArray:
        """``dJ_k ζ_r`` for every body along the measured motion, shape (G, n + 2, 6).

        ``D_0 = 0``, ``D_k = (d/dt U_{k-1,k}^T) V_r,k-1 + U_{k-1,k}^T D_{k-1}`` with the rate of
        the transform from the measured joint rate (kinematics._transform_rate_times).
        """
        n = self.n
        # c_k = (d/dt U_{k-1,k}^T) V_r,k-1 for every joint at once. Revolute (ω = a q̇ in B_k):
        # -blockdiag(S(ω), S(ω)) U^T V_r,k-1; prismatic (v = a q̇): [-v × (R^T ω_r,k-1); 0].
        Ut = self.Ut[:, 1 : n + 1]
        y = np.einsum("gkij,gkj->gki", Ut, V_r[:, :n])
        w = self._axis * self._qd[..., None]
        c = -_cross(w[:, :, None, :], y.reshape(self.G, n, 2, 3)).reshape(self.G, n, 6)
        if self._any_pris:
            pri = np.zeros_like(c)
            Rt_w = np.einsum("gkij,gkj->gki", Ut[..., 3:, 3:], V_r[:, :n, 3:])
            pri[..., :3] = -_cross(w, Rt_w)
            c = np.where(self._pris[..., None], pri, c)
        D = np.empty_like(V_r)
        D[:, 0] = 0.0
        D[:, 1] = c[:, 0]
        for k in range(2, n + 2):
            D[:, k] = np.einsum("gij,gj->gi", self.Ut[:, k], D[:, k - 1])
            if k <= n:
                D[:, k] += c[:, k - 1]
        return D

    def task_drift(self, V_r: FloatArray, D: FloatArray) -> FloatArray:
        """``dJ_i ζ_r`` of the 4-DoF task from ``V_r = J ζ_r`` and ``D = dJ ζ_r``, shape (G, 4).

        ``d/dt (R_WE x) = R_WE (ω_E × x + ẋ)`` with ω_E the measured angular velocity in E.
        """
        R = self.R_W[:, -1]
        wE = self.V[:, -1, 3:]
        rates = _cross(wE[:, None, :], V_r[:, -1].reshape(-1, 2, 3)) + D[:, -1].reshape(-1, 2, 3)
        lin, ang = rates[:, 0], rates[:, 1]
        out = np.empty((self.G, 4))
        out[:, :3] = np.einsum("gab,gb->ga", R, lin)
        out[:, 3] = np.einsum("ga,ga->g", R[:, 2], ang)
        return out

    def tip_wrench(self, f: FloatArray) -> FloatArray:
        """4-D task wrenches (G, 4) as 6-D wrenches in E (recursion.tip_wrench), shape (G, 6)."""
        R = self.R_W[:, -1]
        F = np.empty((self.G, 6))
        F[:, :3] = np.einsum("gba,gb->ga", R, f[:, :3])
        F[:, 3:] = f[:, 3, None] * R[:, 2]
        return F

    def backward(self, F_star: FloatArray, F_E: FloatArray) -> FloatArray:
        """Cut forces (recursion.backward_recursion), shape (G, n + 2, 6)."""
        n = self.n
        F = np.empty((self.G, n + 2, 6))
        F[:, n + 1] = F_E
        for k in range(n, -1, -1):
            F[:, k] = F_star[:, k] + np.einsum("gji,gj->gi", self.Ut[:, k + 1], F[:, k + 1])
        return F

    def generalized_forces(self, F_cut: FloatArray) -> FloatArray:
        """``u = (F_P[0], F_P[5], z_j^T F_Bj)``, shape (G, n + 2)."""
        u = np.empty((self.G, self.nd))
        u[:, 0] = F_cut[:, 0, 0]
        u[:, 1] = F_cut[:, 0, 5]
        u[:, 2:] = np.einsum("gjc,gjc->gj", self.z, F_cut[:, 1 : self.n + 1])
        return u

    def actuator_torques(self, u: FloatArray) -> FloatArray:
        """``τ_R,L = (r/2)(F_v ± M_ω/b)``, joint torques unchanged, shape (G, n + 2)."""
        tau = u.copy()
        half_r = 0.5 * self._wheel_r
        m = u[:, 1] / self._wheel_b
        tau[:, 0] = half_r * (u[:, 0] + m)
        tau[:, 1] = half_r * (u[:, 0] - m)
        return tau
