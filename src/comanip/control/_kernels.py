r"""Compiled (numba) kernels of the controllers' step: one call per control period.

Every controller of the 4-DoF task (``paper``, ``zhu``, ``fixed``, ``oracle``: :mod:`vdc`;
``pd``: :mod:`baselines`; the release stop: :mod:`safe_stop`) runs its whole step in one kernel
over flat float64 arrays built once at construction from the descriptions (geometry only; the
estimates come in the settings). The kernels are the same mathematics as the readable functions,
which stay as the oracles the tests compare against (tests/test_control_kernels.py):

* the chain's forward recursion -- :func:`comanip.robots.kinematics.chain_motion` (poses,
  velocity transforms ``U_{k-1,k}^T``, body velocities, the drift ``dJ ζ_r`` along the measured
  motion) and the task Jacobian and its rate (``task_jacobian``, ``task_jacobian_rate``);
* the 13-parameter regressor Y (DESIGN §2, :func:`comanip.rigid_body.regressor`), applied as
  ``Y θ̂`` and ``Y^T (V_r - V)`` without forming Y, from a sparse table of its coefficients read
  off the readable regressor at import (Y is linear in dV and g and bilinear in (ω, V), with
  small integer coefficients, so the table is exact);
* the backward recursion, generalized forces and actuator torques
  (:func:`comanip.control.recursion.backward_recursion`, ``generalized_forces``,
  ``actuator_torques``; DESIGN §5.5, paper eqs. 20-23);
* the 4-DoF grasp kinematics and load distribution (:mod:`comanip.payload`: grasp-map blocks,
  the weighted right inverse ``Λ W^T (W Λ W^T)^{-1}`` of eq. 8 over the active grasps, the
  equal-sharing internal part; :mod:`comanip.control.reconfig`);
* the projected adaptation (:func:`comanip.adaptation.projected_step`).

The module is controller-side only: it never imports comanip.plant, comanip.compiled or
pinocchio (tests check it). It imports numba, so the controllers import it on their first step,
not at construction (``comanip validate`` builds a controller and must stay light).

Fused use from another compiled function: :func:`controller_advance` (module end) documents the
array contract.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from comanip.rigid_body import N_PARAMETERS, regressor
from comanip.robots.description import MobileManipulator

__all__ = [
    "Chains",
    "Packed",
    "Workspace",
    "build_chains",
    "build_workspace",
    "controller_advance",
    "internal_part",
    "load_share",
    "pack_pd",
    "pack_safe_stop",
    "pack_vdc",
    "pd_step",
    "projected_step",
    "regressor_table",
    "safe_stop_command",
    "vdc_step",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
MaskArray = NDArray[Any]  # bool or int64: nonzero entries are set

# Status codes of the step kernels (the Python side raises the matching comanip error).
OK = 0
SINGULAR = 1  # info[0]: the robot; cond[robot] its condition number
NOT_FINITE = 2  # info[0]: the first non-finite entry of Y^T (V_r - V) (flat index)


# --------------------------------------------------------------------------------------------
# constant arrays built once from the descriptions
# --------------------------------------------------------------------------------------------


class Chains(NamedTuple):
    """The geometry of N robots as flat arrays (numba takes a NamedTuple of arrays).

    Chain bodies per robot i: P, links 1..n_i, E (``n_i + 2``), rows ``body_start[i]`` on;
    joints rows ``joint_start[i]`` on; velocity coordinates ``(v, ω, q̇_1..n)`` at
    ``dof_start[i]``; configuration ``(x, y, heading, q_1..n)`` at ``q_start[i]``. The mount is
    folded into the first joint's fixed transform, as in :mod:`comanip.robots.kinematics`.
    """

    n_joints: IntArray  # (N,)
    joint_start: IntArray  # (N + 1,)
    body_start: IntArray  # (N + 1,)
    dof_start: IntArray  # (N + 1,)
    q_start: IntArray  # (N + 1,)
    R0: FloatArray  # (J, 3, 3) fixed rotation before each joint
    p0: FloatArray  # (J, 3) fixed translation before each joint
    axis: FloatArray  # (J, 3)
    prismatic: MaskArray  # (J,)
    tip_R: FloatArray  # (N, 3, 3)
    tip_p: FloatArray  # (N, 3)
    wheel_radius: FloatArray  # (N,)
    half_track: FloatArray  # (N,)


class Workspace(NamedTuple):
    """Per-body arrays the kernels fill every step (allocated once, rows as Chains.body_start).

    After a step they hold the measured state's kinematics: relative and world rotations,
    positions, velocities V, required V_r and dV_r, the end frame's body Jacobian J_E.
    """

    R_rel: FloatArray  # (C, 3, 3)
    r_rel: FloatArray  # (C, 3)
    R_W: FloatArray  # (C, 3, 3)
    p_W: FloatArray  # (C, 3)
    V: FloatArray  # (C, 6)
    V_r: FloatArray  # (C, 6)
    dV_r: FloatArray  # (C, 6)
    drift_c: FloatArray  # (C, 6) per-joint term of dJ ζ_r
    J_E: FloatArray  # (N, 6, nd_max)
    Jinv: FloatArray  # (N, nd_max, 4)


def build_chains(robots: tuple[MobileManipulator, ...]) -> Chains:
    """The flat geometry arrays of ``robots`` (their inertias are not read)."""
    n = np.array([r.n_joints for r in robots], dtype=np.int64)
    N = len(robots)

    def starts(sizes: IntArray) -> IntArray:
        out = np.zeros(N + 1, dtype=np.int64)
        out[1:] = np.cumsum(sizes)
        return out

    R0, p0, axis, pris = [], [], [], []
    for robot in robots:
        for j, joint in enumerate(robot.arm.joints):
            R_, p_ = joint.origin.R, joint.origin.p
            if j == 0:  # the mount is folded into the first joint's fixed transform
                R_, p_ = robot.mount.R @ R_, robot.mount.p + robot.mount.R @ p_
            R0.append(R_)
            p0.append(p_)
            axis.append(joint.axis)
            pris.append(bool(joint.prismatic))
    J = len(R0)
    return Chains(
        n_joints=n,
        joint_start=starts(n),
        body_start=starts(n + 2),
        dof_start=starts(n + 2),
        q_start=starts(n + 3),
        R0=np.array(R0, dtype=float).reshape(J, 3, 3),
        p0=np.array(p0, dtype=float).reshape(J, 3),
        axis=np.array(axis, dtype=float).reshape(J, 3),
        prismatic=np.array(pris, dtype=np.bool_).reshape(J),
        tip_R=np.array([r.arm.tip.R for r in robots], dtype=float),
        tip_p=np.array([r.arm.tip.p for r in robots], dtype=float),
        wheel_radius=np.array([r.platform.wheel_radius for r in robots], dtype=float),
        half_track=np.array([r.platform.half_track for r in robots], dtype=float),
    )


def build_workspace(chains: Chains) -> Workspace:
    """Zeroed work arrays for ``chains``."""
    C = int(chains.body_start[-1])
    N = chains.n_joints.shape[0]
    nd_max = int(chains.n_joints.max()) + 2
    return Workspace(
        R_rel=np.zeros((C, 3, 3)),
        r_rel=np.zeros((C, 3)),
        R_W=np.zeros((C, 3, 3)),
        p_W=np.zeros((C, 3)),
        V=np.zeros((C, 6)),
        V_r=np.zeros((C, 6)),
        dV_r=np.zeros((C, 6)),
        drift_c=np.zeros((C, 6)),
        J_E=np.zeros((N, 6, nd_max)),
        Jinv=np.zeros((N, nd_max, 4)),
    )


def regressor_table() -> tuple[IntArray, IntArray, IntArray, FloatArray]:
    """The non-zero coefficients of Y as (feature, row, column, coefficient) arrays.

    ``Y[row, col] = Σ coef φ[feature]`` with ``φ = [dV (6), ω_a V_c at 6 + 6a + c (18), g (3)]``.
    Y (DESIGN §2, :func:`comanip.rigid_body.regressor`) is linear in dV and g and bilinear in
    (ω, V), so probing the readable regressor with unit vectors gives its coefficients exactly.
    """
    T = np.zeros((27, 6, N_PARAMETERS))
    z6, z3 = np.zeros(6), np.zeros(3)
    eye6, eye3 = np.eye(6), np.eye(3)
    for a in range(6):
        T[a] = regressor(eye6[a], z6, z3, z3)
    for a in range(3):
        for c in range(6):
            T[6 + 6 * a + c] = regressor(z6, eye6[c], eye3[a], z3)
    for a in range(3):
        T[24 + a] = regressor(z6, z6, z3, eye3[a])
    feat, row, col = np.nonzero(T)
    return (
        feat.astype(np.int64),
        row.astype(np.int64),
        col.astype(np.int64),
        T[feat, row, col].astype(float),
    )


_FEAT, _ROW, _COL, _COEF = regressor_table()


# --------------------------------------------------------------------------------------------
# small dense helpers
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _cross(a: FloatArray, b: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@njit(cache=True)
def _mat3(A: FloatArray, B: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """``out = A B`` for 3x3 matrices (out may not alias A or B)."""
    for a in range(3):
        for b in range(3):
            out[a, b] = A[a, 0] * B[0, b] + A[a, 1] * B[1, b] + A[a, 2] * B[2, b]


@njit(cache=True)
def _ut(R: FloatArray, r: FloatArray, x: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """``out = U^T x`` with ``U^T = [[R^T, -R^T S(r)], [0, R^T]]`` (out may not alias x)."""
    d0 = x[0] - (r[1] * x[5] - r[2] * x[4])
    d1 = x[1] - (r[2] * x[3] - r[0] * x[5])
    d2 = x[2] - (r[0] * x[4] - r[1] * x[3])
    for a in range(3):
        out[a] = R[0, a] * d0 + R[1, a] * d1 + R[2, a] * d2
        out[3 + a] = R[0, a] * x[3] + R[1, a] * x[4] + R[2, a] * x[5]


@njit(cache=True)
def _u(R: FloatArray, r: FloatArray, F: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """``out = U F = [R f; r × (R f) + R n]`` (the transpose of :func:`_ut`)."""
    f0 = R[0, 0] * F[0] + R[0, 1] * F[1] + R[0, 2] * F[2]
    f1 = R[1, 0] * F[0] + R[1, 1] * F[1] + R[1, 2] * F[2]
    f2 = R[2, 0] * F[0] + R[2, 1] * F[1] + R[2, 2] * F[2]
    n0 = R[0, 0] * F[3] + R[0, 1] * F[4] + R[0, 2] * F[5]
    n1 = R[1, 0] * F[3] + R[1, 1] * F[4] + R[1, 2] * F[5]
    n2 = R[2, 0] * F[3] + R[2, 1] * F[4] + R[2, 2] * F[5]
    out[0], out[1], out[2] = f0, f1, f2
    out[3] = r[1] * f2 - r[2] * f1 + n0
    out[4] = r[2] * f0 - r[0] * f2 + n1
    out[5] = r[0] * f1 - r[1] * f0 + n2


@njit(cache=True)
def _invert(A: FloatArray, out: FloatArray) -> bool:  # pragma: no cover
    """Gauss-Jordan inverse with partial pivoting of a small square A; False if singular."""
    n = A.shape[0]
    M = np.empty((n, 2 * n))
    for i in range(n):
        for j in range(n):
            M[i, j] = A[i, j]
            M[i, n + j] = 1.0 if i == j else 0.0
    for col in range(n):
        piv = col
        best = abs(M[col, col])
        for i in range(col + 1, n):
            if abs(M[i, col]) > best:
                best = abs(M[i, col])
                piv = i
        if not best > 0.0:
            return False
        if piv != col:
            for j in range(2 * n):
                tmp = M[col, j]
                M[col, j] = M[piv, j]
                M[piv, j] = tmp
        d = 1.0 / M[col, col]
        for j in range(2 * n):
            M[col, j] *= d
        for i in range(n):
            if i != col:
                f = M[i, col]
                if f != 0.0:
                    for j in range(2 * n):
                        M[i, j] -= f * M[col, j]
    for i in range(n):
        for j in range(n):
            out[i, j] = M[i, n + j]
    return True


@njit(cache=True)
def _sym_eig_extremes(A: FloatArray) -> tuple[float, float]:  # pragma: no cover
    """Largest and smallest eigenvalue of a small symmetric matrix (cyclic Jacobi)."""
    n = A.shape[0]
    M = A.copy()
    for _sweep in range(100):
        off = 0.0
        scale = 0.0
        for i in range(n):
            scale += M[i, i] * M[i, i]
            for j in range(i + 1, n):
                off += M[i, j] * M[i, j]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                if M[p, q] == 0.0:
                    continue
                theta = (M[q, q] - M[p, p]) / (2.0 * M[p, q])
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    mkp, mkq = M[k, p], M[k, q]
                    M[k, p] = c * mkp - s * mkq
                    M[k, q] = s * mkp + c * mkq
                for k in range(n):
                    mpk, mqk = M[p, k], M[q, k]
                    M[p, k] = c * mpk - s * mqk
                    M[q, k] = s * mpk + c * mqk
    lo = M[0, 0]
    hi = M[0, 0]
    for i in range(1, n):
        lo = min(lo, M[i, i])
        hi = max(hi, M[i, i])
    return hi, lo


@njit(cache=True)
def _right_inverse(J: FloatArray, Jinv: FloatArray) -> float:  # pragma: no cover
    """``J⁻¹`` (square) or ``J⁺ = J^T (J J^T)⁻¹`` (wide, full row rank) into Jinv; returns the
    condition number (1-norm for a square J, the ratio of the singular values otherwise, as
    :func:`comanip.control.recursion.required_reduced_motion`); inf if singular."""
    k, m = J.shape
    if m == k:
        if not _invert(J, Jinv):
            Jinv[:, :] = np.nan
            return np.inf
        n1 = 0.0
        n2 = 0.0
        for j in range(k):
            c1 = 0.0
            c2 = 0.0
            for i in range(k):
                c1 += abs(J[i, j])
                c2 += abs(Jinv[i, j])
            n1 = max(n1, c1)
            n2 = max(n2, c2)
        return n1 * n2
    G = np.empty((k, k))
    for a in range(k):
        for b in range(k):
            acc = 0.0
            for j in range(m):
                acc += J[a, j] * J[b, j]
            G[a, b] = acc
    hi, lo = _sym_eig_extremes(G)
    Ginv = np.empty((k, k))
    if not (lo > 0.0 and _invert(G, Ginv)):
        Jinv[:, :] = np.nan
        return np.inf
    for j in range(m):
        for b in range(k):
            acc = 0.0
            for a in range(k):
                acc += J[a, j] * Ginv[a, b]
            Jinv[j, b] = acc
    return float(np.sqrt(hi / lo))


@njit(cache=True)
def _wrap(a: float) -> float:  # pragma: no cover
    """comanip.spatial.wrap_angle: to [-π, π)."""
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    if w >= np.pi:
        w -= 2.0 * np.pi
    return w


# --------------------------------------------------------------------------------------------
# robot chains
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _chain_kinematics(
    ch: Chains, ws: Workspace, i: int, q: FloatArray, zeta: FloatArray, positions: bool
) -> None:  # pragma: no cover
    """Poses, measured body velocities and the end frame's body Jacobian of robot i
    (kinematics.chain_poses, body_jacobians, chain_motion's V)."""
    n = ch.n_joints[i]
    b0 = ch.body_start[i]
    j0 = ch.joint_start[i]
    q0 = ch.q_start[i]
    d0 = ch.dof_start[i]
    nd = n + 2
    Rq = np.empty((3, 3))
    # relative transforms
    ct, st = np.cos(q[q0 + 2]), np.sin(q[q0 + 2])
    R = ws.R_rel[b0]
    R[:, :] = 0.0
    R[0, 0], R[0, 1], R[1, 0], R[1, 1], R[2, 2] = ct, -st, st, ct, 1.0
    ws.r_rel[b0, 0], ws.r_rel[b0, 1], ws.r_rel[b0, 2] = q[q0], q[q0 + 1], 0.0
    for j in range(n):
        R0 = ch.R0[j0 + j]
        a = ch.axis[j0 + j]
        qa = q[q0 + 3 + j]
        Rk = ws.R_rel[b0 + 1 + j]
        rk = ws.r_rel[b0 + 1 + j]
        if ch.prismatic[j0 + j]:
            Rk[:, :] = R0
            for c in range(3):
                rk[c] = ch.p0[j0 + j, c] + qa * (
                    R0[c, 0] * a[0] + R0[c, 1] * a[1] + R0[c, 2] * a[2]
                )
        else:
            s, c_ = np.sin(qa), np.cos(qa)
            # Rodrigues: Rq = I + s K + (1 - c) K², K = S(a), K² = a a^T - |a|² I
            v = 1.0 - c_
            aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
            Rq[0, 0] = 1.0 + v * (a[0] * a[0] - aa)
            Rq[1, 1] = 1.0 + v * (a[1] * a[1] - aa)
            Rq[2, 2] = 1.0 + v * (a[2] * a[2] - aa)
            Rq[0, 1] = -s * a[2] + v * a[0] * a[1]
            Rq[1, 0] = s * a[2] + v * a[0] * a[1]
            Rq[0, 2] = s * a[1] + v * a[0] * a[2]
            Rq[2, 0] = -s * a[1] + v * a[0] * a[2]
            Rq[1, 2] = -s * a[0] + v * a[1] * a[2]
            Rq[2, 1] = s * a[0] + v * a[1] * a[2]
            _mat3(R0, Rq, Rk)
            rk[:] = ch.p0[j0 + j]
    ws.R_rel[b0 + n + 1] = ch.tip_R[i]
    ws.r_rel[b0 + n + 1] = ch.tip_p[i]
    # world poses
    ws.R_W[b0] = ws.R_rel[b0]
    ws.p_W[b0] = ws.r_rel[b0]
    for k in range(1, n + 2):
        Rp = ws.R_W[b0 + k - 1]
        _mat3(Rp, ws.R_rel[b0 + k], ws.R_W[b0 + k])
        if positions:
            rk = ws.r_rel[b0 + k]
            for a in range(3):
                ws.p_W[b0 + k, a] = ws.p_W[b0 + k - 1, a] + (
                    Rp[a, 0] * rk[0] + Rp[a, 1] * rk[1] + Rp[a, 2] * rk[2]
                )
    # velocities: V_0 = (v, 0, 0, 0, 0, ω), V_k = U^T V_{k-1} + z_k q̇_k
    V = ws.V
    V[b0, :] = 0.0
    V[b0, 0] = zeta[d0]
    V[b0, 5] = zeta[d0 + 1]
    for k in range(1, n + 2):
        _ut(ws.R_rel[b0 + k], ws.r_rel[b0 + k], V[b0 + k - 1], V[b0 + k])
        if k <= n:
            off = 0 if ch.prismatic[j0 + k - 1] else 3
            for c in range(3):
                V[b0 + k, off + c] += ch.axis[j0 + k - 1, c] * zeta[d0 + 1 + k]
    # end frame's body Jacobian, column by column
    JE = ws.J_E[i]
    col = np.empty(6)
    tmp = np.empty(6)
    for jc in range(nd):
        col[:] = 0.0
        if jc == 0:
            col[0] = 1.0
            start = 1
        elif jc == 1:
            col[5] = 1.0
            start = 1
        else:
            jj = jc - 2  # arm joint jj enters at body jj + 1
            off = 0 if ch.prismatic[j0 + jj] else 3
            for c in range(3):
                col[off + c] = ch.axis[j0 + jj, c]
            start = jj + 2
        for k in range(start, n + 2):
            _ut(ws.R_rel[b0 + k], ws.r_rel[b0 + k], col, tmp)
            col[:] = tmp
        JE[:, jc] = col


@njit(cache=True)
def _task_jacobian(ch: Chains, ws: Workspace, i: int, J_i: FloatArray) -> None:  # pragma: no cover
    """J_i of the 4-DoF task (rows x, y, z, ω_z, world-aligned), shape (4, n + 2)."""
    nd = ch.n_joints[i] + 2
    R = ws.R_W[ch.body_start[i + 1] - 1]
    JE = ws.J_E[i]
    for j in range(nd):
        for a in range(3):
            J_i[a, j] = R[a, 0] * JE[0, j] + R[a, 1] * JE[1, j] + R[a, 2] * JE[2, j]
        J_i[3, j] = R[2, 0] * JE[3, j] + R[2, 1] * JE[4, j] + R[2, 2] * JE[5, j]


@njit(cache=True)
def _required_chain(
    ch: Chains,
    ws: Workspace,
    i: int,
    zeta: FloatArray,
    zeta_r: FloatArray,
    dzeta_r_out: FloatArray,
    dV_g_r: FloatArray,
) -> None:  # pragma: no cover
    """V_r = J ζ_r along the chain, the drift dJ ζ_r along the measured motion, the task drift
    dJ_i ζ_r, then ``dζ_r = J_i⁻¹ (dV_g_r - dJ_i ζ_r)`` and ``dV_r = J dζ_r + dJ ζ_r``
    (DESIGN §5.4, eq. 14). ``zeta_r`` and ``dzeta_r_out`` are robot i's slices."""
    n = ch.n_joints[i]
    b0 = ch.body_start[i]
    j0 = ch.joint_start[i]
    d0 = ch.dof_start[i]
    nd = n + 2
    Vr = ws.V_r
    cc = ws.drift_c
    Vr[b0, :] = 0.0
    Vr[b0, 0] = zeta_r[0]
    Vr[b0, 5] = zeta_r[1]
    y = np.empty(6)
    w = np.empty(3)
    tmp = np.empty(3)
    D = np.zeros(6)
    Dn = np.empty(6)
    for k in range(1, n + 2):
        Rk = ws.R_rel[b0 + k]
        rk = ws.r_rel[b0 + k]
        _ut(Rk, rk, Vr[b0 + k - 1], y)
        Vr[b0 + k, :] = y
        cc[b0 + k, :] = 0.0
        if k <= n:
            jj = j0 + k - 1
            qd = zeta[d0 + 1 + k]
            for c in range(3):
                w[c] = ch.axis[jj, c] * qd
            # c_k = (d/dt U^T) V_r,k-1: revolute -[w × y_l; w × y_a], prismatic [-w × y_a; 0]
            if ch.prismatic[jj]:
                _cross(w, y[3:], tmp)
                for c in range(3):
                    cc[b0 + k, c] = -tmp[c]
                    Vr[b0 + k, c] += ch.axis[jj, c] * zeta_r[1 + k]
            else:
                _cross(w, y[:3], tmp)
                for c in range(3):
                    cc[b0 + k, c] = -tmp[c]
                _cross(w, y[3:], tmp)
                for c in range(3):
                    cc[b0 + k, 3 + c] = -tmp[c]
                    Vr[b0 + k, 3 + c] += ch.axis[jj, c] * zeta_r[1 + k]
        # D_k = U^T D_{k-1} + c_k
        _ut(Rk, rk, D, Dn)
        for c in range(6):
            D[c] = Dn[c] + cc[b0 + k, c]
    # task drift: d/dt(R_WE x) = R_WE (ω_E × x + ẋ), x = V_r,E, ẋ = D_E
    e = b0 + n + 1
    R = ws.R_W[e]
    wE = ws.V[e, 3:]
    lin = np.empty(3)
    ang = np.empty(3)
    _cross(wE, Vr[e, :3], lin)
    _cross(wE, Vr[e, 3:], ang)
    for c in range(3):
        lin[c] += D[c]
        ang[c] += D[3 + c]
    rhs = np.empty(4)
    for a in range(3):
        rhs[a] = dV_g_r[a] - (R[a, 0] * lin[0] + R[a, 1] * lin[1] + R[a, 2] * lin[2])
    rhs[3] = dV_g_r[3] - (R[2, 0] * ang[0] + R[2, 1] * ang[1] + R[2, 2] * ang[2])
    Jinv = ws.Jinv[i]
    for j in range(nd):
        acc = 0.0
        for a in range(4):
            acc += Jinv[j, a] * rhs[a]
        dzeta_r_out[j] = acc
    # dV_r: A_0 = J_0 dζ_r, A_k = U^T A_{k-1} + z_k dζ_r,k + c_k
    dVr = ws.dV_r
    dVr[b0, :] = 0.0
    dVr[b0, 0] = dzeta_r_out[0]
    dVr[b0, 5] = dzeta_r_out[1]
    for k in range(1, n + 2):
        _ut(ws.R_rel[b0 + k], ws.r_rel[b0 + k], dVr[b0 + k - 1], dVr[b0 + k])
        for c in range(6):
            dVr[b0 + k, c] += cc[b0 + k, c]
        if k <= n:
            jj = j0 + k - 1
            off = 0 if ch.prismatic[jj] else 3
            for c in range(3):
                dVr[b0 + k, off + c] += ch.axis[jj, c] * dzeta_r_out[1 + k]


@njit(cache=True)
def _backward(
    ch: Chains,
    ws: Workspace,
    i: int,
    F_star: FloatArray,
    row0: int,
    tip: FloatArray,
    F_cut: FloatArray,
    u: FloatArray,
    tau: FloatArray,
) -> None:  # pragma: no cover
    """Backward recursion from the 4-D tip load (recursion.tip_wrench, backward_recursion,
    eq. 20), the generalized forces u and the actuator torques (eq. 23) of robot i.

    F_star rows ``row0..row0+n`` are robot i's bodies P, links; F_cut rows are its chain bodies
    (Chains.body_start); u and tau are robot i's slices."""
    n = ch.n_joints[i]
    b0 = ch.body_start[i]
    j0 = ch.joint_start[i]
    e = b0 + n + 1
    R = ws.R_W[e]
    # tip wrench in E: [R^T f; m_z R[2, :]]
    for a in range(3):
        F_cut[e, a] = R[0, a] * tip[0] + R[1, a] * tip[1] + R[2, a] * tip[2]
        F_cut[e, 3 + a] = tip[3] * R[2, a]
    tmp = np.empty(6)
    for k in range(n, -1, -1):
        _u(ws.R_rel[b0 + k + 1], ws.r_rel[b0 + k + 1], F_cut[b0 + k + 1], tmp)
        for c in range(6):
            F_cut[b0 + k, c] = F_star[row0 + k, c] + tmp[c]
    u[0] = F_cut[b0, 0]
    u[1] = F_cut[b0, 5]
    for j in range(n):
        off = 0 if ch.prismatic[j0 + j] else 3
        acc = 0.0
        for c in range(3):
            acc += ch.axis[j0 + j, c] * F_cut[b0 + 1 + j, off + c]
        u[2 + j] = acc


@njit(cache=True)
def _actuator_torques(
    ch: Chains, i: int, u: FloatArray, tau: FloatArray
) -> None:  # pragma: no cover
    """``τ_R,L = (r/2)(F_v ± M_ω/b)``, joint torques unchanged (eq. 23)."""
    half_r = 0.5 * ch.wheel_radius[i]
    m = u[1] / ch.half_track[i]
    tau[0] = half_r * (u[0] + m)
    tau[1] = half_r * (u[0] - m)
    for j in range(2, u.shape[0]):
        tau[j] = u[j]


# --------------------------------------------------------------------------------------------
# payload, 4-DoF task
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _grasp_blocks(p_grasp: FloatArray, beta: float, r: FloatArray) -> None:  # pragma: no cover
    """Lever arms ``r_i = R_WO p_i`` (world-aligned); the blocks are
    ``W_i = [[I, 0], [(-r_y, r_x, 0), 1]]`` (payload.grasp_map_blocks), kept implicit."""
    c, s = np.cos(beta), np.sin(beta)
    for i in range(p_grasp.shape[0]):
        r[i, 0] = c * p_grasp[i, 0] - s * p_grasp[i, 1]
        r[i, 1] = s * p_grasp[i, 0] + c * p_grasp[i, 1]
        r[i, 2] = p_grasp[i, 2]


@njit(cache=True)
def _wt(r: FloatArray, i: int, V: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    """``out = W_i^T V``: the velocity of grasp i from the object's (eq. 13)."""
    out[0] = V[0] - r[i, 1] * V[3]
    out[1] = V[1] + r[i, 0] * V[3]
    out[2] = V[2]
    out[3] = V[3]


@njit(cache=True)
def load_share(
    r: FloatArray, alpha: FloatArray, active: MaskArray, F_o: FloatArray, f: FloatArray
) -> None:  # pragma: no cover
    """``f = W⁺ F_o`` over the active grasps (weighted right inverse ``Λ W^T (W Λ W^T)^{-1}``,
    eq. 8; reconfig.active_load_share), zero rows for the others (and all zero if none)."""
    N = r.shape[0]
    G = np.zeros((4, 4))
    Wi = np.zeros((4, 4))
    any_active = False
    for i in range(N):
        if not active[i]:
            continue
        any_active = True
        # W_i W_i^T with W_i = [[I, 0], [(-r_y, r_x, 0), 1]]
        Wi[:, :] = 0.0
        Wi[0, 0] = Wi[1, 1] = Wi[2, 2] = 1.0
        Wi[0, 3] = Wi[3, 0] = -r[i, 1]
        Wi[1, 3] = Wi[3, 1] = r[i, 0]
        Wi[3, 3] = 1.0 + r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1]
        for a in range(4):
            for b in range(4):
                G[a, b] += alpha[i] * Wi[a, b]
    f[:, :] = 0.0
    if not any_active:
        return
    Ginv = np.empty((4, 4))
    if not _invert(G, Ginv):
        f[:, :] = np.nan
        return
    y = np.empty(4)
    for a in range(4):
        y[a] = Ginv[a, 0] * F_o[0] + Ginv[a, 1] * F_o[1] + Ginv[a, 2] * F_o[2] + Ginv[a, 3] * F_o[3]
    tmp = np.empty(4)
    for i in range(N):
        if active[i]:
            _wt(r, i, y, tmp)
            for a in range(4):
                f[i, a] = alpha[i] * tmp[a]


@njit(cache=True)
def internal_part(
    r: FloatArray, active: MaskArray, f: FloatArray, out: FloatArray
) -> None:  # pragma: no cover
    """``f_a - W_a⁺ W_a f_a`` over the active grasps with the equal-sharing W⁺ (the orthogonal
    projection on the internal wrenches; payload.internal_part, reconfig.active_internal_part),
    zero rows for the others. ``out`` may not alias ``f``."""
    N = r.shape[0]
    F = np.zeros(4)
    n_active = 0
    for i in range(N):
        if active[i]:
            n_active += 1
            F[0] += f[i, 0]
            F[1] += f[i, 1]
            F[2] += f[i, 2]
            F[3] += -r[i, 1] * f[i, 0] + r[i, 0] * f[i, 1] + f[i, 3]
    eq = np.full(N, 1.0 / max(n_active, 1))
    load_share(r, eq, active, F, out)
    for i in range(N):
        if active[i]:
            for a in range(4):
                out[i, a] = f[i, a] - out[i, a]


# --------------------------------------------------------------------------------------------
# regressor and adaptation
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _regressor_apply(
    feat: IntArray,
    row: IntArray,
    col: IntArray,
    coef: FloatArray,
    dV: FloatArray,
    V: FloatArray,
    omega: FloatArray,
    g: FloatArray,
    theta: FloatArray,
    e: FloatArray,
    F: FloatArray,
    s_theta: FloatArray,
    with_s: bool,
) -> None:  # pragma: no cover
    """``F = Y θ`` and (with_s) ``s_theta = Y^T e`` of one body, Y = Y(dV, V, ω, g) (DESIGN §2)."""
    phi = np.empty(27)
    for a in range(6):
        phi[a] = dV[a]
    for a in range(3):
        for c in range(6):
            phi[6 + 6 * a + c] = omega[a] * V[c]
    for a in range(3):
        phi[24 + a] = g[a]
    F[:] = 0.0
    if with_s:
        s_theta[:] = 0.0
    for t in range(feat.shape[0]):
        y = coef[t] * phi[feat[t]]
        F[row[t]] += y * theta[col[t]]
        if with_s:
            s_theta[col[t]] += y * e[row[t]]


@njit(cache=True)
def projected_step(
    theta: FloatArray,
    s: FloatArray,
    rho: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    dt: float,
    out: FloatArray,
) -> None:  # pragma: no cover
    """``out = clip(θ̂ + dt ρ s, lower, upper)`` over flat arrays (adaptation.projected_step)."""
    for j in range(theta.shape[0]):
        v = theta[j] + dt * rho[j] * s[j]
        out[j] = min(max(v, lower[j]), upper[j])


@njit(cache=True)
def _first_not_finite(x: FloatArray) -> int:  # pragma: no cover
    for j in range(x.shape[0]):
        if not np.isfinite(x[j]):
            return j
    return -1


# --------------------------------------------------------------------------------------------
# the VDC step (paper, zhu, fixed, oracle)
# --------------------------------------------------------------------------------------------


class VDCParams(NamedTuple):
    """Constants of one VDC controller (vdc._VDCBase), flat; flags say which terms exist."""

    p_grasp: FloatArray  # (N, 3)
    grasp_yaw: FloatArray  # (N,)
    alpha: FloatArray  # (N,) load weights
    theta_row: IntArray  # (N + 1,) robot i's bodies are estimate rows theta_row[i]..
    lam: float
    gravity: float
    max_condition: float
    period: float
    adapt: bool
    use_gamma: bool
    gamma: FloatArray  # (N, 4), the feedback sign folded in
    use_K: bool
    K_diag: FloatArray  # (B, 6)
    use_damping: bool
    damping: FloatArray  # (total dofs,)
    use_f_int: bool
    f_int: FloatArray  # (N, 4)
    internal_gain: float
    rho: FloatArray  # (B * 13,)
    lower: FloatArray  # (B * 13,)
    upper: FloatArray  # (B * 13,)
    feat: IntArray
    row: IntArray
    col: IntArray
    coef: FloatArray


class VDCOut(NamedTuple):
    """What one VDC step writes (preallocated; rows per robot as Chains)."""

    tau: FloatArray  # (dofs,)
    u: FloatArray  # (dofs,)
    zeta_r: FloatArray  # (dofs,)
    dzeta_r: FloatArray  # (dofs,)
    J_i: FloatArray  # (N, 4, nd_max)
    s: FloatArray  # (N, 4)
    object_side_error: FloatArray  # (N, 4)
    V_o_r: FloatArray  # (4,)
    dV_o_r: FloatArray  # (4,)
    f_d: FloatArray  # (N, 4)
    tip: FloatArray  # (N, 4)
    F_cut: FloatArray  # (C, 6)
    F_star: FloatArray  # (B, 6)
    s_theta: FloatArray  # (B, 13)
    cond: FloatArray  # (N,)
    r: FloatArray  # (N, 3) lever arms at the measured pose
    info: IntArray  # (1,)


@njit(cache=True)
def _vdc_core(
    ch: Chains,
    ws: Workspace,
    par: VDCParams,
    out: VDCOut,
    q: FloatArray,
    zeta: FloatArray,
    X_o: FloatArray,
    V_o: FloatArray,
    X_d: FloatArray,
    V_d: FloatArray,
    A_d: FloatArray,
    active: MaskArray,
    commanded: MaskArray,
    nominal: bool,
    frozen: MaskArray,
    f_meas: FloatArray,
    use_f_meas: bool,
    f_internal: FloatArray,
    theta: FloatArray,
    theta_next: FloatArray,
) -> int:  # pragma: no cover
    """One step of the adaptive VDC (vdc module docstring, steps 1-6; DESIGN §5).

    Reads q, ζ (flat, Chains layout), the object's X_o, V_o, the desired (X_d, V_d, A_d), the
    masks of :mod:`comanip.control.reconfig`, optional measured grasp wrenches, the estimates θ
    (B, 13); writes ``out``, ``theta_next = clip(θ + T ρ Y^T (V_r - V))`` (if par.adapt) and
    updates ``f_internal`` (the integral state of the internal-wrench feedback) in place.

    Returns OK, SINGULAR (robot in out.info[0]; nothing but ``out`` written) or NOT_FINITE
    (entry in out.info[0]; nothing but ``out`` written).
    """
    N = ch.n_joints.shape[0]
    lam, grav = par.lam, par.gravity
    # 1. required object motion (eq. 9)
    V_o_r, dV_o_r = out.V_o_r, out.dV_o_r
    for a in range(4):
        e = X_d[a] - X_o[a]
        if a == 3:
            e = _wrap(e)
        V_o_r[a] = V_d[a] + lam * e
        dV_o_r[a] = A_d[a] + lam * (V_d[a] - V_o[a])
    # 2. the object as a 6-D body in O (row 0 of the estimates)
    B = theta.shape[0]
    dV_b = np.empty((B, 6))
    Vr_b = np.empty((B, 6))
    V_b = np.empty((B, 6))
    w_b = np.empty((B, 3))
    g_b = np.empty((B, 3))
    c, s_ = np.cos(X_o[3]), np.sin(X_o[3])
    vx = c * V_o_r[0] + s_ * V_o_r[1]
    vy = -s_ * V_o_r[0] + c * V_o_r[1]
    ax = c * dV_o_r[0] + s_ * dV_o_r[1]
    ay = -s_ * dV_o_r[0] + c * dV_o_r[1]
    bd = V_o[3]
    dV_b[0, 0] = ax + bd * vy
    dV_b[0, 1] = ay - bd * vx
    dV_b[0, 2] = dV_o_r[2]
    dV_b[0, 3], dV_b[0, 4], dV_b[0, 5] = 0.0, 0.0, dV_o_r[3]
    Vr_b[0, 0], Vr_b[0, 1], Vr_b[0, 2] = vx, vy, V_o_r[2]
    Vr_b[0, 3], Vr_b[0, 4], Vr_b[0, 5] = 0.0, 0.0, V_o_r[3]
    V_b[0, 0] = c * V_o[0] + s_ * V_o[1]
    V_b[0, 1] = -s_ * V_o[0] + c * V_o[1]
    V_b[0, 2], V_b[0, 3], V_b[0, 4], V_b[0, 5] = V_o[2], 0.0, 0.0, bd
    w_b[0, 0], w_b[0, 1], w_b[0, 2] = 0.0, 0.0, bd
    g_b[0, 0], g_b[0, 1], g_b[0, 2] = 0.0, 0.0, grav

    # 4. grasps: W_i^T V_o_r, its derivative (with the drift -β̇_r β̇ (r_x, r_y, 0)), and the
    # object-side velocity error; then every robot's forward recursion
    r = out.r
    _grasp_blocks(par.p_grasp, X_o[3], r)
    V_g_r = np.empty(4)
    dV_g_r = np.empty(4)
    dVo = np.empty(4)
    tmp4 = np.empty(4)
    tmp4b = np.empty(4)
    for a in range(4):
        dVo[a] = V_o_r[a] - V_o[a]
    worst = -1
    worst_cond = -1.0
    for i in range(N):
        n = ch.n_joints[i]
        nd = n + 2
        b0 = ch.body_start[i]
        d0 = ch.dof_start[i]
        _wt(r, i, V_o_r, V_g_r)
        _wt(r, i, dV_o_r, dV_g_r)
        dV_g_r[0] -= (V_o_r[3] * bd) * r[i, 0]
        dV_g_r[1] -= (V_o_r[3] * bd) * r[i, 1]
        _wt(r, i, dVo, out.object_side_error[i])
        free = (not nominal) and (not active[i]) and commanded[i]
        _chain_kinematics(ch, ws, i, q, zeta, free)
        J_i = out.J_i[i, :, :nd]
        _task_jacobian(ch, ws, i, J_i)
        Jinv = ws.Jinv[i, :nd, :]
        cnd = _right_inverse(J_i, Jinv)
        out.cond[i] = cnd
        checked = nominal or commanded[i]
        if checked and not cnd <= par.max_condition:
            cw = np.inf if np.isnan(cnd) else cnd
            if cw > worst_cond:
                worst, worst_cond = i, cw
        if free:
            # position feedback on the own grasp (vdc._VDCBase._grasp_feedback)
            e_ = b0 + n + 1
            R_E = ws.R_W[e_]
            yaw = np.arctan2(R_E[1, 0] - R_E[0, 1], R_E[0, 0] + R_E[1, 1])
            _wt(r, i, V_o, tmp4)
            for a in range(4):
                acc = 0.0
                for j in range(nd):
                    acc += J_i[a, j] * zeta[d0 + j]
                tmp4b[a] = acc
            for a in range(3):
                V_g_r[a] += lam * (X_o[a] + r[i, a] - ws.p_W[e_, a])
            V_g_r[3] += lam * _wrap(X_o[3] + par.grasp_yaw[i] - yaw)
            for a in range(4):
                dV_g_r[a] += lam * (tmp4[a] - tmp4b[a])
        for a in range(4):
            acc = 0.0
            for j in range(nd):
                acc += J_i[a, j] * zeta[d0 + j]
            out.s[i, a] = V_g_r[a] - acc
        zr = out.zeta_r[d0 : d0 + nd]
        for j in range(nd):
            acc = 0.0
            for a in range(4):
                acc += Jinv[j, a] * V_g_r[a]
            zr[j] = acc
        _required_chain(ch, ws, i, zeta, zr, out.dzeta_r[d0 : d0 + nd], dV_g_r)
        row0 = par.theta_row[i]
        for kk in range(n + 1):
            rb = row0 + kk
            cb = b0 + kk
            for a in range(6):
                dV_b[rb, a] = ws.dV_r[cb, a]
                Vr_b[rb, a] = ws.V_r[cb, a]
                V_b[rb, a] = ws.V[cb, a]
            for a in range(3):
                w_b[rb, a] = ws.V[cb, 3 + a]
                g_b[rb, a] = grav * ws.R_W[cb, 2, a]
    if worst >= 0:
        out.info[0] = worst
        return SINGULAR

    # regressor of every body: F* = Y θ̂ [+ K (V_r - V)], s_θ = Y^T (V_r - V)
    F_star = out.F_star
    e6 = np.empty(6)
    for b in range(B):
        for a in range(6):
            e6[a] = Vr_b[b, a] - V_b[b, a]
        _regressor_apply(
            par.feat,
            par.row,
            par.col,
            par.coef,
            dV_b[b],
            Vr_b[b],
            w_b[b],
            g_b[b],
            theta[b],
            e6,
            F_star[b],
            out.s_theta[b],
            par.adapt,
        )
        if par.use_K:
            for a in range(6):
                F_star[b, a] += par.K_diag[b, a] * e6[a]
    if par.adapt:
        if not nominal:
            # assignment, not a product: a robot not commanded may carry NaN
            for b in range(B):
                if frozen[b]:
                    out.s_theta[b, :] = 0.0
        bad = _first_not_finite(out.s_theta.reshape(-1))
        if bad >= 0:
            out.info[0] = bad
            return NOT_FINITE

    # 2-3. object wrench world-aligned (roll/pitch rows dropped), f_d = W⁺ F_o_r + f_int
    F_o_r = np.empty(4)
    F_o_r[0] = c * F_star[0, 0] - s_ * F_star[0, 1]
    F_o_r[1] = s_ * F_star[0, 0] + c * F_star[0, 1]
    F_o_r[2] = F_star[0, 2]
    F_o_r[3] = F_star[0, 5]
    all_active = np.ones(N, dtype=np.int64)
    act = all_active if nominal else active
    f_d = out.f_d
    load_share(r, par.alpha, act, F_o_r, f_d)
    f_tmp = np.empty((N, 4))
    if par.use_f_int:
        internal_part(r, act, par.f_int, f_tmp)
        f_d += f_tmp
    tip = out.tip
    tip[:, :] = f_d
    # optional internal-wrench feedback on measured grasp wrenches (VDCSettings)
    if par.internal_gain > 0.0 and use_f_meas:
        cint = np.empty((N, 4))
        for i in range(N):
            for a in range(4):
                cint[i, a] = f_internal[i, a] + par.internal_gain * (f_d[i, a] - f_meas[i, a])
        internal_part(r, act, cint, f_internal)
        tip += f_internal

    # 5. backward recursion from the tip loads, torques
    for i in range(N):
        n = ch.n_joints[i]
        nd = n + 2
        d0 = ch.dof_start[i]
        if par.use_gamma:
            for a in range(4):
                tip[i, a] += par.gamma[i, a] * out.s[i, a]
        u = out.u[d0 : d0 + nd]
        tau = out.tau[d0 : d0 + nd]
        _backward(ch, ws, i, F_star, par.theta_row[i], tip[i], out.F_cut, u, tau)
        if par.use_damping:
            for j in range(nd):
                u[j] += par.damping[d0 + j] * (out.zeta_r[d0 + j] - zeta[d0 + j])
        _actuator_torques(ch, i, u, tau)
        if not nominal and not commanded[i]:
            tau[:] = 0.0

    # 6. adaptation after the command: θ̂_{k+1} from θ̂_k
    if par.adapt:
        projected_step(
            theta.reshape(-1),
            out.s_theta.reshape(-1),
            par.rho,
            par.lower,
            par.upper,
            par.period,
            theta_next.reshape(-1),
        )
    return OK


# --------------------------------------------------------------------------------------------
# the grasp PD (baselines.GraspPD) and the safe stop
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _gravity_star(
    ch: Chains,
    ws: Workspace,
    i: int,
    theta: FloatArray,
    row0: int,
    grav: float,
    F_star: FloatArray,
) -> None:  # pragma: no cover
    """Every body's gravity wrench ``G = [m g_B; (m r) × g_B]`` (rigid_body.gravity_wrench),
    ``g_B = grav R_WB^T e_z``, into rows row0.. of F_star."""
    n = ch.n_joints[i]
    b0 = ch.body_start[i]
    g = np.empty(3)
    for kk in range(n + 1):
        for a in range(3):
            g[a] = grav * ws.R_W[b0 + kk, 2, a]
        th = theta[row0 + kk]
        F_star[row0 + kk, 0] = th[0] * g[0]
        F_star[row0 + kk, 1] = th[0] * g[1]
        F_star[row0 + kk, 2] = th[0] * g[2]
        F_star[row0 + kk, 3] = th[2] * g[2] - th[3] * g[1]
        F_star[row0 + kk, 4] = th[3] * g[0] - th[1] * g[2]
        F_star[row0 + kk, 5] = th[1] * g[1] - th[2] * g[0]


@njit(cache=True)
def _pd_core(
    ch: Chains,
    ws: Workspace,
    p_grasp: FloatArray,
    grasp_yaw: FloatArray,
    alpha: FloatArray,
    theta_row: IntArray,
    body_theta: FloatArray,
    weight: float,
    Kp: FloatArray,
    Kd: FloatArray,
    grav: float,
    q: FloatArray,
    zeta: FloatArray,
    X_o: FloatArray,
    X_d: FloatArray,
    V_d: FloatArray,
    active: MaskArray,
    commanded: MaskArray,
    nominal: bool,
    f_share: FloatArray,
    s: FloatArray,
    F_cut: FloatArray,
    u: FloatArray,
    tau: FloatArray,
) -> None:  # pragma: no cover
    """The grasp PD with gravity compensation (baselines module docstring) of every robot.

    ``f_share = W⁺ (0, 0, weight, 0)`` over the active grasps at the measured pose, the grasp
    poses and velocities of the desired motion, ``u_i = G_i(q_i) + J_i^T (f_share,i + K_p e_x +
    K_d s_i)`` by the backward recursion with every body's net force its gravity wrench."""
    N = ch.n_joints.shape[0]
    r = np.empty((N, 3))
    _grasp_blocks(p_grasp, X_o[3], r)
    act = np.ones(N, dtype=np.int64) if nominal else active
    F_w = np.zeros(4)
    F_w[2] = weight
    load_share(r, alpha, act, F_w, f_share)
    r_d = np.empty((N, 3))
    _grasp_blocks(p_grasp, X_d[3], r_d)
    V_gd = np.empty(4)
    F_star = np.empty((body_theta.shape[0], 6))
    tip = np.empty(4)
    for i in range(N):
        n = ch.n_joints[i]
        nd = n + 2
        d0 = ch.dof_start[i]
        e_ = ch.body_start[i] + n + 1
        _chain_kinematics(ch, ws, i, q, zeta, True)
        J_i = np.empty((4, nd))
        _task_jacobian(ch, ws, i, J_i)
        R_E = ws.R_W[e_]
        _wt(r_d, i, V_d, V_gd)
        for a in range(4):
            acc = 0.0
            for j in range(nd):
                acc += J_i[a, j] * zeta[d0 + j]
            s[i, a] = V_gd[a] - acc
        for a in range(3):
            e_x = X_d[a] + r_d[i, a] - ws.p_W[e_, a]
            tip[a] = f_share[i, a] + Kp[a] * e_x + Kd[a] * s[i, a]
        yaw_d = X_d[3] + grasp_yaw[i]
        yaw_d = np.arctan2(np.sin(yaw_d), np.cos(yaw_d))
        e_yaw = _wrap(yaw_d - np.arctan2(R_E[1, 0], R_E[0, 0]))
        tip[3] = f_share[i, 3] + Kp[3] * e_yaw + Kd[3] * s[i, 3]
        _gravity_star(ch, ws, i, body_theta, theta_row[i], grav, F_star)
        uu = u[d0 : d0 + nd]
        tt = tau[d0 : d0 + nd]
        _backward(ch, ws, i, F_star, theta_row[i], tip, F_cut, uu, tt)
        _actuator_torques(ch, i, uu, tt)
        if not commanded[i]:
            tt[:] = 0.0


@njit(cache=True)
def _safe_stop_core(
    ch: Chains,
    ws: Workspace,
    theta: FloatArray,
    grav: float,
    k_v: float,
    k_omega: float,
    Kp: float,
    Kd: float,
    q_hold: FloatArray,
    q: FloatArray,
    zeta: FloatArray,
    F_cut: FloatArray,
    u: FloatArray,
    tau: FloatArray,
) -> None:  # pragma: no cover
    """The safe stop of robot 0 of ``ch`` (safe_stop module docstring): gravity compensation
    with the estimates by the backward recursion, braking of (v, ω), a PD about ``q_hold`` on
    the arm; writes u and the actuator torques tau."""
    _chain_kinematics(ch, ws, 0, q, zeta, False)
    F_star = np.empty((theta.shape[0], 6))
    _gravity_star(ch, ws, 0, theta, 0, grav, F_star)
    zero = np.zeros(4)
    # a zero tip load: _backward maps the 4-D load (all zero) to a zero wrench in E
    _backward(ch, ws, 0, F_star, 0, zero, F_cut, u, tau)
    u[0] -= k_v * zeta[0]
    u[1] -= k_omega * zeta[1]
    for j in range(2, u.shape[0]):
        u[j] += Kp * (q_hold[j - 2] - q[j + 1]) - Kd * zeta[j]
    _actuator_torques(ch, 0, u, tau)


# --------------------------------------------------------------------------------------------
# packed entry points: a handful of flat buffers per call
# --------------------------------------------------------------------------------------------
#
# Calling a compiled function from Python costs a type check per argument (about a µs for an
# array, far more for a NamedTuple of arrays), which for the ~70 arrays of a step would cost
# more than the step. So every array lives in one of three flat buffers -- int64 constants and
# masks (ib), float64 constants, work arrays and inputs (fb), and a float64 "frame" per step
# (the packed measurement and everything the step writes) -- and a layout table says where each
# named field is. Python keeps numpy views into the buffers (:class:`Packed`); the kernels
# rebuild the NamedTuples above from views, which costs nothing compiled.

INT_FIELDS = (
    "n_joints", "joint_start", "body_start", "dof_start", "q_start", "prismatic",
    "theta_row", "feat", "row", "col", "flags", "active", "commanded", "frozen", "info",
)  # fmt: skip
FLOAT_FIELDS = (
    "R0", "p0", "axis", "tip_R", "tip_p", "wheel_radius", "half_track",
    "R_rel", "r_rel", "R_W", "p_W", "V", "V_r", "dV_r", "drift_c", "J_E", "Jinv",
    "p_grasp", "grasp_yaw", "alpha", "gamma", "K_diag", "damping", "f_int", "rho", "lower",
    "upper", "coef", "scalars", "theta_next", "X_o", "V_o", "X_d", "V_d", "A_d",
    "body_theta", "Kp", "Kd", "q_hold",
)  # fmt: skip
FRAME_FIELDS = (
    "q", "zeta", "f_meas", "tau", "u", "zeta_r", "dzeta_r", "J_i", "s", "object_side_error",
    "V_o_r", "dV_o_r", "f_d", "tip", "F_cut", "F_star", "s_theta", "cond", "r", "theta_used",
)  # fmt: skip
# Rows of the layout table (INT_FIELDS, then FLOAT_FIELDS, then FRAME_FIELDS), spelled out
# because numba reads them as compile-time constants.
(
    I_N_JOINTS, I_JOINT_START, I_BODY_START, I_DOF_START, I_Q_START, I_PRISMATIC, I_THETA_ROW,
    I_FEAT, I_ROW, I_COL, I_FLAGS, I_ACTIVE, I_COMMANDED, I_FROZEN, I_INFO,
) = range(15)  # fmt: skip
(
    F_R0, F_P0, F_AXIS, F_TIP_R, F_TIP_P, F_WHEEL_RADIUS, F_HALF_TRACK,
    F_R_REL, F_R_REL_P, F_R_W, F_P_W, F_V, F_V_R, F_DV_R, F_DRIFT_C, F_J_E, F_JINV,
    F_P_GRASP, F_GRASP_YAW, F_ALPHA, F_GAMMA, F_K_DIAG, F_DAMPING, F_F_INT, F_RHO, F_LOWER,
    F_UPPER, F_COEF, F_SCALARS, F_THETA_NEXT, F_X_O, F_V_O, F_X_D, F_V_D, F_A_D,
    F_BODY_THETA, F_KP, F_KD, F_Q_HOLD,
) = range(15, 15 + 39)  # fmt: skip
(
    R_Q, R_ZETA, R_F_MEAS, R_TAU, R_U, R_ZETA_R, R_DZETA_R, R_J_I, R_S, R_OSE,
    R_V_O_R, R_DV_O_R, R_F_D, R_TIP, R_F_CUT, R_F_STAR, R_S_THETA, R_COND, R_R, R_THETA_USED,
) = range(54, 54 + 20)  # fmt: skip
# flags (ib "flags"): which terms exist, and the per-step switches
FLAG_ADAPT, FLAG_GAMMA, FLAG_K, FLAG_DAMPING, FLAG_F_INT, FLAG_NOMINAL, FLAG_F_MEAS = range(7)
# scalars (fb "scalars")
S_LAM, S_GRAVITY, S_MAX_CONDITION, S_PERIOD, S_INTERNAL_GAIN, S_WEIGHT = range(6)
S_K_V, S_K_OMEGA, S_KP, S_KD = range(6, 10)
N_FLAGS, N_SCALARS = 7, 10

assert len(INT_FIELDS) == 15 and len(FLOAT_FIELDS) == 39 and len(FRAME_FIELDS) == 20


def _pack(
    fields: tuple[str, ...], arrays: dict[str, NDArray[np.generic]], dtype: type
) -> tuple[NDArray[np.generic], dict[str, NDArray[np.generic]], IntArray]:
    """One flat buffer holding ``arrays`` (missing fields: empty), its views, layout rows
    ``(offset, d0, d1, d2)`` (unused dimensions 1)."""
    shapes = [np.shape(arrays[f]) if f in arrays else (0,) for f in fields]
    sizes = [int(np.prod(sh)) for sh in shapes]
    buf: NDArray[np.generic] = np.zeros(int(sum(sizes)), dtype=dtype)
    rows = np.ones((len(fields), 4), dtype=np.int64)
    views = {}
    offset = 0
    for f, sh, size in zip(fields, shapes, sizes, strict=True):
        view = buf[offset : offset + size].reshape(sh)
        if f in arrays:
            view[...] = arrays[f]
        views[f] = view
        k = fields.index(f)
        rows[k, 0] = offset
        rows[k, 1 : 1 + len(sh)] = sh
        offset += size
    return buf, views, rows


class Packed:
    """The buffers of one controller: ``layout``, ``ib``, ``fb`` and two frames, with named
    views (``i``, ``f``, ``frames[k]``) that Python reads and writes."""

    def __init__(
        self,
        ints: dict[str, NDArray[np.generic]],
        floats: dict[str, NDArray[np.generic]],
        frame: dict[str, NDArray[np.generic]],
    ) -> None:
        self.ib, self.i, rows_i = _pack(INT_FIELDS, ints, np.int64)
        self.fb, self.f, rows_f = _pack(FLOAT_FIELDS, floats, np.float64)
        packed = [_pack(FRAME_FIELDS, frame, np.float64) for _ in range(2)]
        self.frame_buffers = tuple(p[0] for p in packed)
        self.frames = tuple(p[1] for p in packed)
        self.layout = np.vstack([rows_i, rows_f, packed[0][2]])


def _chain_arrays(chains: Chains) -> tuple[dict[str, Any], dict[str, Any]]:
    """The Chains and Workspace fields as (int, float) buffer contents."""
    ws = build_workspace(chains)
    ints = {
        "n_joints": chains.n_joints,
        "joint_start": chains.joint_start,
        "body_start": chains.body_start,
        "dof_start": chains.dof_start,
        "q_start": chains.q_start,
        "prismatic": chains.prismatic.astype(np.int64),
    }
    floats = {
        "R0": chains.R0,
        "p0": chains.p0,
        "axis": chains.axis,
        "tip_R": chains.tip_R,
        "tip_p": chains.tip_p,
        "wheel_radius": chains.wheel_radius,
        "half_track": chains.half_track,
        "R_rel": ws.R_rel,
        "r_rel": ws.r_rel,
        "R_W": ws.R_W,
        "p_W": ws.p_W,
        "V": ws.V,
        "V_r": ws.V_r,
        "dV_r": ws.dV_r,
        "drift_c": ws.drift_c,
        "J_E": ws.J_E,
        "Jinv": ws.Jinv,
    }
    return ints, floats


def _frame_arrays(chains: Chains, n_estimates: int) -> dict[str, Any]:
    N = chains.n_joints.shape[0]
    nq, nz = int(chains.q_start[-1]), int(chains.dof_start[-1])
    C = int(chains.body_start[-1])
    nd_max = int(chains.n_joints.max()) + 2
    B = n_estimates
    return {
        "q": np.zeros(nq),
        "zeta": np.zeros(nz),
        "f_meas": np.zeros((N, 4)),
        "tau": np.zeros(nz),
        "u": np.zeros(nz),
        "zeta_r": np.zeros(nz),
        "dzeta_r": np.zeros(nz),
        "J_i": np.zeros((N, 4, nd_max)),
        "s": np.zeros((N, 4)),
        "object_side_error": np.zeros((N, 4)),
        "V_o_r": np.zeros(4),
        "dV_o_r": np.zeros(4),
        "f_d": np.zeros((N, 4)),
        "tip": np.zeros((N, 4)),
        "F_cut": np.zeros((C, 6)),
        "F_star": np.zeros((B, 6)),
        "s_theta": np.zeros((B, N_PARAMETERS)),
        "cond": np.zeros(N),
        "r": np.zeros((N, 3)),
        "theta_used": np.zeros((B, N_PARAMETERS)),
    }


def pack_vdc(
    robots: tuple[MobileManipulator, ...],
    *,
    p_grasp: FloatArray,
    grasp_yaw: FloatArray,
    alpha: FloatArray,
    theta_row: IntArray,
    lam: float,
    gravity: float,
    max_condition: float,
    period: float,
    adapt: bool,
    gamma: FloatArray | None,
    K_diag: FloatArray | None,
    damping: FloatArray | None,
    f_int: FloatArray | None,
    internal_gain: float,
    rho: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
) -> Packed:
    """The buffers of a VDC controller (vdc._VDCBase): geometry, constants, work arrays."""
    chains = build_chains(robots)
    ints, floats = _chain_arrays(chains)
    N = len(robots)
    B = int(theta_row[-1])
    feat, row, col, coef = regressor_table()
    flags = np.zeros(N_FLAGS, dtype=np.int64)
    flags[FLAG_ADAPT] = adapt
    flags[FLAG_GAMMA] = gamma is not None
    flags[FLAG_K] = K_diag is not None
    flags[FLAG_DAMPING] = damping is not None
    flags[FLAG_F_INT] = f_int is not None
    scalars = np.zeros(N_SCALARS)
    scalars[S_LAM], scalars[S_GRAVITY], scalars[S_MAX_CONDITION] = lam, gravity, max_condition
    scalars[S_PERIOD], scalars[S_INTERNAL_GAIN] = period, internal_gain
    nz = int(chains.dof_start[-1])
    ints.update(
        theta_row=theta_row,
        feat=feat,
        row=row,
        col=col,
        flags=flags,
        active=np.ones(N, dtype=np.int64),
        commanded=np.ones(N, dtype=np.int64),
        frozen=np.zeros(B, dtype=np.int64),
        info=np.zeros(1, dtype=np.int64),
    )
    floats.update(
        p_grasp=p_grasp,
        grasp_yaw=grasp_yaw,
        alpha=alpha,
        gamma=np.zeros((N, 4)) if gamma is None else gamma,
        K_diag=np.zeros((B, 6)) if K_diag is None else K_diag,
        damping=np.zeros(nz) if damping is None else damping,
        f_int=np.zeros((N, 4)) if f_int is None else f_int,
        rho=rho,
        lower=lower,
        upper=upper,
        coef=coef,
        scalars=scalars,
        theta_next=np.zeros((B, N_PARAMETERS)),
        X_o=np.zeros(4),
        V_o=np.zeros(4),
        X_d=np.zeros(4),
        V_d=np.zeros(4),
        A_d=np.zeros(4),
    )
    return Packed(ints, floats, _frame_arrays(chains, B))


def pack_pd(
    robots: tuple[MobileManipulator, ...],
    *,
    p_grasp: FloatArray,
    grasp_yaw: FloatArray,
    alpha: FloatArray,
    body_theta: FloatArray,
    theta_row: IntArray,
    weight: float,
    Kp: FloatArray,
    Kd: FloatArray,
    gravity: float,
) -> Packed:
    """The buffers of the grasp PD (baselines.GraspPD)."""
    chains = build_chains(robots)
    ints, floats = _chain_arrays(chains)
    N = len(robots)
    scalars = np.zeros(N_SCALARS)
    scalars[S_GRAVITY], scalars[S_WEIGHT] = gravity, weight
    ints.update(
        theta_row=theta_row,
        flags=np.zeros(N_FLAGS, dtype=np.int64),
        active=np.ones(N, dtype=np.int64),
        commanded=np.ones(N, dtype=np.int64),
    )
    floats.update(
        p_grasp=p_grasp,
        grasp_yaw=grasp_yaw,
        alpha=alpha,
        body_theta=body_theta,
        Kp=Kp,
        Kd=Kd,
        scalars=scalars,
        X_o=np.zeros(4),
        X_d=np.zeros(4),
        V_d=np.zeros(4),
    )
    return Packed(ints, floats, _frame_arrays(chains, 0))


def pack_safe_stop(
    robot: MobileManipulator,
    *,
    body_theta: FloatArray,
    q_hold: FloatArray,
    gravity: float,
    k_v: float,
    k_omega: float,
    Kp: float,
    Kd: float,
) -> Packed:
    """The buffers of one robot's safe stop (safe_stop.SafeStop)."""
    chains = build_chains((robot,))
    ints, floats = _chain_arrays(chains)
    scalars = np.zeros(N_SCALARS)
    scalars[S_GRAVITY], scalars[S_K_V], scalars[S_K_OMEGA] = gravity, k_v, k_omega
    scalars[S_KP], scalars[S_KD] = Kp, Kd
    floats.update(body_theta=body_theta, q_hold=q_hold, scalars=scalars)
    return Packed(ints, floats, _frame_arrays(chains, 0))


@njit(cache=True)
def _v1(b: NDArray[Any], lay: IntArray, k: int) -> NDArray[Any]:  # pragma: no cover
    o = lay[k, 0]
    return b[o : o + lay[k, 1]]


@njit(cache=True)
def _v2(b: NDArray[Any], lay: IntArray, k: int) -> NDArray[Any]:  # pragma: no cover
    o, d0, d1 = lay[k, 0], lay[k, 1], lay[k, 2]
    return b[o : o + d0 * d1].reshape((d0, d1))


@njit(cache=True)
def _v3(b: NDArray[Any], lay: IntArray, k: int) -> NDArray[Any]:  # pragma: no cover
    o, d0, d1, d2 = lay[k, 0], lay[k, 1], lay[k, 2], lay[k, 3]
    return b[o : o + d0 * d1 * d2].reshape((d0, d1, d2))


@njit(cache=True)
def _unpack_chain(
    lay: IntArray, ib: IntArray, fb: FloatArray
) -> tuple[Chains, Workspace]:  # pragma: no cover
    ch = Chains(
        _v1(ib, lay, I_N_JOINTS),
        _v1(ib, lay, I_JOINT_START),
        _v1(ib, lay, I_BODY_START),
        _v1(ib, lay, I_DOF_START),
        _v1(ib, lay, I_Q_START),
        _v3(fb, lay, F_R0),
        _v2(fb, lay, F_P0),
        _v2(fb, lay, F_AXIS),
        _v1(ib, lay, I_PRISMATIC),
        _v3(fb, lay, F_TIP_R),
        _v2(fb, lay, F_TIP_P),
        _v1(fb, lay, F_WHEEL_RADIUS),
        _v1(fb, lay, F_HALF_TRACK),
    )
    ws = Workspace(
        _v3(fb, lay, F_R_REL),
        _v2(fb, lay, F_R_REL_P),
        _v3(fb, lay, F_R_W),
        _v2(fb, lay, F_P_W),
        _v2(fb, lay, F_V),
        _v2(fb, lay, F_V_R),
        _v2(fb, lay, F_DV_R),
        _v2(fb, lay, F_DRIFT_C),
        _v3(fb, lay, F_J_E),
        _v3(fb, lay, F_JINV),
    )
    return ch, ws


@njit(cache=True)
def vdc_step(
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    theta: FloatArray,
    f_internal: FloatArray,
) -> int:  # pragma: no cover
    """One VDC step over packed buffers (:func:`_vdc_core`; vdc module docstring, steps 1-6).

    Inputs: the frame's q, zeta, f_meas; fb's X_o, V_o, X_d, V_d, A_d; ib's masks and the
    per-step flags (nominal, f_meas present); ``theta`` (B, 13) the current estimates and
    ``f_internal`` (N, 4) the internal-wrench feedback's state. On OK the frame holds the
    step's results (``theta_used`` the estimates the command used), ``theta`` θ̂_{k+1}
    (if adapting) and ``f_internal`` its update; otherwise (SINGULAR, NOT_FINITE, ib "info")
    ``theta`` and ``f_internal`` are unchanged.
    """
    ch, ws = _unpack_chain(lay, ib, fb)
    flags = _v1(ib, lay, I_FLAGS)
    sc = _v1(fb, lay, F_SCALARS)
    par = VDCParams(
        _v2(fb, lay, F_P_GRASP),
        _v1(fb, lay, F_GRASP_YAW),
        _v1(fb, lay, F_ALPHA),
        _v1(ib, lay, I_THETA_ROW),
        sc[S_LAM],
        sc[S_GRAVITY],
        sc[S_MAX_CONDITION],
        sc[S_PERIOD],
        flags[FLAG_ADAPT] != 0,
        flags[FLAG_GAMMA] != 0,
        _v2(fb, lay, F_GAMMA),
        flags[FLAG_K] != 0,
        _v2(fb, lay, F_K_DIAG),
        flags[FLAG_DAMPING] != 0,
        _v1(fb, lay, F_DAMPING),
        flags[FLAG_F_INT] != 0,
        _v2(fb, lay, F_F_INT),
        sc[S_INTERNAL_GAIN],
        _v1(fb, lay, F_RHO),
        _v1(fb, lay, F_LOWER),
        _v1(fb, lay, F_UPPER),
        _v1(ib, lay, I_FEAT),
        _v1(ib, lay, I_ROW),
        _v1(ib, lay, I_COL),
        _v1(fb, lay, F_COEF),
    )
    out = VDCOut(
        _v1(fr, lay, R_TAU),
        _v1(fr, lay, R_U),
        _v1(fr, lay, R_ZETA_R),
        _v1(fr, lay, R_DZETA_R),
        _v3(fr, lay, R_J_I),
        _v2(fr, lay, R_S),
        _v2(fr, lay, R_OSE),
        _v1(fr, lay, R_V_O_R),
        _v1(fr, lay, R_DV_O_R),
        _v2(fr, lay, R_F_D),
        _v2(fr, lay, R_TIP),
        _v2(fr, lay, R_F_CUT),
        _v2(fr, lay, R_F_STAR),
        _v2(fr, lay, R_S_THETA),
        _v1(fr, lay, R_COND),
        _v2(fr, lay, R_R),
        _v1(ib, lay, I_INFO),
    )
    theta_next = _v2(fb, lay, F_THETA_NEXT)
    status = _vdc_core(
        ch,
        ws,
        par,
        out,
        _v1(fr, lay, R_Q),
        _v1(fr, lay, R_ZETA),
        _v1(fb, lay, F_X_O),
        _v1(fb, lay, F_V_O),
        _v1(fb, lay, F_X_D),
        _v1(fb, lay, F_V_D),
        _v1(fb, lay, F_A_D),
        _v1(ib, lay, I_ACTIVE),
        _v1(ib, lay, I_COMMANDED),
        flags[FLAG_NOMINAL] != 0,
        _v1(ib, lay, I_FROZEN),
        _v2(fr, lay, R_F_MEAS),
        flags[FLAG_F_MEAS] != 0,
        f_internal,
        theta,
        theta_next,
    )
    if status == OK:
        used = _v2(fr, lay, R_THETA_USED)
        used[:, :] = theta
        if par.adapt:
            theta[:, :] = theta_next
    return status


@njit(cache=True)
def controller_advance(
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    theta: FloatArray,
    f_internal: FloatArray,
) -> int:  # pragma: no cover
    """One VDC control step for a compiled closed loop (callable from another ``@njit``
    function, e.g. fused with the compiled plant's ``plant_advance``).

    Contract -- arrays in, torques out, estimates updated in place:

    * the buffers come from :func:`pack_vdc` (``Packed.layout``, ``.ib``, ``.fb``, one of
      ``.frame_buffers``); field rows are the module's ``I_*``, ``F_*``, ``R_*`` constants;
    * in: the frame's ``q``, ``zeta`` (flat, robot i's ``(x, y, heading, q_1..n)`` at
      ``q_start[i]`` and ``(v, ω, q̇_1..n)`` at ``dof_start[i]``) and ``f_meas`` (N, 4);
      fb's ``X_o``, ``V_o`` and the desired ``X_d``, ``V_d``, ``A_d`` at this step's time (the
      caller evaluates its trajectory); ib's masks ``active``, ``commanded``, ``frozen`` and
      ``flags[FLAG_NOMINAL]``, ``flags[FLAG_F_MEAS]``;
    * out: the frame's ``tau`` (flat, dof layout) and every other frame field; ``theta``
      (B, 13) holds θ̂_{k+1}; ``f_internal`` (N, 4) updated;
    * returns OK, or SINGULAR / NOT_FINITE (ib ``info``): ``theta`` and ``f_internal`` are then
      unchanged, the torques invalid, and the caller must stop.
    """
    return vdc_step(lay, ib, fb, fr, theta, f_internal)


@njit(cache=True)
def pd_step(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray
) -> None:  # pragma: no cover
    """The grasp PD over packed buffers (:func:`_pd_core`); results in the frame's tau, u,
    F_cut, f_d (the weight shares) and s."""
    ch, ws = _unpack_chain(lay, ib, fb)
    sc = _v1(fb, lay, F_SCALARS)
    flags = _v1(ib, lay, I_FLAGS)
    _pd_core(
        ch,
        ws,
        _v2(fb, lay, F_P_GRASP),
        _v1(fb, lay, F_GRASP_YAW),
        _v1(fb, lay, F_ALPHA),
        _v1(ib, lay, I_THETA_ROW),
        _v2(fb, lay, F_BODY_THETA),
        sc[S_WEIGHT],
        _v1(fb, lay, F_KP),
        _v1(fb, lay, F_KD),
        sc[S_GRAVITY],
        _v1(fr, lay, R_Q),
        _v1(fr, lay, R_ZETA),
        _v1(fb, lay, F_X_O),
        _v1(fb, lay, F_X_D),
        _v1(fb, lay, F_V_D),
        _v1(ib, lay, I_ACTIVE),
        _v1(ib, lay, I_COMMANDED),
        flags[FLAG_NOMINAL] != 0,
        _v2(fr, lay, R_F_D),
        _v2(fr, lay, R_S),
        _v2(fr, lay, R_F_CUT),
        _v1(fr, lay, R_U),
        _v1(fr, lay, R_TAU),
    )


@njit(cache=True)
def safe_stop_command(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray
) -> None:  # pragma: no cover
    """The safe stop over packed buffers (:func:`_safe_stop_core`): the frame's q, zeta in,
    u and tau out."""
    ch, ws = _unpack_chain(lay, ib, fb)
    sc = _v1(fb, lay, F_SCALARS)
    _safe_stop_core(
        ch,
        ws,
        _v2(fb, lay, F_BODY_THETA),
        sc[S_GRAVITY],
        sc[S_K_V],
        sc[S_K_OMEGA],
        sc[S_KP],
        sc[S_KD],
        _v1(fb, lay, F_Q_HOLD),
        _v1(fr, lay, R_Q),
        _v1(fr, lay, R_ZETA),
        _v2(fr, lay, R_F_CUT),
        _v1(fr, lay, R_U),
        _v1(fr, lay, R_TAU),
    )
