r"""The VDC rigid body in Zhu's 13-parameter linear form.

For a body with frame A, mass m, mass centre r (in A) and inertia tensor I_c about the mass
centre (in A), the Newton-Euler equations about A's origin are (Brahmi et al. 2013, eq. 18)::

    M_A dV_A/dt + C_A(ω) V_A + G_A = F*_A

    M_A    = [[m I,     -m S(r)],
              [m S(r),   I_c - m S(r) S(r)]]
    C_A(ω) = [[m S(ω),        -m S(ω) S(r)],
              [m S(r) S(ω),    -m S(r) S(ω) S(r) + I_c S(ω) + S(ω) I_c]]
    G_A    = [m g_A; m S(r) g_A],     g_A = R_WA^T (0, 0, +9.81)   (g points UP here)

C_A depends only on ω and is skew-symmetric. The parameter vector, in Zhu's order, is::

    θ = [m, m r_x, m r_y, m r_z, m r_x², m r_y², m r_z²,
         m r_x r_y - I_xy, m r_x r_z - I_xz, m r_y r_z - I_yz, I_xx, I_yy, I_zz]

with I_xy, ... the entries of I_c. The model is linear in θ: ``Y θ = M dV + C V + G``
(:func:`regressor`). It depends on θ only through 11 combinations -- m, m r, the inertia about A's
origin (6) and m|r|² (the identity ``-S(r)S(ω)S(r) + S(r)²S(ω) + S(ω)S(r)² = -|r|² S(ω)`` turns the
m r r products of C into m|r|²) -- so a stacked regressor has rank 11 and two directions of θ are
never excited. Estimates therefore need not converge to the true values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import DimensionError, ModelError
from comanip.spatial import skew

__all__ = [
    "N_PARAMETERS",
    "THETA_NAMES",
    "RigidBodyInertia",
    "coriolis_matrix",
    "gravity_wrench",
    "inertia_problems",
    "mass_matrix",
    "net_wrench",
    "regressor",
]

FloatArray = NDArray[np.float64]

N_PARAMETERS = 13
"""Length of a VDC body parameter vector θ."""

THETA_NAMES: tuple[str, ...] = (
    "m",
    "m*rx",
    "m*ry",
    "m*rz",
    "m*rx^2",
    "m*ry^2",
    "m*rz^2",
    "m*rx*ry-Ixy",
    "m*rx*rz-Ixz",
    "m*ry*rz-Iyz",
    "Ixx",
    "Iyy",
    "Izz",
)
"""Names of the 13 entries of θ, in order."""

# Relative tolerance for symmetry and for the triangle inequality of principal moments.
_REL_TOL = 1e-9


def inertia_problems(mass: float, com: ArrayLike, inertia: ArrayLike) -> list[str]:
    """Everything that makes (mass, com, inertia) non-physical, as readable sentences.

    The single source of the messages of :class:`RigidBodyInertia`'s validation.

    Parameters
    ----------
    mass : float
        Mass, kg.
    com : array_like, shape (3,)
        Mass centre in the body frame, m.
    inertia : array_like, shape (3, 3)
        Inertia tensor about the mass centre, body axes, kg·m².

    Returns
    -------
    list of str
        Empty when the inertia is physically valid.
    """
    problems: list[str] = []
    try:
        m = float(mass)
    except (TypeError, ValueError):
        return [f"mass must be a number, got {mass!r}"]
    try:
        c = np.asarray(com, dtype=float)
    except (TypeError, ValueError):
        return [f"com must be 3 numbers, got {com!r}"]
    try:
        I = np.asarray(inertia, dtype=float)
    except (TypeError, ValueError):
        return [f"inertia must be a 3×3 array of numbers, got {inertia!r}"]
    if not np.isfinite(m):
        problems.append(f"mass must be finite, got {m}")
    elif m <= 0.0:
        problems.append(f"mass must be > 0, got {m}")
    if c.shape != (3,):
        problems.append(f"com must have shape (3,), got {c.shape}")
    elif not np.all(np.isfinite(c)):
        problems.append(f"com must be finite, got {c.tolist()}")
    if I.shape != (3, 3):
        problems.append(f"inertia must have shape (3, 3), got {I.shape}")
        return problems
    if not np.all(np.isfinite(I)):
        problems.append(f"inertia must be finite, got {I.tolist()}")
        return problems
    scale = max(float(np.max(np.abs(I))), 1e-300)
    asym = float(np.max(np.abs(I - I.T)))
    if asym > _REL_TOL * scale:
        problems.append(f"inertia must be symmetric: max |I - I^T| = {asym:.3g}")
        return problems
    eig = np.linalg.eigvalsh(0.5 * (I + I.T))
    if eig[0] <= 0.0:
        problems.append(
            f"inertia must be positive definite: smallest principal moment = {eig[0]:.6g}"
        )
        return problems
    # Triangle inequality of the principal moments: each is at most the sum of the other two.
    for k in range(3):
        others = float(eig.sum() - eig[k])
        if eig[k] > others * (1.0 + _REL_TOL):
            problems.append(
                "inertia violates the triangle inequality: principal moment "
                f"{eig[k]:.6g} > sum of the other two {others:.6g} (by {eig[k] - others:.3g})"
            )
            break
    return problems


@dataclass(frozen=True)
class RigidBodyInertia:
    """Inertial description of a rigid body, validated at construction.

    Parameters
    ----------
    mass : float
        Mass, kg (> 0).
    com : array_like, shape (3,)
        Mass centre in the body frame, m.
    inertia : array_like, shape (3, 3)
        Inertia tensor about the mass centre, body axes, kg·m² (symmetric positive definite,
        principal moments satisfying the triangle inequality).

    Raises
    ------
    ModelError
        If the values are not physical; the message says what is wrong and by how much.
    """

    mass: float
    com: FloatArray = field(default_factory=lambda: np.zeros(3))
    inertia: FloatArray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        problems = inertia_problems(self.mass, self.com, self.inertia)
        if problems:
            raise ModelError("invalid rigid-body inertia: " + "; ".join(problems))
        com = np.array(self.com, dtype=float)
        inertia = np.array(self.inertia, dtype=float)
        com.setflags(write=False)
        inertia = 0.5 * (inertia + inertia.T)
        inertia.setflags(write=False)
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "inertia", inertia)

    def theta(self) -> FloatArray:
        """The 13-parameter vector θ in Zhu's order (see module docstring)."""
        m = self.mass
        rx, ry, rz = self.com
        I = self.inertia
        return np.array(
            [
                m,
                m * rx,
                m * ry,
                m * rz,
                m * rx * rx,
                m * ry * ry,
                m * rz * rz,
                m * rx * ry - I[0, 1],
                m * rx * rz - I[0, 2],
                m * ry * rz - I[1, 2],
                I[0, 0],
                I[1, 1],
                I[2, 2],
            ]
        )

    @classmethod
    def from_theta(cls, theta: ArrayLike, rtol: float = 1e-9) -> RigidBodyInertia:
        """Recover the inertia from a θ that is consistent with one.

        θ has 13 entries for 10 physical quantities; it is consistent when m > 0 and
        ``m r_i² == (m r_i)² / m`` for each axis (to ``rtol``), and the recovered inertia is
        physical.

        Raises
        ------
        ModelError
            Naming the first inconsistency and its size.
        DimensionError
            If θ does not have 13 entries.
        """
        th = np.asarray(theta, dtype=float)
        if th.shape != (N_PARAMETERS,):
            raise DimensionError(f"theta must have shape (13,), got {th.shape}")
        if not np.all(np.isfinite(th)):
            raise ModelError(f"theta must be finite, got {th.tolist()}")
        m = float(th[0])
        if m <= 0.0:
            raise ModelError(f"theta[0] (mass) must be > 0, got {m}")
        com = th[1:4] / m
        for k, axis in enumerate("xyz"):
            implied = m * com[k] ** 2
            given = float(th[4 + k])
            if abs(implied - given) > rtol * max(abs(given), abs(implied), 1e-12) + 1e-15:
                raise ModelError(
                    f"theta is inconsistent: theta[{4 + k}] (m*r{axis}^2) = {given:.9g} but "
                    f"(m*r{axis})^2/m = {implied:.9g} (difference {given - implied:.3g})"
                )
        rx, ry, rz = com
        Ixy = m * rx * ry - th[7]
        Ixz = m * rx * rz - th[8]
        Iyz = m * ry * rz - th[9]
        inertia = np.array([[th[10], Ixy, Ixz], [Ixy, th[11], Iyz], [Ixz, Iyz, th[12]]])
        return cls(mass=m, com=com, inertia=inertia)

    def spatial_inertia(self) -> FloatArray:
        """The 6×6 mass matrix M_A about the body frame's origin."""
        return mass_matrix(self.theta())


def _theta(theta: ArrayLike) -> FloatArray:
    th = np.asarray(theta, dtype=float)
    if th.shape[-1:] != (N_PARAMETERS,):
        raise DimensionError(f"theta must have shape (..., 13), got {th.shape}")
    return th


def _vec(x: ArrayLike, n: int, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.shape[-1:] != (n,):
        raise DimensionError(f"{name} must have shape (..., {n}), got {a.shape}")
    return a


def _origin_inertia(th: FloatArray) -> FloatArray:
    """Inertia tensor about the frame origin, I_c - m S(r)S(r), from θ (batched)."""
    I = np.empty((*th.shape[:-1], 3, 3))
    I[..., 0, 0] = th[..., 10] + th[..., 5] + th[..., 6]
    I[..., 1, 1] = th[..., 11] + th[..., 4] + th[..., 6]
    I[..., 2, 2] = th[..., 12] + th[..., 4] + th[..., 5]
    I[..., 0, 1] = I[..., 1, 0] = -th[..., 7]
    I[..., 0, 2] = I[..., 2, 0] = -th[..., 8]
    I[..., 1, 2] = I[..., 2, 1] = -th[..., 9]
    return I


def mass_matrix(theta: ArrayLike) -> FloatArray:
    """The VDC mass matrix M_A of a body (batched over leading axes of θ).

    Returns
    -------
    ndarray, shape (..., 6, 6)
    """
    th = _theta(theta)
    M = np.zeros((*th.shape[:-1], 6, 6))
    m = th[..., 0]
    Smr = skew(th[..., 1:4])
    for k in range(3):
        M[..., k, k] = m
    M[..., :3, 3:] = -Smr
    M[..., 3:, :3] = Smr
    M[..., 3:, 3:] = _origin_inertia(th)
    return M


def coriolis_matrix(theta: ArrayLike, omega: ArrayLike) -> FloatArray:
    """The VDC centrifugal/Coriolis matrix C_A(ω) (skew-symmetric; batched).

    Written with the inertia about the origin I_A and m|r|²:
    the lower-right block ``-m S(r)S(ω)S(r) + I_c S(ω) + S(ω) I_c`` equals
    ``I_A S(ω) + S(ω) I_A - m|r|² S(ω)``.

    Returns
    -------
    ndarray, shape (..., 6, 6)
    """
    th = _theta(theta)
    w = _vec(omega, 3, "omega")
    Sw = skew(w)
    m = th[..., 0][..., None, None]
    Smr = skew(th[..., 1:4])
    IA = _origin_inertia(th)
    mr2 = (th[..., 4] + th[..., 5] + th[..., 6])[..., None, None]
    batch = np.broadcast_shapes(th.shape[:-1], w.shape[:-1])
    C = np.zeros((*batch, 6, 6))
    C[..., :3, :3] = m * Sw
    C[..., :3, 3:] = -Sw @ Smr
    C[..., 3:, :3] = Smr @ Sw
    C[..., 3:, 3:] = IA @ Sw + Sw @ IA - mr2 * Sw
    return C


def gravity_wrench(theta: ArrayLike, g_A: ArrayLike) -> FloatArray:
    """The VDC gravity term ``G_A = [m g_A; S(m r) g_A]`` (batched).

    Parameters
    ----------
    g_A : array_like, shape (..., 3)
        ``R_WA^T (0, 0, +9.81)``: the gravity acceleration with its sign flipped (points up),
        in the body frame.
    """
    th = _theta(theta)
    g = _vec(g_A, 3, "g_A")
    f = th[..., 0][..., None] * g
    n = np.cross(th[..., 1:4], g)
    return np.concatenate(np.broadcast_arrays(f, n), axis=-1)


def net_wrench(
    theta: ArrayLike, dV: ArrayLike, V: ArrayLike, omega: ArrayLike, g_A: ArrayLike
) -> FloatArray:
    """``M dV + C(ω) V + G`` evaluated from the matrices (the reference for :func:`regressor`)."""
    M = mass_matrix(theta)
    C = coriolis_matrix(theta, omega)
    dv = _vec(dV, 6, "dV")
    v = _vec(V, 6, "V")
    return (M @ dv[..., None])[..., 0] + (C @ v[..., None])[..., 0] + gravity_wrench(theta, g_A)


def _inertia_action(x: FloatArray) -> FloatArray:
    """L(x) with ``I x = L(x) [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` for a symmetric I (batched)."""
    L = np.zeros((*x.shape[:-1], 3, 6))
    L[..., 0, 0] = x[..., 0]
    L[..., 1, 1] = x[..., 1]
    L[..., 2, 2] = x[..., 2]
    L[..., 0, 3] = x[..., 1]
    L[..., 1, 3] = x[..., 0]
    L[..., 0, 4] = x[..., 2]
    L[..., 2, 4] = x[..., 0]
    L[..., 1, 5] = x[..., 2]
    L[..., 2, 5] = x[..., 1]
    return L


def regressor(dV_r: ArrayLike, V_r: ArrayLike, omega: ArrayLike, g_A: ArrayLike) -> FloatArray:
    """Zhu's dynamic regressor Y_A, closed form (Brahmi et al. eqs. 16-19).

    ``regressor(dV_r, V_r, ω, g_A) @ θ == M dV_r + C(ω) V_r + G`` for every θ.

    Parameters
    ----------
    dV_r : array_like, shape (..., 6)
        Required acceleration (derivative of the body components of V_r).
    V_r : array_like, shape (..., 6)
        Required velocity ``[v; w]``.
    omega : array_like, shape (..., 3)
        MEASURED angular velocity of the body (C depends on it).
    g_A : array_like, shape (..., 3)
        Upward gravity in the body frame (see :func:`gravity_wrench`).

    Returns
    -------
    ndarray, shape (..., 6, 13)
    """
    dV = _vec(dV_r, 6, "dV_r")
    Vr = _vec(V_r, 6, "V_r")
    w = _vec(omega, 3, "omega")
    g = _vec(g_A, 3, "g_A")
    if dV.ndim == 1 and Vr.ndim == 1 and w.ndim == 1 and g.ndim == 1:
        return _regressor_single(dV, Vr, w, g)
    a, alpha = dV[..., :3], dV[..., 3:]
    u, wr = Vr[..., :3], Vr[..., 3:]
    batch = np.broadcast_shapes(dV.shape[:-1], Vr.shape[:-1], w.shape[:-1], g.shape[:-1])
    a, alpha, u, wr, w, g = (np.broadcast_to(x, (*batch, 3)) for x in (a, alpha, u, wr, w, g))

    lin = a + np.cross(w, u) + g  # multiplies m (force) and -S(.) m r (moment)
    Sw = skew(w)
    Y = np.zeros((*batch, 6, N_PARAMETERS))
    Y[..., :3, 0] = lin
    # force: -m S(r) α - m S(ω) S(r) w = [S(α) + S(ω) S(w)] (m r)
    Y[..., :3, 1:4] = skew(alpha) + Sw @ skew(wr)
    # moment: S(m r) lin = -S(lin) (m r)
    Y[..., 3:, 1:4] = -skew(lin)
    # moment: I_A (α + ω × w) + ω × (I_A w) - m|r|² ω × w
    K = _inertia_action(alpha + np.cross(w, wr)) + Sw @ _inertia_action(wr)
    w_cross = np.cross(w, wr)
    Y[..., 3:, 4] = K[..., 1] + K[..., 2] - w_cross
    Y[..., 3:, 5] = K[..., 0] + K[..., 2] - w_cross
    Y[..., 3:, 6] = K[..., 0] + K[..., 1] - w_cross
    Y[..., 3:, 7] = -K[..., 3]
    Y[..., 3:, 8] = -K[..., 4]
    Y[..., 3:, 9] = -K[..., 5]
    Y[..., 3:, 10] = K[..., 0]
    Y[..., 3:, 11] = K[..., 1]
    Y[..., 3:, 12] = K[..., 2]
    return Y


def _regressor_single(dV: FloatArray, Vr: FloatArray, w: FloatArray, g: FloatArray) -> FloatArray:
    """:func:`regressor` for one sample, in scalar arithmetic.

    The same closed form as the batched path, written out entry by entry: a control step calls
    the regressor once per body, and numpy's per-call overhead on 3-vectors dominates there.
    """
    ax, ay, az, al_x, al_y, al_z = dV.tolist()
    ux, uy, uz, vx, vy, vz = Vr.tolist()
    wx, wy, wz = w.tolist()
    gx, gy, gz = g.tolist()
    # lin = a + ω × u + g
    lx = ax + wy * uz - wz * uy + gx
    ly = ay + wz * ux - wx * uz + gy
    lz = az + wx * uy - wy * ux + gz
    # c = ω × w_r ; b = α + c
    cx = wy * vz - wz * vy
    cy = wz * vx - wx * vz
    cz = wx * vy - wy * vx
    bx, by, bz = al_x + cx, al_y + cy, al_z + cz
    Y = np.zeros((6, N_PARAMETERS))
    Y[0, 0], Y[1, 0], Y[2, 0] = lx, ly, lz
    # [S(α) + S(ω) S(w_r)] : S(ω)S(w) = w ω^T - (ω·w) I
    dot = wx * vx + wy * vy + wz * vz
    Y[0, 1] = vx * wx - dot
    Y[0, 2] = -al_z + vx * wy
    Y[0, 3] = al_y + vx * wz
    Y[1, 1] = al_z + vy * wx
    Y[1, 2] = vy * wy - dot
    Y[1, 3] = -al_x + vy * wz
    Y[2, 1] = -al_y + vz * wx
    Y[2, 2] = al_x + vz * wy
    Y[2, 3] = vz * wz - dot
    # -S(lin)
    Y[3, 2], Y[3, 3] = lz, -ly
    Y[4, 1], Y[4, 3] = -lz, lx
    Y[5, 1], Y[5, 2] = ly, -lx

    # K = L(b) + S(ω) L(w_r), columns (xx, yy, zz, xy, xz, yz)
    # L(x) columns: xx -> (x1,0,0), yy -> (0,x2,0), zz -> (0,0,x3),
    #               xy -> (x2,x1,0), xz -> (x3,0,x1), yz -> (0,x3,x2)
    def cr(px: float, py: float, pz: float) -> tuple[float, float, float]:
        return wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px

    t = cr(vx, 0.0, 0.0)
    k_xx = (bx + t[0], t[1], t[2])
    t = cr(0.0, vy, 0.0)
    k_yy = (t[0], by + t[1], t[2])
    t = cr(0.0, 0.0, vz)
    k_zz = (t[0], t[1], bz + t[2])
    t = cr(vy, vx, 0.0)
    k_xy = (by + t[0], bx + t[1], t[2])
    t = cr(vz, 0.0, vx)
    k_xz = (bz + t[0], t[1], bx + t[2])
    t = cr(0.0, vz, vy)
    k_yz = (t[0], bz + t[1], by + t[2])
    for r in range(3):
        Y[3 + r, 4] = k_yy[r] + k_zz[r]
        Y[3 + r, 5] = k_xx[r] + k_zz[r]
        Y[3 + r, 6] = k_xx[r] + k_yy[r]
        Y[3 + r, 7] = -k_xy[r]
        Y[3 + r, 8] = -k_xz[r]
        Y[3 + r, 9] = -k_yz[r]
        Y[3 + r, 10] = k_xx[r]
        Y[3 + r, 11] = k_yy[r]
        Y[3 + r, 12] = k_zz[r]
    Y[3, 4] -= cx
    Y[4, 4] -= cy
    Y[5, 4] -= cz
    Y[3, 5] -= cx
    Y[4, 5] -= cy
    Y[5, 5] -= cz
    Y[3, 6] -= cx
    Y[4, 6] -= cy
    Y[5, 6] -= cz
    return Y
