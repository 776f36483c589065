r"""Numba kernels of the compiled plant for a 6-DoF payload (formulation: :mod:`comanip.compiled`,
"A 6-DoF payload"; the model is :class:`comanip.plant.SixDofPlant`'s, eqs. (5), (6)).

The per-robot terms are :func:`comanip.compiled._kernels._robot_terms` with its ``six`` rows
(one recursion for both payloads, compiled once per payload kind in
:func:`comanip.compiled._kernels._terms`, which every kernel here calls); this module adds the
free object on R³ × SO(3), the 6-row welds, the elimination onto the payload with 6×6 blocks,
and the RKMK RK4 step on SO(3) of the Pinocchio plant (same stages, same chart, the SO(3) maps
of :mod:`comanip.plant_sixdof_kernels`).

Flat state: ``y = [q_1, ζ_1, ..., q_N, ζ_N, p, R row by row, v, ω]`` (the Pinocchio plant's).
Task rows, linear first as Pinocchio's: ``(x, y, z, ω_x, ω_y, ω_z)``; the recursion's rows are
(x, y, z, ω_z) in jac rows 0-3 and (ω_x, ω_y) in rows 5, 6 (:data:`TASK_ROW`), its drift
(x, y, z, ω_z, ω_x, ω_y) in vec[i, 0] (:data:`DRIFT_COL`).

Workspace layout (shapes of :class:`comanip.compiled._kernels.Workspace` for k = 6): rob
(N, nd, nd + 8): L, then ``Y = L⁻¹Jᵀ`` (6 columns), z and 1/L_rr; jac (N, 7, nd); vec (N, 7, 6):
drift, pose (p, yaw), c_i, r_i, potential energy, R_E (rows 5, 6); mat (N + 1, 19, 6): A_i in
rows 0-5, A_i⁻¹ in 6-11, scratch 12-18 (:func:`_kernels._spd_inverse_rcond`'s layout); row N
the payload's K and its factor; glob (2, 6): r and the payload acceleration.

Params: rows as the 4-DoF ones plus the grasp rotation R_G,i at ``10 nmax + 13 .. + 15``; glob
(30,): ``[m, 0 × 7, g, α, β, singularity tolerance, I_c (9), I_c⁻¹ (9)]`` (indices 8-11 as the
4-DoF ones, which :func:`_kernels._robot_terms` and :func:`_kernels._fallback` read).
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
from numba import njit

from comanip.compiled._kernels import (
    ARM_RCOND,
    CHAIN_SINGULAR,
    FALLBACK,
    FASTMATH,
    MASS_NOT_PD,
    NOT_FINITE,
    OK,
    ONE,
    RK4,
    STAGE_ROW,
    ZERO,
    Params,
    Workspace,
    _chol,
    _chol_solve,
    _fallback,
    _spd_inverse_rcond,
    _terms,
)
from comanip.plant_sixdof_kernels import dexp_inv_times, so3_exp, so3_log

K6 = 6
K6_N = cast(int, np.int64(K6))  # K6 as an int64 argument (ZERO's reason, compiled._kernels)
POSE = 12  # p and R row by row
TASK_ROW = (0, 1, 2, 5, 6, 3)  # jac row of task row a
DRIFT_COL = (0, 1, 2, 4, 5, 3)  # vec[i, 0] column of task row a
G_I = 12  # offset of I_c in Params.glob (I_c⁻¹ follows at 21)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _skew(r0: float, r1: float, r2: float, a: int, b: int) -> float:  # pragma: no cover
    """Entry (a, b) of S(r) (``S(r) x = r × x``)."""
    if a == 0:
        return -r2 if b == 1 else (r1 if b == 2 else 0.0)
    if a == 1:
        return r2 if b == 0 else (-r0 if b == 2 else 0.0)
    return -r1 if b == 0 else (r0 if b == 1 else 0.0)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _object(
    pay: np.ndarray,
    ys: np.ndarray,
    yr: int,
    pz: int,
    Rm: np.ndarray,
    Iw: np.ndarray,
    Iwi: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The object's rotation R (Rm), ``R I_c Rᵀ`` (Iw) and ``R I_c⁻¹ Rᵀ`` (Iwi) at ys[yr]."""
    for a in range(3):
        for b in range(3):
            Rm[a, b] = ys[yr, pz + 3 + 3 * a + b]
    for a in range(3):
        for b in range(3):
            s = 0.0
            si = 0.0
            for c in range(3):
                tc = 0.0
                tci = 0.0
                for d in range(3):
                    tc += Rm[a, d] * pay[G_I + 3 * d + c]
                    tci += Rm[a, d] * pay[G_I + 9 + 3 * d + c]
                s += tc * Rm[b, c]
                si += tci * Rm[b, c]
            Iw[a, b] = s
            Iwi[a, b] = si


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _evaluate6(
    ints: np.ndarray,
    rows: np.ndarray,
    pay: np.ndarray,
    rob: np.ndarray,
    jac: np.ndarray,
    vec: np.ndarray,
    mat: np.ndarray,
    G: np.ndarray,
    S: np.ndarray,
    ys: np.ndarray,
    yr: int,
    U: np.ndarray,
    att: np.ndarray,
    dys: np.ndarray,
    dr: int,
    F: np.ndarray,
    gs: np.ndarray,
    gr: int,
) -> tuple[int, float]:  # pragma: no cover - compiled
    """:func:`comanip.compiled._kernels._evaluate` for the 6-DoF payload, after the caller's
    :func:`comanip.compiled._kernels._terms` of every robot: per robot one Cholesky pass giving
    L, ``Y = L⁻¹Jᵀ``, ``z = L⁻¹(u − b)``, ``A_i = YᵀY`` and ``c_i = Yᵀz − γ_i`` (eq. 6), A_i⁻¹
    and its condition (scaled by ``diag(A_i + W_iᵀ M_o⁻¹ W_i)``); the eliminated robots' ``W_i
    A_i⁻¹ W_iᵀ`` and ``W_i A_i⁻¹ c_i`` summed into the payload's ``K = M_o + Σ ...`` and ``r =
    −b_o + Σ ...`` (eq. 5: ``M_o = blockdiag(m I, R I_c Rᵀ)``, ``b_o = (0, 0, m g, ω × R I_c Rᵀ
    ω)``), K a = r solved into G[1]. Returns (OK, 0), (FALLBACK, n_s) or a failure, as the 4-DoF
    kernel."""
    N = ints.shape[0]
    nmax = ints.shape[1] - 2
    base_t = 10 * nmax + 5
    ndm = jac.shape[2]
    size = ys.shape[1]
    pz = size - POSE - K6
    alpha2 = 2.0 * pay[9]
    beta_sq = pay[10] * pay[10]
    tol = pay[11]
    arm_tol = max(ARM_RCOND, tol)
    m_o = pay[0]
    g = pay[8]
    Rm = np.empty((3, 3))
    Iw = np.empty((3, 3))
    Iwi = np.empty((3, 3))
    _object(pay, ys, yr, pz, Rm, Iw, Iwi)
    w0 = ys[yr, pz + 15]
    w1 = ys[yr, pz + 16]
    w2 = ys[yr, pz + 17]
    # K = M_o and r = −b_o to start with
    for a in range(K6):
        for b in range(K6):
            mat[N, a, b] = 0.0
    for a in range(3):
        mat[N, a, a] = m_o
        for b in range(3):
            mat[N, 3 + a, 3 + b] = Iw[a, b]
    h0 = Iw[0, 0] * w0 + Iw[0, 1] * w1 + Iw[0, 2] * w2
    h1 = Iw[1, 0] * w0 + Iw[1, 1] * w1 + Iw[1, 2] * w2
    h2 = Iw[2, 0] * w0 + Iw[2, 1] * w1 + Iw[2, 2] * w2
    G[0, 0] = 0.0
    G[0, 1] = 0.0
    G[0, 2] = -m_o * g
    G[0, 3] = -(w1 * h2 - w2 * h1)
    G[0, 4] = -(w2 * h0 - w0 * h2)
    G[0, 5] = -(w0 * h1 - w1 * h0)
    cv = np.empty(K6)
    jz = np.empty(K6)
    e = np.empty(K6)
    E = np.empty((3, 3))
    phi = np.empty(3)
    T = np.empty((3, 3))
    B = np.empty((K6, K6))
    n_s = 0
    status = OK
    info = 0.0
    for i in range(N):
        if status != OK:
            continue
        n = ints[i, 0]
        nd = n + 2
        o = ints[i, 1]
        zo = o + n + 3
        v = ys[yr, zo]
        dys[dr, o] = v * jac[i, 0, 0]
        dys[dr, o + 1] = v * jac[i, 1, 0]
        for k in range(nd - 1):
            dys[dr, o + 2 + k] = ys[yr, zo + 1 + k]
        for b in range(K6):
            F[i, b] = 0.0
            cv[b] = 0.0
            jz[b] = 0.0
            for a in range(K6):
                mat[i, a, b] = 0.0
        pd = True
        for r in range(nd):
            for c in range(r):
                acc = rob[i, r, c]
                for k in range(c):
                    acc -= rob[i, r, k] * rob[i, c, k]
                rob[i, r, c] = acc * rob[i, c, ndm + 7]
            acc = rob[i, r, r]
            for k in range(r):
                acc -= rob[i, r, k] * rob[i, r, k]
            if not acc > 0.0:
                pd = False
                acc = 1.0
            lrr = math.sqrt(acc)
            inv = 1.0 / lrr
            rob[i, r, r] = lrr
            rob[i, r, ndm + 7] = inv
            zr = U[i, r] - jac[i, 4, r]
            for k in range(r):
                zr -= rob[i, r, k] * rob[i, k, ndm + 6]
            zr *= inv
            rob[i, r, ndm + 6] = zr
            zb = ys[yr, zo + r]
            for a in range(K6):
                ja = jac[i, TASK_ROW[a], r]
                ya = ja
                for k in range(r):
                    ya -= rob[i, r, k] * rob[i, k, ndm + a]
                ya *= inv
                rob[i, r, ndm + a] = ya
                cv[a] += ya * zr
                jz[a] += ja * zb
            for a in range(K6):
                ya = rob[i, r, ndm + a]
                for b in range(a + 1):
                    mat[i, a, b] += ya * rob[i, r, ndm + b]
        if not pd:
            status = MASS_NOT_PD
            info = float(i)
            continue
        for a in range(K6):
            for b in range(a):
                mat[i, b, a] = mat[i, a, b]
        if att[i] == 0:
            continue
        # r_i = R p_i, the weld error e and γ_i of eq. (6)
        gx = rows[i, base_t + 6, 0]
        gy = rows[i, base_t + 6, 1]
        gz = rows[i, base_t + 6, 2]
        rx = Rm[0, 0] * gx + Rm[0, 1] * gy + Rm[0, 2] * gz
        ry = Rm[1, 0] * gx + Rm[1, 1] * gy + Rm[1, 2] * gz
        rz = Rm[2, 0] * gx + Rm[2, 1] * gy + Rm[2, 2] * gz
        vec[i, 3, 0] = rx
        vec[i, 3, 1] = ry
        vec[i, 3, 2] = rz
        e[0] = vec[i, 1, 0] - (ys[yr, pz] + rx)
        e[1] = vec[i, 1, 1] - (ys[yr, pz + 1] + ry)
        e[2] = vec[i, 1, 2] - (ys[yr, pz + 2] + rz)
        # log(R_E R_Gᵀ), R_G = R R_G,i (T)
        for a in range(3):
            for b in range(3):
                T[a, b] = (
                    Rm[a, 0] * rows[i, base_t + 8, b]
                    + Rm[a, 1] * rows[i, base_t + 9, b]
                    + Rm[a, 2] * rows[i, base_t + 10, b]
                )
        for a in range(3):
            ea0 = vec[i, 5 + (3 * a) // 6, (3 * a) % 6]
            ea1 = vec[i, 5 + (3 * a + 1) // 6, (3 * a + 1) % 6]
            ea2 = vec[i, 5 + (3 * a + 2) // 6, (3 * a + 2) % 6]
            for b in range(3):
                E[a, b] = ea0 * T[b, 0] + ea1 * T[b, 1] + ea2 * T[b, 2]
        so3_log(E, phi)
        e[3] = phi[0]
        e[4] = phi[1]
        e[5] = phi[2]
        # W_iᵀ V_o = (v + ω × r_i, ω) and ω × (ω × r_i)
        c0 = w1 * rz - w2 * ry
        c1 = w2 * rx - w0 * rz
        c2 = w0 * ry - w1 * rx
        for a in range(K6):
            if a < 3:
                cw = (c0, c1, c2)[a]
                wv = ys[yr, pz + 12 + a] + cw
                ww = (w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0)[a]
            else:
                wv = ys[yr, pz + 12 + a]
                ww = 0.0
            gamma = -vec[i, 0, DRIFT_COL[a]] + ww - alpha2 * (jz[a] - wv) - beta_sq * e[a]
            cv[a] -= gamma + gs[gr, i, a]
            vec[i, 2, a] = cv[a]
        # scaling: diag(A_i + W_iᵀ M_o⁻¹ W_i); W_iᵀ M_o⁻¹ W_i = [[I/m + S(r)ᵀ Iwi S(r), ·],
        # [·, Iwi]]
        for a in range(3):
            dl = 1.0 / m_o
            for c in range(3):
                sc = _skew(rx, ry, rz, c, a)
                if sc != 0.0:
                    t = 0.0
                    for d in range(3):
                        t += Iwi[c, d] * _skew(rx, ry, rz, d, a)
                    dl += sc * t
            mat[i, 3 * K6, a] = mat[i, a, a] + dl
            mat[i, 3 * K6, 3 + a] = mat[i, 3 + a, 3 + a] + Iwi[a, a]
        rc = _spd_inverse_rcond(mat, i, K6_N)
        if rc < arm_tol:  # not eliminable on its own: A_i (rows 0-5) for the dense fallback
            S[n_s] = i
            n_s += 1
            continue
        # B = W_i A_i⁻¹: rows 0-2 of A⁻¹, rows 3-5 S(r) A⁻¹[0:3] + A⁻¹[3:6]
        for b in range(K6):
            for a in range(3):
                B[a, b] = mat[i, K6 + a, b]
                B[3 + a, b] = (
                    _skew(rx, ry, rz, a, 0) * mat[i, K6, b]
                    + _skew(rx, ry, rz, a, 1) * mat[i, K6 + 1, b]
                    + _skew(rx, ry, rz, a, 2) * mat[i, K6 + 2, b]
                    + mat[i, K6 + 3 + a, b]
                )
        # K += B W_iᵀ, (B W_iᵀ)[a, c] = B[a, c] + (c ≥ 3) Σ_d B[a, d] S(r)[c − 3, d]; r += B c_i
        for a in range(K6):
            acc = 0.0
            for c in range(K6):
                val = B[a, c]
                if c >= 3:
                    for d in range(3):
                        val += B[a, d] * _skew(rx, ry, rz, c - 3, d)
                mat[N, a, c] += val
                acc += B[a, c] * cv[c]
            G[0, a] += acc
    if status == OK:
        for a in range(K6):
            for b in range(K6):
                mat[N, K6 + a, b] = mat[N, a, b]
            G[1, a] = G[0, a]
        if _chol(mat, N, K6_N, K6_N):
            _chol_solve(mat, N, K6_N, K6_N, G, ONE)
        else:
            status = CHAIN_SINGULAR
    if status == OK and n_s > 0:
        status = FALLBACK
        info = float(n_s)
    return status, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _finish6(
    ints: np.ndarray,
    rob: np.ndarray,
    vec: np.ndarray,
    mat: np.ndarray,
    G: np.ndarray,
    S: np.ndarray,
    ys: np.ndarray,
    yr: int,
    att: np.ndarray,
    dys: np.ndarray,
    dr: int,
    F: np.ndarray,
    n_s: int,
) -> int:  # pragma: no cover - compiled
    """The end of :func:`_evaluate6` with the payload acceleration a in G[1] (and the
    wrenches of the robots in S in F): ``f_i = A_i⁻¹ (c_i − W_iᵀ a)``, ``W_iᵀ a = (a_v +
    a_ω × r_i, a_ω)``, every robot's ``ζ̇ = L⁻ᵀ (z − Y f)``, the object's ``ṗ = v``,
    ``Ṙ = S(ω) R`` (row by row) and ``dV_o = a``. NOT_FINITE if any rate is not finite."""
    N = ints.shape[0]
    ndm = rob.shape[1]
    pz = ys.shape[1] - POSE - K6
    wa = np.empty(K6)
    for i in range(N):
        n = ints[i, 0]
        nd = n + 2
        zo = ints[i, 1] + n + 3
        if att[i] != 0:
            is_s = False
            for k in range(n_s):
                if S[k] == i:
                    is_s = True
            if not is_s:
                rx = vec[i, 3, 0]
                ry = vec[i, 3, 1]
                rz = vec[i, 3, 2]
                wa[0] = vec[i, 2, 0] - (G[1, 0] + (G[1, 4] * rz - G[1, 5] * ry))
                wa[1] = vec[i, 2, 1] - (G[1, 1] + (G[1, 5] * rx - G[1, 3] * rz))
                wa[2] = vec[i, 2, 2] - (G[1, 2] + (G[1, 3] * ry - G[1, 4] * rx))
                for a in range(3, K6):
                    wa[a] = vec[i, 2, a] - G[1, a]
                for a in range(K6):
                    val = 0.0
                    for b in range(K6):
                        val += mat[i, K6 + a, b] * wa[b]
                    F[i, a] = val
        for r in range(nd - 1, -1, -1):
            acc = rob[i, r, ndm + 6]
            for a in range(K6):
                acc -= rob[i, r, ndm + a] * F[i, a]
            for k in range(r + 1, nd):
                acc -= rob[i, k, r] * dys[dr, zo + k]
            dys[dr, zo + r] = acc * rob[i, r, ndm + 7]
    for a in range(3):
        dys[dr, pz + a] = ys[yr, pz + 12 + a]
    w0 = ys[yr, pz + 15]
    w1 = ys[yr, pz + 16]
    w2 = ys[yr, pz + 17]
    for c in range(3):
        R0 = ys[yr, pz + 3 + c]
        R1 = ys[yr, pz + 6 + c]
        R2 = ys[yr, pz + 9 + c]
        dys[dr, pz + 3 + c] = -w2 * R1 + w1 * R2
        dys[dr, pz + 6 + c] = w2 * R0 - w0 * R2
        dys[dr, pz + 9 + c] = -w1 * R0 + w0 * R1
    for a in range(K6):
        dys[dr, pz + 12 + a] = G[1, a]
    finite = True
    for a in range(dys.shape[1]):
        finite = finite and math.isfinite(dys[dr, a])
    return OK if finite else NOT_FINITE


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _stage6(
    P: Params,
    W: Workspace,
    ys: np.ndarray,
    yr: int,
    U: np.ndarray,
    att: np.ndarray,
    dys: np.ndarray,
    dr: int,
    F: np.ndarray,
    gs: np.ndarray,
    gr: int,
) -> tuple[int, float]:  # pragma: no cover - compiled
    """One evaluation: the robots' terms (:func:`comanip.compiled._kernels._terms`),
    :func:`_evaluate6`, the dense fallback if needed, :func:`_finish6`."""
    _terms(P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, ys, yr, ZERO, P.ints.shape[0], True)
    st, info = _evaluate6(
        P.ints, P.rows, P.glob, W.rob, W.jac, W.vec, W.mat, W.glob, W.S, ys, yr, U, att,
        dys, dr, F, gs, gr,
    )  # fmt: skip
    n_s = 0
    if st == FALLBACK:
        st, info, n_s = _fallback(W.mat, W.vec, W.S, W.glob, F, P.glob[11], st, info)
    if st == OK:
        st = _finish6(P.ints, W.rob, W.vec, W.mat, W.glob, W.S, ys, yr, att, dys, dr, F, n_s)
    return st, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def evaluate6(
    P: Params,
    W: Workspace,
    y: np.ndarray,
    U: np.ndarray,
    att: np.ndarray,
    dy: np.ndarray,
    F: np.ndarray,
    gshift: np.ndarray,
) -> tuple[int, float]:  # pragma: no cover - compiled
    """State derivative dy (the rotation slot holds ``Ṙ = S(ω) R``) and grasp wrenches F (N, 6)
    at the flat state y (:func:`comanip.compiled._kernels.evaluate` for the 6-DoF payload)."""
    n = y.shape[0]
    return _stage6(
        P, W, y.reshape((1, n)), ZERO, U, att, dy.reshape((1, n)), ZERO, F,
        gshift.reshape((1, gshift.shape[0], gshift.shape[1])), ZERO,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _set_rotation(
    ys: np.ndarray, yr: int, p: int, sigma: np.ndarray, R0: np.ndarray, E: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The rotation slot of ys[yr] ← ``exp(S(σ)) R0`` (row by row)."""
    so3_exp(sigma, E)
    for a in range(3):
        for b in range(3):
            ys[yr, p + 3 + 3 * a + b] = E[a, 0] * R0[0, b] + E[a, 1] * R0[1, b] + E[a, 2] * R0[2, b]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def step6(
    P: Params,
    W: Workspace,
    y: np.ndarray,
    U: np.ndarray,
    att: np.ndarray,
    dt: float,
    method: int,
    y_new: np.ndarray,
    F0: np.ndarray,
) -> tuple[int, int, float]:  # pragma: no cover - compiled
    """One step of ``dt`` with U held, as :meth:`comanip.plant.SixDofPlant.step_with_wrenches`:
    RKMK RK4 (method 0: classical RK4 in the chart ``R = exp(S(σ)) R_n``, ``σ̇ = J_l(σ)⁻¹ ω``,
    the other coordinates plain RK4) or semi-implicit Euler (1: velocities first, then the
    configuration with the new velocities, ``R_{n+1} = exp(S(dt ω_{n+1})) R_n``). Writes y_new
    and the first stage's wrenches F0. Returns (status, stage 0..3 that failed, info)."""
    n = y.shape[0]
    N = P.ints.shape[0]
    ks = W.stages
    p = n - POSE - K6
    R0 = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            R0[a, b] = y[p + 3 + 3 * a + b]
    E = np.empty((3, 3))
    sig = np.empty(3)
    s = np.zeros((4, 3))
    gs = W.aux[1:2]
    for a in range(n):
        ks[4, a] = y[a]
    st, info = _stage6(P, W, ks, STAGE_ROW, U, att, ks, ZERO, F0, gs, ZERO)
    if st != OK:
        return st, 0, info
    if method == RK4:
        for a in range(N):
            for b in range(K6):
                W.aux[0, a, b] = F0[a, b]
        for a in range(3):
            s[0, a] = y[p + 15 + a]
        for stage in range(1, 4):
            h = dt if stage == 3 else 0.5 * dt
            for a in range(n):
                ks[4, a] = y[a] + h * ks[stage - 1, a]
            for a in range(3):
                sig[a] = h * s[stage - 1, a]
            _set_rotation(ks, STAGE_ROW, p, sig, R0, E)
            st, info = _stage6(P, W, ks, STAGE_ROW, U, att, ks, stage, F0, gs, ZERO)
            if st != OK:
                for a in range(N):
                    for b in range(K6):
                        F0[a, b] = W.aux[0, a, b]
                return st, stage, info
            dexp_inv_times(sig, ks[4, p + 15 : p + 18], s[stage])
        for a in range(N):
            for b in range(K6):
                F0[a, b] = W.aux[0, a, b]
        h6 = dt / 6.0
        for a in range(n):
            y_new[a] = y[a] + h6 * (ks[0, a] + 2.0 * (ks[1, a] + ks[2, a]) + ks[3, a])
        for a in range(3):
            sig[a] = h6 * (s[0, a] + 2.0 * (s[1, a] + s[2, a]) + s[3, a])
        _set_rotation(y_new.reshape((1, n)), ZERO, p, sig, R0, E)
        return OK, 0, 0.0
    for a in range(n):
        y_new[a] = y[a]
    for i in range(N):
        na = P.ints[i, 0]
        o = P.ints[i, 1]
        zo = o + na + 3
        for a in range(na + 2):
            y_new[zo + a] += dt * ks[0, zo + a]
        th = y[o + 2]
        v = y_new[zo]
        y_new[o] += dt * v * math.cos(th)
        y_new[o + 1] += dt * v * math.sin(th)
        for a in range(na + 1):
            y_new[o + 2 + a] += dt * y_new[zo + 1 + a]
    for a in range(K6):
        y_new[p + 12 + a] += dt * ks[0, p + 12 + a]
    for a in range(3):
        y_new[p + a] += dt * y_new[p + 12 + a]
        sig[a] = dt * y_new[p + 15 + a]
    _set_rotation(y_new.reshape((1, n)), ZERO, p, sig, R0, E)
    return OK, 0, 0.0


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def all_robot_terms6(P: Params, W: Workspace, y: np.ndarray) -> None:  # pragma: no cover
    """:func:`comanip.compiled._kernels.all_robot_terms` with the 6-DoF rows (a separate kernel:
    the 4-DoF one compiles without them)."""
    _terms(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, y.reshape((1, y.shape[0])), ZERO,
        ZERO, P.ints.shape[0], True,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def robot_terms6(P: Params, W: Workspace, i: int, y: np.ndarray) -> None:  # pragma: no cover
    """:func:`comanip.compiled._kernels.robot_terms` with the 6-DoF rows."""
    _terms(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, y.reshape((1, y.shape[0])), ZERO, i,
        i + 1, True,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def grasp_residuals6(
    P: Params, W: Workspace, y: np.ndarray, att: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Weld residuals (N, 6) as :meth:`comanip.plant.SixDofPlant.grasp_residual`:
    ``(p_E − (p + R p_i), log(R_E (R R_G,i)ᵀ))``; zero rows for released grasps."""
    N = P.ints.shape[0]
    nmax = P.ints.shape[1] - 2
    base_t = 10 * nmax + 5
    pz = y.shape[0] - POSE - K6
    ys = y.reshape((1, y.shape[0]))
    Rm = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            Rm[a, b] = y[pz + 3 + 3 * a + b]
    T = np.empty((3, 3))
    E = np.empty((3, 3))
    phi = np.empty(3)
    for i in range(N):
        for a in range(K6):
            out[i, a] = 0.0
        if att[i] == 0:
            continue
        _terms(P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, ys, ZERO, i, i + 1, True)
        for a in range(3):
            r = (
                Rm[a, 0] * P.rows[i, base_t + 6, 0]
                + Rm[a, 1] * P.rows[i, base_t + 6, 1]
                + Rm[a, 2] * P.rows[i, base_t + 6, 2]
            )
            out[i, a] = W.vec[i, 1, a] - (y[pz + a] + r)
            for b in range(3):
                T[a, b] = (
                    Rm[a, 0] * P.rows[i, base_t + 8, b]
                    + Rm[a, 1] * P.rows[i, base_t + 9, b]
                    + Rm[a, 2] * P.rows[i, base_t + 10, b]
                )
        for a in range(3):
            ea0 = W.vec[i, 5 + (3 * a) // 6, (3 * a) % 6]
            ea1 = W.vec[i, 5 + (3 * a + 1) // 6, (3 * a + 1) % 6]
            ea2 = W.vec[i, 5 + (3 * a + 2) // 6, (3 * a + 2) % 6]
            for b in range(3):
                E[a, b] = ea0 * T[b, 0] + ea1 * T[b, 1] + ea2 * T[b, 2]
        so3_log(E, phi)
        for a in range(3):
            out[i, 3 + a] = phi[a]


def flush_stale_cache() -> bool:
    """Flush this module's numba caches if a kernel file they call changed since they were
    cached; True if it flushed (run at import).

    numba keys a cached function on its own file only: the cached kernels here would keep the
    :mod:`comanip.compiled._kernels` functions (the per-robot recursion, the dense fallback)
    and the SO(3) maps of :mod:`comanip.plant_sixdof_kernels` they were compiled with, whatever
    later edits to those files. A hash of the three files beside the cache
    (``compiled._sixdof.deps``) tells, as :func:`comanip.fused_loop.flush_stale_cache` does for
    the fused loop.
    """
    import contextlib
    import hashlib
    import sys
    from pathlib import Path

    import comanip.compiled._kernels as kernels
    import comanip.plant_sixdof_kernels as so3

    dispatchers = [
        f for f in vars(sys.modules[__name__]).values() if getattr(f, "_cache", None) is not None
    ]
    dispatchers = [f for f in dispatchers if getattr(f, "py_func", None) is not None]
    dispatchers = [f for f in dispatchers if f.py_func.__module__ == __name__]
    where = getattr(getattr(evaluate6, "_cache", None), "_cache_path", None)
    if where is None:  # caching off: nothing stale
        return False
    digest = hashlib.sha256()
    for module in (kernels, so3, sys.modules[__name__]):
        digest.update(Path(str(module.__file__)).read_bytes())
    stamp = Path(where) / "compiled._sixdof.deps"
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    for f in dispatchers:
        f._cache.flush()
    with contextlib.suppress(OSError):  # a read-only cache directory: numba does not write either
        stamp.write_text(digest.hexdigest())
    return True


flush_stale_cache()
