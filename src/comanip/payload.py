r"""The transported object, its grasps, the grasp map and the load distribution (DESIGN §4).

The object frame O is at the object's mass centre. Its pose is ``X_o = (x, y, z, β)`` for the
paper's 4-DoF task (roll and pitch held at zero by an ideal constraint, β the yaw) or
``(x, y, z, R_WO row by row)`` (12 numbers) for the 6-DoF task. The object velocity ``V_o`` is
world-aligned: ``(ẋ, ẏ, ż, β̇)`` or ``(v; ω)``.

Each grasp i transmits the wrench ``f_i`` that robot i applies to the object, world-aligned at the
grasp point: ``(f_x, f_y, f_z, m_z)`` for the 4-DoF task (a passive roll/pitch wrist), ``(f; m)``
for the 6-DoF task. With ``r_i = R_WO p_i`` the world-aligned vector from the mass centre to
grasp i::

    F_o = Σ_i W_i f_i,     W_i(6-D) = [[I, 0], [S(r_i), I]],    W_i(4-D) = S4 W_i(6-D) S4^T

and ``W_i^T V_o`` is the grasp point's task velocity. Internal wrenches are the null space of
``W = [W_1 ... W_N]`` (dimension ``k N - k``, k the task dimension). Desired grasp wrenches are
``f_d = W⁺ F*_o + f_int`` (paper eq. 8) with a weighted right inverse W⁺; the internal part of a
set of wrenches f is ``f - W⁺ W f`` with the unweighted (equal-sharing) inverse.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError, DimensionError, ModelError
from comanip.rigid_body import RigidBodyInertia
from comanip.spatial import rot_z, skew

__all__ = [
    "Grasp",
    "Payload",
    "brahmi2013_payload",
    "circular_grasps",
    "grasp_map",
    "grasp_map_blocks",
    "grasp_poses",
    "grasp_velocities",
    "grasp_velocity_drift",
    "internal_part",
    "internal_wrench_basis",
    "internal_wrenches",
    "load_distribution",
    "object_rotation",
]

FloatArray = NDArray[np.float64]

_S4 = np.zeros((4, 6))
_S4[0, 0] = _S4[1, 1] = _S4[2, 2] = _S4[3, 5] = 1.0


@dataclass(frozen=True)
class Grasp:
    """Where and how a robot holds the object.

    Parameters
    ----------
    position : array_like, shape (3,)
        Grasp point in the object frame O, m.
    rotation : array_like, shape (3, 3)
        Orientation of the robot's grasp frame relative to O when grasped. In the 4-DoF task only
        its yaw matters (roll/pitch are free at the wrist).
    """

    position: FloatArray
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        p = np.array(self.position, dtype=float)
        R = np.array(self.rotation, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ModelError(f"grasp position must be 3 finite numbers, got {p.tolist()}")
        if R.shape != (3, 3) or float(np.max(np.abs(R.T @ R - np.eye(3)))) > 1e-9:
            raise ModelError("grasp rotation must be a 3×3 rotation matrix")
        p.setflags(write=False)
        R.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", R)

    @staticmethod
    def at(position: ArrayLike, yaw: float = 0.0) -> Grasp:
        """A grasp at ``position`` whose grasp frame is rotated by ``yaw`` about O's z axis."""
        return Grasp(np.asarray(position, dtype=float), rot_z(yaw))

    @property
    def yaw(self) -> float:
        """Yaw of the grasp frame relative to O."""
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))


@dataclass(frozen=True)
class Payload:
    """A rigid object held at ``len(grasps)`` grasps.

    Parameters
    ----------
    inertia : RigidBodyInertia
        True inertia in O (its mass centre must be O's origin).
    grasps : tuple of Grasp
        One per robot, in robot order.
    task_dim : int
        4 (the paper's x, y, z, yaw) or 6.
    """

    inertia: RigidBodyInertia
    grasps: tuple[Grasp, ...]
    task_dim: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "grasps", tuple(self.grasps))
        if self.task_dim not in (4, 6):
            raise ModelError(f"payload.task_dim must be 4 or 6, got {self.task_dim}")
        if len(self.grasps) == 0:
            raise ModelError("payload.grasps must hold at least one grasp")
        com = self.inertia.com
        if float(np.max(np.abs(com))) > 1e-12:
            raise ModelError(
                f"payload.inertia.com must be (0, 0, 0): frame O is at the mass centre, "
                f"got {com.tolist()}"
            )

    @property
    def n_grasps(self) -> int:
        """Number of grasps N."""
        return len(self.grasps)

    @property
    def pose_size(self) -> int:
        """Length of a pose vector X_o: 4 or 12."""
        return 4 if self.task_dim == 4 else 12

    def with_grasps(self, grasps: tuple[Grasp, ...]) -> Payload:
        """The same object held at other grasps."""
        return Payload(self.inertia, grasps, self.task_dim)


def brahmi2013_payload() -> Payload:
    """The object of the paper's simulation (DESIGN §4): 1 kg, I = diag(1, 1, 1), grasped at
    (∓0.5, 0, 0) by robots whose tips point along +x (robot 1) and -x (robot 2) of O."""
    return Payload(
        RigidBodyInertia(1.0, np.zeros(3), np.eye(3)),
        (Grasp.at([-0.5, 0.0, 0.0], 0.0), Grasp.at([0.5, 0.0, 0.0], np.pi)),
        task_dim=4,
    )


def circular_grasps(
    n: int, radius: float, height: float = 0.0, phase: float = 0.0
) -> tuple[Grasp, ...]:
    """``n`` grasps evenly spaced on a circle around O's z axis, each reached from outside.

    Grasp i sits at angle ``φ_i = phase + 2π i / n`` on the circle of radius ``radius`` in O's xy
    plane at ``z = height``; its grasp frame has yaw ``φ_i + π`` relative to O, so the robot's
    tip (the grasp frame's x axis) points at O's axis: the robot stands outside the circle and
    reaches inward. ``circular_grasps(2, 0.5, phase=π)`` gives the grasps of
    :func:`brahmi2013_payload` (DESIGN §4): (-0.5, 0, 0) with yaw 0 and (+0.5, 0, 0) with yaw π.

    Parameters
    ----------
    n : int
        Number of grasps (>= 1).
    radius : float
        Circle radius, m (> 0 and finite).
    height : float
        z of the grasp points in O, m.
    phase : float
        Angle of grasp 0, rad.

    Raises
    ------
    ModelError
        If n < 1, radius is not > 0 and finite, or height/phase are not finite.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ModelError(f"circular_grasps: n must be an integer >= 1, got {n!r}")
    if not (np.isfinite(radius) and radius > 0.0):
        raise ModelError(f"circular_grasps: radius must be > 0 and finite, got {radius}")
    if not (np.isfinite(height) and np.isfinite(phase)):
        raise ModelError(
            f"circular_grasps: height and phase must be finite, got height={height}, phase={phase}"
        )
    grasps = []
    for i in range(int(n)):
        phi = phase + 2.0 * np.pi * i / n
        position = [radius * np.cos(phi), radius * np.sin(phi), height]
        grasps.append(Grasp.at(position, phi + np.pi))
    return tuple(grasps)


def _pose(payload: Payload, pose: ArrayLike) -> FloatArray:
    X = np.asarray(pose, dtype=float)
    if X.shape != (payload.pose_size,):
        raise DimensionError(
            f"object pose must have shape ({payload.pose_size},) for task_dim "
            f"{payload.task_dim}, got {X.shape}"
        )
    return X


def object_rotation(payload: Payload, pose: ArrayLike) -> FloatArray:
    """R_WO of the object at ``pose``."""
    X = _pose(payload, pose)
    if payload.task_dim == 4:
        return rot_z(float(X[3]))
    return X[3:].reshape(3, 3).copy()


def _lever_arms(payload: Payload, pose: ArrayLike) -> FloatArray:
    """World-aligned vectors r_i from the mass centre to each grasp point, shape (N, 3)."""
    R = object_rotation(payload, pose)
    return np.array([R @ g.position for g in payload.grasps])


def grasp_map_blocks(payload: Payload, pose: ArrayLike) -> FloatArray:
    """The blocks W_i of the grasp map, shape (N, k, k) with k the task dimension."""
    r = _lever_arms(payload, pose)
    N = payload.n_grasps
    W6 = np.zeros((N, 6, 6))
    W6[:, :3, :3] = np.eye(3)
    W6[:, 3:, 3:] = np.eye(3)
    W6[:, 3:, :3] = skew(r)
    if payload.task_dim == 6:
        return W6
    return np.asarray(_S4 @ W6 @ _S4.T)


def grasp_map(payload: Payload, pose: ArrayLike) -> FloatArray:
    """W = [W_1 ... W_N], shape (k, k N): ``F_o = W f`` for stacked grasp wrenches f."""
    blocks = grasp_map_blocks(payload, pose)
    return np.concatenate(list(blocks), axis=1)


def grasp_poses(payload: Payload, pose: ArrayLike) -> FloatArray:
    """Task-space poses that the robots' grasp frames must have, one row per grasp.

    4-DoF: rows ``(x, y, z, yaw)``; 6-DoF: rows ``(x, y, z, R_WG row by row)``.
    """
    X = _pose(payload, pose)
    R = object_rotation(payload, X)
    r = _lever_arms(payload, X)
    p = X[:3] + r
    if payload.task_dim == 4:
        yaw = np.array([X[3] + g.yaw for g in payload.grasps])
        return np.column_stack([p, np.arctan2(np.sin(yaw), np.cos(yaw))])
    Rg = np.array([R @ g.rotation for g in payload.grasps])
    return np.column_stack([p, Rg.reshape(-1, 9)])


def grasp_velocities(payload: Payload, pose: ArrayLike, V_o: ArrayLike) -> FloatArray:
    """Task velocity of every grasp point, ``W_i^T V_o``, shape (N, k)."""
    V = np.asarray(V_o, dtype=float)
    if V.shape != (payload.task_dim,):
        raise DimensionError(f"V_o must have shape ({payload.task_dim},), got {V.shape}")
    blocks = grasp_map_blocks(payload, pose)
    return np.asarray(np.einsum("nji,j->ni", blocks, V))


def grasp_velocity_drift(
    payload: Payload, pose: ArrayLike, V_o: ArrayLike, V_other: ArrayLike | None = None
) -> FloatArray:
    """``(d/dt W_i^T) V_other`` along the object motion V_o, shape (N, k).

    The grasp task acceleration is ``W_i^T dV_o + (d/dt W_i^T) V_o``. With ``V_other`` (e.g. a
    required object velocity) the rate of W_i^T is still taken along the measured V_o.
    """
    V = np.asarray(V_o, dtype=float)
    Vx = V if V_other is None else np.asarray(V_other, dtype=float)
    k = payload.task_dim
    if V.shape != (k,) or Vx.shape != (k,):
        raise DimensionError(f"V_o and V_other must have shape ({k},), got {V.shape}, {Vx.shape}")
    r = _lever_arms(payload, pose)
    omega = np.array([0.0, 0.0, V[3]]) if k == 4 else V[3:]
    w_other = np.array([0.0, 0.0, Vx[3]]) if k == 4 else Vx[3:]
    r_dot = np.cross(omega, r)  # d/dt r_i
    lin = np.cross(w_other, r_dot)  # d/dt (ω_other × r_i) at fixed ω_other
    out = np.zeros((payload.n_grasps, k))
    out[:, :3] = lin
    return out


def load_distribution(
    payload: Payload, pose: ArrayLike, weights: ArrayLike | None = None
) -> FloatArray:
    """A right inverse W⁺ of the grasp map (paper eq. 8), shape (k N, k).

    ``weights`` (one positive number per grasp, default equal) are the shares α_i: the weighted
    inverse ``Λ W^T (W Λ W^T)^{-1}`` with ``Λ = diag(α_i I_k)`` minimises ``Σ |f_i|² / α_i``; equal
    weights give the Moore-Penrose inverse, which produces no internal wrench.
    """
    W = grasp_map(payload, pose)
    N, k = payload.n_grasps, payload.task_dim
    if weights is None:
        alpha = np.full(N, 1.0 / N)
    else:
        alpha = np.asarray(weights, dtype=float)
        if alpha.shape != (N,):
            raise ConfigError(
                f"load weights must have one entry per grasp ({N}), got {alpha.shape}"
            )
        if not np.all(np.isfinite(alpha)) or np.any(alpha <= 0.0):
            raise ConfigError(f"load weights must be finite and > 0, got {alpha.tolist()}")
    lam = np.repeat(alpha, k)
    WL = W * lam  # W Λ
    return np.asarray(WL.T @ np.linalg.inv(WL @ W.T))


def internal_wrench_basis(payload: Payload, pose: ArrayLike) -> FloatArray:
    """An orthonormal basis of the internal wrenches (null space of W), shape (k N, k N - k)."""
    from scipy.linalg import null_space  # imported here: scipy.linalg takes 0.3 s to import

    return np.asarray(null_space(grasp_map(payload, pose)))


def internal_part(payload: Payload, pose: ArrayLike, f: ArrayLike) -> FloatArray:
    """The internal part ``f - W⁺ W f`` of stacked grasp wrenches f, with the Moore-Penrose
    (equal-sharing) W⁺: the orthogonal projection onto the internal wrenches. Why this inverse
    and not another: docs/own_simulator.md, "Which internal wrench the metrics report"."""
    fv = np.asarray(f, dtype=float)
    k, N = payload.task_dim, payload.n_grasps
    if fv.shape != (k * N,):
        raise DimensionError(f"f must have shape ({k * N},), got {fv.shape}")
    W = grasp_map(payload, pose)
    Wp = load_distribution(payload, pose)
    return np.asarray(fv - Wp @ (W @ fv))


_BLOCK_ENTRIES = 4096
"""Grasp-samples per block of :func:`internal_wrenches` (32 KB per temporary array)."""


def internal_wrenches(
    payload: Payload, X_o: FloatArray, f: FloatArray, attached: FloatArray | None = None
) -> FloatArray:
    """The internal part ``f - W⁺ W f`` (Moore-Penrose, equal-sharing W⁺, :func:`internal_part`;
    the definition the metrics and figures use, docs/own_simulator.md) of every sample's grasp
    wrenches at once (the batched form of :func:`internal_part`).

    ``W⁺ W f = Wᵀ λ`` with ``(W Wᵀ) λ = W f``. The Gram matrix ``G = W Wᵀ = Σ_i W_i W_iᵀ`` has
    the block form ``[[a I, B], [Bᵀ, D]]`` with ``a`` the number of attached grasps, so ``λ``
    comes from the Schur complement of the ``a I`` block in closed form (a scalar for the 4-DoF
    task, a 3×3 solve by its adjugate for the 6-DoF one), per sample, vectorised over the
    samples: no batched LAPACK solve. The Schur complement is ``a I`` plus a sum of squared
    lever-arm deviations, so its eigenvalues are ``>= a``: the division is always well posed.

    Parameters
    ----------
    X_o : ndarray, shape (n, p)
        Object poses.
    f : ndarray, shape (n, N, k)
        Grasp wrenches.
    attached : ndarray, shape (n, N), optional
        Which grasps were attached at each sample (nonzero: attached; default all). The internal
        part of a sample is taken over its attached grasps (W and W⁺ of those only): an open
        grasp transmits nothing, and the equal share the full W⁺ would give it is not an
        internal wrench. Open grasps get zero rows.

    Returns
    -------
    ndarray, shape (n, N, k)
        NaN where the pose or the wrenches are not finite.
    """
    n = f.shape[0]
    # (whole-array checks first: a row-wise all() over rows of 4 costs as much as the rest)
    if np.isfinite(X_o).all() and np.isfinite(f).all():
        ok = None
        X, fv = X_o, f
    else:
        ok = np.isfinite(X_o).all(axis=1) & np.isfinite(f.reshape(n, -1)).all(axis=1)
        if not ok.any():
            return np.full_like(f, np.nan)
        X, fv = X_o[ok], f[ok]
    mask: NDArray[np.bool_] | None = None
    if attached is not None:
        held = np.asarray(attached) != 0.0
        mask = held if ok is None else held[ok]
        if mask.all():
            mask = None  # every grasp attached: the same as no mask, without its products
    P = np.array([g.position for g in payload.grasps])
    # grasp-major, sample-minor (k, N, m) layout: the sums over the grasps add whole rows
    fT = np.ascontiguousarray(np.transpose(fv, (2, 1, 0)))
    mT = None if mask is None else np.ascontiguousarray(mask.T)
    core = _internal_wrenches_6d if payload.task_dim == 6 else _internal_wrenches_4d
    m, N = X.shape[0], P.shape[0]
    # blocks of samples whose temporaries, (N, block) each, stay in the cache and below the
    # allocator's mmap threshold (a fresh mapping per temporary costs more than the algebra)
    block = max(16, _BLOCK_ENTRIES // N)
    innerT = np.empty_like(fT)
    for lo in range(0, m, block):
        hi = min(m, lo + block)
        innerT[:, :, lo:hi] = core(
            X[lo:hi], fT[:, :, lo:hi], P, None if mT is None else mT[:, lo:hi]
        )
    inner = np.ascontiguousarray(np.transpose(innerT, (2, 1, 0)))
    if ok is None:
        return inner
    out = np.full_like(f, np.nan)
    out[ok] = inner
    return out


def _internal_wrenches_4d(
    X: FloatArray, f: FloatArray, P: FloatArray, mask: NDArray[np.bool_] | None
) -> FloatArray:
    """:func:`internal_wrenches` for the 4-DoF task on finite samples: poses X (m, 4),
    wrenches f (4, N, m), grasp points P (N, 3) in O, attached mask (N, m) or None for all;
    returns (4, N, m).

    ``W_i = [[I3, 0], [u_iᵀ, 1]]`` with ``u_i = (-r_y, r_x, 0)``, ``r_i = Rz(β) p_i``
    (:func:`grasp_map`), so ``G = [[a I3, s], [sᵀ, d]]`` with ``s = Σ u_i``,
    ``d = a + Σ |u_i|²``; ``σ = d - |s|²/a``, ``λ_4 = (F_4 - s·F_{1:3}/a)/σ``,
    ``λ_{1:3} = (F_{1:3} - s λ_4)/a`` and grasp i's internal wrench is
    ``f_i - (λ_{1:3} + u_i λ_4, λ_4)``."""
    c, sn = np.cos(X[:, 3]), np.sin(X[:, 3])
    ux = -(P[:, 0:1] * sn + P[:, 1:2] * c)  # -r_y, (N, m)
    uy = P[:, 0:1] * c - P[:, 1:2] * sn  # r_x
    fx, fy, fz, mz = f[0], f[1], f[2], f[3]
    if mask is None:
        a = np.full(X.shape[0], float(f.shape[1]))
    else:
        # Open grasps: zero columns of W (and zero wrenches), so G and W f sum over the
        # attached ones only.
        m = mask.astype(float)
        ux, uy = ux * m, uy * m
        fx, fy, fz, mz = fx * m, fy * m, fz * m, mz * m
        a = m.sum(axis=0)
    sx, sy = ux.sum(axis=0), uy.sum(axis=0)
    Fx, Fy, Fz = fx.sum(axis=0), fy.sum(axis=0), fz.sum(axis=0)
    F4 = (ux * fx + uy * fy + mz).sum(axis=0)
    d = a + (ux * ux + uy * uy).sum(axis=0)
    none = a == 0.0  # no grasp attached: W f = 0, nothing is internal (λ = 0)
    a_ = np.where(none, 1.0, a)
    sigma = np.where(none, 1.0, d - (sx * sx + sy * sy) / a_)
    lam4 = (F4 - (sx * Fx + sy * Fy) / a_) / sigma
    lx, ly, lz = (Fx - sx * lam4) / a_, (Fy - sy * lam4) / a_, Fz / a_
    out = np.empty_like(f)
    out[0] = fx - (lx + ux * lam4)
    out[1] = fy - (ly + uy * lam4)
    out[2] = fz - lz
    out[3] = mz - lam4
    if mask is not None:
        out *= mask  # open grasps: zero rows
    return out


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a × b along the first axis (3, ...)."""
    return np.stack(
        (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    )


def _internal_wrenches_6d(
    X: FloatArray, f: FloatArray, P: FloatArray, mask: NDArray[np.bool_] | None
) -> FloatArray:
    """:func:`internal_wrenches` for the 6-DoF task on finite samples: poses X (m, 12),
    wrenches f (6, N, m), grasp points P (N, 3) in O, attached mask (N, m) or None; returns
    (6, N, m).

    ``W_i = [[I, 0], [S(r_i), I]]``, ``r_i = R_WO p_i``, so with ``c = Σ r_i`` (attached)
    ``G = [[a I, -S(c)], [S(c), D]]``, ``D = a I + Σ (|r_i|² I - r_i r_iᵀ)``. Eliminating
    ``λ_l = (F_l + c × λ_a)/a``: ``(D + S(c)²/a) λ_a = F_a - c × F_l / a`` (3×3, symmetric,
    eigenvalues ``>= a``), solved by its adjugate; grasp i's internal wrench is
    ``f_i - (λ_l - r_i × λ_a, λ_a)``."""
    R = X[:, 3:].reshape(-1, 3, 3)
    r = np.einsum("mij,nj->inm", R, P)  # (3, N, m) world-aligned lever arms
    fl, fa = f[:3], f[3:]
    if mask is None:
        a = np.full(X.shape[0], float(f.shape[1]))
    else:
        mk = mask.astype(float)
        r, fl, fa = r * mk, fl * mk, fa * mk
        a = mk.sum(axis=0)
    none = a == 0.0  # no grasp attached: nothing is internal
    a_ = np.where(none, 1.0, a)
    c = r.sum(axis=1)  # (3, m)
    F_l = fl.sum(axis=1)
    F_a = (_cross(r, fl) + fa).sum(axis=1)

    # Σ = (a + Σ|r_i|² - |c|²/a) I - Σ r_i r_iᵀ + c cᵀ/a, entries by name
    def entry(i: int, j: int) -> FloatArray:
        return np.asarray(c[i] * c[j] / a_ - (r[i] * r[j]).sum(axis=0))

    diag = a_ + (r * r).sum(axis=(0, 1)) - (c * c).sum(axis=0) / a_
    xx, yy, zz = entry(0, 0) + diag, entry(1, 1) + diag, entry(2, 2) + diag
    xy, xz, yz = entry(0, 1), entry(0, 2), entry(1, 2)
    b0, b1, b2 = F_a - _cross(c, F_l) / a_
    # the adjugate of the symmetric Σ (its cofactors), det = row 0 · cofactors of row 0
    A00, A11, A22 = yy * zz - yz * yz, xx * zz - xz * xz, xx * yy - xy * xy
    A01, A02, A12 = xz * yz - xy * zz, xy * yz - xz * yy, xy * xz - xx * yz
    det = xx * A00 + xy * A01 + xz * A02
    lam_a = (
        np.stack(
            (
                A00 * b0 + A01 * b1 + A02 * b2,
                A01 * b0 + A11 * b1 + A12 * b2,
                A02 * b0 + A12 * b1 + A22 * b2,
            )
        )
        / det
    )  # (3, m)
    lam_l = (F_l + _cross(c, lam_a)) / a_
    out = np.empty_like(f)
    out[:3] = fl - (lam_l[:, None, :] - _cross(r, lam_a[:, None, :]))
    out[3:] = fa - lam_a[:, None, :]
    if mask is not None:
        out *= mask  # open grasps: zero rows
    return out
