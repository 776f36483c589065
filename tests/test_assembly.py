"""Tests of comanip.robots.assembly: closed-chain assembly by inverse kinematics.

Targets come from forward kinematics of known configurations (round trips) or from the
reference scenario of DESIGN §6, whose configuration is written out here by hand. Every solution
is checked by forward kinematics against the payload's grasp poses.
"""

from __future__ import annotations

import numpy as np
import pytest

from comanip.errors import ConfigError, DimensionError
from comanip.payload import (
    Grasp,
    Payload,
    brahmi2013_payload,
    circular_grasps,
    grasp_map,
    grasp_poses,
)
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    assemble,
    assemble_robot,
    grasp_pose,
    li_ge_wang_2008,
    pose_residual,
    task_jacobian,
)
from comanip.spatial import axis_angle, rot_y, rot_z

X_O_BRAHMI = np.array([1.0, 1.1, 1.0, 0.0])
Q_BRAHMI = (
    np.array([-0.5, 0.1, np.pi / 2, -np.pi / 2, 0.0]),
    np.array([2.5, 0.1, np.pi / 2, np.pi / 2, 0.0]),
)
METHODS = ("auto", "newton")


def _inertia() -> RigidBodyInertia:
    return RigidBodyInertia(1.0, np.array([0.1, 0.0, 0.05]), np.diag([0.2, 0.3, 0.4]))


def _platform() -> DifferentialDrivePlatform:
    return DifferentialDrivePlatform(0.3, 0.4, RigidBodyInertia(5.0, np.array([0.6, 0.0, 0.1])))


def yaw_pitch_pitch_robot(name: str = "ypp") -> MobileManipulator:
    """Redundant for the 4-DoF task: 5 unknowns (x, y, 3 joints) for 4 equations."""
    joints = (
        Joint("yaw", JointType.REVOLUTE, np.array([0.0, 0.0, 1.0])),
        Joint(
            "pitch1",
            JointType.REVOLUTE,
            np.array([0.0, 1.0, 0.0]),
            Transform.from_translation([0.1, 0.0, 0.6]),
        ),
        Joint(
            "pitch2",
            JointType.REVOLUTE,
            np.array([0.0, 1.0, 0.0]),
            Transform(rot_y(0.1), np.array([0.7, 0.0, 0.05])),
        ),
    )
    return MobileManipulator(
        name,
        _platform(),
        Arm(
            joints,
            tuple(Link(f"l{k}", _inertia()) for k in range(3)),
            Transform.from_translation([0.5, 0.0, 0.0]),
        ),
        mount=Transform(rot_z(0.3), np.array([0.4, 0.1, 0.3])),
    )


def six_dof_robot(name: str = "six") -> MobileManipulator:
    """4 joints (revolute, prismatic, skewed revolute, revolute): square for the 6-DoF task."""
    skewed = np.array([0.3, -0.4, 0.866])
    skewed /= np.linalg.norm(skewed)
    joints = (
        Joint("r1", JointType.REVOLUTE, np.array([0.0, 0.0, 1.0])),
        Joint(
            "p2",
            JointType.PRISMATIC,
            np.array([0.0, 0.0, 1.0]),
            Transform.from_translation([0.1, 0.0, 0.5]),
        ),
        Joint(
            "r3",
            JointType.REVOLUTE,
            skewed,
            Transform(axis_angle([0.0, 1.0, 1.0], -0.4), np.array([0.4, 0.1, 0.0])),
        ),
        Joint(
            "r4",
            JointType.REVOLUTE,
            np.array([1.0, 0.0, 0.0]),
            Transform(axis_angle([1.0, 0.0, 1.0], 0.5), np.array([0.3, 0.0, 0.1])),
        ),
    )
    return MobileManipulator(
        name,
        _platform(),
        Arm(
            joints,
            tuple(Link(f"l{k}", _inertia()) for k in range(4)),
            Transform(axis_angle([1.0, -1.0, 2.0], 0.7), np.array([0.3, 0.2, 0.1])),
        ),
        mount=Transform(rot_z(-0.5), np.array([0.5, 0.1, 0.2])),
    )


def mirrored_preset(name: str = "mirrored") -> MobileManipulator:
    """The preset with joint 2 about +y (positive q2 LOWERS the tip): not the preset geometry,
    so "auto" must fall back to Newton."""
    base = li_ge_wang_2008(name)
    j1, j2 = base.arm.joints
    j2m = Joint(j2.name, j2.kind, np.array([0.0, 1.0, 0.0]), j2.origin)
    arm = Arm((j1, j2m), base.arm.links, base.arm.tip)
    return MobileManipulator(name, base.platform, arm, base.mount)


def max_residual(robot: MobileManipulator, q: np.ndarray, target: np.ndarray) -> float:
    return float(np.max(np.abs(pose_residual(robot, q, target))))


def well_conditioned_q(rng: np.random.Generator, robot: MobileManipulator, k: int) -> np.ndarray:
    """A random configuration whose task Jacobian is far from singular."""
    while True:
        q = rng.uniform(-2.5, 2.5, size=robot.nq)
        for j, joint in enumerate(robot.arm.joints):
            if joint.prismatic:
                q[3 + j] = rng.uniform(-0.5, 0.5)
        if np.linalg.svd(task_jacobian(robot, q, k), compute_uv=False)[k - 1] > 0.05:
            return q


# --------------------------------------------------------------------------------------------
# The reference scenario (acceptance 4)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", [*METHODS, "closed_form"])
def test_assembly_reproduces_design_section_6(method: str) -> None:
    robots = (li_ge_wang_2008("robot1"), li_ge_wang_2008("robot2"))
    payload = brahmi2013_payload()
    qs = assemble(robots, payload, X_O_BRAHMI, (np.pi / 2, np.pi / 2), method=method)  # type: ignore[arg-type]
    assert len(qs) == 2
    for q, q_ref, robot, target in zip(
        qs, Q_BRAHMI, robots, grasp_poses(payload, X_O_BRAHMI), strict=True
    ):
        assert q.shape == (5,)
        np.testing.assert_allclose(q, q_ref, rtol=0.0, atol=1e-9)
        assert max_residual(robot, q, target) < 1e-12


def test_object_out_of_reach_names_the_robot_residual_and_reason() -> None:
    """An object 5 m above the floor: the grasp height is 3 m beyond the arm's reach."""
    robots = (li_ge_wang_2008("robot1"), li_ge_wang_2008("robot2"))
    X_o = np.array([1.0, 1.1, 5.0, 0.0])
    with pytest.raises(ConfigError) as info:
        assemble(robots, brahmi2013_payload(), X_o, (np.pi / 2, np.pi / 2))
    msg = str(info.value)
    assert "robot 0 ('robot1')" in msg
    assert "grasp height out of reach" in msg
    assert "3 m (height residual)" in msg
    with pytest.raises(ConfigError) as info:
        assemble(robots, brahmi2013_payload(), X_o, (np.pi / 2, np.pi / 2), method="newton")
    msg = str(info.value)
    assert "robot 0 ('robot1')" in msg
    assert "out of reach" in msg
    # refused before the search: the arm reaches 2 m from its first joint at the floor, so the
    # closest the tip gets is 3 m below the target
    assert "beyond the arm's reach of 2 m" in msg
    assert "closer than 3 m to it (height residual)" in msg
    # Only the second robot out of reach: the message names it, not the first.
    payload = Payload(
        brahmi2013_payload().inertia,
        (Grasp.at([-0.5, 0.0, 0.0]), Grasp.at([0.5, 0.0, 4.0], np.pi)),
    )
    with pytest.raises(ConfigError, match=r"robot 1 \('robot2'\).*grasp height out of reach"):
        assemble(robots, payload, X_O_BRAHMI, (np.pi / 2, np.pi / 2))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("z", [2.0, 0.0])  # h + L1 ± L2: arm straight up / straight down
def test_singular_target_raises(method: str, z: float) -> None:
    robots = (li_ge_wang_2008("robot1"), li_ge_wang_2008("robot2"))
    X_o = np.array([1.0, 1.1, z, 0.0])
    with pytest.raises(ConfigError, match=r"robot 0 \('robot1'\): cannot assemble: singular") as e:
        assemble(robots, brahmi2013_payload(), X_o, (np.pi / 2, np.pi / 2), method=method)  # type: ignore[arg-type]
    assert "residual" in str(e.value)


def test_nearly_stretched_target_is_accepted_by_both_methods() -> None:
    robot = li_ge_wang_2008("robot1")
    target = np.array([0.3, -0.2, 1.999, 0.4])
    q_cf = assemble_robot(robot, target, 0.1, method="closed_form")
    q_nt = assemble_robot(robot, target, 0.1, method="newton")
    np.testing.assert_allclose(q_nt, q_cf, atol=1e-9)
    assert max_residual(robot, q_cf, target) < 1e-12


# --------------------------------------------------------------------------------------------
# Round trips: targets from forward kinematics
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["closed_form", "newton"])
def test_preset_round_trip(method: str) -> None:
    """Random preset dimensions and configurations in the branch cos q2 > 0: the solver returns
    the configuration that produced the target (the 4-DoF problem is square: unique there)."""
    rng = np.random.default_rng(40)
    for _ in range(50):
        d, h, L1, L2 = rng.uniform(0.3, 1.5, size=4)
        robot = li_ge_wang_2008(d=d, h=h, link_lengths=(L1, L2))
        q = np.array([*rng.uniform(-3.0, 3.0, size=4), rng.uniform(-1.4, 1.4)])
        q[3] = np.arctan2(np.sin(q[3]), np.cos(q[3]))
        q_sol = assemble_robot(robot, grasp_pose(robot, q, 4), q[2], method=method)  # type: ignore[arg-type]
        np.testing.assert_allclose(q_sol, q, rtol=0.0, atol=1e-9)


def test_redundant_arm_4d() -> None:
    robot = yaw_pitch_pitch_robot()
    rng = np.random.default_rng(41)
    for _ in range(20):
        q = well_conditioned_q(rng, robot, 4)
        target = grasp_pose(robot, q, 4)
        q_sol = assemble_robot(robot, target, q[2], 3)
        assert q_sol[2] == q[2]  # the heading is kept
        assert max_residual(robot, q_sol, target) <= 1e-10
        assert np.all(np.abs(q_sol[3:]) <= np.pi)  # revolute angles wrapped


def test_six_dof_arm_6d() -> None:
    robot = six_dof_robot()
    rng = np.random.default_rng(42)
    for _ in range(20):
        q = well_conditioned_q(rng, robot, 6)
        target = grasp_pose(robot, q, 6)
        q_sol = assemble_robot(robot, target, q[2])
        assert q_sol[2] == q[2]
        assert max_residual(robot, q_sol, target) <= 1e-10


def test_auto_uses_newton_for_a_non_preset_geometry() -> None:
    robot = mirrored_preset()
    q = np.array([0.2, -0.3, 0.5, 0.7, -0.4])  # -0.4 about +y raises the tip by L2 sin 0.4
    target = grasp_pose(robot, q, 4)
    assert target[2] == pytest.approx(1.0 + np.sin(0.4))
    with pytest.raises(ConfigError, match="method 'closed_form' needs the geometry"):
        assemble_robot(robot, target, q[2], method="closed_form")
    np.testing.assert_allclose(assemble_robot(robot, target, q[2]), q, atol=1e-9)


def test_preset_with_custom_dimensions_uses_the_closed_form() -> None:
    robot = li_ge_wang_2008(d=0.7, h=0.2, link_lengths=(0.9, 1.3))
    target = np.array([0.4, 0.5, 1.5, -2.0])
    q = assemble_robot(robot, target, 1.0)
    np.testing.assert_array_equal(q, assemble_robot(robot, target, 1.0, method="closed_form"))
    assert max_residual(robot, q, target) < 1e-12


# --------------------------------------------------------------------------------------------
# N robots (acceptance 5)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("N", [3, 5])
def test_robots_around_a_payload(N: int) -> None:
    robots = tuple(li_ge_wang_2008(f"robot{i + 1}") for i in range(N))
    payload = Payload(
        RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(N, 0.5, phase=np.pi)
    )
    X_o = np.array([1.0, 1.1, 1.2, 0.3])
    # Each platform faces the object sideways (heading = grasp yaw + π/2 in the world).
    headings = [X_o[3] + g.yaw + np.pi / 2 for g in payload.grasps]
    qs = assemble(robots, payload, X_o, headings)
    assert len(qs) == N
    assert grasp_map(payload, X_o).shape == (4, 4 * N)
    targets = grasp_poses(payload, X_o)
    for robot, q, target, heading in zip(robots, qs, targets, headings, strict=True):
        assert q[2] == heading
        assert max_residual(robot, q, target) < 1e-10
        assert abs(np.linalg.det(task_jacobian(robot, q, 4))) > 0.1
    # The same with Newton: the same configurations.
    for q, q_nt in zip(qs, assemble(robots, payload, X_o, headings, method="newton"), strict=True):
        np.testing.assert_allclose(q_nt, q, atol=1e-9)


def test_three_six_dof_robots_with_a_6d_payload() -> None:
    """6-DoF task: grasps defined from reachable robot poses, then the object placed and the
    chain reassembled."""
    rng = np.random.default_rng(43)
    robots = tuple(six_dof_robot(f"six{i}") for i in range(3))
    R_WO = axis_angle([0.2, -0.1, 1.0], 0.4)
    p_WO = np.array([1.0, 2.0, 0.8])
    X_o = np.concatenate([p_WO, R_WO.reshape(9)])
    grasps = []
    for robot in robots:
        g = grasp_pose(robot, well_conditioned_q(rng, robot, 6), 6)
        R_WG = g[3:].reshape(3, 3)
        grasps.append(Grasp(R_WO.T @ (g[:3] - p_WO), R_WO.T @ R_WG))
    payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), tuple(grasps), task_dim=6)
    headings = [0.3, -1.0, 2.0]
    # The grasps came from robots at other headings: at these, the chain must still close.
    qs = assemble(robots, payload, X_o, headings)
    assert grasp_map(payload, X_o).shape == (6, 18)
    for robot, q, target in zip(robots, qs, grasp_poses(payload, X_o), strict=True):
        assert max_residual(robot, q, target) <= 1e-10


# --------------------------------------------------------------------------------------------
# Arguments
# --------------------------------------------------------------------------------------------


def test_argument_errors() -> None:
    robot = li_ge_wang_2008("robot1")
    payload = brahmi2013_payload()
    with pytest.raises(ConfigError, match=r"robots \(1\), payload grasps \(2\) and headings \(2\)"):
        assemble((robot,), payload, X_O_BRAHMI, (0.0, 0.0))
    with pytest.raises(ConfigError, match=r"headings \(3\)"):
        assemble((robot, robot), payload, X_O_BRAHMI, (0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"robot 0 \('robot1'\).*too few degrees of freedom"):
        assemble_robot(robot, np.concatenate([np.zeros(3), np.eye(3).ravel()]), 0.0)
    with pytest.raises(DimensionError, match=r"grasp_pose must have shape \(4,\).*got \(5,\)"):
        assemble_robot(robot, np.zeros(5), 0.0)
    with pytest.raises(ConfigError, match=r"robot 2 \('robot1'\): heading must be finite"):
        assemble_robot(robot, [0.0, 0.0, 1.0, 0.0], np.nan, 2)
    with pytest.raises(ConfigError, match="grasp_pose must be finite"):
        assemble_robot(robot, [0.0, np.inf, 1.0, 0.0], 0.0)
    with pytest.raises(ConfigError, match="method must be 'auto', 'closed_form' or 'newton'"):
        assemble_robot(robot, [0.0, 0.0, 1.0, 0.0], 0.0, method="lm")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="tol must be > 0"):
        assemble_robot(robot, [0.0, 0.0, 1.0, 0.0], 0.0, tol=0.0)
    with pytest.raises(DimensionError, match=r"q_arm0 must have shape \(2,\)"):
        assemble_robot(robot, [0.0, 0.0, 1.0, 0.0], 0.0, method="newton", q_arm0=[0.0])
    with pytest.raises(ConfigError, match=r"robot 'robot1'"):
        assemble_robot(robot, [0.0, 0.0, 9.0, 0.0], 0.0, None)


def test_pose_residual_format() -> None:
    robot = li_ge_wang_2008()
    q = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    g4 = grasp_pose(robot, q, 4)
    np.testing.assert_array_equal(pose_residual(robot, q, g4), np.zeros(4))
    # The yaw residual is wrapped: a target yaw 2π away is the same yaw.
    assert (
        np.max(np.abs(pose_residual(robot, q, g4 + np.array([0.0, 0.0, 0.0, 2 * np.pi])))) < 1e-15
    )
    off = pose_residual(robot, q, g4 + np.array([0.1, -0.2, 0.3, 0.4]))
    np.testing.assert_allclose(off, [-0.1, 0.2, -0.3, -0.4], atol=1e-15)
    g6 = grasp_pose(robot, q, 6)
    assert pose_residual(robot, q, g6).shape == (12,)
    np.testing.assert_array_equal(pose_residual(robot, q, g6), np.zeros(12))
