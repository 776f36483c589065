r"""Numba kernels of the compiled plant (4-DoF payload); see :mod:`comanip.compiled` for the
formulation. Everything here works on the flat arrays of :class:`Params` (built once from the
descriptions by :func:`comanip.compiled.plant.build_params`) and the scratch arrays of
:class:`Workspace`; nothing allocates on the regular path.

Conventions of the per-robot recursion (one robot, written from the rigid-body algorithms and
not from Pinocchio or the controllers):

* every vector is world-aligned and positions are relative to the platform origin O_p =
  (x, y, 0): the dynamics are invariant under planar translation, and a reference point on the
  robot keeps the lever arms short (no cancellation far from the world origin);
* body 0 is the platform (rotation R_z(θ)), body k = 1..n the link moved by arm joint k;
* the forward pass gives each body's rotation R_k, its frame origin p_k, angular velocity ω_k,
  and the classical accelerations at ζ̇ = 0 (α_k, a_k of the origin) -- the velocity-product
  terms; the reduced velocity ζ = (v, ω, q̇) enters through the platform twist
  (ω_0 = ω ẑ, v_0 = v e_x(θ), a_0 = ω_0 × v_0: ζ's components are constant in P) and q̇;
* columns of the motion subspace ("partial velocities", Kane) at O_p, one per entry of ζ:
  (0, e_x) for v, (ẑ, 0) for ω, (a_k, p_k × a_k) for a revolute joint with world axis a_k,
  (0, a_k) for a prismatic one; column j moves the bodies from β(j) on (β = 0 for v and ω);
* mass matrix by the composite-rigid-body algorithm: with all inertias about the common point
  O_p the composite inertia of bodies k..n is a plain sum of (m, h = m c, I_O), and
  ``M_ij = s_iᵀ I^c_{β(j)} s_j`` (i ≤ j);
* bias by recursive Newton–Euler at ζ̇ = 0 with gravity: body wrenches
  ``F_b = m_b (a_c,b − g)``, ``N_b = I_b α_b + ω_b × I_b ω_b`` moved to O_p and summed from the
  tip down, ``b_j = s_jᵀ (N^c_{β(j)}, F^c_{β(j)})``.

Status codes returned by the kernels: :data:`OK`, :data:`MASS_NOT_PD` (``info`` = the robot),
:data:`CHAIN_SINGULAR` (``info`` = the reciprocal condition number found),
:data:`NOT_FINITE`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

OK = 0
MASS_NOT_PD = 1
CHAIN_SINGULAR = 2
NOT_FINITE = 3

RK4 = 0
SEMI_IMPLICIT_EULER = 1

K = 4  # task dimension of the 4-DoF payload
ARM_RCOND = 1e-4
"""An attached robot whose scaled ``A_i = J_i M_i⁻¹ J_iᵀ`` (scaled by the diagonal of
``A_i + W_iᵀ M_o⁻¹ W_i``, so relative to the object's own mobility) has a reciprocal condition
number (1-norm) below ``max(ARM_RCOND, singularity_tolerance)`` is not eliminated onto the
payload; its grasp wrench stays an unknown of the dense fallback system (module docstring of
:mod:`comanip.compiled`). Eliminating an arm at rcond ρ loses about ε/ρ of relative accuracy,
so 1e-4 keeps the eliminated path within 1e-12 of the exact solve."""


class Params(NamedTuple):
    """Flat description of the plant: N robots, at most ``nmax`` arm joints, entries past a
    robot's own joint count are zero padding and never read. Few arrays on purpose: numba's
    compile time grows with the number of arrays a kernel takes (about 40 ms each).

    ``ints`` (N, 2 + nmax) int64: ``[n_arm, offset of q_i in y, kind of joint 1..nmax]`` (kind 0
    revolute, 1 prismatic; ζ_i follows q_i at +3+n). ``rows`` (N, 10 nmax + 13, 3) float64, rows
    of 3 numbers: joint k (0-based) at ``5k``: axis (in the joint frame), placement rotation
    (3 rows; ``mount ∘ origin`` for joint 1), placement position; body b (0 the platform) at
    ``5 nmax + 5b``: (mass, 0, 0), mass centre, inertia about it (3 rows), in the body frame;
    then at ``t = 10 nmax + 5``: tip rotation (3 rows), tip position, the wheel map (2 rows,
    first 2 columns), grasp point in O, (grasp yaw, 0, 0). ``glob`` (12,): M_o diagonal
    (m, m, m, I_zz), b_o = (0, 0, m g, 0), gravity, Baumgarte α, β, singularity tolerance.
    """

    ints: IntArray
    rows: FloatArray
    glob: FloatArray


class Workspace(NamedTuple):
    """Scratch arrays of one plant (not thread-safe: one plant per thread); nd = nmax + 2.

    ``body`` (nd, 17, 3): per body R (rows 0-2), origin p (3), ω (4), α (5), a (6), world joint
    axis (7), composite first moment h (8), inertia (9-11), force (12), moment (13), mass (14,
    column 0); per column of ζ the motion subspace's angular (15) and linear (16) parts.
    ``small`` (17, 3): eight 3-vectors and three 3×3 matrices. ``rob`` (N, nd, nd + 5): M_r
    (then its Cholesky factor), M⁻¹Jᵀ, M⁻¹(u − b). ``jac`` (N, 5, nd): J (rows 0-3), b_r (4).
    ``vec`` (N, 7, 4): J̇ζ, grasp pose, c_i, lever arm r_i, unused, unused, (potential energy,
    0, 0, 0). ``mat`` (N, 8, 4): A_i, A_i⁻¹. ``glob`` (16, 4): K, its
    factor, scratch 4×4, scratch 4-vector, right-hand sides (3 rows). ``S`` (N,): robots of the
    dense fallback. ``stages`` (5, size): RK4 stages k1..k4 and the stage state. ``aux`` (2, N, 4):
    later-stage wrenches, zeros (no γ shift).
    """

    body: FloatArray
    small: FloatArray
    rob: FloatArray
    jac: FloatArray
    vec: FloatArray
    mat: FloatArray
    glob: FloatArray
    S: IntArray
    stages: FloatArray
    aux: FloatArray


# ------------------------------------------------------------------ small dense linear algebra
@njit(cache=True, error_model="numpy")
def _chol(A: np.ndarray, n: int) -> bool:  # pragma: no cover - compiled
    """In-place Cholesky factor (lower triangle) of the leading n×n block; False if not PD."""
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    return True


@njit(cache=True, error_model="numpy")
def _chol_solve(L: np.ndarray, n: int, x: np.ndarray) -> None:  # pragma: no cover - compiled
    """Solve (L Lᵀ) x = x in place for a vector x of length n."""
    for i in range(n):
        s = x[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True, error_model="numpy")
def _chol_solve_cols(L: np.ndarray, n: int, X: np.ndarray, m: int) -> None:  # pragma: no cover
    """Solve (L Lᵀ) X = X in place for the m columns of X (n×m)."""
    for c in range(m):
        for i in range(n):
            s = X[i, c]
            for k in range(i):
                s -= L[i, k] * X[k, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = X[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]


@njit(cache=True, error_model="numpy")
def _spd_inverse_rcond(
    A: np.ndarray, n: int, Ainv: np.ndarray, L: np.ndarray, d: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Inverse of the SPD n×n matrix A by scaled Cholesky, and the reciprocal condition number
    (1-norm, exact) of the scaled matrix D A D, D = diag(d)^(-1/2) with the reference diagonal
    given in d (overwritten); 0 if A is not PD. L (n×n) is scratch."""
    for i in range(n):
        if not d[i] > 0.0:
            return 0.0
        d[i] = 1.0 / math.sqrt(d[i])
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            L[i, j] = A[i, j] * d[i] * d[j]
            col += abs(L[i, j])
        norm = max(norm, col)
    if not _chol(L, n):
        return 0.0
    for i in range(n):
        for j in range(n):
            Ainv[i, j] = 1.0 if i == j else 0.0
    _chol_solve_cols(L, n, Ainv, n)
    inorm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(Ainv[i, j])
        inorm = max(inorm, col)
    for i in range(n):
        for j in range(n):
            Ainv[i, j] *= d[i] * d[j]
    if not (inorm < np.inf and norm > 0.0):
        return 0.0
    return 1.0 / (norm * inorm)


# ------------------------------------------------------------------ one robot
@njit(cache=True, error_model="numpy")
def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0] = x
    out[1] = y
    out[2] = z


@njit(cache=True, error_model="numpy")
def robot_terms(P: Params, W: Workspace, i: int, y: np.ndarray) -> None:  # pragma: no cover
    """Reduced dynamics (M_r, b_r of eq. (1)), task Jacobian J, drift J̇ζ, grasp pose and
    potential energy of robot i at the flat state y, into W.rob[i] (M_r), W.jac[i] (J, b_r) and
    W.vec[i] (J̇ζ, pose, potential energy) (recursions: module docstring)."""
    n = P.ints[i, 0]
    nd = n + 2
    nb = n + 1
    o = P.ints[i, 1]
    zo = o + n + 3
    g = P.glob[8]
    nmax = P.ints.shape[1] - 2
    base_b = 5 * nmax
    base_t = 10 * nmax + 5
    rows = P.rows[i]
    ndm = W.jac.shape[2]
    th = y[o + 2]
    v = y[zo]
    w = y[zo + 1]
    c = math.cos(th)
    s = math.sin(th)
    B = W.body
    R = B[:, 0:3, :]
    p = B[:, 3, :]
    om = B[:, 4, :]
    al = B[:, 5, :]
    ac = B[:, 6, :]
    ax = B[:, 7, :]
    t = W.small[0:8]
    r = t[0]
    wxr = t[1]
    u = t[2]
    dd = t[3]
    Rpre = W.small[8:11]
    Rj = W.small[11:14]
    # platform (body 0)
    for a in range(3):
        for b in range(3):
            R[0, a, b] = 0.0
        p[0, a] = 0.0
        om[0, a] = 0.0
        al[0, a] = 0.0
    R[0, 0, 0] = c
    R[0, 0, 1] = -s
    R[0, 1, 0] = s
    R[0, 1, 1] = c
    R[0, 2, 2] = 1.0
    om[0, 2] = w
    ac[0, 0] = -w * v * s
    ac[0, 1] = w * v * c
    ac[0, 2] = 0.0
    # forward pass over the arm
    for k in range(1, nb):
        j = k - 1
        Ro = rows[5 * j + 1 : 5 * j + 4]
        po = rows[5 * j + 4]
        al_loc = rows[5 * j]
        qk = y[o + 3 + j]
        qd = y[zo + 2 + j]
        for a in range(3):
            for b in range(3):
                Rpre[a, b] = (
                    R[k - 1, a, 0] * Ro[0, b]
                    + R[k - 1, a, 1] * Ro[1, b]
                    + (R[k - 1, a, 2] * Ro[2, b])
                )
        for a in range(3):
            p[k, a] = p[k - 1, a] + (
                R[k - 1, a, 0] * po[0] + R[k - 1, a, 1] * po[1] + R[k - 1, a, 2] * po[2]
            )
            ax[k, a] = Rpre[a, 0] * al_loc[0] + Rpre[a, 1] * al_loc[1] + Rpre[a, 2] * al_loc[2]
        if P.ints[i, 2 + j] == 0:
            # Rodrigues: Rot(a, q) = cos q I + sin q [a]× + (1 − cos q) a aᵀ (a in the child frame)
            cq = math.cos(qk)
            sq = math.sin(qk)
            e0, e1, e2 = al_loc[0], al_loc[1], al_loc[2]
            vq = 1.0 - cq
            Rj[0, 0] = cq + vq * e0 * e0
            Rj[0, 1] = vq * e0 * e1 - sq * e2
            Rj[0, 2] = vq * e0 * e2 + sq * e1
            Rj[1, 0] = vq * e1 * e0 + sq * e2
            Rj[1, 1] = cq + vq * e1 * e1
            Rj[1, 2] = vq * e1 * e2 - sq * e0
            Rj[2, 0] = vq * e2 * e0 - sq * e1
            Rj[2, 1] = vq * e2 * e1 + sq * e0
            Rj[2, 2] = cq + vq * e2 * e2
            for a in range(3):
                for b in range(3):
                    R[k, a, b] = (
                        Rpre[a, 0] * Rj[0, b] + Rpre[a, 1] * Rj[1, b] + Rpre[a, 2] * Rj[2, b]
                    )
        else:
            for a in range(3):
                for b in range(3):
                    R[k, a, b] = Rpre[a, b]
                p[k, a] += ax[k, a] * qk
        for a in range(3):
            r[a] = p[k, a] - p[k - 1, a]
        _cross(om[k - 1], r, wxr)
        _cross(al[k - 1], r, u)
        _cross(om[k - 1], wxr, dd)
        for a in range(3):
            ac[k, a] = ac[k - 1, a] + u[a] + dd[a]
        if P.ints[i, 2 + j] == 0:
            for a in range(3):
                u[a] = ax[k, a] * qd
            _cross(om[k - 1], u, dd)
            for a in range(3):
                om[k, a] = om[k - 1, a] + u[a]
                al[k, a] = al[k - 1, a] + dd[a]
        else:
            for a in range(3):
                u[a] = ax[k, a] * qd
            _cross(om[k - 1], u, dd)
            for a in range(3):
                om[k, a] = om[k - 1, a]
                al[k, a] = al[k - 1, a]
                ac[k, a] += 2.0 * dd[a]
    # body wrenches and inertias about O_p (Newton–Euler at ζ̇ = 0, gravity (0, 0, −g))
    cm = B[:, 14, 0]
    ch = B[:, 8, :]
    cI = B[:, 9:12, :]
    cF = B[:, 12, :]
    cN = B[:, 13, :]
    Iw = W.small[14:17]
    cb = t[4]
    F = t[5]
    Nb = t[6]
    pot = 0.0
    for k in range(nb):
        m = rows[base_b + 5 * k, 0]
        Ic = rows[base_b + 5 * k + 2 : base_b + 5 * k + 5]
        cl = rows[base_b + 5 * k + 1]
        for a in range(3):
            dd[a] = R[k, a, 0] * cl[0] + R[k, a, 1] * cl[1] + R[k, a, 2] * cl[2]
            cb[a] = p[k, a] + dd[a]
        # I_w = R I_c Rᵀ
        for a in range(3):
            for b in range(3):
                Rj[a, b] = R[k, a, 0] * Ic[0, b] + R[k, a, 1] * Ic[1, b] + R[k, a, 2] * Ic[2, b]
        for a in range(3):
            for b in range(3):
                Iw[a, b] = Rj[a, 0] * R[k, b, 0] + Rj[a, 1] * R[k, b, 1] + Rj[a, 2] * R[k, b, 2]
        # a_c = a_k + α × d + ω × (ω × d)
        _cross(om[k], dd, wxr)
        _cross(om[k], wxr, u)
        _cross(al[k], dd, r)
        for a in range(3):
            F[a] = m * (ac[k, a] + r[a] + u[a])
        F[2] += m * g
        # N = I α + ω × I ω
        for a in range(3):
            u[a] = Iw[a, 0] * om[k, 0] + Iw[a, 1] * om[k, 1] + Iw[a, 2] * om[k, 2]
        _cross(om[k], u, Nb)
        for a in range(3):
            Nb[a] += Iw[a, 0] * al[k, 0] + Iw[a, 1] * al[k, 1] + Iw[a, 2] * al[k, 2]
        _cross(cb, F, u)
        c2 = cb[0] * cb[0] + cb[1] * cb[1] + cb[2] * cb[2]
        cm[k] = m
        for a in range(3):
            cF[k, a] = F[a]
            cN[k, a] = Nb[a] + u[a]
            ch[k, a] = m * cb[a]
            for b in range(3):
                cI[k, a, b] = Iw[a, b] - m * cb[a] * cb[b]
            cI[k, a, a] += m * c2
        pot += m * g * cb[2]
    W.vec[i, 6, 0] = pot
    # composites: sums from the tip down (common reference point O_p)
    for k in range(nb - 1, 0, -1):
        cm[k - 1] += cm[k]
        for a in range(3):
            ch[k - 1, a] += ch[k, a]
            cF[k - 1, a] += cF[k, a]
            cN[k - 1, a] += cN[k, a]
            for b in range(3):
                cI[k - 1, a, b] += cI[k, a, b]
    # motion subspace columns at O_p
    sw = B[:, 15, :]
    sv = B[:, 16, :]
    for a in range(3):
        sw[0, a] = 0.0
        sv[1, a] = 0.0
        sw[1, a] = 0.0
    sv[0, 0] = c
    sv[0, 1] = s
    sv[0, 2] = 0.0
    sw[1, 2] = 1.0
    for k in range(1, nb):
        jj = k + 1
        if P.ints[i, 1 + k] == 0:
            for a in range(3):
                sw[jj, a] = ax[k, a]
            _cross(p[k], ax[k], u)
            for a in range(3):
                sv[jj, a] = u[a]
        else:
            for a in range(3):
                sw[jj, a] = 0.0
                sv[jj, a] = ax[k, a]
    # M_ij = s_iᵀ I^c_{β(j)} s_j and b_j = s_jᵀ (N^c, F^c)_{β(j)}
    M = W.rob[i, :, :ndm]
    bb = W.jac[i, 4]
    Lm = t[7]
    for jj in range(nd):
        beta = 0 if jj < 2 else jj - 1
        m = cm[beta]
        # L = m v + ω × h ;  H = I ω + h × v
        _cross(sw[jj], ch[beta], u)
        for a in range(3):
            Lm[a] = m * sv[jj, a] + u[a]
        _cross(ch[beta], sv[jj], dd)
        for a in range(3):
            dd[a] += (
                cI[beta, a, 0] * sw[jj, 0] + cI[beta, a, 1] * sw[jj, 1] + cI[beta, a, 2] * sw[jj, 2]
            )
        for ii in range(jj + 1):
            val = 0.0
            for a in range(3):
                val += sw[ii, a] * dd[a] + sv[ii, a] * Lm[a]
            M[ii, jj] = val
            M[jj, ii] = val
        val = 0.0
        for a in range(3):
            val += sw[jj, a] * cN[beta, a] + sv[jj, a] * cF[beta, a]
        bb[jj] = val
    # task: grasp frame E = last link ∘ tip
    J = W.jac[i, 0:4]
    tp = rows[base_t + 3]
    tR = rows[base_t : base_t + 3]
    pE = t[4]
    for a in range(3):
        dd[a] = R[n, a, 0] * tp[0] + R[n, a, 1] * tp[1] + R[n, a, 2] * tp[2]
        pE[a] = p[n, a] + dd[a]
    J[0, 0] = c
    J[1, 0] = s
    J[2, 0] = 0.0
    J[3, 0] = 0.0
    J[0, 1] = -pE[1]
    J[1, 1] = pE[0]
    J[2, 1] = 0.0
    J[3, 1] = 1.0
    for k in range(1, nb):
        jj = k + 1
        if P.ints[i, 1 + k] == 0:
            for a in range(3):
                r[a] = pE[a] - p[k, a]
            _cross(ax[k], r, u)
            for a in range(3):
                J[a, jj] = u[a]
            J[3, jj] = ax[k, 2]
        else:
            for a in range(3):
                J[a, jj] = ax[k, a]
            J[3, jj] = 0.0
    _cross(om[n], dd, wxr)
    _cross(om[n], wxr, u)
    _cross(al[n], dd, r)
    Jd = W.vec[i, 0]
    for a in range(3):
        Jd[a] = ac[n, a] + r[a] + u[a]
    Jd[3] = al[n, 2]
    # R_E = R_n R_tip; ψ = atan2(R10 − R01, R00 + R11)
    for a in range(2):
        for b in range(2):
            Rj[a, b] = R[n, a, 0] * tR[0, b] + R[n, a, 1] * tR[1, b] + R[n, a, 2] * tR[2, b]
    pose = W.vec[i, 1]
    pose[0] = y[o] + pE[0]
    pose[1] = y[o + 1] + pE[1]
    pose[2] = pE[2]
    pose[3] = math.atan2(Rj[1, 0] - Rj[0, 1], Rj[0, 0] + Rj[1, 1])


# ------------------------------------------------------------------ the closed chain
@njit(cache=True, error_model="numpy")
def _wrap(e: float) -> float:  # pragma: no cover - compiled
    return (e + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy")
def evaluate(
    P: Params,
    W: Workspace,
    y: np.ndarray,
    U: np.ndarray,
    att: np.ndarray,
    dy: np.ndarray,
    F: np.ndarray,
    gshift: np.ndarray,
) -> tuple[int, float]:  # pragma: no cover - compiled
    """State derivative dy and grasp wrenches F (N, 4) at the flat state y under generalized
    forces U (N, nd_max) with the attached grasps ``att`` (N, 0/1): the reduced dynamics of every
    robot, then the elimination onto the payload (:mod:`comanip.compiled`). ``gshift`` (N, 4) is
    added to every γ_i (zero but for the velocity projection). Returns (status, info)."""
    N = P.ints.shape[0]
    nmax = P.ints.shape[1] - 2
    base_t = 10 * nmax + 5
    ndm = W.jac.shape[2]
    pay = P.glob
    pz = y.shape[0] - 2 * K
    X = y[pz : pz + K]
    V = y[pz + K :]
    alpha2 = 2.0 * P.glob[9]
    beta_sq = P.glob[10] * P.glob[10]
    tol = P.glob[11]
    arm_tol = max(ARM_RCOND, tol)
    cb = math.cos(X[3])
    sb = math.sin(X[3])
    wz = V[3]
    Kp = W.glob[0:4]
    for a in range(K):
        for b in range(K):
            Kp[a, b] = 0.0
        Kp[a, a] = pay[a]
    kr = W.glob[13:16]
    for a in range(K):
        kr[0, a] = -pay[4 + a]
    n_s = 0
    for i in range(N):
        robot_terms(P, W, i, y)
        n = P.ints[i, 0]
        nd = n + 2
        o = P.ints[i, 1]
        zo = o + n + 3
        # configuration kinematics: ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, q̇_arm
        v = y[zo]
        dy[o] = v * math.cos(y[o + 2])
        dy[o + 1] = v * math.sin(y[o + 2])
        for k in range(nd - 1):
            dy[o + 2 + k] = y[zo + 1 + k]
        M = W.rob[i, :, :ndm]
        if not _chol(M, nd):
            return MASS_NOT_PD, float(i)
        XJ = W.rob[i, :, ndm : ndm + 4]
        xh = W.rob[i, :, ndm + 4]
        J = W.jac[i, 0:4]
        for a in range(nd):
            xh[a] = U[i, a] - W.jac[i, 4, a]
            for b in range(K):
                XJ[a, b] = J[b, a]
        _chol_solve(M, nd, xh)
        _chol_solve_cols(M, nd, XJ, K)
        for b in range(K):
            F[i, b] = 0.0
        if att[i] == 0:
            continue
        # γ_i of eq. (4) with r_i = R_z(β) p_i, e = pose − object grasp pose, ė = Jζ − W_iᵀV_o
        gp = P.rows[i, base_t + 6]
        gyaw = P.rows[i, base_t + 7, 0]
        rx = cb * gp[0] - sb * gp[1]
        ry = sb * gp[0] + cb * gp[1]
        rz = gp[2]
        W.vec[i, 3, 0] = rx
        W.vec[i, 3, 1] = ry
        W.vec[i, 3, 2] = rz
        pose = W.vec[i, 1]
        ci = W.vec[i, 2]
        for a in range(K):
            jz = 0.0
            for b in range(nd):
                jz += J[a, b] * y[zo + b]
            ci[a] = jz  # J ζ for now
        e0 = pose[0] - rx - X[0]
        e1 = pose[1] - ry - X[1]
        e2 = pose[2] - rz - X[2]
        e3 = _wrap(pose[3] - gyaw - X[3])
        de0 = ci[0] - V[0] + wz * ry
        de1 = ci[1] - V[1] - wz * rx
        de2 = ci[2] - V[2]
        de3 = ci[3] - V[3]
        Jd = W.vec[i, 0]
        g0 = -Jd[0] - wz * wz * rx - alpha2 * de0 - beta_sq * e0
        g1 = -Jd[1] - wz * wz * ry - alpha2 * de1 - beta_sq * e1
        g2 = -Jd[2] - alpha2 * de2 - beta_sq * e2
        g3 = -Jd[3] - alpha2 * de3 - beta_sq * e3
        g0 += gshift[i, 0]
        g1 += gshift[i, 1]
        g2 += gshift[i, 2]
        g3 += gshift[i, 3]
        # A = J M⁻¹ Jᵀ, c = J M⁻¹ h − γ
        A = W.mat[i, 0:4]
        Ainv = W.mat[i, 4:8]
        for a in range(K):
            s = 0.0
            for k in range(nd):
                s += J[a, k] * xh[k]
            ci[a] = s
            for b in range(K):
                s = 0.0
                for k in range(nd):
                    s += J[a, k] * XJ[k, b]
                A[a, b] = s
        ci[0] -= g0
        ci[1] -= g1
        ci[2] -= g2
        ci[3] -= g3
        # Scaled by diag(A_i + W_iᵀ M_o⁻¹ W_i), not by diag(A_i) alone: a direction the arm
        # cannot move in (A_i's row ≈ 0, e.g. z at q2 = ±π/2) would look regular after
        # Jacobi scaling by its own vanishing diagonal.
        d4 = W.glob[12]
        d4[0] = A[0, 0] + 1.0 / pay[0] + ry * ry / pay[3]
        d4[1] = A[1, 1] + 1.0 / pay[1] + rx * rx / pay[3]
        d4[2] = A[2, 2] + 1.0 / pay[2]
        d4[3] = A[3, 3] + 1.0 / pay[3]
        rc = _spd_inverse_rcond(A, K, Ainv, W.glob[8:12], d4)
        if rc < arm_tol:
            W.S[n_s] = i
            n_s += 1
            continue
        # eliminate f_i = A⁻¹ (c_i − W_iᵀ a):  K += W_i A⁻¹ W_iᵀ,  r += W_i A⁻¹ c_i
        _accumulate(Ainv, ci, rx, ry, Kp, kr[0])
    # the payload block
    Kf = W.glob[4:8]
    for a in range(K):
        for b in range(K):
            Kf[a, b] = Kp[a, b]
    if not _chol(Kf, K):
        return CHAIN_SINGULAR, 0.0
    acc = kr[1]
    if n_s == 0:
        for a in range(K):
            acc[a] = kr[0, a]
        _chol_solve(Kf, K, acc)
    else:
        rc = _dense_fallback(P, W, n_s, F, acc)
        if rc < tol:
            return CHAIN_SINGULAR, rc
    # wrenches of the eliminated robots, then every robot's ζ̇
    for i in range(N):
        n = P.ints[i, 0]
        nd = n + 2
        zo = P.ints[i, 1] + n + 3
        if att[i] != 0:
            is_s = False
            for k in range(n_s):
                if W.S[k] == i:
                    is_s = True
            if not is_s:
                rx = W.vec[i, 3, 0]
                ry = W.vec[i, 3, 1]
                ci = W.vec[i, 2]
                w0 = ci[0] - (acc[0] - acc[3] * ry)
                w1 = ci[1] - (acc[1] + acc[3] * rx)
                w2 = ci[2] - acc[2]
                w3 = ci[3] - acc[3]
                Ai = W.mat[i, 4:8]
                for a in range(K):
                    F[i, a] = Ai[a, 0] * w0 + Ai[a, 1] * w1 + Ai[a, 2] * w2 + Ai[a, 3] * w3
        XJ = W.rob[i, :, ndm : ndm + 4]
        for a in range(nd):
            s = W.rob[i, a, ndm + 4]
            for b in range(K):
                s -= XJ[a, b] * F[i, b]
            dy[zo + a] = s
    for a in range(K):
        dy[pz + a] = V[a]
        dy[pz + K + a] = acc[a]
    for a in range(dy.shape[0]):
        if not math.isfinite(dy[a]):
            return NOT_FINITE, 0.0
    return OK, 0.0


@njit(cache=True, error_model="numpy")
def _accumulate(
    Ai: np.ndarray, ci: np.ndarray, rx: float, ry: float, Kp: np.ndarray, kr: np.ndarray
) -> None:  # pragma: no cover - compiled
    """K += W_i A⁻¹ W_iᵀ and r += W_i A⁻¹ c_i with W_i = [[I, 0], [(−r_y, r_x, 0), 1]].

    B = W_i A⁻¹ has A⁻¹'s rows 0..2 and row 3 = −r_y row 0 + r_x row 1 + row 3; then
    (B W_iᵀ)[a] = (B[a, 0], B[a, 1], B[a, 2], −r_y B[a, 0] + r_x B[a, 1] + B[a, 3]).
    """
    for a in range(4):
        if a < 3:
            b0 = Ai[a, 0]
            b1 = Ai[a, 1]
            b2 = Ai[a, 2]
            b3 = Ai[a, 3]
        else:
            b0 = -ry * Ai[0, 0] + rx * Ai[1, 0] + Ai[3, 0]
            b1 = -ry * Ai[0, 1] + rx * Ai[1, 1] + Ai[3, 1]
            b2 = -ry * Ai[0, 2] + rx * Ai[1, 2] + Ai[3, 2]
            b3 = -ry * Ai[0, 3] + rx * Ai[1, 3] + Ai[3, 3]
        Kp[a, 0] += b0
        Kp[a, 1] += b1
        Kp[a, 2] += b2
        Kp[a, 3] += -ry * b0 + rx * b1 + b3
        kr[a] += b0 * ci[0] + b1 * ci[1] + b2 * ci[2] + b3 * ci[3]


@njit(cache=True, error_model="numpy")
def _dense_fallback(
    P: Params, W: Workspace, n_s: int, F: np.ndarray, acc: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Solve for the wrenches of the robots in W.S[:n_s] (not eliminable on their own) and the
    payload acceleration: ``(A_S + W_Sᵀ K⁻¹ W_S) f_S = c_S − W_Sᵀ K⁻¹ r``, then
    ``a = K⁻¹ (r + W_S f_S)``. Writes F rows of S and acc; returns the reciprocal condition
    number of the Jacobi-scaled system (0 when it is not positive definite)."""
    m = K * n_s
    Kf = W.glob[4:8]
    Kinv = np.zeros((K, K))
    for a in range(K):
        Kinv[a, a] = 1.0
    _chol_solve_cols(Kf, K, Kinv, K)
    # Wt (m × 4): the stacked W_iᵀ of S
    Wt = np.zeros((m, K))
    for s in range(n_s):
        i = W.S[s]
        for a in range(K):
            Wt[K * s + a, a] = 1.0
        Wt[K * s + 0, 3] = -W.vec[i, 3, 1]
        Wt[K * s + 1, 3] = W.vec[i, 3, 0]
    WK = np.zeros((m, K))
    for a in range(m):
        for b in range(K):
            for k in range(K):
                WK[a, b] += Wt[a, k] * Kinv[k, b]
    G = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            for k in range(K):
                G[a, b] += WK[a, k] * Wt[b, k]
    rhs = np.empty(m)
    kr0 = W.glob[13]
    for s in range(n_s):
        i = W.S[s]
        for a in range(K):
            for b in range(K):
                G[K * s + a, K * s + b] += W.mat[i, a, b]
            val = W.vec[i, 2, a]
            for k in range(K):
                val -= WK[K * s + a, k] * kr0[k]
            rhs[K * s + a] = val
    Ginv = np.empty((m, m))
    dG = np.empty(m)
    for a in range(m):
        dG[a] = G[a, a]
    rc = _spd_inverse_rcond(G, m, Ginv, np.empty((m, m)), dG)
    if rc < P.glob[11]:
        return rc
    rr = np.empty(K)
    for a in range(K):
        rr[a] = kr0[a]
    for s in range(n_s):
        i = W.S[s]
        for a in range(K):
            val = 0.0
            for b in range(m):
                val += Ginv[K * s + a, b] * rhs[b]
            F[i, a] = val
        for a in range(K):
            for b in range(K):
                rr[a] += Wt[K * s + b, a] * F[i, b]
    for a in range(K):
        val = 0.0
        for b in range(K):
            val += Kinv[a, b] * rr[b]
        acc[a] = val
    return rc


# ------------------------------------------------------------------ integration
@njit(cache=True, error_model="numpy")
def step(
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
    """One step of ``dt`` with U held: classic RK4 (method 0) or semi-implicit Euler (1, the
    velocities first, then the configuration with the new velocities). Writes y_new and the
    first stage's wrenches F0. Returns (status, stage 0..3 that failed, info)."""
    ks = W.stages
    ys = W.stages[4]
    n = y.shape[0]
    n_stages = 4 if method == RK4 else 1
    # One call site of evaluate (LLVM inlines it once, not four times: compile time); the
    # first stage's wrenches go to F0, the later ones to scratch.
    for stage in range(n_stages):
        if stage > 0:
            h = dt if stage == 3 else 0.5 * dt
            prev = ks[stage - 1]
            for a in range(n):
                ys[a] = y[a] + h * prev[a]
        src = y if stage == 0 else ys
        F_out = F0 if stage == 0 else W.aux[0]
        st, info = evaluate(P, W, src, U, att, ks[stage], F_out, W.aux[1])
        if st != OK:
            return st, stage, info
    k1 = ks[0]
    if method == RK4:
        k2 = ks[1]
        k3 = ks[2]
        k4 = ks[3]
        h6 = dt / 6.0
        for a in range(n):
            y_new[a] = y[a] + h6 * (k1[a] + 2.0 * (k2[a] + k3[a]) + k4[a])
        return OK, 0, 0.0
    for a in range(n):
        y_new[a] = y[a]
    for i in range(P.ints.shape[0]):
        na = P.ints[i, 0]
        o = P.ints[i, 1]
        zo = o + na + 3
        for a in range(na + 2):
            y_new[zo + a] += dt * k1[zo + a]
        th = y[o + 2]
        v = y_new[zo]
        y_new[o] += dt * v * math.cos(th)
        y_new[o + 1] += dt * v * math.sin(th)
        for a in range(na + 1):
            y_new[o + 2 + a] += dt * y_new[zo + 1 + a]
    pz = n - 2 * K
    for a in range(K):
        y_new[pz + K + a] += dt * k1[pz + K + a]
        y_new[pz + a] += dt * y_new[pz + K + a]
    return OK, 0, 0.0


@njit(cache=True, error_model="numpy")
def plant_advance(
    P: Params,
    W: Workspace,
    y: np.ndarray,
    U: np.ndarray,
    att: np.ndarray,
    dt: float,
    n_steps: int,
    method: int,
    F0: np.ndarray,
) -> tuple[int, int, float]:  # pragma: no cover - compiled
    """Advance the flat state y IN PLACE by ``n_steps`` steps of ``dt`` with U held, for a fused
    loop calling from another njit function (contract: :mod:`comanip.compiled`). F0 gets the
    grasp wrenches at the start of the last step taken. Returns (status, steps completed, info);
    on a failure y holds the state at the start of the failing step."""
    y_new = np.empty_like(y)
    for s in range(n_steps):
        st, _, info = step(P, W, y, U, att, dt, method, y_new, F0)
        if st != OK:
            return st, s, info
        y[:] = y_new
    return OK, n_steps, 0.0


@njit(cache=True, error_model="numpy")
def all_robot_terms(P: Params, W: Workspace, y: np.ndarray) -> None:  # pragma: no cover
    """:func:`robot_terms` of every robot (for energy, Jacobians, poses and reports)."""
    for i in range(P.ints.shape[0]):
        robot_terms(P, W, i, y)


@njit(cache=True, error_model="numpy")
def grasp_residuals(
    P: Params, W: Workspace, y: np.ndarray, att: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Grasp residuals (N, 4) exactly as :meth:`comanip.plant.Plant.grasp_residual`: the robot
    grasp-frame pose minus the object's grasp pose ``(X_o[:3] + R_z(β) p_i, β + yaw_i)``, the
    yaw wrapped to [−π, π) as :func:`comanip.spatial.wrap_angle`; zero rows for released
    grasps (what the loop's state guard needs every step, without Python per robot)."""
    N = P.ints.shape[0]
    nmax = P.ints.shape[1] - 2
    base_t = 10 * nmax + 5
    pz = y.shape[0] - 2 * K
    cb = math.cos(y[pz + 3])
    sb = math.sin(y[pz + 3])
    for i in range(N):
        for a in range(K):
            out[i, a] = 0.0
        if att[i] == 0:
            continue
        robot_terms(P, W, i, y)
        gp = P.rows[i, base_t + 6]
        pose = W.vec[i, 1]
        out[i, 0] = pose[0] - (y[pz] + (cb * gp[0] - sb * gp[1]))
        out[i, 1] = pose[1] - (y[pz + 1] + (sb * gp[0] + cb * gp[1]))
        out[i, 2] = pose[2] - (y[pz + 2] + gp[2])
        w = (pose[3] - (y[pz + 3] + P.rows[i, base_t + 7, 0]) + math.pi) % (2.0 * math.pi)
        w -= math.pi
        if w >= math.pi:  # just below −π the modulo rounds up to 2π (spatial.wrap_angle)
            w -= 2.0 * math.pi
        out[i, 3] = w
