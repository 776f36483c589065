"""Tests of the robot descriptions (comanip.robots.description) and the preset (DESIGN §3).

Validation: every invalid field raises ModelError whose message names the field. The preset is
checked value by value against DESIGN §3, and every choice (*) is shown to be a parameter.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comanip.errors import ModelError
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import (
    PRESETS,
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    chain_poses,
    li_ge_wang_2008,
)
from comanip.spatial import axis_angle, rot_z


def unit_inertia() -> RigidBodyInertia:
    return RigidBodyInertia(1.0, np.zeros(3), np.eye(3))


def revolute(name: str, axis: list[float], origin: Transform | None = None) -> Joint:
    return Joint(name, JointType.REVOLUTE, np.array(axis), origin or Transform())


# --------------------------------------------------------------------------------------------
# Transform
# --------------------------------------------------------------------------------------------


def test_transform_defaults_and_translation() -> None:
    T = Transform()
    np.testing.assert_array_equal(T.R, np.eye(3))
    np.testing.assert_array_equal(T.p, np.zeros(3))
    T = Transform.from_translation([1.0, -2.0, 3.0])
    np.testing.assert_array_equal(T.p, [1.0, -2.0, 3.0])
    np.testing.assert_array_equal(T.R, np.eye(3))


def test_transform_is_frozen_and_read_only() -> None:
    T = Transform(rot_z(0.3), np.array([1.0, 2.0, 3.0]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        T.p = np.zeros(3)  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        T.p[0] = 5.0


def test_transform_copies_its_input() -> None:
    p = np.array([1.0, 2.0, 3.0])
    T = Transform(np.eye(3), p)
    p[0] = 9.0
    assert T.p[0] == 1.0


@pytest.mark.parametrize(
    "R",
    [
        np.diag([1.0, 1.0, -1.0]),  # a reflection: orthonormal but det -1
        np.diag([1.0, 2.0, 1.0]),  # not orthonormal
        rot_z(0.4) + 1e-6,  # slightly off
    ],
)
def test_transform_rejects_non_rotation(R: np.ndarray) -> None:
    with pytest.raises(ModelError, match=r"Transform\.R"):
        Transform(R, np.zeros(3))


def test_transform_rejects_bad_shape_and_non_finite() -> None:
    with pytest.raises(ModelError, match=r"Transform\.p"):
        Transform(np.eye(3), np.zeros(2))
    with pytest.raises(ModelError, match=r"Transform\.p"):
        Transform(np.eye(3), np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ModelError, match=r"Transform\.R"):
        Transform(np.eye(2), np.zeros(3))


# --------------------------------------------------------------------------------------------
# Joint, Link, Arm
# --------------------------------------------------------------------------------------------


def test_joint_motion_vectors() -> None:
    a = np.array([2.0, -1.0, 2.0]) / 3.0
    zr = Joint("r", JointType.REVOLUTE, a).motion_vector()
    zp = Joint("p", JointType.PRISMATIC, a).motion_vector()
    np.testing.assert_array_equal(zr, np.concatenate([np.zeros(3), a]))
    np.testing.assert_array_equal(zp, np.concatenate([a, np.zeros(3)]))
    assert Joint("p", JointType.PRISMATIC, a).prismatic
    assert not Joint("r", JointType.REVOLUTE, a).prismatic


@pytest.mark.parametrize("axis", [[0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
def test_joint_rejects_non_unit_axis(axis: list[float]) -> None:
    with pytest.raises(ModelError, match=r"joint 'shoulder': axis must be a unit vector"):
        Joint("shoulder", JointType.REVOLUTE, np.array(axis))


def test_joint_accepts_axis_unit_to_rounding() -> None:
    a = np.array([1.0, 2.0, 3.0])
    a = a / np.linalg.norm(a)
    Joint("j", JointType.REVOLUTE, a)  # |a| = 1 to rounding: accepted


def test_joint_rejects_bad_axis_shape_kind_and_limit() -> None:
    with pytest.raises(ModelError, match=r"joint 'j': axis must have shape"):
        Joint("j", JointType.REVOLUTE, np.array([0.0, 1.0]))
    with pytest.raises(ModelError, match=r"joint 'j': kind must be a JointType"):
        Joint("j", "revolute", np.array([0.0, 0.0, 1.0]))  # type: ignore[arg-type]
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ModelError, match=r"joint 'j': torque_limit"):
            Joint("j", JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), torque_limit=bad)


def test_link_rejects_non_inertia() -> None:
    with pytest.raises(ModelError, match=r"link 'forearm': inertia"):
        Link("forearm", np.eye(3))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("mass", "inertia", "words"),
    [
        (-1.0, np.eye(3), "mass must be > 0"),
        (1.0, np.diag([1.0, 1.0, -1.0]), "positive definite"),
        (1.0, np.diag([1.0, 1.0, 3.0]), "triangle inequality"),
        (1.0, np.array([[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "symmetric"),
    ],
)
def test_invalid_inertia_raises_model_error_naming_the_field(
    mass: float, inertia: np.ndarray, words: str
) -> None:
    with pytest.raises(ModelError, match=words):
        Link("l", RigidBodyInertia(mass, np.zeros(3), inertia))


def test_arm_counts_and_names() -> None:
    j1 = revolute("a", [0.0, 0.0, 1.0])
    j2 = revolute("b", [0.0, 1.0, 0.0])
    link = Link("l", unit_inertia())
    with pytest.raises(ModelError, match=r"2 joints but 1 links"):
        Arm((j1, j2), (link,))
    with pytest.raises(ModelError, match=r"1 joints but 2 links"):
        Arm((j1,), (link, link))
    with pytest.raises(ModelError, match=r"arm\.joints must hold at least one joint"):
        Arm((), ())
    with pytest.raises(ModelError, match=r"arm\.joints: names must be unique"):
        Arm((j1, j1), (link, link))
    arm = Arm([j1, j2], [link, link])  # type: ignore[arg-type]  # lists become tuples
    assert isinstance(arm.joints, tuple)
    assert isinstance(arm.links, tuple)
    assert arm.n_joints == 2


# --------------------------------------------------------------------------------------------
# Platform and MobileManipulator
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["wheel_radius", "half_track"])
@pytest.mark.parametrize("value", [0.0, -0.5, np.inf, np.nan])
def test_platform_rejects_non_positive_dimensions(field: str, value: float) -> None:
    kwargs = {"wheel_radius": 0.5, "half_track": 0.5, field: value}
    with pytest.raises(ModelError, match=rf"platform\.{field} must be > 0"):
        DifferentialDrivePlatform(inertia=unit_inertia(), **kwargs)


def test_platform_rejects_bad_inertia_and_limit() -> None:
    with pytest.raises(ModelError, match=r"platform\.inertia"):
        DifferentialDrivePlatform(0.5, 0.5, np.eye(3))  # type: ignore[arg-type]
    for bad in (0.0, -3.0, np.nan):
        with pytest.raises(ModelError, match=r"platform\.wheel_torque_limit"):
            DifferentialDrivePlatform(0.5, 0.5, unit_inertia(), wheel_torque_limit=bad)


def test_wheel_map_and_wheel_torques_are_inverse() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        r, b = rng.uniform(0.05, 2.0, size=2)
        platform = DifferentialDrivePlatform(r, b, unit_inertia())
        tau = rng.normal(size=2) * 10.0
        F_v, M_w = platform.wheel_map() @ tau
        # DESIGN §3, written out: F_v = (τ_R + τ_L)/r, M_ω = b (τ_R − τ_L)/r.
        assert F_v == pytest.approx((tau[0] + tau[1]) / r, rel=1e-12)
        assert M_w == pytest.approx(b * (tau[0] - tau[1]) / r, rel=1e-12)
        np.testing.assert_allclose(platform.wheel_torques(F_v, M_w), tau, rtol=1e-12, atol=1e-12)


def test_mobile_manipulator_sizes_inputs_and_limits() -> None:
    robot = li_ge_wang_2008(
        "limited", wheel_torque_limit=50.0, joint_torque_limits=(None, 20.0), wheel_radius=0.25
    )
    assert (robot.n_joints, robot.n_dof, robot.nq, robot.n_bodies) == (2, 4, 5, 3)
    np.testing.assert_array_equal(robot.torque_limits(), [50.0, 50.0, np.inf, 20.0])
    Bt = robot.input_matrix()
    np.testing.assert_allclose(Bt[:2, :2], robot.platform.wheel_map())
    np.testing.assert_array_equal(Bt[2:, 2:], np.eye(2))
    np.testing.assert_array_equal(Bt[:2, 2:], 0.0)
    np.testing.assert_array_equal(Bt[2:, :2], 0.0)
    inertias = robot.body_inertias()
    assert inertias[0] is robot.platform.inertia
    assert inertias[1:] == tuple(link.inertia for link in robot.arm.links)
    assert li_ge_wang_2008().torque_limits().tolist() == [np.inf] * 4


def test_descriptions_are_frozen() -> None:
    robot = li_ge_wang_2008()
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.name = "other"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.platform.wheel_radius = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        robot.arm.joints[0].axis[0] = 1.0


# --------------------------------------------------------------------------------------------
# The preset li_ge_wang_2008 (DESIGN §3)
# --------------------------------------------------------------------------------------------


def test_preset_values_match_design() -> None:
    robot = li_ge_wang_2008()
    assert PRESETS["li_ge_wang_2008"] is li_ge_wang_2008
    P = robot.platform
    assert (P.wheel_radius, P.half_track, P.wheel_torque_limit) == (0.5, 0.5, None)
    assert P.inertia.mass == 6.0
    np.testing.assert_array_equal(P.inertia.com, [1.0, 0.0, 0.0])  # (d, 0, 0), d = 1
    np.testing.assert_array_equal(P.inertia.inertia, np.diag([10.0, 10.0, 19.0]))
    np.testing.assert_array_equal(robot.mount.p, [1.0, 0.0, 0.0])  # at the mass centre, h = 0
    np.testing.assert_array_equal(robot.mount.R, np.eye(3))
    j1, j2 = robot.arm.joints
    assert j1.kind is JointType.REVOLUTE and j2.kind is JointType.REVOLUTE
    np.testing.assert_array_equal(j1.axis, [0.0, 0.0, 1.0])  # vertical
    assert j2.axis[2] == 0.0  # horizontal
    np.testing.assert_array_equal(j2.origin.p, [0.0, 0.0, 1.0])  # top of link 1, L1 = 1
    l1, l2 = robot.arm.links
    for link, com in ((l1, [0.0, 0.0, 0.5]), (l2, [0.5, 0.0, 0.0])):
        assert link.inertia.mass == 1.0
        np.testing.assert_array_equal(link.inertia.com, com)  # the middle of the link
        np.testing.assert_array_equal(link.inertia.inertia, np.eye(3))
    np.testing.assert_array_equal(robot.arm.tip.p, [1.0, 0.0, 0.0])  # tip of link 2, L2 = 1


def test_preset_positive_q2_raises_the_tip() -> None:
    robot = li_ge_wang_2008()
    z = [chain_poses(robot, [0.0, 0.0, 0.0, 0.0, q2]).p_W[-1, 2] for q2 in (-0.3, 0.0, 0.3)]
    assert z[0] < z[1] < z[2]
    np.testing.assert_allclose(z, 1.0 + np.sin([-0.3, 0.0, 0.3]), atol=1e-15)


def test_preset_every_choice_is_a_parameter() -> None:
    robot = li_ge_wang_2008(
        "custom",
        wheel_radius=0.3,
        half_track=0.7,
        platform_mass=8.0,
        platform_yaw_inertia=21.0,
        platform_roll_pitch_inertia=12.0,
        d=0.8,
        h=0.25,
        link_lengths=(1.2, 0.9),
        link_masses=(1.5, 0.7),
        link_inertias=(0.4, 0.3),
        wheel_torque_limit=40.0,
        joint_torque_limits=(30.0, 25.0),
    )
    assert robot.name == "custom"
    P = robot.platform
    assert (P.wheel_radius, P.half_track, P.wheel_torque_limit) == (0.3, 0.7, 40.0)
    assert P.inertia.mass == 8.0
    np.testing.assert_array_equal(P.inertia.com, [0.8, 0.0, 0.0])
    np.testing.assert_array_equal(P.inertia.inertia, np.diag([12.0, 12.0, 21.0]))
    np.testing.assert_array_equal(robot.mount.p, [0.8, 0.0, 0.25])
    np.testing.assert_array_equal(robot.arm.joints[1].origin.p, [0.0, 0.0, 1.2])
    np.testing.assert_array_equal(robot.arm.tip.p, [0.9, 0.0, 0.0])
    l1, l2 = robot.arm.links
    assert (l1.inertia.mass, l2.inertia.mass) == (1.5, 0.7)
    np.testing.assert_array_equal(l1.inertia.com, [0.0, 0.0, 0.6])
    np.testing.assert_array_equal(l2.inertia.com, [0.45, 0.0, 0.0])
    np.testing.assert_array_equal(l1.inertia.inertia, 0.4 * np.eye(3))
    np.testing.assert_array_equal(l2.inertia.inertia, 0.3 * np.eye(3))
    np.testing.assert_array_equal(robot.torque_limits(), [40.0, 40.0, 30.0, 25.0])
    # The grasp point at q = 0: (d + L2, 0, h + L1).
    np.testing.assert_allclose(chain_poses(robot, np.zeros(5)).p_W[-1], [1.7, 0.0, 1.45])


def test_preset_rejects_invalid_parameters_with_model_error() -> None:
    with pytest.raises(ModelError, match=r"platform\.wheel_radius"):
        li_ge_wang_2008(wheel_radius=0.0)
    with pytest.raises(ModelError, match=r"platform\.half_track"):
        li_ge_wang_2008(half_track=-1.0)
    with pytest.raises(ModelError, match="mass must be > 0"):
        li_ge_wang_2008(link_masses=(1.0, -1.0))


def test_general_robot_builds() -> None:
    """A 3-joint arm with a prismatic joint, a skewed axis and rotated origins is a valid robot."""
    axis = np.array([0.3, -0.4, 0.866])
    axis /= np.linalg.norm(axis)
    joints = (
        revolute("yaw", [0.0, 0.0, 1.0]),
        Joint(
            "slide",
            JointType.PRISMATIC,
            np.array([1.0, 0.0, 0.0]),
            Transform(axis_angle([1.0, 1.0, 0.0], 0.3), np.array([0.1, 0.0, 0.5])),
        ),
        Joint("skew", JointType.REVOLUTE, axis, Transform.from_translation([0.4, 0.1, 0.0])),
    )
    links = tuple(Link(f"l{k}", unit_inertia()) for k in range(3))
    robot = MobileManipulator(
        "general",
        DifferentialDrivePlatform(0.2, 0.3, unit_inertia()),
        Arm(joints, links, tip=Transform(rot_z(0.2), np.array([0.3, 0.0, 0.0]))),
        mount=Transform(rot_z(-0.5), np.array([0.5, 0.1, 0.2])),
    )
    assert (robot.n_joints, robot.n_dof, robot.nq) == (3, 5, 6)
    assert robot.arm.joints[1].prismatic
