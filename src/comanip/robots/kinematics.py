r"""Kinematics of a mobile manipulator, written out in numpy (no Pinocchio).

Bodies are indexed ``0 = P`` (platform), ``1..n`` (links), ``n + 1 = E`` (grasp frame). For each
body k >= 1, ``R_rel[k], r_rel[k]`` give its pose in body k-1, so Zhu's transform from k to k-1 is
``U_{k-1,k} = force_transform(R_rel[k], r_rel[k])`` (DESIGN §1).

Velocities follow the forward recursion (Brahmi et al. eq. 14; Zhu 1997)::

    V_P = [v, 0, 0, 0, 0, ω]                    (no side slip, planar motion)
    V_k = U_{k-1,k}^T V_{k-1} + z_k q̇_k          (z_k the joint motion vector; none for E)
    dV_k = U_{k-1,k}^T dV_{k-1} + (d/dt U_{k-1,k}^T) V_{k-1} + z_k q̈_k

Tasks (DESIGN §4): the 4-DoF task velocity is the grasp point's world-aligned linear velocity and
the world-z component of the grasp frame's angular velocity, ``[ẋ, ẏ, ż, ψ̇]``; its position-level
yaw is that of the grasp frame's x axis (:func:`comanip.spatial.yaw_of`), whose rate equals ω_z when
the grasp frame carries no roll about its x axis (a yaw joint followed by pitch joints, as the
reference arm). The 6-DoF task is the world-aligned ``[v; ω]`` of the grasp frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import DimensionError
from comanip.robots.description import MobileManipulator
from comanip.spatial import skew, velocity_transform, yaw_of

__all__ = [
    "ChainMotion",
    "ChainPoses",
    "body_jacobians",
    "chain_motion",
    "chain_poses",
    "grasp_pose",
    "task_jacobian",
    "task_jacobian_rate",
    "task_selection",
    "task_velocity",
]

FloatArray = NDArray[np.float64]


def _rodrigues(a: FloatArray, angle: float) -> FloatArray:
    """Rotation about the unit axis a (Rodrigues, written out: this is on the per-step path)."""
    x, y, z = a.tolist()
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    return np.array(
        [
            [c + t * x * x, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, c + t * y * y, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, c + t * z * z],
        ]
    )


def _rot_z(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _check_q(robot: MobileManipulator, q: ArrayLike, name: str = "q") -> FloatArray:
    arr = np.asarray(q, dtype=float)
    if arr.shape != (robot.nq,):
        raise DimensionError(
            f"{name} for robot {robot.name!r} must have shape ({robot.nq},) "
            f"= (x, y, heading, {robot.n_joints} joints), got {arr.shape}"
        )
    return arr


def _check_zeta(robot: MobileManipulator, zeta: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(zeta, dtype=float)
    if arr.shape != (robot.n_dof,):
        raise DimensionError(
            f"{name} for robot {robot.name!r} must have shape ({robot.n_dof},) "
            f"= (v, ω, {robot.n_joints} joint rates), got {arr.shape}"
        )
    return arr


@dataclass(frozen=True)
class ChainPoses:
    """Relative and world poses of every body of one robot at a configuration.

    Attributes
    ----------
    R_rel, r_rel : ndarray, shapes (n+2, 3, 3), (n+2, 3)
        Pose of body k in body k-1 (entry 0 is the platform in the world).
    R_W, p_W : ndarray, shapes (n+2, 3, 3), (n+2, 3)
        World poses of P, the links and E.
    """

    R_rel: FloatArray
    r_rel: FloatArray
    R_W: FloatArray
    p_W: FloatArray


def chain_poses(robot: MobileManipulator, q: ArrayLike) -> ChainPoses:
    """Poses of the platform, every link and the grasp frame for ``q = (x, y, heading, q_arm)``."""
    qv = _check_q(robot, q)
    n = robot.n_joints
    nb = n + 2
    R_rel = np.empty((nb, 3, 3))
    r_rel = np.empty((nb, 3))
    R_rel[0] = _rot_z(qv[2])
    r_rel[0] = (qv[0], qv[1], 0.0)
    for j, joint in enumerate(robot.arm.joints):
        R0, p0 = joint.origin.R, joint.origin.p
        if j == 0:  # the mount is folded into the first joint's fixed transform
            R0, p0 = robot.mount.R @ R0, robot.mount.p + robot.mount.R @ p0
        qj = qv[3 + j]
        if joint.prismatic:
            R_rel[j + 1] = R0
            r_rel[j + 1] = p0 + R0 @ (joint.axis * qj)
        else:
            R_rel[j + 1] = R0 @ _rodrigues(joint.axis, qj)
            r_rel[j + 1] = p0
    R_rel[n + 1] = robot.arm.tip.R
    r_rel[n + 1] = robot.arm.tip.p
    R_W = np.empty_like(R_rel)
    p_W = np.empty_like(r_rel)
    R_W[0], p_W[0] = R_rel[0], r_rel[0]
    for k in range(1, nb):
        p_W[k] = p_W[k - 1] + R_W[k - 1] @ r_rel[k]
        R_W[k] = R_W[k - 1] @ R_rel[k]
    return ChainPoses(R_rel, r_rel, R_W, p_W)


def _motion_vectors(robot: MobileManipulator) -> FloatArray:
    """z_k for k = 1..n (rows), in the link frames."""
    return np.array([joint.motion_vector() for joint in robot.arm.joints])


def _transforms(poses: ChainPoses) -> FloatArray:
    """U_{k-1,k}^T for k = 1..n+1 (entry 0 unused)."""
    return velocity_transform(poses.R_rel, poses.r_rel)


def _transform_rate_times(
    robot: MobileManipulator, k: int, Ut_k: FloatArray, X: FloatArray, qd_arm: FloatArray
) -> FloatArray:
    """``(d/dt U_{k-1,k}^T) X`` for a matrix X with 6 rows (k = 1..n; the tip's rate is zero).

    For a revolute joint (B rotating at ω = a q̇ in B, fixed origin) ``d/dt U^T = -Ŝ U^T`` with
    ``Ŝ = blockdiag(S(ω), S(ω))``; for a prismatic one (origin moving at v = a q̇ in B)
    ``d/dt U^T = [[0, -S(v) R^T], [0, 0]]`` (see :func:`comanip.spatial.velocity_transform_rate`,
    of which this is the product written out).
    """
    joint = robot.arm.joints[k - 1]
    x, y, z = (joint.axis * qd_arm[k - 1]).tolist()
    S = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    if joint.prismatic:
        out = np.zeros_like(X)
        # U^T's lower-right block is R^T: the rate is -S(v) R^T acting on the angular rows.
        out[:3] = -S @ (Ut_k[3:, 3:] @ X[3:])
        return out
    Y = Ut_k @ X
    out = np.empty_like(Y)
    out[:3] = -S @ Y[:3]
    out[3:] = -S @ Y[3:]
    return out


def body_jacobians(robot: MobileManipulator, q: ArrayLike) -> FloatArray:
    """Body Jacobians J_k with ``V_k = J_k ζ`` for P, the links and E.

    Returns
    -------
    ndarray, shape (n+2, 6, 2+n)
    """
    poses = chain_poses(robot, q)
    return _jacobians(robot, poses)


def _jacobians(robot: MobileManipulator, poses: ChainPoses) -> FloatArray:
    n = robot.n_joints
    Ut = _transforms(poses)
    z = _motion_vectors(robot)
    J = np.zeros((n + 2, 6, n + 2))
    J[0, 0, 0] = 1.0
    J[0, 5, 1] = 1.0
    for k in range(1, n + 2):
        J[k] = Ut[k] @ J[k - 1]
        if k <= n:
            J[k, :, 1 + k] += z[k - 1]
    return J


@dataclass(frozen=True)
class ChainMotion:
    """Body velocities (and optionally required velocities and accelerations) of one robot.

    Attributes
    ----------
    poses : ChainPoses
    V : ndarray, shape (n+2, 6)
        Measured body velocities of P, the links and E (body components).
    J, dJ : ndarray, shape (n+2, 6, 2+n)
        Body Jacobians and their time derivatives along the measured motion.
    V_r, dV_r : ndarray, shape (n+2, 6) or None
        Required velocities and their derivatives when ζ_r, dζ_r were given.
    """

    poses: ChainPoses
    V: FloatArray
    J: FloatArray
    dJ: FloatArray
    V_r: FloatArray | None
    dV_r: FloatArray | None


def chain_motion(
    robot: MobileManipulator,
    q: ArrayLike,
    zeta: ArrayLike,
    zeta_r: ArrayLike | None = None,
    dzeta_r: ArrayLike | None = None,
) -> ChainMotion:
    """Forward recursion of velocities and Jacobians (paper eq. 14; DESIGN §1, §5 step 4).

    With ``zeta_r`` and ``dzeta_r`` (required reduced velocity and its derivative) it also returns
    the required body velocities ``V_r = J ζ_r`` and accelerations ``dV_r = J dζ_r + dJ ζ_r``,
    where dJ is taken along the MEASURED motion (the transforms depend on the actual q).
    """
    qv = _check_q(robot, q)
    zv = _check_zeta(robot, zeta, "zeta")
    n = robot.n_joints
    poses = chain_poses(robot, qv)
    Ut = _transforms(poses)
    z = _motion_vectors(robot)
    J = np.zeros((n + 2, 6, n + 2))
    dJ = np.zeros_like(J)
    J[0, 0, 0] = 1.0
    J[0, 5, 1] = 1.0
    for k in range(1, n + 2):
        J[k] = Ut[k] @ J[k - 1]
        dJ[k] = Ut[k] @ dJ[k - 1]
        if k <= n:
            dJ[k] += _transform_rate_times(robot, k, Ut[k], J[k - 1], zv[2:])
            J[k, :, 1 + k] += z[k - 1]
    V = J @ zv
    V_r = dV_r = None
    if zeta_r is not None or dzeta_r is not None:
        if zeta_r is None or dzeta_r is None:
            raise DimensionError("zeta_r and dzeta_r must be given together")
        zr = _check_zeta(robot, zeta_r, "zeta_r")
        dzr = _check_zeta(robot, dzeta_r, "dzeta_r")
        V_r = J @ zr
        dV_r = J @ dzr + dJ @ zr
    return ChainMotion(poses, V, J, dJ, V_r, dV_r)


def task_selection(task_dim: int) -> FloatArray:
    """Rows of the world-aligned 6-D grasp velocity kept by a task: 4 → (x, y, z, ω_z), 6 → all."""
    if task_dim == 4:
        S = np.zeros((4, 6))
        S[0, 0] = S[1, 1] = S[2, 2] = S[3, 5] = 1.0
        return S
    if task_dim == 6:
        return np.eye(6)
    raise DimensionError(f"task_dim must be 4 or 6, got {task_dim}")


def grasp_pose(robot: MobileManipulator, q: ArrayLike, task_dim: int = 4) -> FloatArray:
    """Task-space pose of the grasp frame.

    Returns
    -------
    ndarray
        task_dim 4: ``(x, y, z, yaw)``; task_dim 6: ``(x, y, z)`` followed by the 9 entries of
        R_WE row by row (shape (12,)).
    """
    poses = chain_poses(robot, q)
    p, R = poses.p_W[-1], poses.R_W[-1]
    if task_dim == 4:
        return np.array([p[0], p[1], p[2], yaw_of(R)])
    if task_dim == 6:
        return np.concatenate([p, R.reshape(9)])
    raise DimensionError(f"task_dim must be 4 or 6, got {task_dim}")


def _world_rotation(R: FloatArray) -> FloatArray:
    Rbar = np.zeros((6, 6))
    Rbar[:3, :3] = R
    Rbar[3:, 3:] = R
    return Rbar


def task_jacobian(robot: MobileManipulator, q: ArrayLike, task_dim: int = 4) -> FloatArray:
    """Task Jacobian: task velocity (world-aligned, DESIGN §4) = J ζ.

    For the reference robot and the 4-DoF task (rows x, y, z, yaw; columns v, ω, q̇1, q̇2) its
    determinant is ``-d L2 cos q2``.
    """
    poses = chain_poses(robot, q)
    J = _jacobians(robot, poses)
    return np.asarray(task_selection(task_dim) @ _world_rotation(poses.R_W[-1]) @ J[-1])


def task_jacobian_rate(
    robot: MobileManipulator, q: ArrayLike, zeta: ArrayLike, task_dim: int = 4
) -> FloatArray:
    """Time derivative of :func:`task_jacobian` along the motion ζ (analytic).

    The drift term of the task acceleration is ``task_jacobian_rate(...) @ zeta``.
    """
    motion = chain_motion(robot, q, zeta)
    return _task_rate(motion, task_dim)


def _task_rate(motion: ChainMotion, task_dim: int) -> FloatArray:
    R = motion.poses.R_W[-1]
    w = motion.V[-1, 3:]
    Sw = skew(w)
    Rbar = _world_rotation(R)
    dRbar = _world_rotation(R @ Sw)
    return np.asarray(task_selection(task_dim) @ (dRbar @ motion.J[-1] + Rbar @ motion.dJ[-1]))


def task_velocity(
    robot: MobileManipulator, q: ArrayLike, zeta: ArrayLike, task_dim: int = 4
) -> FloatArray:
    """Task velocity of the grasp frame, ``task_jacobian(q) @ zeta``."""
    zv = _check_zeta(robot, zeta, "zeta")
    return task_jacobian(robot, q, task_dim) @ zv
