r"""The VDC recursions of one mobile manipulator and of the object, as pure functions.

Everything here is a function of explicit arguments (descriptions, measured state, required
motion, estimates); the controllers in :mod:`comanip.control.vdc` compose them and keep the
state. Bodies of a robot are indexed ``0 = P`` (platform), ``1..n`` (links), ``n + 1 = E`` (the
massless grasp frame), as in :mod:`comanip.robots.kinematics`.

Robot (DESIGN §5 steps 4-5, paper eqs. 14, 18-23 corrected)
-----------------------------------------------------------
With the required reduced velocity ζ_r and its derivative dζ_r, the forward recursion gives every
body's required velocity ``V_r = J ζ_r`` and acceleration ``dV_r = J dζ_r + dJ ζ_r`` (dJ along
the measured motion). Each body's required net force is
``F*_r = Y(dV_r, V_r, ω, g) θ̂ [+ K (V_r - V)]`` (paper eq. 19; K only in Zhu's form). The tip
load f (4-D ``[f_x, f_y, f_z, m_z]`` or 6-D, the wrench the robot is to apply to the object,
world-aligned at the grasp point) enters the chain as the 6-D ``[f; 0, 0, m_z]`` rotated into the
grasp frame E, ``F_E = blockdiag(R_WE^T, R_WE^T) [f; m]``, and the backward recursion (paper
eq. 20 with its typo corrected: each body adds the cut force of the NEXT body, not the net
forces of all its descendants)::

    F_Bn = F*_Bn_r + U_{Bn,E} F_E
    F_Bj = F*_Bj_r + U_{Bj,Bj+1} F_Bj+1
    F_P  = F*_P_r + U_{P,B1} F_B1

gives the joint torques ``τ_j = z_j^T F_Bj``, and the platform's forward force and yaw moment
``F_v = F_P[0]``, ``M_ω = F_P[5]`` give the wheel torques ``τ_R,L = (r/2)(F_v ± M_ω/b)``. The
generalized force dual to ζ is ``u = (F_v, M_ω, τ_1..n) = Σ_k J_k^T F*_k_r + J_i^T f``; with θ̂ = θ,
ζ_r = ζ and dζ_r = ζ̇ it is the reduced inverse dynamics ``M_r ζ̇ + b_r + J_i^T f`` of the robot.

Object (DESIGN §5 steps 1-2; 4-DoF task)
----------------------------------------
``V_o_r = V_d + λ (X_d - X_o)`` (eq. 9, yaw error wrapped) and ``dV_o_r = A_d + λ (V_d - V_o)``
(no acceleration measurement). The object is a 6-D VDC body in its frame O (``R_WO = rot_z(β)``):
``V_O_r = [R^T v_r; 0, 0, β̇_r]``, ``dV_O_r = [R^T a_r - ω × R^T v_r; 0, 0, β̈_r]`` (the
derivative of body components along the measured rotation), measured ``ω = (0, 0, β̇)``,
``g_O = R^T (0, 0, 9.81)``; its required wrench ``F*_O_r = Y_O θ̂_o`` is returned world-aligned
with the roll/pitch rows dropped, ``F_o_r = [R f; (R m)_z]``.

Virtual power flows (DESIGN §2)
-------------------------------
See :func:`cut_power_flows`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import DimensionError, SingularityError
from comanip.rigid_body import N_PARAMETERS, regressor
from comanip.robots.description import MobileManipulator
from comanip.robots.kinematics import ChainMotion, ChainPoses, chain_motion
from comanip.spatial import GRAVITY, force_transform, skew, wrap_angle

__all__ = [
    "ObjectMotion",
    "RobotRecursion",
    "actuator_torques",
    "backward_recursion",
    "body_gravity",
    "cut_power_flows",
    "generalized_forces",
    "object_body_motion",
    "object_required_velocity",
    "object_task_wrench",
    "required_reduced_motion",
    "task_jacobian_and_rate",
    "tip_wrench",
    "vdc_recursion",
]

FloatArray = NDArray[np.float64]

_TASK_ROWS = {4: np.array([0, 1, 2, 5]), 6: np.arange(6)}


def _task_rows(task_dim: int) -> FloatArray:
    try:
        return _TASK_ROWS[task_dim]
    except KeyError:
        raise DimensionError(f"task_dim must be 4 or 6, got {task_dim}") from None


# --------------------------------------------------------------------------------------------
# object
# --------------------------------------------------------------------------------------------


def object_required_velocity(
    X_d: ArrayLike, V_d: ArrayLike, A_d: ArrayLike, X_o: ArrayLike, V_o: ArrayLike, lam: float
) -> tuple[FloatArray, FloatArray]:
    """Required object velocity and its derivative for the 4-DoF task (paper eq. 9; DESIGN §5.1).

    ``V_o_r = V_d + λ (X_d - X_o)`` with the yaw error wrapped to [-π, π), and
    ``dV_o_r = A_d + λ (V_d - V_o)`` -- the exact time derivative since ``Ẋ_o = V_o`` for the
    4-DoF pose (x, y, z, β).

    Returns
    -------
    (ndarray, ndarray), shapes (4,), (4,)
    """
    e = np.asarray(X_d, dtype=float) - np.asarray(X_o, dtype=float)
    if e.shape != (4,):
        raise DimensionError(f"X_d and X_o must have shape (4,), got {e.shape}")
    e[3] = float(wrap_angle(e[3]))
    V_d_ = np.asarray(V_d, dtype=float)
    V_o_r = V_d_ + lam * e
    dV_o_r = np.asarray(A_d, dtype=float) + lam * (V_d_ - np.asarray(V_o, dtype=float))
    return V_o_r, dV_o_r


@dataclass(frozen=True)
class ObjectMotion:
    """The object as a 6-D VDC body in its frame O (DESIGN §5.2).

    Attributes
    ----------
    R_WO : ndarray, shape (3, 3)
    V_O, V_O_r, dV_O_r : ndarray, shape (6,)
        Measured and required body velocity, required acceleration (body components).
    omega : ndarray, shape (3,)
        Measured angular velocity in O.
    g_O : ndarray, shape (3,)
        Upward gravity in O.
    """

    R_WO: FloatArray
    V_O: FloatArray
    V_O_r: FloatArray
    dV_O_r: FloatArray
    omega: FloatArray
    g_O: FloatArray


def object_body_motion(
    X_o: ArrayLike,
    V_o: ArrayLike,
    V_o_r: ArrayLike,
    dV_o_r: ArrayLike,
    gravity: float = GRAVITY,
) -> ObjectMotion:
    """Body-frame quantities of the object for the 4-DoF task (DESIGN §5.2).

    ``V_O = [R^T v; 0, 0, β̇]``, ``V_O_r = [R^T v_r; 0, 0, β̇_r]``,
    ``dV_O_r = [R^T a_r - ω × (R^T v_r); 0, 0, β̈_r]`` with ``R = rot_z(β)`` and ω = (0, 0, β̇)
    measured: d/dt (R^T v_r) = R^T a_r + Ṙ^T v_r and ``Ṙ^T = -S(ω) R^T``.
    """
    X = np.asarray(X_o, dtype=float)
    V = np.asarray(V_o, dtype=float)
    Vr = np.asarray(V_o_r, dtype=float)
    dVr = np.asarray(dV_o_r, dtype=float)
    c, s = np.cos(X[3]), np.sin(X[3])
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    omega = np.array([0.0, 0.0, V[3]])
    v_r_O = R.T @ Vr[:3]
    V_O = np.array([*(R.T @ V[:3]), 0.0, 0.0, V[3]])
    V_O_r = np.array([*v_r_O, 0.0, 0.0, Vr[3]])
    dV_O_r = np.array([*(R.T @ dVr[:3] - np.cross(omega, v_r_O)), 0.0, 0.0, dVr[3]])
    g_O = gravity * R[2, :]
    return ObjectMotion(R, V_O, V_O_r, dV_O_r, omega, g_O)


def object_task_wrench(R_WO: ArrayLike, F_O: ArrayLike) -> FloatArray:
    """A 6-D wrench in O (about its origin) as the world-aligned 4-D task wrench ``[R f; (R m)_z]``.

    The roll/pitch moments are carried by the ideal constraint of the 4-DoF task and dropped.
    """
    R = np.asarray(R_WO, dtype=float)
    F = np.asarray(F_O, dtype=float)
    m = R @ F[3:]
    return np.array([*(R @ F[:3]), m[2]])


# --------------------------------------------------------------------------------------------
# robot
# --------------------------------------------------------------------------------------------


def task_jacobian_and_rate(motion: ChainMotion, task_dim: int = 4) -> tuple[FloatArray, FloatArray]:
    """The task Jacobian J_i and its time derivative along the measured motion.

    ``J_i = S blockdiag(R_WE, R_WE) J_E`` and
    ``dJ_i = S (blockdiag(R_WE S(ω_E), R_WE S(ω_E)) J_E + blockdiag(R_WE, R_WE) dJ_E)`` with S
    the task's row selection (DESIGN §4: rows x, y, z, ω_z for the 4-DoF task), the same as
    :func:`comanip.robots.task_jacobian` and :func:`comanip.robots.task_jacobian_rate`.

    Returns
    -------
    (ndarray, ndarray), shapes (k, 2 + n)
    """
    rows = _task_rows(task_dim)
    R = motion.poses.R_W[-1]
    J_E, dJ_E = motion.J[-1], motion.dJ[-1]
    RS = R @ skew(motion.V[-1, 3:])
    J6 = np.concatenate([R @ J_E[:3], R @ J_E[3:]])
    dJ6 = np.concatenate([RS @ J_E[:3] + R @ dJ_E[:3], RS @ J_E[3:] + R @ dJ_E[3:]])
    return J6[rows], dJ6[rows]


def required_reduced_motion(
    J_i: ArrayLike,
    dJ_i: ArrayLike,
    V_g_r: ArrayLike,
    dV_g_r: ArrayLike,
    max_condition: float = 1e8,
    time: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``ζ_r = J_i⁻¹ V_g_r`` and ``dζ_r = J_i⁻¹ (dV_g_r - dJ_i ζ_r)`` (DESIGN §5.4).

    A square J_i is inverted; a wide one (a redundant robot) uses the Moore-Penrose inverse, in
    which case dζ_r is the minimum-norm solution rather than the exact derivative of ζ_r (the
    null-space part of ``d/dt J_i⁺`` is dropped; see docs/deviations.md).

    Raises
    ------
    SingularityError
        When the condition number of J_i (1-norm estimate for a square J_i, singular values
        otherwise) exceeds ``max_condition`` or J_i has fewer columns than rows.
    """
    J = np.asarray(J_i, dtype=float)
    k, m = J.shape
    if m < k:
        raise SingularityError(
            f"task Jacobian has {m} columns for a {k}-D task: the robot cannot follow the grasp",
            time=time,
        )
    if m == k:
        try:
            Jinv = np.linalg.inv(J)
        except np.linalg.LinAlgError:
            cond = np.inf
        else:
            cond = float(np.linalg.norm(J, 1) * np.linalg.norm(Jinv, 1))
    else:
        U, sv, Vt = np.linalg.svd(J, full_matrices=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else np.inf
        if np.isfinite(cond):
            Jinv = (Vt.T / sv) @ U.T
    if not cond <= max_condition:
        raise SingularityError(
            f"task Jacobian is ill-conditioned: condition number {cond:.3g} > max_condition "
            f"{max_condition:.3g} (for the reference robot: cos q2 near 0)",
            time=time,
        )
    zeta_r = Jinv @ np.asarray(V_g_r, dtype=float)
    dzeta_r = Jinv @ (np.asarray(dV_g_r, dtype=float) - np.asarray(dJ_i, dtype=float) @ zeta_r)
    return zeta_r, dzeta_r


def body_gravity(R_W: ArrayLike, gravity: float = GRAVITY) -> FloatArray:
    """Upward gravity in each body frame, ``R_WB^T (0, 0, g)`` = g times row 2 of R_WB.

    Parameters
    ----------
    R_W : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    return gravity * np.asarray(R_W, dtype=float)[..., 2, :]


def tip_wrench(R_WE: ArrayLike, f: ArrayLike) -> FloatArray:
    """A task wrench (world-aligned, at the grasp point) as a 6-D wrench in the grasp frame E.

    The 4-D ``[f_x, f_y, f_z, m_z]`` becomes ``[f; 0, 0, m_z]`` (the passive roll/pitch wrist
    transmits no roll/pitch moment; DESIGN §4), then ``F_E = blockdiag(R_WE^T, R_WE^T) [f; m]``.
    A 6-D f is rotated as is.
    """
    R = np.asarray(R_WE, dtype=float)
    fv = np.asarray(f, dtype=float)
    if fv.shape == (4,):
        m = np.array([0.0, 0.0, fv[3]])
    elif fv.shape == (6,):
        m = fv[3:]
    else:
        raise DimensionError(f"tip load must have shape (4,) or (6,), got {fv.shape}")
    return np.concatenate([R.T @ fv[:3], R.T @ m])


def backward_recursion(
    robot: MobileManipulator, poses: ChainPoses, F_star_r: ArrayLike, F_E: ArrayLike
) -> FloatArray:
    """Cut forces from the tip to the platform (paper eq. 20, corrected; DESIGN §5.5).

    ``F_{n+1} = F_E`` and ``F_k = F*_k + U_{k,k+1} F_{k+1}`` for k = n, ..., 0 with
    ``U_{k,k+1} = force_transform(R_rel[k+1], r_rel[k+1])``. Row k is the force that body k's
    parent side (the joint k, or the wheels and ground for k = 0) exerts on body k, in body k's
    frame; row n + 1 is the load at the grasp.

    Parameters
    ----------
    F_star_r : array_like, shape (1 + n, 6)
        Net force of each body (platform, links).
    F_E : array_like, shape (6,)
        Tip load in the grasp frame.

    Returns
    -------
    ndarray, shape (n + 2, 6)
    """
    n = robot.n_joints
    Fs = np.asarray(F_star_r, dtype=float)
    U = force_transform(poses.R_rel[1:], poses.r_rel[1:])  # U[k-1] = U_{k-1,k}
    F = np.empty((n + 2, 6))
    F[n + 1] = F_E
    for k in range(n, -1, -1):
        F[k] = Fs[k] + U[k] @ F[k + 1]
    return F


def generalized_forces(robot: MobileManipulator, F_cut: ArrayLike) -> FloatArray:
    """``u = (F_v, M_ω, τ_1..n)`` from the cut forces: ``F_P[0]``, ``F_P[5]``, ``z_j^T F_Bj``."""
    F = np.asarray(F_cut, dtype=float)
    u = np.empty(robot.n_dof)
    u[0] = F[0, 0]
    u[1] = F[0, 5]
    for j, joint in enumerate(robot.arm.joints):
        u[2 + j] = joint.motion_vector() @ F[1 + j]
    return u


def actuator_torques(robot: MobileManipulator, u: ArrayLike) -> FloatArray:
    """Actuator torques τ = (τ_R, τ_L, τ_1..n) with ``B^T τ = u``: τ_R,L = (r/2)(F_v ± M_ω/b)."""
    uv = np.asarray(u, dtype=float)
    tau = uv.copy()
    tau[0], tau[1] = robot.platform.wheel_torques(float(uv[0]), float(uv[1]))
    return tau


@dataclass(frozen=True)
class RobotRecursion:
    """Result of :func:`vdc_recursion` for one robot.

    Attributes
    ----------
    motion : ChainMotion
        Measured and required motion of every body (V_r, dV_r set).
    Y : ndarray, shape (1 + n, 6, 13)
        Regressors of the platform and links, ``Y(dV_r, V_r, ω, g)``.
    F_star_r : ndarray, shape (1 + n, 6)
        Required net forces ``Y θ̂ [+ K (V_r - V)]``.
    F_cut : ndarray, shape (n + 2, 6)
        Required cut forces of P, B_1..B_n (each in its own frame) and the tip load F_E.
    u : ndarray, shape (2 + n,)
        Generalized forces ``(F_v, M_ω, τ_1..n)`` (joint damping included).
    tau : ndarray, shape (2 + n,)
        Actuator torques ``(τ_R, τ_L, τ_1..n)``.
    """

    motion: ChainMotion
    Y: FloatArray
    F_star_r: FloatArray
    F_cut: FloatArray
    u: FloatArray
    tau: FloatArray


def _recursion_from_motion(
    robot: MobileManipulator,
    motion: ChainMotion,
    Y: FloatArray,
    theta_hat: FloatArray,
    tip_load: FloatArray,
    K_bodies: FloatArray | None,
    joint_damping: FloatArray | None,
    zeta: FloatArray,
    zeta_r: FloatArray,
) -> RobotRecursion:
    """Backward half of :func:`vdc_recursion` given the motion and the regressors."""
    assert motion.V_r is not None
    nb = robot.n_bodies
    F_star_r = np.einsum("kij,kj->ki", Y, theta_hat)
    if K_bodies is not None:
        F_star_r += np.einsum("kij,kj->ki", K_bodies, motion.V_r[:nb] - motion.V[:nb])
    F_E = tip_wrench(motion.poses.R_W[-1], tip_load)
    F_cut = backward_recursion(robot, motion.poses, F_star_r, F_E)
    u = generalized_forces(robot, F_cut)
    if joint_damping is not None:
        u += joint_damping * (zeta_r - zeta)
    return RobotRecursion(motion, Y, F_star_r, F_cut, u, actuator_torques(robot, u))


def vdc_recursion(
    robot: MobileManipulator,
    q: ArrayLike,
    zeta: ArrayLike,
    zeta_r: ArrayLike,
    dzeta_r: ArrayLike,
    theta_hat: ArrayLike,
    tip_load: ArrayLike,
    *,
    K_bodies: ArrayLike | None = None,
    joint_damping: ArrayLike | None = None,
    gravity: float = GRAVITY,
) -> RobotRecursion:
    """Actuator torques of one robot by the VDC recursions (DESIGN §5 steps 4-5; module docstring).

    This is the function the controllers' step calls (through the same helpers), exposed so that
    it can be checked on its own: with ``theta_hat`` the true parameters, ``zeta_r = zeta`` and
    ``dzeta_r`` = the actual acceleration ζ̇, ``u`` equals the reduced inverse dynamics
    ``M_r ζ̇ + b_r + J_i^T f`` of the robot loaded by the tip wrench f = ``tip_load``.

    Parameters
    ----------
    robot : MobileManipulator
    q, zeta : array_like, shapes (3 + n,), (2 + n,)
        Measured configuration and reduced velocity.
    zeta_r, dzeta_r : array_like, shape (2 + n,)
        Required reduced velocity and its time derivative.
    theta_hat : array_like, shape (1 + n, 13)
        Parameter estimates of (platform, link 1..n).
    tip_load : array_like, shape (4,) or (6,)
        Wrench the robot is to apply to the object, world-aligned at the grasp point
        (``f_d,i + Γ_i s_i`` in the paper's controller).
    K_bodies : array_like, shape (1 + n, 6, 6), optional
        Zhu's per-body feedback gains: ``F*_r = Y θ̂ + K (V_r - V)``.
    joint_damping : array_like, shape (2 + n,), optional
        Zhu's joint-level damping: ``u += k (ζ_r - ζ)`` (platform v, ω and the arm joints).
    gravity : float
        Gravity acceleration magnitude, m/s².

    Returns
    -------
    RobotRecursion
    """
    th = np.asarray(theta_hat, dtype=float)
    if th.shape != (robot.n_bodies, N_PARAMETERS):
        raise DimensionError(
            f"theta_hat for robot {robot.name!r} must have shape ({robot.n_bodies}, 13), "
            f"got {th.shape}"
        )
    zv = np.asarray(zeta, dtype=float)
    zr = np.asarray(zeta_r, dtype=float)
    motion = chain_motion(robot, q, zv, zr, dzeta_r)
    assert motion.V_r is not None and motion.dV_r is not None
    nb = robot.n_bodies
    Y = regressor(
        motion.dV_r[:nb],
        motion.V_r[:nb],
        motion.V[:nb, 3:],
        body_gravity(motion.poses.R_W[:nb], gravity),
    )
    K = None if K_bodies is None else np.asarray(K_bodies, dtype=float)
    if K is not None and K.shape != (nb, 6, 6):
        raise DimensionError(f"K_bodies must have shape ({nb}, 6, 6), got {K.shape}")
    kd = None if joint_damping is None else np.asarray(joint_damping, dtype=float)
    if kd is not None and kd.shape != (robot.n_dof,):
        raise DimensionError(f"joint_damping must have shape ({robot.n_dof},), got {kd.shape}")
    return _recursion_from_motion(
        robot, motion, Y, th, np.asarray(tip_load, dtype=float), K, kd, zv, zr
    )


# --------------------------------------------------------------------------------------------
# virtual power flows
# --------------------------------------------------------------------------------------------


def cut_power_flows(
    robot: MobileManipulator,
    motion: ChainMotion,
    zeta: ArrayLike,
    zeta_r: ArrayLike,
    dF_cut: ArrayLike,
    object_side_velocity_error: ArrayLike | None = None,
    df_tip: ArrayLike | None = None,
) -> FloatArray:
    r"""Virtual power ``p = (V_r - V)^T (F_r - F)`` at every cut of one robot (DESIGN §2).

    For each cut the power is computed from both sides, with the SAME force difference
    ``ΔF = F_r - F`` (required minus actual cut force, ``dF_cut``):

    * row 0, the wheels/ground cut of the platform: parent side (the wheels)
      ``Δv ΔF_P[0] + Δω ΔF_P[5]`` with ``Δζ = ζ_r - ζ``; child side ``(V_P_r - V_P)^T ΔF_P``.
      They agree because V_P_r and V_P both satisfy the no-slip constraint (their difference
      has only v and ω components): the ground's constraint forces do no virtual work.
    * rows j = 1..n, joint j: parent side ``(U_{j-1,j}^T (V_{j-1,r} - V_{j-1}))^T ΔF_j`` (the
      cut seen from a frame fixed on the parent), child side ``(V_{j,r} - V_j)^T ΔF_j``. They
      differ by ``Δq̇_j z_j^T ΔF_j``, which vanishes when the joint actuator applies the commanded
      torque (``z_j^T F_j = τ_j = z_j^T F_j,r``).
    * row n + 1, the grasp: robot side ``(V_E_r - V_E)^T ΔF_E`` and object side
      ``(W_i^T (V_o_r - V_o))^T Δf`` (``object_side_velocity_error`` and the 4-D ``df_tip``);
      they agree while the grasp constraint ``J_i ζ = W_i^T V_o`` holds. Without the object-side
      arguments the robot-side value is repeated.

    The per-body balance is the telescoping ``(V_k_r - V_k)^T (F*_k_r - F*_k) = p_k(child) -
    p_{k+1}(parent)``, with ``ΔF*_k = ΔF_k - U_{k,k+1} ΔF_{k+1}``.

    Parameters
    ----------
    motion : ChainMotion
        With V_r set.
    zeta, zeta_r : array_like, shape (2 + n,)
    dF_cut : array_like, shape (n + 2, 6)
        ``F_r - F`` at P, B_1..B_n and E (rows as :func:`backward_recursion`).
    object_side_velocity_error : array_like, shape (k,), optional
    df_tip : array_like, shape (k,), optional

    Returns
    -------
    ndarray, shape (n + 2, 2)
        Column 0 the parent side, column 1 the child side.
    """
    assert motion.V_r is not None
    n = robot.n_joints
    dF = np.asarray(dF_cut, dtype=float)
    if dF.shape != (n + 2, 6):
        raise DimensionError(f"dF_cut must have shape ({n + 2}, 6), got {dF.shape}")
    e = motion.V_r - motion.V
    dz = np.asarray(zeta_r, dtype=float) - np.asarray(zeta, dtype=float)
    Ut = np.swapaxes(force_transform(motion.poses.R_rel[1:], motion.poses.r_rel[1:]), -1, -2)
    p = np.empty((n + 2, 2))
    p[0, 0] = dz[0] * dF[0, 0] + dz[1] * dF[0, 5]
    p[0, 1] = e[0] @ dF[0]
    for k in range(1, n + 1):
        p[k, 0] = (Ut[k - 1] @ e[k - 1]) @ dF[k]
        p[k, 1] = e[k] @ dF[k]
    p[n + 1, 0] = e[n + 1] @ dF[n + 1]  # E is fixed on link n: e_E = U_{n,E}^T e_n
    if object_side_velocity_error is None or df_tip is None:
        p[n + 1, 1] = p[n + 1, 0]
    else:
        p[n + 1, 1] = np.asarray(object_side_velocity_error, float) @ np.asarray(df_tip, float)
    return p
