"""Tests of comanip.robots.kinematics (DESIGN §1, §3, §4).

Everything is compared with something computed independently of the forward recursion:

* central finite differences of poses along a reduced velocity ζ, with the nonholonomic map
  ``q̇ = (v cos θ, v sin θ, ω, q̇_arm)`` written out here;
* a Pinocchio model of the same robot built in this file (PX, PY, RZ joints for the platform;
  unaligned revolute/prismatic joints for the arm);
* the closed-form grasp position and Jacobian determinant of DESIGN §3.

Robots: the preset li_ge_wang_2008; a 3-joint yaw-pitch-pitch arm (its grasp frame never rolls
about its x axis, so the 4-DoF yaw rate is ω_z); and a general 3-joint arm with a prismatic
joint, a skewed revolute axis and rotated origins, mount and tip (6-DoF task only).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from comanip.errors import DimensionError
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    body_jacobians,
    chain_motion,
    chain_poses,
    grasp_pose,
    li_ge_wang_2008,
    task_jacobian,
    task_jacobian_rate,
    task_selection,
    task_velocity,
)
from comanip.spatial import axis_angle, rot_y, rot_z, unskew

N_CONFIGS = 60
H = 1e-5  # central-difference step: truncation ~H² ~ 1e-10, rounding ~1e-16/H ~ 1e-11
FD_TOL = 1e-8


# --------------------------------------------------------------------------------------------
# Robots and helpers
# --------------------------------------------------------------------------------------------


def _inertia() -> RigidBodyInertia:
    return RigidBodyInertia(1.3, np.array([0.1, -0.05, 0.2]), np.diag([0.3, 0.4, 0.5]))


def _platform() -> DifferentialDrivePlatform:
    return DifferentialDrivePlatform(0.3, 0.4, RigidBodyInertia(5.0, np.array([0.6, 0.0, 0.1])))


def yaw_pitch_pitch_robot() -> MobileManipulator:
    """3 revolute joints: vertical, then two parallel horizontal axes. Origins, mount and tip
    rotate only about the vertical (before joint 2) or the pitch axis (after), so the grasp
    frame is always R_z(ψ) R_y(φ): no roll about its x axis."""
    joints = (
        Joint("yaw", JointType.REVOLUTE, np.array([0.0, 0.0, 1.0])),
        Joint(
            "pitch1",
            JointType.REVOLUTE,
            np.array([0.0, 1.0, 0.0]),
            Transform(rot_z(0.2), np.array([0.1, 0.05, 0.6])),
        ),
        Joint(
            "pitch2",
            JointType.REVOLUTE,
            np.array([0.0, 1.0, 0.0]),
            Transform(rot_y(0.1), np.array([0.7, 0.0, 0.05])),
        ),
    )
    links = tuple(Link(f"l{k}", _inertia()) for k in range(3))
    return MobileManipulator(
        "ypp",
        _platform(),
        Arm(joints, links, tip=Transform(rot_y(-0.2), np.array([0.5, 0.02, -0.03]))),
        mount=Transform(rot_z(0.3), np.array([0.4, 0.1, 0.3])),
    )


def general_robot() -> MobileManipulator:
    """Revolute (tilted), prismatic (along a rotated axis), revolute (skewed axis)."""
    skewed = np.array([0.3, -0.4, 0.866])
    skewed /= np.linalg.norm(skewed)
    slide = np.array([0.6, 0.0, 0.8])
    joints = (
        Joint(
            "r1",
            JointType.REVOLUTE,
            np.array([0.0, 0.0, 1.0]),
            Transform(axis_angle([1.0, 0.2, 0.0], 0.15), np.array([0.0, 0.0, 0.1])),
        ),
        Joint(
            "p2",
            JointType.PRISMATIC,
            slide,
            Transform(axis_angle([1.0, 1.0, 0.0], 0.3), np.array([0.1, 0.0, 0.5])),
        ),
        Joint(
            "r3",
            JointType.REVOLUTE,
            skewed,
            Transform(axis_angle([0.0, 1.0, 1.0], -0.4), np.array([0.4, 0.1, 0.0])),
        ),
    )
    links = tuple(Link(f"l{k}", _inertia()) for k in range(3))
    return MobileManipulator(
        "general",
        _platform(),
        Arm(
            joints,
            links,
            tip=Transform(axis_angle([1.0, -1.0, 2.0], 0.7), np.array([0.3, 0.2, 0.1])),
        ),
        mount=Transform(axis_angle([0.2, 0.1, 1.0], -0.5), np.array([0.5, 0.1, 0.2])),
    )


PRESET = li_ge_wang_2008()
YPP = yaw_pitch_pitch_robot()
GENERAL = general_robot()
ROBOTS_4D = {"preset": PRESET, "yaw_pitch_pitch": YPP}
ROBOTS_6D = {"preset": PRESET, "yaw_pitch_pitch": YPP, "general": GENERAL}
ALL_ROBOTS = ROBOTS_6D


def random_q(rng: np.random.Generator, robot: MobileManipulator) -> np.ndarray:
    """A general configuration: away from 0, π/2 in every coordinate."""
    q = rng.uniform(-2.5, 2.5, size=robot.nq)
    for j, joint in enumerate(robot.arm.joints):
        if joint.prismatic:
            q[3 + j] = rng.uniform(-0.6, 0.6)
    return q


def q_dot(q: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Configuration rate of a reduced velocity: (v cos θ, v sin θ, ω, q̇_arm)."""
    theta = q[2]
    return np.concatenate([[zeta[0] * np.cos(theta), zeta[0] * np.sin(theta), zeta[1]], zeta[2:]])


def central(f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    return np.asarray((f(q + H * qd) - f(q - H * qd)) / (2.0 * H))


def fd_task_velocity(
    robot: MobileManipulator, q: np.ndarray, zeta: np.ndarray, k: int
) -> np.ndarray:
    """Task velocity by central differences of the grasp pose (DESIGN §4 / lead's notes)."""
    qd = q_dot(q, zeta)
    qp, qm = q + H * qd, q - H * qd
    Pp, Pm = chain_poses(robot, qp), chain_poses(robot, qm)
    v = (Pp.p_W[-1] - Pm.p_W[-1]) / (2.0 * H)
    if k == 4:
        gp, gm = grasp_pose(robot, qp, 4), grasp_pose(robot, qm, 4)
        dyaw = np.arctan2(np.sin(gp[3] - gm[3]), np.cos(gp[3] - gm[3])) / (2.0 * H)
        return np.array([*v, dyaw])
    R = chain_poses(robot, q).R_W[-1]
    Rd = (Pp.R_W[-1] - Pm.R_W[-1]) / (2.0 * H)
    return np.concatenate([v, unskew(Rd @ R.T)])  # world angular velocity


def fd_jacobian(robot: MobileManipulator, q: np.ndarray, k: int) -> np.ndarray:
    return np.column_stack([fd_task_velocity(robot, q, e, k) for e in np.eye(robot.n_dof)])


# --------------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------------


def test_preset_grasp_pose_matches_design_formula() -> None:
    """p_E and ψ_E of DESIGN §3 for random configurations and random preset dimensions."""
    rng = np.random.default_rng(10)
    for _ in range(N_CONFIGS):
        d, h, L1, L2 = rng.uniform(0.3, 1.5, size=4)
        robot = li_ge_wang_2008(d=d, h=h, link_lengths=(L1, L2))
        x, y, th, q1, q2 = rng.uniform(-3.0, 3.0, size=5)
        q2 = rng.uniform(-1.5, 1.5)  # cos q2 > 0: the x axis of E points along θ + q1
        p = chain_poses(robot, [x, y, th, q1, q2]).p_W[-1]
        expected = np.array(
            [
                x + d * np.cos(th) + L2 * np.cos(q2) * np.cos(th + q1),
                y + d * np.sin(th) + L2 * np.cos(q2) * np.sin(th + q1),
                h + L1 + L2 * np.sin(q2),
            ]
        )
        np.testing.assert_allclose(p, expected, atol=1e-13)
        g = grasp_pose(robot, [x, y, th, q1, q2], 4)
        np.testing.assert_allclose(g[:3], expected, atol=1e-13)
        assert np.cos(g[3] - (th + q1)) == pytest.approx(1.0, abs=1e-12)


def test_platform_frame_is_planar_pose() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = random_q(rng, GENERAL)
        P = chain_poses(GENERAL, q)
        np.testing.assert_allclose(P.p_W[0], [q[0], q[1], 0.0], atol=1e-15)
        np.testing.assert_allclose(P.R_W[0], rot_z(q[2]), atol=1e-15)


def test_grasp_pose_6d_format() -> None:
    rng = np.random.default_rng(12)
    q = random_q(rng, GENERAL)
    P = chain_poses(GENERAL, q)
    g = grasp_pose(GENERAL, q, 6)
    assert g.shape == (12,)
    np.testing.assert_array_equal(g[:3], P.p_W[-1])
    np.testing.assert_array_equal(g[3:].reshape(3, 3), P.R_W[-1])
    with pytest.raises(DimensionError, match="task_dim must be 4 or 6, got 5"):
        grasp_pose(GENERAL, q, 5)


# --------------------------------------------------------------------------------------------
# Independent model: Pinocchio
# --------------------------------------------------------------------------------------------


def pinocchio_model(robot: MobileManipulator) -> tuple[pin.Model, list[int], int]:
    """The same kinematic tree in Pinocchio: world -> PX -> PY -> RZ (= P) -> arm joints."""
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "x")
    jid = model.addJoint(jid, pin.JointModelPY(), pin.SE3.Identity(), "y")
    jid = model.addJoint(jid, pin.JointModelRZ(), pin.SE3.Identity(), "heading")
    ids = [jid]
    for j, joint in enumerate(robot.arm.joints):
        R0, p0 = joint.origin.R, joint.origin.p
        if j == 0:
            R0, p0 = robot.mount.R @ R0, robot.mount.p + robot.mount.R @ p0
        jm = (
            pin.JointModelPrismaticUnaligned(joint.axis)
            if joint.prismatic
            else pin.JointModelRevoluteUnaligned(joint.axis)
        )
        jid = model.addJoint(jid, jm, pin.SE3(R0, p0), joint.name)
        ids.append(jid)
    fid = model.addFrame(
        pin.Frame("grasp", jid, pin.SE3(robot.arm.tip.R, robot.arm.tip.p), pin.FrameType.OP_FRAME)
    )
    return model, ids, fid


@pytest.mark.parametrize("name", list(ALL_ROBOTS))
def test_poses_and_body_jacobians_match_pinocchio(name: str) -> None:
    robot = ALL_ROBOTS[name]
    model, ids, fid = pinocchio_model(robot)
    data = model.createData()
    rng = np.random.default_rng(13)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        th = q[2]
        # ζ -> Pinocchio's q̇ = (ẋ, ẏ, θ̇, q̇_arm): the nonholonomic selection S(θ).
        S = np.zeros((robot.nq, robot.n_dof))
        S[0, 0], S[1, 0], S[2, 1] = np.cos(th), np.sin(th), 1.0
        S[3:, 2:] = np.eye(robot.n_joints)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        P = chain_poses(robot, q)
        J = body_jacobians(robot, q)
        for k, jid in enumerate(ids):
            np.testing.assert_allclose(P.R_W[k], data.oMi[jid].rotation, atol=1e-13)
            np.testing.assert_allclose(P.p_W[k], data.oMi[jid].translation, atol=1e-13)
            J_pin = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL) @ S
            np.testing.assert_allclose(J[k], J_pin, atol=1e-12)
        np.testing.assert_allclose(P.R_W[-1], data.oMf[fid].rotation, atol=1e-13)
        np.testing.assert_allclose(P.p_W[-1], data.oMf[fid].translation, atol=1e-13)
        J_pin = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL) @ S
        np.testing.assert_allclose(J[-1], J_pin, atol=1e-12)
        # The 6-D task Jacobian is the LOCAL_WORLD_ALIGNED frame Jacobian.
        J_lwa = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED) @ S
        np.testing.assert_allclose(task_jacobian(robot, q, 6), J_lwa, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Body velocities (forward recursion) against finite differences of body poses
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(ALL_ROBOTS))
def test_body_velocities_equal_finite_differences_of_poses(name: str) -> None:
    robot = ALL_ROBOTS[name]
    rng = np.random.default_rng(14)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        zeta = rng.normal(size=robot.n_dof)
        m = chain_motion(robot, q, zeta)
        qd = q_dot(q, zeta)
        Pp, Pm = chain_poses(robot, q + H * qd), chain_poses(robot, q - H * qd)
        P = m.poses
        for k in range(robot.n_joints + 2):
            p_dot = (Pp.p_W[k] - Pm.p_W[k]) / (2.0 * H)
            R_dot = (Pp.R_W[k] - Pm.R_W[k]) / (2.0 * H)
            V_fd = np.concatenate([P.R_W[k].T @ p_dot, unskew(P.R_W[k].T @ R_dot)])
            np.testing.assert_allclose(m.V[k], V_fd, atol=FD_TOL)
        # No side slip, planar platform (DESIGN §3).
        np.testing.assert_allclose(m.V[0], [zeta[0], 0, 0, 0, 0, zeta[1]], atol=1e-15)
        np.testing.assert_allclose(m.J, body_jacobians(robot, q), atol=1e-15)


# --------------------------------------------------------------------------------------------
# Task Jacobians (acceptance 1)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(ROBOTS_4D))
def test_task_jacobian_4d_equals_finite_differences(name: str) -> None:
    robot = ROBOTS_4D[name]
    rng = np.random.default_rng(15)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        J = task_jacobian(robot, q, 4)
        assert J.shape == (4, robot.n_dof)
        np.testing.assert_allclose(J, fd_jacobian(robot, q, 4), atol=FD_TOL)


@pytest.mark.parametrize("name", list(ROBOTS_6D))
def test_task_jacobian_6d_equals_finite_differences(name: str) -> None:
    robot = ROBOTS_6D[name]
    rng = np.random.default_rng(16)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        J = task_jacobian(robot, q, 6)
        assert J.shape == (6, robot.n_dof)
        np.testing.assert_allclose(J, fd_jacobian(robot, q, 6), atol=FD_TOL)


def test_4d_yaw_rate_is_not_omega_z_when_the_grasp_frame_rolls() -> None:
    """Why the 4-DoF test uses a yaw-pitch-pitch arm: with roll about E's x axis (general arm),
    the rate of yaw_of(R) differs from ω_z, and the finite-difference check detects it."""
    rng = np.random.default_rng(17)
    worst = 0.0
    for _ in range(20):
        q = random_q(rng, GENERAL)
        diff = task_jacobian(GENERAL, q, 4)[3] - fd_jacobian(GENERAL, q, 4)[3]
        worst = max(worst, float(np.max(np.abs(diff))))
    assert worst > 1e-2


def test_task_selection_and_velocity() -> None:
    S4 = task_selection(4)
    np.testing.assert_array_equal(S4 @ np.arange(6.0), [0.0, 1.0, 2.0, 5.0])
    np.testing.assert_array_equal(task_selection(6), np.eye(6))
    with pytest.raises(DimensionError, match="task_dim must be 4 or 6, got 3"):
        task_selection(3)
    rng = np.random.default_rng(18)
    q = random_q(rng, YPP)
    zeta = rng.normal(size=YPP.n_dof)
    for k in (4, 6):
        np.testing.assert_allclose(
            task_velocity(YPP, q, zeta, k), task_jacobian(YPP, q, k) @ zeta, atol=1e-15
        )
    np.testing.assert_allclose(task_jacobian(YPP, q, 4), S4 @ task_jacobian(YPP, q, 6))


def test_preset_task_jacobian_determinant() -> None:
    """det J = -d L2 cos q2 (rows x, y, z, yaw; columns v, ω, q̇1, q̇2), DESIGN §3."""
    rng = np.random.default_rng(19)
    for _ in range(N_CONFIGS):
        d, h, L1, L2 = rng.uniform(0.2, 1.8, size=4)
        robot = li_ge_wang_2008(d=d, h=h, link_lengths=(L1, L2))
        q = rng.uniform(-3.0, 3.0, size=5)
        det = np.linalg.det(task_jacobian(robot, q, 4))
        assert det == pytest.approx(-d * L2 * np.cos(q[4]), abs=1e-12)
    # The default preset: det = -cos q2, singular at q2 = ±π/2 only.
    assert np.linalg.det(task_jacobian(PRESET, [0.3, -0.2, 0.7, 0.4, 0.0], 4)) == pytest.approx(
        -1.0
    )
    assert abs(np.linalg.det(task_jacobian(PRESET, [0.3, -0.2, 0.7, 0.4, np.pi / 2], 4))) < 1e-15


# --------------------------------------------------------------------------------------------
# Drift terms dJ ζ and required accelerations (acceptance 2)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "k"), [(n, 4) for n in ROBOTS_4D] + [(n, 6) for n in ROBOTS_6D])
def test_task_jacobian_rate_equals_finite_differences(name: str, k: int) -> None:
    robot = ROBOTS_6D[name]
    rng = np.random.default_rng(20)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        zeta = rng.normal(size=robot.n_dof)
        dJ = task_jacobian_rate(robot, q, zeta, k)
        dJ_fd = central(lambda x: task_jacobian(robot, x, k), q, q_dot(q, zeta))
        np.testing.assert_allclose(dJ, dJ_fd, atol=FD_TOL)
        np.testing.assert_allclose(dJ @ zeta, dJ_fd @ zeta, atol=FD_TOL)


@pytest.mark.parametrize("name", list(ALL_ROBOTS))
def test_body_jacobian_rates_equal_finite_differences(name: str) -> None:
    robot = ALL_ROBOTS[name]
    rng = np.random.default_rng(21)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        zeta = rng.normal(size=robot.n_dof)
        dJ = chain_motion(robot, q, zeta).dJ
        dJ_fd = central(lambda x: body_jacobians(robot, x), q, q_dot(q, zeta))
        np.testing.assert_allclose(dJ, dJ_fd, atol=FD_TOL)


@pytest.mark.parametrize("name", list(ALL_ROBOTS))
def test_required_accelerations_are_consistent(name: str) -> None:
    """dV_r = J dζ_r + dJ ζ_r equals the derivative of V_r(t) = J(q(t)) ζ_r(t) along the
    measured motion q̇(ζ): with ζ_r = ζ it is the body acceleration of a motion with ζ̇ = a."""
    robot = ALL_ROBOTS[name]
    rng = np.random.default_rng(22)
    for _ in range(N_CONFIGS):
        q = random_q(rng, robot)
        zeta, a = rng.normal(size=(2, robot.n_dof))
        zeta_r, dzeta_r = rng.normal(size=(2, robot.n_dof))
        qd = q_dot(q, zeta)
        for zr, dzr in ((zeta, a), (zeta_r, dzeta_r)):
            m = chain_motion(robot, q, zeta, zr, dzr)
            Jp, Jm = body_jacobians(robot, q + H * qd), body_jacobians(robot, q - H * qd)
            dV_fd = (Jp @ (zr + H * dzr) - Jm @ (zr - H * dzr)) / (2.0 * H)
            assert m.V_r is not None and m.dV_r is not None
            np.testing.assert_allclose(m.V_r, m.J @ zr, atol=1e-15)
            np.testing.assert_allclose(m.dV_r, dV_fd, atol=FD_TOL)


def test_grasp_acceleration_from_drift_matches_second_difference() -> None:
    """Along an actual trajectory (ζ(t) = ζ0 + a t, q integrated with the nonholonomic map), the
    grasp position's acceleration equals J a + dJ ζ (linear rows of the 6-D task)."""
    rng = np.random.default_rng(23)
    robot = PRESET
    q0 = random_q(rng, robot)
    zeta0, a = rng.normal(size=(2, robot.n_dof))

    def trajectory_q(t: float, steps: int = 400) -> np.ndarray:
        # RK4 of q̇ = q_dot(q, ζ0 + a s) from 0 to t; error ~ (t/steps)^4, far below the test's.
        q, dt = q0.copy(), t / steps
        for i in range(steps):
            s = i * dt
            k1 = q_dot(q, zeta0 + a * s)
            k2 = q_dot(q + 0.5 * dt * k1, zeta0 + a * (s + 0.5 * dt))
            k3 = q_dot(q + 0.5 * dt * k2, zeta0 + a * (s + 0.5 * dt))
            k4 = q_dot(q + dt * k3, zeta0 + a * (s + dt))
            q = q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return q

    h = 1e-3
    p = [chain_poses(robot, trajectory_q(t)).p_W[-1] for t in (-h, 0.0, h)]
    acc_fd = (p[2] - 2.0 * p[1] + p[0]) / h**2
    acc = task_jacobian(robot, q0, 6) @ a + task_jacobian_rate(robot, q0, zeta0, 6) @ zeta0
    np.testing.assert_allclose(acc[:3], acc_fd, atol=1e-5)


# --------------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------------


def test_shape_errors_name_the_robot_and_argument() -> None:
    with pytest.raises(DimensionError, match=r"q for robot 'ypp' must have shape \(6,\)"):
        chain_poses(YPP, np.zeros(5))
    with pytest.raises(DimensionError, match=r"zeta for robot 'ypp' must have shape \(5,\)"):
        chain_motion(YPP, np.zeros(6), np.zeros(4))
    with pytest.raises(DimensionError, match="zeta_r and dzeta_r must be given together"):
        chain_motion(YPP, np.zeros(6), np.zeros(5), zeta_r=np.zeros(5))
    with pytest.raises(DimensionError, match=r"dzeta_r for robot 'ypp'"):
        chain_motion(YPP, np.zeros(6), np.zeros(5), np.zeros(5), np.zeros(3))
