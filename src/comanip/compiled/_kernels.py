r"""Numba kernels of the compiled plant (4-DoF payload; the per-robot recursion and the dense
fallback serve the 6-DoF payload's kernels, :mod:`comanip.compiled._sixdof`, too); see
:mod:`comanip.compiled` for the formulation. Everything here works on the flat arrays of
:class:`Params` (built once from the descriptions by
:func:`comanip.compiled.plant.build_params`) and the scratch arrays of :class:`Workspace`;
nothing allocates on the regular path.

Conventions of the per-robot recursion (one robot, written from the rigid-body algorithms and
not from Pinocchio or the controllers):

* every vector is in the platform's axes P and positions are relative to the platform origin
  O_p = (x, y, 0): the dynamics are invariant under planar translation and under rotation
  about the vertical (gravity is vertical), so M_r and b_r do not depend on (x, y, θ); a
  reference point on the robot keeps the lever arms short (no cancellation far from the world
  origin); only the task rows x, y of J and J̇ζ and the grasp pose are rotated into the world,
  by R_z(θ), at the end;
* body 0 is the platform (rotation I in its own axes), body k = 1..n the link moved by arm
  joint k;
* the forward pass gives each body's rotation R_k, its frame origin p_k, angular velocity ω_k,
  and the classical accelerations at ζ̇ = 0 (α_k, a_k of the origin) -- the velocity-product
  terms; the reduced velocity ζ = (v, ω, q̇) enters through the platform twist
  (ω_0 = ω ẑ, v_0 = v e_x, a_0 = ω_0 × v_0: ζ's components are constant in P) and q̇;
* columns of the motion subspace ("partial velocities", Kane) at O_p, one per entry of ζ:
  (0, e_x) for v, (ẑ, 0) for ω, (a_k, p_k × a_k) for a revolute joint with axis a_k,
  (0, a_k) for a prismatic one; column j moves the bodies from β(j) on (β = 0 for v and ω);
* mass matrix by the composite-rigid-body algorithm: with all inertias about the common point
  O_p the composite inertia of bodies k..n is a plain sum of (m, h = m c, I_O), and
  ``M_ij = s_iᵀ I^c_{β(j)} s_j`` (i ≤ j; the constant columns of v and ω reduce to entries
  of the composite: M_00 = m, M_01 = −h_y, M_11 = I_zz, M_0j = L_x, M_1j = H_z);
* bias by recursive Newton–Euler at ζ̇ = 0 with gravity: body wrenches
  ``F_b = m_b (a_c,b − g)``, ``N_b = I_b α_b + ω_b × I_b ω_b`` moved to O_p and summed from the
  tip down, ``b_j = s_jᵀ (N^c_{β(j)}, F^c_{β(j)})``.

Compiled structure (run time and compile time, measured): one evaluation is :func:`_terms`
(the per-robot recursion of every robot), :func:`_evaluate` (the elimination), then
:func:`_finish` (wrenches and ζ̇), none calling another compiled function (the 4×4 algebra is
straight-line scalar code, inlined, that LLVM keeps in registers), because a call's error path
keeps numba from pruning the reference counts of every array argument of the caller (an
atomic operation each, at every call); the integrator calls them in turn (its own counts are
kept anyway: once per call of it, not per stage), and the dense fallback between the last two
(:func:`_fallback`) only when :func:`_evaluate` returns :data:`FALLBACK`. The recursion is
compiled once, in :func:`_terms`, which every kernel needing the robot terms calls: an
``inline="always"`` copy in each was a full pass through numba's front end apiece.
The integrators' loop over steps is inside one function (:func:`_advance`), so its arguments
are counted once per call. The wrappers taking the Params/Workspace tuples only unpack them.

Status codes returned by the kernels: :data:`OK`, :data:`MASS_NOT_PD` (``info`` = the robot),
:data:`CHAIN_SINGULAR` (``info`` = the reciprocal condition number found),
:data:`NOT_FINITE` (:data:`FALLBACK` is internal).
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

FASTMATH = {"contract"}
"""numba's fast-math flags of every plant kernel: only ``contract``, which lets LLVM fuse a
multiply and an add into one FMA instruction (one rounding instead of two: results move in the
last bits; 10 % less time per plant step, bench/bench_fused_loop.py --baseline-src). Not
``nnan``/``ninf`` (the guards test for NaN and ±inf) nor ``reassoc`` (it would reorder the
sums, and measured no faster)."""

OK = 0
MASS_NOT_PD = 1
CHAIN_SINGULAR = 2
NOT_FINITE = 3
FALLBACK = 4  # internal: _evaluate stopped before the dense fallback (_fallback, _finish)

RK4 = 0
SEMI_IMPLICIT_EULER = 1

K = 4  # task dimension of the 4-DoF payload

# Row indices passed to the shared inner kernels (_evaluate, _finish, _spd_inverse_rcond) as
# int64 scalars, not int literals: numba compiles a callee once per literal value it is called
# with, and _evaluate alone is ~30 s of compilation per signature.
# (cast: the kernels' parameters are annotated int, which np.int64 is to numba but not to mypy)
ZERO = cast(int, np.int64(0))
ONE = cast(int, np.int64(1))
STAGE_ROW = cast(int, np.int64(4))  # row of the stage array holding the stage state (_advance)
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

    ``body`` (nd, :data:`NBF`): per body of the robot being evaluated (row k) its origin p,
    joint axis, composite mass, first moment h, inertia (6 entries), force and moment (about
    O_p, in the platform's axes), and per arm column of ζ (row j ≥ 2) the motion subspace's
    angular and linear parts (offsets ``B_*``). ``rob`` (N, nd, nd + 6): M_r (then its
    Cholesky factor L), then in columns nd .. nd + 5 ``Y = L⁻¹Jᵀ``, ``z = L⁻¹(u − b)`` and
    1/L_rr. ``jac`` (N, 5, nd): J (rows 0-3), b_r (4). ``vec`` (N, 5, 4): J̇ζ, grasp pose,
    c_i, lever arm r_i, (potential energy, 0, 0, 0). ``mat`` (N + 1, 13, 4): per robot A_i
    (rows 0-3, written for the dense fallback's robots only) and A_i⁻¹ (rows 4-7, the
    eliminated robots); row N: the payload's K (rows 0-3, for the fallback) and its
    Cholesky factor (4-7); rows 8-12 scratch of :func:`_spd_inverse_rcond`'s layout.
    ``glob`` (2, 4): the payload's right-hand side r and acceleration. ``S`` (N,): robots of
    the dense fallback. ``stages`` (6, size): RK4 stages k1..k4, the stage state and
    plant_advance's next state. ``aux`` (2, N, 4): the first stage's wrenches, zeros (no γ
    shift).
    """

    body: FloatArray
    rob: FloatArray
    jac: FloatArray
    vec: FloatArray
    mat: FloatArray
    glob: FloatArray
    S: IntArray
    stages: FloatArray
    aux: FloatArray


# offsets of the fields of a row of Workspace.body
B_P = 0  # body origin p (3)
B_AX = 3  # axis of the joint that moves the body, in the platform's axes (3)
B_CM = 6  # composite mass of bodies k..n (1); the composite fields B_CM..B_CN+2 are contiguous
B_CH = 7  # composite first moment h = Σ m c (3)
B_CI = 10  # composite inertia about O_p: xx, yy, zz, xy, xz, yz (6)
B_CF = 16  # composite force (3)
B_CN = 19  # composite moment about O_p (3)
B_SW = 22  # motion subspace column j: angular part (3)
B_SV = 25  # motion subspace column j: linear part at O_p (3)
NBF = 28
V_POT = 4  # row of Workspace.vec holding the potential energy (column 0)


# ------------------------------------------------------------------ small dense linear algebra
# The matrices live in 3-D scratch arrays and are addressed as A[i, r0 + row, col]: no views
# are created on the hot path (each is a struct with a reference count to update).
@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _chol(A: np.ndarray, i: int, r0: int, n: int) -> bool:  # pragma: no cover - compiled
    """In-place Cholesky factor (lower triangle) of the n×n block A[i, r0:r0+n, :n]; False if
    not positive definite (then the block is partly overwritten)."""
    ok = True
    j = 0
    while ok and j < n:
        s = A[i, r0 + j, j]
        for k in range(j):
            s -= A[i, r0 + j, k] * A[i, r0 + j, k]
        ok = s > 0.0
        d = math.sqrt(s) if ok else 1.0
        A[i, r0 + j, j] = d
        for r in range(j + 1, n):
            s = A[i, r0 + r, j]
            for k in range(j):
                s -= A[i, r0 + r, k] * A[i, r0 + j, k]
            A[i, r0 + r, j] = s / d
        j += 1
    return ok


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _chol_solve(
    L: np.ndarray, i: int, r0: int, n: int, X: np.ndarray, xr: int
) -> None:  # pragma: no cover - compiled
    """Solve (L Lᵀ) x = x in place for the row x = X[xr, :n], L = the factor in
    L[i, r0:r0+n, :n]."""
    for r in range(n):
        s = X[xr, r]
        for k in range(r):
            s -= L[i, r0 + r, k] * X[xr, k]
        X[xr, r] = s / L[i, r0 + r, r]
    for r in range(n - 1, -1, -1):
        s = X[xr, r]
        for k in range(r + 1, n):
            s -= L[i, r0 + k, r] * X[xr, k]
        X[xr, r] = s / L[i, r0 + r, r]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _spd_inverse_rcond(A: np.ndarray, i: int, n: int) -> float:  # pragma: no cover - compiled
    """Inverse of the SPD n×n matrix in A[i, 0:n, :n] by scaled Cholesky, written to
    A[i, n:2n, :n], and the reciprocal condition number (1-norm, exact) of the scaled matrix
    D A D, D = diag(d)^(-1/2) with the reference diagonal d given in A[i, 3n, :n]
    (overwritten); 0 if A is not positive definite. A[i, 2n:3n] is scratch (the factor)."""
    dr = 3 * n
    lr = 2 * n
    ok = True
    for r in range(n):
        dv = A[i, dr, r]
        if not dv > 0.0:
            ok = False
            dv = 1.0
        A[i, dr, r] = 1.0 / math.sqrt(dv)
    norm = 0.0
    for j in range(n):
        col = 0.0
        for r in range(n):
            v = A[i, r, j] * A[i, dr, r] * A[i, dr, j]
            A[i, lr + r, j] = v
            col += abs(v)
        if col > norm:
            norm = col
    rc = 0.0
    # (no short-circuit `and` around the inlined code: it defeats numba's reference-count
    # pruning of the caller)
    factored = _chol(A, i, lr, n)
    if not ok:
        factored = False
    if factored:
        # L⁻¹ by forward substitution (lower triangle, in the inverse's rows)
        for j in range(n):
            for r in range(n):
                A[i, n + r, j] = 0.0
            for r in range(j, n):
                s = 0.0
                if r == j:
                    s = 1.0
                for k in range(j, r):
                    s -= A[i, lr + r, k] * A[i, n + k, j]
                A[i, n + r, j] = s / A[i, lr + r, r]
        # L is done with: keep L⁻¹ in its place, so that (D A D)⁻¹ = L⁻ᵀ L⁻¹ can fill the
        # inverse's rows
        for r in range(n):
            for j in range(r + 1):
                A[i, lr + r, j] = A[i, n + r, j]
        for j in range(n):
            for r in range(j, n):
                s = 0.0
                for k in range(r, n):
                    s += A[i, lr + k, r] * A[i, lr + k, j]
                A[i, n + r, j] = s
                A[i, n + j, r] = s
        inorm = 0.0
        for j in range(n):
            col = 0.0
            for r in range(n):
                col += abs(A[i, n + r, j])
            if not col <= inorm:  # NaN propagates
                inorm = col
        for r in range(n):
            for j in range(n):
                A[i, n + r, j] *= A[i, dr, r] * A[i, dr, j]
        if inorm < math.inf and norm > 0.0:
            rc = 1.0 / (norm * inorm)
    return rc


# ------------------------------------------------------------------ one robot
@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _joint(
    rows: np.ndarray,
    i: int,
    j: int,
    revolute: bool,
    q: float,
    R00: float,
    R01: float,
    R02: float,
    R10: float,
    R11: float,
    R12: float,
    R20: float,
    R21: float,
    R22: float,
) -> tuple[
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
    float,
]:  # pragma: no cover - compiled
    """Across arm joint j of robot i at position q, from the parent's rotation R (relative to
    the reference axes: the platform's in :func:`_robot_terms`): the child's rotation (9,
    row-major), the displacement of its origin from the parent's (3) and the joint's axis (3),
    in the reference axes. The child frame is ``placement ∘ Rot(axis, q)`` (revolute)
    or ``placement ∘ Trans(axis q)`` (prismatic), the axis given in the child frame."""
    r0 = 5 * j
    # Rpre = R Ro (the placement)
    o00 = rows[i, r0 + 1, 0]
    o01 = rows[i, r0 + 1, 1]
    o02 = rows[i, r0 + 1, 2]
    o10 = rows[i, r0 + 2, 0]
    o11 = rows[i, r0 + 2, 1]
    o12 = rows[i, r0 + 2, 2]
    o20 = rows[i, r0 + 3, 0]
    o21 = rows[i, r0 + 3, 1]
    o22 = rows[i, r0 + 3, 2]
    p00 = R00 * o00 + R01 * o10 + R02 * o20
    p01 = R00 * o01 + R01 * o11 + R02 * o21
    p02 = R00 * o02 + R01 * o12 + R02 * o22
    p10 = R10 * o00 + R11 * o10 + R12 * o20
    p11 = R10 * o01 + R11 * o11 + R12 * o21
    p12 = R10 * o02 + R11 * o12 + R12 * o22
    p20 = R20 * o00 + R21 * o10 + R22 * o20
    p21 = R20 * o01 + R21 * o11 + R22 * o21
    p22 = R20 * o02 + R21 * o12 + R22 * o22
    t0 = rows[i, r0 + 4, 0]
    t1 = rows[i, r0 + 4, 1]
    t2 = rows[i, r0 + 4, 2]
    dx = R00 * t0 + R01 * t1 + R02 * t2
    dy = R10 * t0 + R11 * t1 + R12 * t2
    dz = R20 * t0 + R21 * t1 + R22 * t2
    e0 = rows[i, r0, 0]
    e1 = rows[i, r0, 1]
    e2 = rows[i, r0, 2]
    ax = p00 * e0 + p01 * e1 + p02 * e2
    ay = p10 * e0 + p11 * e1 + p12 * e2
    az = p20 * e0 + p21 * e1 + p22 * e2
    if not revolute:
        return (p00, p01, p02, p10, p11, p12, p20, p21, p22, dx + ax * q, dy + ay * q,
                dz + az * q, ax, ay, az)  # fmt: skip
    # Rodrigues: Rot(e, q) = cos q I + sin q [e]× + (1 − cos q) e eᵀ
    cq = math.cos(q)
    sq = math.sin(q)
    vq = 1.0 - cq
    j00 = cq + vq * e0 * e0
    j01 = vq * e0 * e1 - sq * e2
    j02 = vq * e0 * e2 + sq * e1
    j10 = vq * e1 * e0 + sq * e2
    j11 = cq + vq * e1 * e1
    j12 = vq * e1 * e2 - sq * e0
    j20 = vq * e2 * e0 - sq * e1
    j21 = vq * e2 * e1 + sq * e0
    j22 = cq + vq * e2 * e2
    return (
        p00 * j00 + p01 * j10 + p02 * j20,
        p00 * j01 + p01 * j11 + p02 * j21,
        p00 * j02 + p01 * j12 + p02 * j22,
        p10 * j00 + p11 * j10 + p12 * j20,
        p10 * j01 + p11 * j11 + p12 * j21,
        p10 * j02 + p11 * j12 + p12 * j22,
        p20 * j00 + p21 * j10 + p22 * j20,
        p20 * j01 + p21 * j11 + p22 * j21,
        p20 * j02 + p21 * j12 + p22 * j22,
        dx,
        dy,
        dz,
        ax,
        ay,
        az,
    )


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _tip(
    rows: np.ndarray,
    i: int,
    base_t: int,
    R00: float,
    R01: float,
    R02: float,
    R10: float,
    R11: float,
    R12: float,
    R20: float,
    R21: float,
    R22: float,
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """The grasp frame E = last link ∘ tip from the last link's rotation R (in the platform's
    axes): the offset of E's origin from the last link's (3) and the yaw's cosine and sine
    parts ``(R00 + R11, R10 − R01)`` of R_E = R R_tip (the yaw ``atan2(R10 − R01, R00 + R11)``
    once rotated into the world by :func:`_to_world`)."""
    t0 = rows[i, base_t + 3, 0]
    t1 = rows[i, base_t + 3, 1]
    t2 = rows[i, base_t + 3, 2]
    s00 = rows[i, base_t, 0]
    s01 = rows[i, base_t, 1]
    s10 = rows[i, base_t + 1, 0]
    s11 = rows[i, base_t + 1, 1]
    s20 = rows[i, base_t + 2, 0]
    s21 = rows[i, base_t + 2, 1]
    e00 = R00 * s00 + R01 * s10 + R02 * s20
    e01 = R00 * s01 + R01 * s11 + R02 * s21
    e10 = R10 * s00 + R11 * s10 + R12 * s20
    e11 = R10 * s01 + R11 * s11 + R12 * s21
    return (
        R00 * t0 + R01 * t1 + R02 * t2,
        R10 * t0 + R11 * t1 + R12 * t2,
        R20 * t0 + R21 * t1 + R22 * t2,
        e00 + e11,
        e10 - e01,
    )


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _to_world(
    x: float, y: float, c: float, s: float, ex: float, ey: float, ez: float, yc: float, ys: float
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    """The grasp pose (x, y, z, yaw) in the world from E's origin (ex, ey, ez) relative to O_p
    and its yaw parts (yc, ys) in the platform's axes, with (c, s) = (cos θ, sin θ):
    R_z(θ) rotates both, so the yaw is ``atan2(s yc + c ys, c yc − s ys)`` (in (−π, π])."""
    return (
        x + (c * ex - s * ey),
        y + (s * ex + c * ey),
        ez,
        math.atan2(s * yc + c * ys, c * yc - s * ys),
    )


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def robot_terms(P: Params, W: Workspace, i: int, y: np.ndarray) -> None:  # pragma: no cover
    """Reduced dynamics (M_r, b_r of eq. (1)), task Jacobian J, drift J̇ζ, grasp pose and
    potential energy of robot i at the flat state y, into W.rob[i] (M_r), W.jac[i] (J, b_r) and
    W.vec[i] (J̇ζ, pose, potential energy): :func:`_robot_terms`."""
    _terms(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, y.reshape((1, y.shape[0])), ZERO, i,
        i + 1, False,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _terms(
    ints: np.ndarray,
    rows: np.ndarray,
    glob: np.ndarray,
    bd: np.ndarray,
    M: np.ndarray,
    J: np.ndarray,
    vec: np.ndarray,
    ys: np.ndarray,
    yr: int,
    i0: int,
    i1: int,
    six: bool,
) -> None:  # pragma: no cover - compiled
    """:func:`_robot_terms` of robots i0 .. i1 − 1 at the state ys[yr]: the one compiled copy of
    the per-robot recursion (per literal ``six``), which every kernel needing the robot terms
    calls (:func:`_advance` and :func:`evaluate` before :func:`_evaluate`, :func:`robot_terms`,
    the 6-DoF kernels). Inlined (``inline="always"``) into each of them it was a full copy
    through numba's front end each (~9 s of compilation apiece; a cProfile of the plant's
    compile puts the IR inliner's deep copies of the callee's IR and the SSA reconstruction of
    the grown caller among the largest costs); out of line here it costs no reference
    counting: its callers already make calls with these arrays (their counts are kept anyway,
    once per call of them: bench/bench_plant.py --refcounts, unchanged) and it calls nothing
    itself."""
    for i in range(i0, i1):
        _robot_terms(ints, rows, glob, bd, M, J, vec, i, ys, yr, six)


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _robot_terms(
    ints: np.ndarray,
    rows: np.ndarray,
    glob: np.ndarray,
    bd: np.ndarray,
    M: np.ndarray,
    J: np.ndarray,
    vec: np.ndarray,
    i: int,
    ys: np.ndarray,
    yr: int,
    six: bool,
) -> None:  # pragma: no cover - compiled
    """Reduced dynamics (M_r, b_r of eq. (1)), task Jacobian J, drift J̇ζ, grasp pose and
    potential energy of robot i at the flat state ys[yr], into W.rob[i] (M_r), W.jac[i] (J,
    b_r) and W.vec[i] (J̇ζ, pose, potential energy) (recursions: module docstring).

    ``six`` (the 6-DoF payload's workspace, :data:`K6`) adds the angular rows ω_x, ω_y of J
    (jac rows 5, 6: the arm columns' axes, 0 for prismatic joints and the platform's columns,
    rotated by R_z(θ)), their drift (vec[i, 0, 4:6]: the last body's α, rotated) and the grasp
    frame's world rotation R_E (row by row in vec[i, 5, 0:6], vec[i, 6, 0:3]); the 4-DoF
    callers pass a literal False, so their code is unchanged.

    The recursions run in the platform's axes (positions relative to O_p): M_r and b_r do
    not depend on θ (gravity is along the axis of θ), so the platform's body needs no
    rotation and the columns of v and ω have the constant subspaces (0, e_x) and (ẑ, 0); the
    task rows x, y of J and J̇ζ and the grasp pose are rotated into the world at the end
    (R_z(θ)). One pass from the platform to the tip carries the current body's rotation,
    origin, ω, α and origin acceleration in scalars and leaves per body only what the later
    passes read (origin, joint axis, motion-subspace column, inertia and wrench about O_p) in
    bd (W.body); M, J, vec are W.rob, W.jac, W.vec."""
    n = ints[i, 0]
    nb = n + 1
    nd = n + 2
    o = ints[i, 1]
    zo = o + n + 3
    nmax = ints.shape[1] - 2
    base_b = 5 * nmax
    base_t = 10 * nmax + 5
    g = glob[8]
    v = ys[yr, zo]
    w = ys[yr, zo + 1]
    # body 0, the platform: R = I (its own axes), origin O_p, ω = w ẑ, α = 0, a = ω ẑ × v e_x
    R00, R01, R02 = 1.0, 0.0, 0.0
    R10, R11, R12 = 0.0, 1.0, 0.0
    R20, R21, R22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    wx, wy, wz = 0.0, 0.0, w
    lx, ly, lz = 0.0, 0.0, 0.0
    cx, cy, cz = 0.0, w * v, 0.0
    pot = 0.0
    for k in range(nb):
        bb = base_b + 5 * k
        l0 = rows[i, bb + 1, 0]
        l1 = rows[i, bb + 1, 1]
        l2 = rows[i, bb + 1, 2]
        i00 = rows[i, bb + 2, 0]
        i01 = rows[i, bb + 2, 1]
        i02 = rows[i, bb + 2, 2]
        i11 = rows[i, bb + 3, 1]
        i12 = rows[i, bb + 3, 2]
        i22 = rows[i, bb + 4, 2]
        if k == 0:  # the platform, in its own axes
            dx, dy, dz = l0, l1, l2
            Ixx, Iyy, Izz, Ixy, Ixz, Iyz = i00, i11, i22, i01, i02, i12
        else:
            j = k - 1
            rev = ints[i, 2 + j] == 0
            (N00, N01, N02, N10, N11, N12, N20, N21, N22, dx, dy, dz, ex, ey, ez) = _joint(
                rows, i, j, rev, ys[yr, o + 3 + j], R00, R01, R02, R10, R11, R12, R20, R21, R22
            )
            qd = ys[yr, zo + 2 + j]
            # origin acceleration carried from the parent: a + α × d + ω × (ω × d)
            ux = wy * dz - wz * dy
            uy = wz * dx - wx * dz
            uz = wx * dy - wy * dx
            cx += (ly * dz - lz * dy) + (wy * uz - wz * uy)
            cy += (lz * dx - lx * dz) + (wz * ux - wx * uz)
            cz += (lx * dy - ly * dx) + (wx * uy - wy * ux)
            # the joint's relative rate u = axis q̇ and the parent's ω × u
            ux = ex * qd
            uy = ey * qd
            uz = ez * qd
            vx = wy * uz - wz * uy
            vy = wz * ux - wx * uz
            vz = wx * uy - wy * ux
            px += dx
            py += dy
            pz += dz
            if rev:
                wx += ux
                wy += uy
                wz += uz
                lx += vx
                ly += vy
                lz += vz
                bd[k + 1, B_SW] = ex
                bd[k + 1, B_SW + 1] = ey
                bd[k + 1, B_SW + 2] = ez
                bd[k + 1, B_SV] = py * ez - pz * ey
                bd[k + 1, B_SV + 1] = pz * ex - px * ez
                bd[k + 1, B_SV + 2] = px * ey - py * ex
            else:
                cx += 2.0 * vx
                cy += 2.0 * vy
                cz += 2.0 * vz
                bd[k + 1, B_SW] = 0.0
                bd[k + 1, B_SW + 1] = 0.0
                bd[k + 1, B_SW + 2] = 0.0
                bd[k + 1, B_SV] = ex
                bd[k + 1, B_SV + 1] = ey
                bd[k + 1, B_SV + 2] = ez
            R00, R01, R02 = N00, N01, N02
            R10, R11, R12 = N10, N11, N12
            R20, R21, R22 = N20, N21, N22
            bd[k, B_P] = px
            bd[k, B_P + 1] = py
            bd[k, B_P + 2] = pz
            bd[k, B_AX] = ex
            bd[k, B_AX + 1] = ey
            bd[k, B_AX + 2] = ez
            # the mass centre offset R l and I = R I_c Rᵀ (I_c symmetric: its upper triangle)
            dx = R00 * l0 + R01 * l1 + R02 * l2
            dy = R10 * l0 + R11 * l1 + R12 * l2
            dz = R20 * l0 + R21 * l1 + R22 * l2
            t00 = R00 * i00 + R01 * i01 + R02 * i02
            t01 = R00 * i01 + R01 * i11 + R02 * i12
            t02 = R00 * i02 + R01 * i12 + R02 * i22
            t10 = R10 * i00 + R11 * i01 + R12 * i02
            t11 = R10 * i01 + R11 * i11 + R12 * i12
            t12 = R10 * i02 + R11 * i12 + R12 * i22
            t20 = R20 * i00 + R21 * i01 + R22 * i02
            t21 = R20 * i01 + R21 * i11 + R22 * i12
            t22 = R20 * i02 + R21 * i12 + R22 * i22
            Ixx = t00 * R00 + t01 * R01 + t02 * R02
            Iyy = t10 * R10 + t11 * R11 + t12 * R12
            Izz = t20 * R20 + t21 * R21 + t22 * R22
            Ixy = t00 * R10 + t01 * R11 + t02 * R12
            Ixz = t00 * R20 + t01 * R21 + t02 * R22
            Iyz = t10 * R20 + t11 * R21 + t12 * R22
        # body k's wrench and inertia about O_p (Newton–Euler at ζ̇ = 0, gravity (0, 0, −g))
        m = rows[i, bb, 0]
        qx = px + dx  # the mass centre
        qy = py + dy
        qz = pz + dz
        # a_c = a + α × d + ω × (ω × d);  F = m (a_c − g)
        ux = wy * dz - wz * dy
        uy = wz * dx - wx * dz
        uz = wx * dy - wy * dx
        fx = m * (cx + (ly * dz - lz * dy) + (wy * uz - wz * uy))
        fy = m * (cy + (lz * dx - lx * dz) + (wz * ux - wx * uz))
        fz = m * (cz + (lx * dy - ly * dx) + (wx * uy - wy * ux)) + m * g
        # N = I α + ω × I ω, then about O_p: + c × F
        hx = Ixx * wx + Ixy * wy + Ixz * wz
        hy = Ixy * wx + Iyy * wy + Iyz * wz
        hz = Ixz * wx + Iyz * wy + Izz * wz
        nx = Ixx * lx + Ixy * ly + Ixz * lz + (wy * hz - wz * hy) + (qy * fz - qz * fy)
        ny = Ixy * lx + Iyy * ly + Iyz * lz + (wz * hx - wx * hz) + (qz * fx - qx * fz)
        nz = Ixz * lx + Iyz * ly + Izz * lz + (wx * hy - wy * hx) + (qx * fy - qy * fx)
        q2 = qx * qx + qy * qy + qz * qz
        bd[k, B_CM] = m
        bd[k, B_CH] = m * qx
        bd[k, B_CH + 1] = m * qy
        bd[k, B_CH + 2] = m * qz
        bd[k, B_CI] = Ixx + m * (q2 - qx * qx)
        bd[k, B_CI + 1] = Iyy + m * (q2 - qy * qy)
        bd[k, B_CI + 2] = Izz + m * (q2 - qz * qz)
        bd[k, B_CI + 3] = Ixy - m * qx * qy
        bd[k, B_CI + 4] = Ixz - m * qx * qz
        bd[k, B_CI + 5] = Iyz - m * qy * qz
        bd[k, B_CF] = fx
        bd[k, B_CF + 1] = fy
        bd[k, B_CF + 2] = fz
        bd[k, B_CN] = nx
        bd[k, B_CN + 1] = ny
        bd[k, B_CN + 2] = nz
        pot += m * g * qz
    vec[i, V_POT, 0] = pot
    # composites: sums from the tip down (common reference point O_p)
    for k in range(nb - 1, 0, -1):
        for f in range(B_CM, B_SW):
            bd[k - 1, f] += bd[k, f]
    # M_ij = s_iᵀ I^c_{β(j)} s_j (i ≤ j) and b_j = s_jᵀ (N^c, F^c)_{β(j)}; the columns of v
    # and ω (β = 0) have s = (0, e_x) and (ẑ, 0): M_00 = m, M_01 = −h_y, M_11 = I_zz,
    # M_0j = L_x and M_1j = H_z of column j's momentum (H, L) = I^c s_j, b_0 = F_x, b_1 = N_z
    M[i, 0, 0] = bd[0, B_CM]
    M[i, 0, 1] = -bd[0, B_CH + 1]
    M[i, 1, 0] = -bd[0, B_CH + 1]
    M[i, 1, 1] = bd[0, B_CI + 2]
    J[i, 4, 0] = bd[0, B_CF]
    J[i, 4, 1] = bd[0, B_CN + 2]
    for jj in range(2, nd):
        beta = jj - 1
        m = bd[beta, B_CM]
        hx = bd[beta, B_CH]
        hy = bd[beta, B_CH + 1]
        hz = bd[beta, B_CH + 2]
        sx = bd[jj, B_SW]
        sy = bd[jj, B_SW + 1]
        sz = bd[jj, B_SW + 2]
        tx = bd[jj, B_SV]
        ty = bd[jj, B_SV + 1]
        tz = bd[jj, B_SV + 2]
        # L = m v + ω × h ;  H = I ω + h × v
        Lx = m * tx + (sy * hz - sz * hy)
        Ly = m * ty + (sz * hx - sx * hz)
        Lz = m * tz + (sx * hy - sy * hx)
        Hx = (bd[beta, B_CI] * sx + bd[beta, B_CI + 3] * sy + bd[beta, B_CI + 4] * sz) + (
            hy * tz - hz * ty
        )
        Hy = (bd[beta, B_CI + 3] * sx + bd[beta, B_CI + 1] * sy + bd[beta, B_CI + 5] * sz) + (
            hz * tx - hx * tz
        )
        Hz = (bd[beta, B_CI + 4] * sx + bd[beta, B_CI + 5] * sy + bd[beta, B_CI + 2] * sz) + (
            hx * ty - hy * tx
        )
        M[i, 0, jj] = Lx
        M[i, jj, 0] = Lx
        M[i, 1, jj] = Hz
        M[i, jj, 1] = Hz
        for ii in range(2, jj + 1):
            val = (
                bd[ii, B_SW] * Hx
                + bd[ii, B_SW + 1] * Hy
                + bd[ii, B_SW + 2] * Hz
                + (bd[ii, B_SV] * Lx + bd[ii, B_SV + 1] * Ly + bd[ii, B_SV + 2] * Lz)
            )
            M[i, ii, jj] = val
            M[i, jj, ii] = val
        J[i, 4, jj] = (sx * bd[beta, B_CN] + sy * bd[beta, B_CN + 1] + sz * bd[beta, B_CN + 2]) + (
            tx * bd[beta, B_CF] + ty * bd[beta, B_CF + 1] + tz * bd[beta, B_CF + 2]
        )
    # task: grasp frame E = last link ∘ tip (the scalars hold the last body), rows x, y
    # rotated into the world by R_z(θ)
    th = ys[yr, o + 2]
    c = math.cos(th)
    s = math.sin(th)
    dx, dy, dz, yc, yw = _tip(rows, i, base_t, R00, R01, R02, R10, R11, R12, R20, R21, R22)
    ex = px + dx
    ey = py + dy
    ez = pz + dz
    J[i, 0, 0] = c
    J[i, 1, 0] = s
    J[i, 2, 0] = 0.0
    J[i, 3, 0] = 0.0
    J[i, 0, 1] = -(s * ex + c * ey)
    J[i, 1, 1] = c * ex - s * ey
    J[i, 2, 1] = 0.0
    J[i, 3, 1] = 1.0
    if six:
        J[i, 5, 0] = 0.0
        J[i, 6, 0] = 0.0
        J[i, 5, 1] = 0.0
        J[i, 6, 1] = 0.0
    for k in range(1, nb):
        jj = k + 1
        ax = bd[k, B_AX]
        ay = bd[k, B_AX + 1]
        az = bd[k, B_AX + 2]
        if ints[i, 1 + k] == 0:
            rx = ex - bd[k, B_P]
            ry = ey - bd[k, B_P + 1]
            rz = ez - bd[k, B_P + 2]
            jx = ay * rz - az * ry
            jy = az * rx - ax * rz
            J[i, 0, jj] = c * jx - s * jy
            J[i, 1, jj] = s * jx + c * jy
            J[i, 2, jj] = ax * ry - ay * rx
            J[i, 3, jj] = az
            if six:
                J[i, 5, jj] = c * ax - s * ay
                J[i, 6, jj] = s * ax + c * ay
        else:
            J[i, 0, jj] = c * ax - s * ay
            J[i, 1, jj] = s * ax + c * ay
            J[i, 2, jj] = az
            J[i, 3, jj] = 0.0
            if six:
                J[i, 5, jj] = 0.0
                J[i, 6, jj] = 0.0
    # J̇ζ: the acceleration of E's origin at ζ̇ = 0, and α_z
    ux = wy * dz - wz * dy
    uy = wz * dx - wx * dz
    uz = wx * dy - wy * dx
    jx = cx + (ly * dz - lz * dy) + (wy * uz - wz * uy)
    jy = cy + (lz * dx - lx * dz) + (wz * ux - wx * uz)
    vec[i, 0, 0] = c * jx - s * jy
    vec[i, 0, 1] = s * jx + c * jy
    vec[i, 0, 2] = cz + (lx * dy - ly * dx) + (wx * uy - wy * ux)
    vec[i, 0, 3] = lz
    gx, gy, gz, psi = _to_world(ys[yr, o], ys[yr, o + 1], c, s, ex, ey, ez, yc, yw)
    vec[i, 1, 0] = gx
    vec[i, 1, 1] = gy
    vec[i, 1, 2] = gz
    vec[i, 1, 3] = psi
    if six:
        vec[i, 0, 4] = c * lx - s * ly
        vec[i, 0, 5] = s * lx + c * ly
        # R_E = R_z(θ) R R_tip (R: the last body's rotation in the platform's axes)
        for b in range(3):
            t0 = rows[i, base_t, b]
            t1 = rows[i, base_t + 1, b]
            t2 = rows[i, base_t + 2, b]
            m0 = R00 * t0 + R01 * t1 + R02 * t2
            m1 = R10 * t0 + R11 * t1 + R12 * t2
            vec[i, 5, b] = c * m0 - s * m1
            vec[i, 5, 3 + b] = s * m0 + c * m1
            vec[i, 6, b] = R20 * t0 + R21 * t1 + R22 * t2


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _grasp_pose(
    ints: np.ndarray, rows: np.ndarray, i: int, y: np.ndarray
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    """Robot i's grasp-frame pose (x, y, z, yaw) at the flat state y by forward kinematics
    alone (the rotations and origins of :func:`_robot_terms`' pass, same operations)."""
    n = ints[i, 0]
    o = ints[i, 1]
    base_t = 10 * (ints.shape[1] - 2) + 5
    R00, R01, R02 = 1.0, 0.0, 0.0
    R10, R11, R12 = 0.0, 1.0, 0.0
    R20, R21, R22 = 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    for j in range(n):
        (R00, R01, R02, R10, R11, R12, R20, R21, R22, dx, dy, dz, _, _, _) = _joint(
            rows, i, j, ints[i, 2 + j] == 0, y[o + 3 + j], R00, R01, R02, R10, R11, R12, R20,
            R21, R22,
        )  # fmt: skip
        px += dx
        py += dy
        pz += dz
    th = y[o + 2]
    c = math.cos(th)
    s = math.sin(th)
    dx, dy, dz, yc, yw = _tip(rows, i, base_t, R00, R01, R02, R10, R11, R12, R20, R21, R22)
    return _to_world(y[o], y[o + 1], c, s, px + dx, py + dy, pz + dz, yc, yw)


# ------------------------------------------------------------------ the closed chain
@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _wrap(e: float) -> float:  # pragma: no cover - compiled
    return (e + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _spd4_inverse_rcond(
    a00: float,
    a10: float,
    a11: float,
    a20: float,
    a21: float,
    a22: float,
    a30: float,
    a31: float,
    a32: float,
    a33: float,
    d0: float,
    d1: float,
    d2: float,
    d3: float,
) -> tuple[
    float, float, float, float, float, float, float, float, float, float, float
]:  # pragma: no cover - compiled
    """:func:`_spd_inverse_rcond` for n = 4 in scalars: the inverse of the SPD matrix A (lower
    triangle a_rc) by Cholesky of the scaled ``B = D A D``, ``D = diag(d)^(-1/2)``, and the
    reciprocal condition number of B (1-norm, exact: ``1 / (‖B‖₁ ‖B⁻¹‖₁)``). Returns the
    inverse's lower triangle (row-major: 00, 10, 11, 20, 21, 22, 30, 31, 32, 33) and the
    reciprocal condition number, 0 when B is not positive definite (then the inverse is
    meaningless). Straight-line code: no loops over the tiny size, no memory."""
    ok = d0 > 0.0 and d1 > 0.0 and d2 > 0.0 and d3 > 0.0
    s0 = 1.0 / math.sqrt(d0) if d0 > 0.0 else 1.0
    s1 = 1.0 / math.sqrt(d1) if d1 > 0.0 else 1.0
    s2 = 1.0 / math.sqrt(d2) if d2 > 0.0 else 1.0
    s3 = 1.0 / math.sqrt(d3) if d3 > 0.0 else 1.0
    b00 = a00 * s0 * s0
    b10 = a10 * s1 * s0
    b11 = a11 * s1 * s1
    b20 = a20 * s2 * s0
    b21 = a21 * s2 * s1
    b22 = a22 * s2 * s2
    b30 = a30 * s3 * s0
    b31 = a31 * s3 * s1
    b32 = a32 * s3 * s2
    b33 = a33 * s3 * s3
    norm = max(
        abs(b00) + abs(b10) + abs(b20) + abs(b30),
        abs(b10) + abs(b11) + abs(b21) + abs(b31),
        abs(b20) + abs(b21) + abs(b22) + abs(b32),
        abs(b30) + abs(b31) + abs(b32) + abs(b33),
    )
    # Cholesky B = L Lᵀ (a pivot that is not > 0, NaN included, fails)
    p0 = b00
    ok = ok and p0 > 0.0
    l00 = math.sqrt(p0) if p0 > 0.0 else 1.0
    m00 = 1.0 / l00
    l10 = b10 * m00
    l20 = b20 * m00
    l30 = b30 * m00
    p1 = b11 - l10 * l10
    ok = ok and p1 > 0.0
    l11 = math.sqrt(p1) if p1 > 0.0 else 1.0
    m11 = 1.0 / l11
    l21 = (b21 - l20 * l10) * m11
    l31 = (b31 - l30 * l10) * m11
    p2 = b22 - l20 * l20 - l21 * l21
    ok = ok and p2 > 0.0
    l22 = math.sqrt(p2) if p2 > 0.0 else 1.0
    m22 = 1.0 / l22
    l32 = (b32 - l30 * l20 - l31 * l21) * m22
    p3 = b33 - l30 * l30 - l31 * l31 - l32 * l32
    ok = ok and p3 > 0.0
    l33 = math.sqrt(p3) if p3 > 0.0 else 1.0
    m33 = 1.0 / l33
    # L⁻¹ (lower, m_rc), then B⁻¹ = L⁻ᵀ L⁻¹: (B⁻¹)_rc = Σ_{k ≥ r} m_kr m_kc (r ≥ c)
    m10 = -l10 * m00 * m11
    m21 = -l21 * m11 * m22
    m20 = -(l20 * m00 + l21 * m10) * m22
    m32 = -l32 * m22 * m33
    m31 = -(l31 * m11 + l32 * m21) * m33
    m30 = -(l30 * m00 + l31 * m10 + l32 * m20) * m33
    c00 = m00 * m00 + m10 * m10 + m20 * m20 + m30 * m30
    c10 = m11 * m10 + m21 * m20 + m31 * m30
    c11 = m11 * m11 + m21 * m21 + m31 * m31
    c20 = m22 * m20 + m32 * m30
    c21 = m22 * m21 + m32 * m31
    c22 = m22 * m22 + m32 * m32
    c30 = m33 * m30
    c31 = m33 * m31
    c32 = m33 * m32
    c33 = m33 * m33
    col0 = abs(c00) + abs(c10) + abs(c20) + abs(c30)
    col1 = abs(c10) + abs(c11) + abs(c21) + abs(c31)
    col2 = abs(c20) + abs(c21) + abs(c22) + abs(c32)
    col3 = abs(c30) + abs(c31) + abs(c32) + abs(c33)
    inorm = col0
    if not col1 <= inorm:  # NaN propagates
        inorm = col1
    if not col2 <= inorm:
        inorm = col2
    if not col3 <= inorm:
        inorm = col3
    rc = 0.0
    if ok and inorm < math.inf and norm > 0.0:
        rc = 1.0 / (norm * inorm)
    return (
        c00 * s0 * s0,
        c10 * s1 * s0,
        c11 * s1 * s1,
        c20 * s2 * s0,
        c21 * s2 * s1,
        c22 * s2 * s2,
        c30 * s3 * s0,
        c31 * s3 * s1,
        c32 * s3 * s2,
        c33 * s3 * s3,
        rc,
    )


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _spd4_solve(
    k00: float,
    k10: float,
    k11: float,
    k20: float,
    k21: float,
    k22: float,
    k30: float,
    k31: float,
    k32: float,
    k33: float,
    r0: float,
    r1: float,
    r2: float,
    r3: float,
) -> tuple[float, float, float, float, bool]:  # pragma: no cover - compiled
    """x = K⁻¹ r for the SPD 4×4 K (lower triangle) by Cholesky, in scalars; False (and x
    meaningless) when K is not positive definite."""
    ok = k00 > 0.0
    l00 = math.sqrt(k00) if k00 > 0.0 else 1.0
    m00 = 1.0 / l00
    l10 = k10 * m00
    l20 = k20 * m00
    l30 = k30 * m00
    p1 = k11 - l10 * l10
    ok = ok and p1 > 0.0
    l11 = math.sqrt(p1) if p1 > 0.0 else 1.0
    m11 = 1.0 / l11
    l21 = (k21 - l20 * l10) * m11
    l31 = (k31 - l30 * l10) * m11
    p2 = k22 - l20 * l20 - l21 * l21
    ok = ok and p2 > 0.0
    l22 = math.sqrt(p2) if p2 > 0.0 else 1.0
    m22 = 1.0 / l22
    l32 = (k32 - l30 * l20 - l31 * l21) * m22
    p3 = k33 - l30 * l30 - l31 * l31 - l32 * l32
    ok = ok and p3 > 0.0
    l33 = math.sqrt(p3) if p3 > 0.0 else 1.0
    m33 = 1.0 / l33
    w0 = r0 * m00
    w1 = (r1 - l10 * w0) * m11
    w2 = (r2 - l20 * w0 - l21 * w1) * m22
    w3 = (r3 - l30 * w0 - l31 * w1 - l32 * w2) * m33
    x3 = w3 * m33
    x2 = (w2 - l32 * x3) * m22
    x1 = (w1 - l21 * x2 - l31 * x3) * m11
    x0 = (w0 - l10 * x1 - l20 * x2 - l30 * x3) * m00
    return x0, x1, x2, x3, ok


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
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
    added to every γ_i (zero but for the velocity projection). Returns (status, info).
    (:func:`_evaluate` on one-row views of y and dy.)"""
    n = y.shape[0]
    ys = y.reshape((1, n))
    dys = dy.reshape((1, n))
    _terms(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, ys, ZERO, ZERO, P.ints.shape[0],
        False,
    )  # fmt: skip
    st, info = _evaluate(
        P.ints, P.rows, P.glob, W.rob, W.jac, W.vec, W.mat, W.glob, W.S, ys, ZERO, U,
        att, dys, ZERO, F, gshift.reshape((1, gshift.shape[0], gshift.shape[1])), ZERO,
    )  # fmt: skip
    n_s = 0
    if st == FALLBACK:
        st, info, n_s = _fallback(W.mat, W.vec, W.S, W.glob, F, P.glob[11], st, info)
    if st == OK:
        st = _finish(P.ints, W.rob, W.vec, W.mat, W.glob, W.S, ys, ZERO, att, dys, ZERO, F, n_s)
    return st, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _evaluate(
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
    """:func:`evaluate` at the state ``ys[yr]`` into ``dys[dr]``, on the members of Params and
    Workspace (the integrators pass rows of the stage array: no views, whose reference counts
    would be atomic operations at every stage), after the caller's :func:`_terms` of every
    robot at the same state (M_r, J, b_r, J̇ζ and the grasp pose in rob, jac and vec).

    Per robot, one pass over the rows r of M = L Lᵀ gives L's row r (Cholesky–Banachiewicz),
    the rows r of ``Y = L⁻¹Jᵀ`` and ``z = L⁻¹(u − b)`` (forward substitution) and their
    contributions to ``A = YᵀY``, ``c = Yᵀz − γ`` and ``Jζ``; A⁻¹ and its condition come from
    :func:`_spd4_inverse_rcond`, the payload's K and r are accumulated in scalars and solved
    by :func:`_spd4_solve` into G[1] (the caller then runs :func:`_fallback` and
    :func:`_finish`: ``ζ̇ = L⁻ᵀ(z − Y f)``). Returns (OK, 0), (:data:`FALLBACK`, n_s) or a
    failure. rob[i] holds L, then Y, z
    and 1/L_rr in columns ndm .. ndm + 5; mat[i, 4:8] A⁻¹ of an eliminated robot, mat[i, 0:4]
    A of one that is not (the dense fallback's), mat[N, 0:4] K and W.glob[0] r."""
    N = ints.shape[0]
    nmax = ints.shape[1] - 2
    base_t = 10 * nmax + 5
    ndm = jac.shape[2]
    size = ys.shape[1]
    pz = size - 2 * K
    X0 = ys[yr, pz]
    X1 = ys[yr, pz + 1]
    X2 = ys[yr, pz + 2]
    X3 = ys[yr, pz + 3]
    V0 = ys[yr, pz + 4]
    V1 = ys[yr, pz + 5]
    V2 = ys[yr, pz + 6]
    wz = ys[yr, pz + 7]
    alpha2 = 2.0 * pay[9]
    beta_sq = pay[10] * pay[10]
    tol = pay[11]
    arm_tol = max(ARM_RCOND, tol)
    inv_m0 = 1.0 / pay[0]
    inv_m1 = 1.0 / pay[1]
    inv_m2 = 1.0 / pay[2]
    inv_i = 1.0 / pay[3]
    cb = math.cos(X3)
    sb = math.sin(X3)
    # the payload's Schur complement K = M_o + Σ W_i A_i⁻¹ W_iᵀ and r = −b_o + Σ W_i A_i⁻¹ c_i
    k00, k11, k22, k33 = pay[0], pay[1], pay[2], pay[3]
    k10 = k20 = k21 = k30 = k31 = k32 = 0.0
    q0, q1, q2, q3 = -pay[4], -pay[5], -pay[6], -pay[7]
    n_s = 0
    # one exit, no break: early exits would keep numba's reference counting of the array
    # arguments (atomic operations at every call) from being pruned
    status = OK
    info = 0.0
    for i in range(N):
        if status != OK:
            continue
        n = ints[i, 0]
        nd = n + 2
        o = ints[i, 1]
        zo = o + n + 3
        # configuration kinematics: ẋ = v cos θ, ẏ = v sin θ (J's column of v), θ̇ = ω, q̇_arm
        v = ys[yr, zo]
        dys[dr, o] = v * jac[i, 0, 0]
        dys[dr, o + 1] = v * jac[i, 1, 0]
        for k in range(nd - 1):
            dys[dr, o + 2 + k] = ys[yr, zo + 1 + k]
        for b in range(K):
            F[i, b] = 0.0
        pd = True
        a00 = a10 = a11 = a20 = a21 = a22 = a30 = a31 = a32 = a33 = 0.0
        c0 = c1 = c2 = c3 = 0.0
        j0 = j1 = j2 = j3 = 0.0
        for r in range(nd):
            # row r of L (M's lower triangle, overwritten), with 1/L_cc from column ndm + 5
            for c in range(r):
                acc = rob[i, r, c]
                for k in range(c):
                    acc -= rob[i, r, k] * rob[i, c, k]
                rob[i, r, c] = acc * rob[i, c, ndm + 5]
            acc = rob[i, r, r]
            for k in range(r):
                acc -= rob[i, r, k] * rob[i, r, k]
            if not acc > 0.0:
                pd = False
                acc = 1.0
            lrr = math.sqrt(acc)
            inv = 1.0 / lrr
            rob[i, r, r] = lrr
            rob[i, r, ndm + 5] = inv
            # rows r of Y = L⁻¹Jᵀ and z = L⁻¹(u − b)
            y0 = jac[i, 0, r]
            y1 = jac[i, 1, r]
            y2 = jac[i, 2, r]
            y3 = jac[i, 3, r]
            zr = U[i, r] - jac[i, 4, r]
            for k in range(r):
                lk = rob[i, r, k]
                y0 -= lk * rob[i, k, ndm]
                y1 -= lk * rob[i, k, ndm + 1]
                y2 -= lk * rob[i, k, ndm + 2]
                y3 -= lk * rob[i, k, ndm + 3]
                zr -= lk * rob[i, k, ndm + 4]
            y0 *= inv
            y1 *= inv
            y2 *= inv
            y3 *= inv
            zr *= inv
            rob[i, r, ndm] = y0
            rob[i, r, ndm + 1] = y1
            rob[i, r, ndm + 2] = y2
            rob[i, r, ndm + 3] = y3
            rob[i, r, ndm + 4] = zr
            # A = YᵀY and Yᵀz; Jζ
            a00 += y0 * y0
            a10 += y1 * y0
            a11 += y1 * y1
            a20 += y2 * y0
            a21 += y2 * y1
            a22 += y2 * y2
            a30 += y3 * y0
            a31 += y3 * y1
            a32 += y3 * y2
            a33 += y3 * y3
            c0 += y0 * zr
            c1 += y1 * zr
            c2 += y2 * zr
            c3 += y3 * zr
            zb = ys[yr, zo + r]
            j0 += jac[i, 0, r] * zb
            j1 += jac[i, 1, r] * zb
            j2 += jac[i, 2, r] * zb
            j3 += jac[i, 3, r] * zb
        if not pd:
            status = MASS_NOT_PD
            info = float(i)
            continue
        if att[i] == 0:
            continue
        # γ_i of eq. (4) with r_i = R_z(β) p_i, e = pose − object grasp pose, ė = Jζ − W_iᵀV_o
        gx = rows[i, base_t + 6, 0]
        gy = rows[i, base_t + 6, 1]
        rx = cb * gx - sb * gy
        ry = sb * gx + cb * gy
        rz = rows[i, base_t + 6, 2]
        vec[i, 3, 0] = rx
        vec[i, 3, 1] = ry
        vec[i, 3, 2] = rz
        e0 = vec[i, 1, 0] - rx - X0
        e1 = vec[i, 1, 1] - ry - X1
        e2 = vec[i, 1, 2] - rz - X2
        e3 = _wrap(vec[i, 1, 3] - rows[i, base_t + 7, 0] - X3)
        g0 = -vec[i, 0, 0] - wz * wz * rx - alpha2 * (j0 - V0 + wz * ry) - beta_sq * e0
        g1 = -vec[i, 0, 1] - wz * wz * ry - alpha2 * (j1 - V1 - wz * rx) - beta_sq * e1
        g2 = -vec[i, 0, 2] - alpha2 * (j2 - V2) - beta_sq * e2
        g3 = -vec[i, 0, 3] - alpha2 * (j3 - wz) - beta_sq * e3
        c0 -= g0 + gs[gr, i, 0]
        c1 -= g1 + gs[gr, i, 1]
        c2 -= g2 + gs[gr, i, 2]
        c3 -= g3 + gs[gr, i, 3]
        vec[i, 2, 0] = c0
        vec[i, 2, 1] = c1
        vec[i, 2, 2] = c2
        vec[i, 2, 3] = c3
        # Scaled by diag(A_i + W_iᵀ M_o⁻¹ W_i), not by diag(A_i) alone: a direction the arm
        # cannot move in (A_i's row ≈ 0, e.g. z at q2 = ±π/2) would look regular after
        # Jacobi scaling by its own vanishing diagonal.
        (n00, n10, n11, n20, n21, n22, n30, n31, n32, n33, rc) = _spd4_inverse_rcond(
            a00, a10, a11, a20, a21, a22, a30, a31, a32, a33,
            a00 + inv_m0 + ry * ry * inv_i, a11 + inv_m1 + rx * rx * inv_i, a22 + inv_m2,
            a33 + inv_i,
        )  # fmt: skip
        if rc < arm_tol:  # not eliminable on its own: A_i for the dense fallback
            mat[i, 0, 0] = a00
            mat[i, 1, 0] = mat[i, 0, 1] = a10
            mat[i, 1, 1] = a11
            mat[i, 2, 0] = mat[i, 0, 2] = a20
            mat[i, 2, 1] = mat[i, 1, 2] = a21
            mat[i, 2, 2] = a22
            mat[i, 3, 0] = mat[i, 0, 3] = a30
            mat[i, 3, 1] = mat[i, 1, 3] = a31
            mat[i, 3, 2] = mat[i, 2, 3] = a32
            mat[i, 3, 3] = a33
            S[n_s] = i
            n_s += 1
            continue
        mat[i, 4, 0] = n00
        mat[i, 5, 0] = mat[i, 4, 1] = n10
        mat[i, 5, 1] = n11
        mat[i, 6, 0] = mat[i, 4, 2] = n20
        mat[i, 6, 1] = mat[i, 5, 2] = n21
        mat[i, 6, 2] = n22
        mat[i, 7, 0] = mat[i, 4, 3] = n30
        mat[i, 7, 1] = mat[i, 5, 3] = n31
        mat[i, 7, 2] = mat[i, 6, 3] = n32
        mat[i, 7, 3] = n33
        # eliminate f_i = A⁻¹ (c_i − W_iᵀ a), W_i = [[I, 0], [(−r_y, r_x, 0), 1]]: with
        # B = W_i A⁻¹ (A⁻¹'s rows 0..2, row 3 = −r_y row 0 + r_x row 1 + row 3),
        # K += B W_iᵀ (column 3 of it = −r_y B[:, 0] + r_x B[:, 1] + B[:, 3]), r += B c_i
        b30 = -ry * n00 + rx * n10 + n30
        b31 = -ry * n10 + rx * n11 + n31
        b32 = -ry * n20 + rx * n21 + n32
        b33 = -ry * n30 + rx * n31 + n33
        k00 += n00
        k10 += n10
        k11 += n11
        k20 += n20
        k21 += n21
        k22 += n22
        k30 += b30
        k31 += b31
        k32 += b32
        k33 += -ry * b30 + rx * b31 + b33
        q0 += n00 * c0 + n10 * c1 + n20 * c2 + n30 * c3
        q1 += n10 * c0 + n11 * c1 + n21 * c2 + n31 * c3
        q2 += n20 * c0 + n21 * c1 + n22 * c2 + n32 * c3
        q3 += b30 * c0 + b31 * c1 + b32 * c2 + b33 * c3
    # the payload block: K a = r, or the dense fallback over the robots in S
    a0 = a1 = a2 = a3 = 0.0
    if status == OK:
        a0, a1, a2, a3, ok = _spd4_solve(
            k00, k10, k11, k20, k21, k22, k30, k31, k32, k33, q0, q1, q2, q3
        )
        if not ok:
            status = CHAIN_SINGULAR
    # K and r for the dense fallback (a call, so not here: a call's error path would keep
    # numba from pruning the reference counts of every array argument), written whatever
    # the status: a write inside the branch would be mat's last use in a branch, which
    # keeps its reference count (an atomic pair at every evaluation); read by the fallback
    # only
    mat[N, 0, 0] = k00
    mat[N, 1, 0] = mat[N, 0, 1] = k10
    mat[N, 1, 1] = k11
    mat[N, 2, 0] = mat[N, 0, 2] = k20
    mat[N, 2, 1] = mat[N, 1, 2] = k21
    mat[N, 2, 2] = k22
    mat[N, 3, 0] = mat[N, 0, 3] = k30
    mat[N, 3, 1] = mat[N, 1, 3] = k31
    mat[N, 3, 2] = mat[N, 2, 3] = k32
    mat[N, 3, 3] = k33
    G[0, 0] = q0
    G[0, 1] = q1
    G[0, 2] = q2
    G[0, 3] = q3
    if status == OK and n_s > 0:
        status = FALLBACK
        info = float(n_s)
    G[1, 0] = a0
    G[1, 1] = a1
    G[1, 2] = a2
    G[1, 3] = a3
    return status, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _fallback(
    mat: np.ndarray,
    vec: np.ndarray,
    S: np.ndarray,
    G: np.ndarray,
    F: np.ndarray,
    tol: float,
    status: int,
    info: float,
) -> tuple[int, float, int]:  # pragma: no cover - compiled
    """After :func:`_evaluate`'s (status, info): for :data:`FALLBACK` (info = n_s robots in S)
    the dense fallback, giving (OK or CHAIN_SINGULAR, rcond, n_s); otherwise (status, info, 0).
    Then :func:`_finish` completes the evaluation when the status is OK. Called only when the
    status is FALLBACK (not inlined: an inlined copy's array arguments would be reference
    counted at every stage)."""
    n_s = 0
    if status == FALLBACK:
        n_s = int(info)
        rc = _dense_fallback(mat, vec, S, G, n_s, F, tol)
        status = OK if rc >= tol else CHAIN_SINGULAR
        info = 0.0 if rc >= tol else rc
    return status, info, n_s


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _finish(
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
    """The end of :func:`_evaluate` with the payload acceleration a in G[1] (and the
    wrenches of the n_s robots in S in F): the eliminated robots' ``f_i = A_i⁻¹ (c_i −
    W_iᵀ a)``, every robot's ``ζ̇ = L⁻ᵀ (z − Y f)`` and the payload rows of dys[dr].
    Returns :data:`NOT_FINITE` if any entry of dys[dr] is not finite, else :data:`OK`. (A
    separate function without calls: its reference counts are pruned, and so are
    :func:`_evaluate`'s.)"""
    N = ints.shape[0]
    ndm = rob.shape[1]
    pz = ys.shape[1] - 2 * K
    a0 = G[1, 0]
    a1 = G[1, 1]
    a2 = G[1, 2]
    a3 = G[1, 3]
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
                w0 = vec[i, 2, 0] - (a0 - a3 * vec[i, 3, 1])
                w1 = vec[i, 2, 1] - (a1 + a3 * vec[i, 3, 0])
                w2 = vec[i, 2, 2] - a2
                w3 = vec[i, 2, 3] - a3
                for a in range(K):
                    F[i, a] = (
                        mat[i, K + a, 0] * w0
                        + mat[i, K + a, 1] * w1
                        + mat[i, K + a, 2] * w2
                        + mat[i, K + a, 3] * w3
                    )
        f0 = F[i, 0]
        f1 = F[i, 1]
        f2 = F[i, 2]
        f3 = F[i, 3]
        for r in range(nd - 1, -1, -1):
            acc = rob[i, r, ndm + 4] - (
                rob[i, r, ndm] * f0
                + rob[i, r, ndm + 1] * f1
                + rob[i, r, ndm + 2] * f2
                + rob[i, r, ndm + 3] * f3
            )
            for k in range(r + 1, nd):
                acc -= rob[i, k, r] * dys[dr, zo + k]
            dys[dr, zo + r] = acc * rob[i, r, ndm + 5]
    finite = True
    for a in range(K):
        dys[dr, pz + a] = ys[yr, pz + K + a]
        dys[dr, pz + K + a] = G[1, a]
    for a in range(dys.shape[1]):
        finite = finite and math.isfinite(dys[dr, a])
    return OK if finite else NOT_FINITE


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _dense_fallback(
    mat: np.ndarray,
    vec: np.ndarray,
    S: np.ndarray,
    G: np.ndarray,
    n_s: int,
    F: np.ndarray,
    tol: float,
) -> float:  # pragma: no cover - compiled
    """Solve for the wrenches of the robots in S[:n_s] (not eliminable on their own) and the
    payload acceleration: ``(A_S + W_Sᵀ K⁻¹ W_S) f_S = c_S − W_Sᵀ K⁻¹ r``, then
    ``a = K⁻¹ (r + W_S f_S)``, with K in mat[N, 0:k], r in G[0], A_i in mat[i, 0:k], c_i and
    r_i in vec[i, 2:4]; k = mat.shape[2] is the task dimension (4, or 6 for the 6-DoF
    payload's ``W_i = [[I, 0], [S(r_i), I]]``). Writes F rows of S and a (G[1]); returns the
    reciprocal condition number of the Jacobi-scaled system (0 when it is not positive
    definite; then F and a are not written). Allocates: it runs only at the instants an arm is
    at its own singularity."""
    k = mat.shape[2]
    m = k * n_s
    N = mat.shape[0] - 1
    kr0 = G[0]
    # K's factor in mat[N, k:2k], then K⁻¹ column by column
    for a in range(k):
        for b in range(k):
            mat[N, k + a, b] = mat[N, a, b]
    _chol(mat, N, k, k)
    Kinv = np.zeros((k, k))
    for b in range(k):
        Kinv[b, b] = 1.0
        _chol_solve(mat, N, k, k, Kinv, b)  # row b of the symmetric K⁻¹
    # Wt (m × k): the stacked W_iᵀ of S
    Wt = np.zeros((m, k))
    for s in range(n_s):
        i = S[s]
        for a in range(k):
            Wt[k * s + a, a] = 1.0
        if k == K:
            Wt[k * s + 0, 3] = -vec[i, 3, 1]
            Wt[k * s + 1, 3] = vec[i, 3, 0]
        else:  # W_iᵀ = [[I, S(r_i)ᵀ], [0, I]]: W_iᵀ V = (v + ω × r_i, ω)
            rx = vec[i, 3, 0]
            ry = vec[i, 3, 1]
            rz = vec[i, 3, 2]
            Wt[k * s + 0, 4] = rz
            Wt[k * s + 0, 5] = -ry
            Wt[k * s + 1, 3] = -rz
            Wt[k * s + 1, 5] = rx
            Wt[k * s + 2, 3] = ry
            Wt[k * s + 2, 4] = -rx
    WK = np.zeros((m, k))
    for a in range(m):
        for b in range(k):
            for c in range(k):
                WK[a, b] += Wt[a, c] * Kinv[c, b]
    # the system in H[0, :m], its inverse in H[0, m:2m] (layout of _spd_inverse_rcond)
    H = np.zeros((1, 3 * m + 1, m))
    for a in range(m):
        for b in range(m):
            for c in range(k):
                H[0, a, b] += WK[a, c] * Wt[b, c]
    rhs = np.empty(m)
    for s in range(n_s):
        i = S[s]
        for a in range(k):
            for b in range(k):
                H[0, k * s + a, k * s + b] += mat[i, a, b]
            val = vec[i, 2, a]
            for c in range(k):
                val -= WK[k * s + a, c] * kr0[c]
            rhs[k * s + a] = val
    for a in range(m):
        H[0, 3 * m, a] = H[0, a, a]
    rc = _spd_inverse_rcond(H, ZERO, m)
    if rc >= tol:
        rr = np.empty(k)
        for a in range(k):
            rr[a] = kr0[a]
        for s in range(n_s):
            i = S[s]
            for a in range(k):
                val = 0.0
                for b in range(m):
                    val += H[0, m + k * s + a, b] * rhs[b]
                F[i, a] = val
            for a in range(k):
                for b in range(k):
                    rr[a] += Wt[k * s + b, a] * F[i, b]
        for a in range(k):
            val = 0.0
            for b in range(k):
                val += Kinv[a, b] * rr[b]
            G[1, a] = val
    return rc


# ------------------------------------------------------------------ integration
@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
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
    status, stage, _, info = _advance(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, W.mat, W.glob, W.S, W.stages,
        W.aux, y, U, att, dt, 1, method, y_new, F0, False,
    )  # fmt: skip
    return status, stage, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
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
    status, _, done, info = _advance(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, W.mat, W.glob, W.S, W.stages,
        W.aux, y, U, att, dt, n_steps, method, W.stages[5], F0, True,
    )  # fmt: skip
    return status, done, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _advance(
    ints: np.ndarray,
    rows: np.ndarray,
    pay: np.ndarray,
    bd: np.ndarray,
    rob: np.ndarray,
    jac: np.ndarray,
    vec: np.ndarray,
    mat: np.ndarray,
    G: np.ndarray,
    S: np.ndarray,
    ks: np.ndarray,
    aux: np.ndarray,
    y: np.ndarray,
    U: np.ndarray,
    att: np.ndarray,
    dt: float,
    n_steps: int,
    method: int,
    y_new: np.ndarray,
    F0: np.ndarray,
    in_place: bool,
) -> tuple[int, int, int, float]:  # pragma: no cover - compiled
    """:func:`step` (n_steps = 1, not in place) and :func:`plant_advance` (in place: y_new is
    copied back into y after each step) on the members of Params and Workspace: one function
    with the loop over steps inside, so that the reference counts of its array arguments are
    updated once per call, not per step. The stage state is row 4 of the stage array ks, the
    stages k1..k4 its rows 0..3; every stage writes its wrenches into F0, the first stage's are
    kept in aux[0] and put back at the end (rows and copies: no views). Returns (status, stage
    that failed, steps completed, info)."""
    n = y.shape[0]
    N = ints.shape[0]
    n_stages = 4 if method == RK4 else 1
    status = OK
    failed = 0
    info = 0.0
    done = 0
    while status == OK and done < n_steps:
        for a in range(n):
            ks[4, a] = y[a]
        for stage in range(n_stages):
            if status != OK:
                continue
            if stage > 0:
                h = dt if stage == 3 else 0.5 * dt
                for a in range(n):
                    ks[4, a] = y[a] + h * ks[stage - 1, a]
            _terms(ints, rows, pay, bd, rob, jac, vec, ks, STAGE_ROW, ZERO, N, False)
            st, inf = _evaluate(
                ints, rows, pay, rob, jac, vec, mat, G, S, ks, STAGE_ROW, U, att, ks, stage,
                F0, aux, ONE,
            )  # fmt: skip
            n_s = 0
            if st == FALLBACK:
                st, inf, n_s = _fallback(mat, vec, S, G, F0, pay[11], st, inf)
            if st == OK:
                st = _finish(ints, rob, vec, mat, G, S, ks, STAGE_ROW, att, ks, stage, F0, n_s)
            if st != OK:
                status = st
                failed = stage
                info = inf
            if stage == 0 and n_stages > 1:
                for i in range(N):
                    for b in range(K):
                        aux[0, i, b] = F0[i, b]
        if n_stages > 1 and (status == OK or failed > 0):
            for i in range(N):
                for b in range(K):
                    F0[i, b] = aux[0, i, b]
        if status == OK and method == RK4:
            h6 = dt / 6.0
            for a in range(n):
                y_new[a] = y[a] + h6 * (ks[0, a] + 2.0 * (ks[1, a] + ks[2, a]) + ks[3, a])
        elif status == OK:
            for a in range(n):
                y_new[a] = y[a]
            for i in range(N):
                na = ints[i, 0]
                o = ints[i, 1]
                zo = o + na + 3
                for a in range(na + 2):
                    y_new[zo + a] += dt * ks[0, zo + a]
                th = y[o + 2]
                v = y_new[zo]
                y_new[o] += dt * v * math.cos(th)
                y_new[o + 1] += dt * v * math.sin(th)
                for a in range(na + 1):
                    y_new[o + 2 + a] += dt * y_new[zo + 1 + a]
            pz = n - 2 * K
            for a in range(K):
                y_new[pz + K + a] += dt * ks[0, pz + K + a]
                y_new[pz + a] += dt * y_new[pz + K + a]
        if status == OK:
            if in_place:
                for a in range(n):
                    y[a] = y_new[a]
            done += 1
    return status, failed, done, info


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def all_robot_terms(P: Params, W: Workspace, y: np.ndarray) -> None:  # pragma: no cover
    """:func:`robot_terms` of every robot (for energy, Jacobians, poses and reports)."""
    _terms(
        P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, y.reshape((1, y.shape[0])), ZERO,
        ZERO, P.ints.shape[0], False,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def grasp_residuals(
    P: Params, W: Workspace, y: np.ndarray, att: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Grasp residuals (N, 4) exactly as :meth:`comanip.plant.Plant.grasp_residual`: the robot
    grasp-frame pose minus the object's grasp pose ``(X_o[:3] + R_z(β) p_i, β + yaw_i)``, the
    yaw wrapped to [−π, π) as :func:`comanip.spatial.wrap_angle`; zero rows for released
    grasps (what the loop's state guard needs every step, without Python per robot). Forward
    kinematics only (:func:`_grasp_pose`); W is not used (kept for the callers' signature)."""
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
        x, yy, z, psi = _grasp_pose(P.ints, P.rows, i, y)
        gx = P.rows[i, base_t + 6, 0]
        gy = P.rows[i, base_t + 6, 1]
        out[i, 0] = x - (y[pz] + (cb * gx - sb * gy))
        out[i, 1] = yy - (y[pz + 1] + (sb * gx + cb * gy))
        out[i, 2] = z - (y[pz + 2] + P.rows[i, base_t + 6, 2])
        w = (psi - (y[pz + 3] + P.rows[i, base_t + 7, 0]) + math.pi) % (2.0 * math.pi)
        w -= math.pi
        if w >= math.pi:  # just below −π the modulo rounds up to 2π (spatial.wrap_angle)
            w -= 2.0 * math.pi
        out[i, 3] = w
