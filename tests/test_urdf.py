"""URDF robots (comanip.robots.urdf), their scenario keys, IK on joint limits, the 6-D built-ins.

References are independent of the converter: Pinocchio's own forward kinematics and CRBA on the
URDF model, and values read from the XML with xml.etree.
"""

from __future__ import annotations

import io
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from comanip.cli import main  # noqa: E402
from comanip.errors import ConfigError  # noqa: E402
from comanip.payload import grasp_poses  # noqa: E402
from comanip.rigid_body import mass_matrix  # noqa: E402
from comanip.robots import li_ge_wang_2008  # noqa: E402
from comanip.robots.assembly import (  # noqa: E402
    assemble_robot,
    default_posture,
    pose_residual,
    vertical_reach,
)
from comanip.robots.description import (  # noqa: E402
    Arm,
    Joint,
    MobileManipulator,
    Transform,
)
from comanip.robots.kinematics import body_jacobians, chain_poses, task_jacobian  # noqa: E402
from comanip.robots.urdf import (  # noqa: E402
    KNOWN_ROBOTS,
    arm_from_urdf,
    platform_from_urdf,
    resolve_urdf,
)
from comanip.scenario import load_scenario, parse_scenario  # noqa: E402
from comanip.scenario.build import (  # noqa: E402
    _posture,
    build_payload,
    build_robot,
    build_trajectory,
)
from comanip.spatial import unskew  # noqa: E402
from comanip.trajectories import Hold, PoseWaypoints, rotation_log, rpy_matrix  # noqa: E402

DATA = Path(__file__).parent / "data" / "urdf"
ARM3 = DATA / "arm3.urdf"
SRC = Path(__file__).parent.parent / "src"

# (source, base_link, tip_link): the three robots of the built-ins and the small test arm.
CHAINS = {
    "ur5": ("example-robot-data:ur5", "base_link", "tool0"),
    "panda": ("example-robot-data:panda", "panda_link0", "panda_hand_tcp"),
    "tiago": ("example-robot-data:tiago", "base_link", "arm_tool_link"),
    "arm3": (str(ARM3), "base_link", "tool"),
}


def _on_platform(arm: Arm, mount: Transform | None = None) -> MobileManipulator:
    base = li_ge_wang_2008("base")
    return MobileManipulator("r", base.platform, arm, mount or Transform())


def _full_model(source: str) -> Any:
    return pin.buildModelFromUrdf(str(resolve_urdf(source)))


def _random_chain_q(model: Any, names: tuple[str, ...], rng: np.random.Generator) -> Any:
    """A full configuration (others neutral) and the chain values (angles, not cos/sin)."""
    q = pin.neutral(model)
    values = []
    for name in names:
        jm = model.joints[model.getJointId(name)]
        lo = model.lowerPositionLimit[jm.idx_q]
        hi = model.upperPositionLimit[jm.idx_q]
        if jm.nq == 2:  # continuous: (cos, sin)
            a = rng.uniform(-np.pi, np.pi)
            q[jm.idx_q : jm.idx_q + 2] = (np.cos(a), np.sin(a))
        else:
            a = rng.uniform(lo, hi)
            q[jm.idx_q] = a
        values.append(a)
    return q, np.array(values)


# --------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("robot", sorted(CHAINS))
def test_tip_pose_matches_pinocchio_forward_kinematics(robot: str) -> None:
    source, base_link, tip_link = CHAINS[robot]
    extra = Transform(rpy_matrix([0.3, -0.2, 0.5]), np.array([0.01, -0.02, 0.05]))
    converted = arm_from_urdf(source, base_link, tip_link, tip=extra)
    mount = Transform(rpy_matrix([0.0, 0.1, -0.4]), np.array([0.2, 0.1, 0.4]))
    mm = _on_platform(converted.arm, mount)
    model = _full_model(source)
    data = model.createData()
    fb = model.getFrameId(base_link, pin.FrameType.BODY)
    ft = model.getFrameId(tip_link, pin.FrameType.BODY)
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(50):
        q_full, q_arm = _random_chain_q(model, converted.joint_names, rng)
        pin.framesForwardKinematics(model, data, q_full)
        bMt = data.oMf[fb].actInv(data.oMf[ft])
        # Expected grasp pose in P: mount, then base_link -> tip_link, then the extra tip.
        R_exp = mount.R @ bMt.rotation @ extra.R
        p_exp = mount.p + mount.R @ (bMt.translation + bMt.rotation @ extra.p)
        poses = chain_poses(mm, np.concatenate([[0.0, 0.0, 0.0], q_arm]))
        worst = max(
            worst,
            float(np.max(np.abs(poses.p_W[-1] - p_exp))),
            float(np.max(np.abs(poses.R_W[-1] - R_exp))),
        )
    assert worst < 1e-12, worst


@pytest.mark.parametrize("robot", sorted(CHAINS))
def test_arm_mass_matrix_matches_pinocchio_crba(robot: str) -> None:
    """M(q) = Σ_k J_kᵀ M_k J_k from comanip's body Jacobians and the converted inertias,
    against CRBA on the URDF model reduced to the chain (everything else frozen at neutral)."""
    source, base_link, tip_link = CHAINS[robot]
    converted = arm_from_urdf(source, base_link, tip_link)
    mm = _on_platform(converted.arm)
    n = mm.n_joints
    model = _full_model(source)
    chain_ids = [model.getJointId(nm) for nm in converted.joint_names]
    lock = [j for j in range(1, model.njoints) if j not in chain_ids]
    reduced = pin.buildReducedModel(model, lock, pin.neutral(model)) if lock else model
    rdata = reduced.createData()
    thetas = [link.inertia.theta() for link in converted.arm.links]
    rng = np.random.default_rng(12)
    worst = 0.0
    for _ in range(20):
        q_red, q_arm = _random_chain_q(reduced, converted.joint_names, rng)
        M_pin = pin.crba(reduced, rdata, q_red)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        J = body_jacobians(mm, np.concatenate([[0.0, 0.0, 0.0], q_arm]))
        M = np.zeros((n, n))
        for k in range(n):
            Jk = J[1 + k][:, 2:]
            M += Jk.T @ mass_matrix(thetas[k]) @ Jk
        worst = max(worst, float(np.max(np.abs(M - M_pin)) / np.max(np.abs(M_pin))))
    assert worst < 1e-10, worst


def _xml(source: str) -> ET.Element:
    return ET.parse(resolve_urdf(source)).getroot()


def _subtree_links(root: ET.Element, first_joint: str) -> set[str]:
    """Every link downstream of a joint (its child and all their descendants)."""
    children: dict[str, list[str]] = {}
    child_of: dict[str, str] = {}
    for j in root.findall("joint"):
        parent = j.find("parent")
        child = j.find("child")
        if parent is None or child is None:
            continue
        children.setdefault(str(parent.get("link")), []).append(str(child.get("link")))
        child_of[str(j.get("name"))] = str(child.get("link"))
    out, todo = set(), [child_of[first_joint]]
    while todo:
        link = todo.pop()
        out.add(link)
        todo.extend(children.get(link, []))
    return out


def _link_masses(root: ET.Element) -> dict[str, float]:
    masses = {}
    for link in root.findall("link"):
        m = link.find("inertial/mass")
        masses[str(link.get("name"))] = float(m.get("value", 0.0)) if m is not None else 0.0
    return masses


@pytest.mark.parametrize("robot", sorted(CHAINS))
def test_limits_and_lumped_mass_carried_over(robot: str) -> None:
    source, base_link, tip_link = CHAINS[robot]
    converted = arm_from_urdf(source, base_link, tip_link)
    root = _xml(source)
    joints = {str(j.get("name")): j for j in root.findall("joint")}
    for joint in converted.arm.joints:
        el = joints[joint.name]
        limit = el.find("limit")
        kind = el.get("type")
        assert kind in ("revolute", "continuous", "prismatic")
        assert joint.kind.value == ("prismatic" if kind == "prismatic" else "revolute")
        if kind == "continuous":
            assert joint.lower is None and joint.upper is None
        else:
            assert limit is not None
            assert joint.lower == pytest.approx(float(limit.get("lower", 0.0)), abs=1e-12)
            assert joint.upper == pytest.approx(float(limit.get("upper", 0.0)), abs=1e-12)
        effort = float(limit.get("effort", 0.0)) if limit is not None else 0.0
        assert joint.torque_limit == (pytest.approx(effort) if effort > 0 else None)
    # The arm's links hold the mass of everything downstream of the first chain joint.
    masses = _link_masses(root)
    downstream = _subtree_links(root, converted.joint_names[0])
    expected = sum(masses[lk] for lk in downstream)
    assert sum(lk.inertia.mass for lk in converted.arm.links) == pytest.approx(expected, rel=1e-12)


def test_test_arm_lumps_the_frozen_branch_and_the_flange() -> None:
    arm = arm_from_urdf(str(ARM3), "base_link", "tool").arm
    assert [lk.name for lk in arm.links] == ["link1", "link2", "link3"]
    assert [lk.inertia.mass for lk in arm.links] == pytest.approx([1.5, 1.0 + 0.3, 0.5 + 0.2])
    assert [j.kind.value for j in arm.joints] == ["revolute", "revolute", "prismatic"]
    np.testing.assert_allclose(arm.joints[1].axis, [0.0, 0.6, 0.8], atol=1e-15)


def test_tiago_platform_values_agree_with_the_xml() -> None:
    source = "example-robot-data:tiago"
    arm = arm_from_urdf(source, "base_link", "arm_tool_link")
    base = platform_from_urdf(source, "base_link", arm.joint_names)
    root = _xml(source)
    masses = _link_masses(root)
    arm_links = _subtree_links(root, "torso_lift_joint")
    expected_mass = sum(m for link, m in masses.items() if link not in arm_links)
    assert base.platform.inertia.mass == pytest.approx(expected_mass, rel=1e-12)
    joints = {str(j.get("name")): j for j in root.findall("joint")}
    ys = []
    for name in ("wheel_right_joint", "wheel_left_joint"):
        origin = joints[name].find("origin")
        assert origin is not None
        ys.append(float(origin.get("xyz", "0 0 0").split()[1]))
    assert base.platform.half_track == pytest.approx(0.5 * abs(ys[1] - ys[0]), abs=1e-15)
    radii = set()
    for link in root.findall("link"):
        if link.get("name") in ("wheel_right_link", "wheel_left_link"):
            cyl = link.find("collision/geometry/cylinder")
            assert cyl is not None
            radii.add(float(cyl.get("radius", 0.0)))
    assert len(radii) == 1 and base.platform.wheel_radius == pytest.approx(radii.pop())
    efforts = [float(joints[n].find("limit").get("effort")) for n in base.wheel_joints]  # type: ignore[union-attr]
    assert base.platform.wheel_torque_limit == pytest.approx(min(efforts))
    assert base.wheel_joints == ("wheel_right_joint", "wheel_left_joint")
    # Total mass is conserved between the platform and the arm.
    total = base.platform.inertia.mass + sum(lk.inertia.mass for lk in arm.arm.links)
    assert total == pytest.approx(sum(masses.values()), rel=1e-12)


def _xyz_rpy(el: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of an <origin> element (absent: identity)."""
    if el is None:
        return np.eye(3), np.zeros(3)
    p = np.array([float(v) for v in el.get("xyz", "0 0 0").split()])
    return rpy_matrix([float(v) for v in el.get("rpy", "0 0 0").split()]), p


def test_tiago_platform_inertia_agrees_with_an_xml_composition() -> None:
    """Mass centre and inertia of the platform in P, composed link by link from the XML:
    each non-arm link's pose in base_link from the joint origins (every joint at 0), its
    <inertial> moved there, summed about the common mass centre."""
    source = "example-robot-data:tiago"
    arm = arm_from_urdf(source, "base_link", "arm_tool_link")
    base = platform_from_urdf(source, "base_link", arm.joint_names)
    root = _xml(source)
    arm_links = _subtree_links(root, "torso_lift_joint")
    parent_joint = {}
    for j in root.findall("joint"):
        child = j.find("child")
        assert child is not None
        parent_joint[str(child.get("link"))] = j

    def pose_in_root(link: str) -> tuple[np.ndarray, np.ndarray]:
        R, p = np.eye(3), np.zeros(3)
        while link in parent_joint:
            j = parent_joint[link]
            Rj, pj = _xyz_rpy(j.find("origin"))
            R, p = Rj @ R, Rj @ p + pj
            parent = j.find("parent")
            assert parent is not None
            link = str(parent.get("link"))
        return R, p

    # Every link that is not the arm's -- also those fixed to base_footprint, above base_link
    # (the cover, the laser) -- expressed in base_link's frame.
    Rb, pb = pose_in_root("base_link")
    bodies = []
    for link in root.findall("link"):
        name = str(link.get("name"))
        inertial = link.find("inertial")
        if name in arm_links or inertial is None:
            continue
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        assert mass_el is not None and inertia_el is not None
        m = float(mass_el.get("value", 0.0))
        g = {k: float(inertia_el.get(k, 0.0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        Ic = np.array(
            [
                [g["ixx"], g["ixy"], g["ixz"]],
                [g["ixy"], g["iyy"], g["iyz"]],
                [g["ixz"], g["iyz"], g["izz"]],
            ]
        )
        Ri, ci = _xyz_rpy(inertial.find("origin"))
        Rr, pr = pose_in_root(name)
        R, p = Rb.T @ Rr, Rb.T @ (pr - pb)
        bodies.append((m, p + R @ ci, R @ Ri @ Ic @ Ri.T @ R.T))
    M = sum(b[0] for b in bodies)
    com = sum(b[0] * b[1] for b in bodies) / M
    inertia = sum(
        b[2] + b[0] * ((b[1] - com) @ (b[1] - com) * np.eye(3) - np.outer(b[1] - com, b[1] - com))
        for b in bodies
    )
    # P is base_link moved to the axle midpoint (the origin of base_link for TIAGo).
    axle = -base.mount.p
    got = base.platform.inertia
    assert got.mass == pytest.approx(M, rel=1e-12)
    np.testing.assert_allclose(got.com, com - axle, atol=1e-12)
    np.testing.assert_allclose(got.inertia, inertia, atol=1e-10)


def test_packaged_names_resolve_to_existing_files() -> None:
    for name in KNOWN_ROBOTS:
        assert resolve_urdf(f"example-robot-data:{name}").is_file(), name


# --------------------------------------------------------------------------- bad input
BAD_SCENARIO = """
[scenario]
name = "bad_urdf"
duration = 0.01

[[robots]]
heading = 0.0
urdf = "{urdf}"
base_link = "{base}"
tip_link = "{tip}"

[payload]
mass = 1.0
inertia = [1.0, 1.0, 1.0]
initial_pose = [1.0, 0.0, 1.0, 0.0]
[[payload.grasps]]
position = [0.0, 0.0, 0.0]

[trajectory]
kind = "hold"

[controller]
name = "paper"
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("urdf", "base", "tip", "needle"),
    [
        ("missing.urdf", "base_link", "tool", "file not found"),
        ("example-robot-data:no_such_robot", "base_link", "tool", "unknown robot 'no_such_robot'"),
        (str(ARM3), "base_lnk", "tool", "unknown link 'base_lnk'"),
        (str(ARM3), "base_link", "toll", "unknown link 'toll'"),
        (str(DATA / "bad_floating_joint.urdf"), "base_link", "tool", "'j2'"),
        (str(DATA / "bad_spherical_joint.urdf"), "base_link", "tool", "[j2]"),
        (str(DATA / "bad_zero_mass_link.urdf"), "base_link", "tool", "'link3'"),
    ],
)
def test_bad_urdf_input_exits_2_with_one_line(
    tmp_path: Path, urdf: str, base: str, tip: str, needle: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(BAD_SCENARIO.format(urdf=urdf, base=base, tip=tip), encoding="utf-8")
    # A subprocess: urdfdom writes its diagnostics to file descriptor 2, which only a child's
    # captured stderr shows.
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.run(
        [sys.executable, "-m", "comanip", "validate", str(path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("comanip: error: "), proc.stderr
    key = "robots[0].base_link" if "base_lnk" in needle else "robots[0].tip_link"
    if "unknown link" not in needle:
        key = "robots[0].urdf"
    assert lines[0].startswith(f"comanip: error: {path}: {key}: "), lines[0]
    assert needle in lines[0], lines[0]


def test_type_words_name_the_joint_in_process() -> None:
    with pytest.raises(ConfigError, match=r"joint 'j2' .* is a floating joint"):
        arm_from_urdf(str(DATA / "bad_floating_joint.urdf"), "base_link", "tool")
    with pytest.raises(ConfigError, match=r"link 'link3' .* zero mass"):
        arm_from_urdf(str(DATA / "bad_zero_mass_link.urdf"), "base_link", "tool")
    with pytest.raises(ConfigError, match=r"not below base_link"):
        arm_from_urdf(str(ARM3), "tool", "base_link")
    with pytest.raises(ConfigError, match=r"links: world, base_link, link1"):
        arm_from_urdf(str(ARM3), "nope", "tool")


# --------------------------------------------------------------------------- scenario keys
def _robot_scenario(robot: dict[str, Any]) -> dict[str, Any]:
    return {
        "scenario": {"name": "keys", "duration": 0.01},
        "robots": [{"heading": 0.0, **robot}],
        "payload": {
            "mass": 1.0,
            "inertia": [1.0, 1.0, 1.0],
            "initial_pose": [1.0, 0.0, 1.0, 0.0],
            "grasps": [{"position": [0.0, 0.0, 0.0]}],
        },
        "trajectory": {"kind": "hold"},
        "controller": {"name": "paper"},
    }


@pytest.mark.parametrize(
    ("robot", "needle"),
    [
        ({"urdf": "x.urdf", "tip_link": "t"}, r"robots\[0\]\.base_link: missing required key"),
        (
            {
                "urdf": "x.urdf",
                "base_link": "b",
                "tip_link": "t",
                "platform_from_urdf": True,
                "platform": {
                    "wheel_radius": 0.1,
                    "half_track": 0.2,
                    "mass": 1.0,
                    "inertia": [1.0, 1.0, 1.0],
                },
            },
            "got both",
        ),
        (
            {
                "urdf": "x.urdf",
                "base_link": "b",
                "tip_link": "t",
                "platform_from_urdf": True,
                "mount": {"p": [0.0, 0.0, 0.1]},
            },
            r"robots\[0\]\.mount: not allowed with 'platform_from_urdf'",
        ),
        ({"preset": "li_ge_wang_2008", "base_link": "b"}, r"base_link: only allowed with 'urdf'"),
        ({"preset": "li_ge_wang_2008", "urdf": "x.urdf"}, "got 'preset' and 'urdf'"),
    ],
)
def test_urdf_keys_are_checked(robot: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        parse_scenario(_robot_scenario(robot))


def test_relative_urdf_path_is_taken_from_the_scenario_folder(tmp_path: Path) -> None:
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "arm3.urdf").write_text(ARM3.read_text(encoding="utf-8"))
    scen = tmp_path / "s.toml"
    scen.write_text(
        BAD_SCENARIO.format(urdf="models/arm3.urdf", base="base_link", tip="tool"),
        encoding="utf-8",
    )
    sc = load_scenario(scen)
    assert sc.robots[0].urdf == str(tmp_path.resolve() / "models" / "arm3.urdf")
    robot = build_robot(sc.robots[0], 0)
    assert [j.name for j in robot.arm.joints] == ["j1", "j2", "j3"]
    # The default platform and mount: li_ge_wang_2008's platform, identity mount.
    default = li_ge_wang_2008("x").platform
    assert (robot.platform.wheel_radius, robot.platform.half_track) == (
        default.wheel_radius,
        default.half_track,
    )
    assert robot.platform.inertia.mass == default.inertia.mass
    np.testing.assert_array_equal(robot.mount.p, np.zeros(3))


def test_posture_length_and_limits_are_checked() -> None:
    sc = load_scenario("ur5_pair")
    robot = build_robot(sc.robots[0], 0)
    bad = sc.robots[0].model_copy(update={"posture": (0.0, 0.0)})
    with pytest.raises(ConfigError, match=r"robots\[0\]\.posture: expected 6 values"):
        _posture(robot, bad, 0)
    bad = sc.robots[0].model_copy(update={"posture": (0.0, 0.0, 4.0, 0.0, 0.0, 0.0)})
    with pytest.raises(ConfigError, match=r"posture\[2\]: joint 'elbow_joint' value 4"):
        _posture(robot, bad, 0)


# --------------------------------------------------------------------------- IK on limits
def _panda() -> MobileManipulator:
    return _on_platform(
        arm_from_urdf(*CHAINS["panda"]).arm, Transform.from_translation([0.2, 0, 0.4])
    )


def test_ik_solutions_stay_inside_the_joint_limits() -> None:
    """Targets made by forward kinematics at random in-limit configurations are solved again,
    from the default posture, to 1e-10 and inside every limit (Panda's joint 4 range excludes
    0, so the unconstrained default start is itself outside)."""
    robot = _panda()
    lower, upper = robot.position_limits()
    assert not lower[3] <= 0.0 <= upper[3]
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(6):
        q_true = np.concatenate(
            [[0.3, -0.2, rng.uniform(-np.pi, np.pi)], rng.uniform(lower + 0.3, upper - 0.3)]
        )
        poses = chain_poses(robot, q_true)
        target = np.concatenate([poses.p_W[-1], poses.R_W[-1].reshape(9)])
        if np.linalg.svd(task_jacobian(robot, q_true, 6), compute_uv=False)[-1] < 1e-3:
            continue
        q = assemble_robot(robot, target, float(q_true[2]), 0)
        assert float(np.max(np.abs(pose_residual(robot, q, target)))) <= 1e-10
        assert np.all(q[3:] >= lower) and np.all(q[3:] <= upper)
        solved += 1
    assert solved >= 4
    assert np.all(default_posture(robot) == 0.5 * (lower + upper))


def test_a_start_outside_the_joint_limits_is_refused_naming_the_joint() -> None:
    """The reference robot with joint 2 limited to ±0.1 rad: the closed form puts q2 at
    asin(0.5) = 0.52 for a grasp 0.5 m above the elbow; the start is refused, naming it."""
    ref = li_ge_wang_2008("limited")
    j1, j2 = ref.arm.joints
    limited = Joint(j2.name, j2.kind, j2.axis, j2.origin, None, -0.1, 0.1)
    robot = MobileManipulator(
        "limited", ref.platform, Arm((j1, limited), ref.arm.links, ref.arm.tip), ref.mount
    )
    with pytest.raises(ConfigError, match=r"outside the joint limits: joint 'joint2' = 0\.5235"):
        assemble_robot(robot, [3.0, 0.0, 1.5, 0.0], 0.0, 0)
    # Newton on the same limited robot: no in-limit solution, the joint at its limit is named.
    with pytest.raises(ConfigError, match=r"'joint2' at its upper limit 0\.1"):
        assemble_robot(robot, [3.0, 0.0, 1.5, 0.0], 0.0, 0, method="newton")
    # Unlimited, the same target is fine.
    q = assemble_robot(ref, [3.0, 0.0, 1.5, 0.0], 0.0, 0)
    assert q[4] == pytest.approx(math.asin(0.5))


def test_an_out_of_reach_6d_start_is_refused() -> None:
    robot = _panda()
    height, reach = vertical_reach(robot)
    target = np.concatenate([[0.0, 0.0, 3.0], np.eye(3).reshape(9)])
    assert 3.0 - height > reach  # refused by the height bound, before the search
    with pytest.raises(
        ConfigError,
        match=r"robot 2 \('r'\): cannot assemble: out of reach: the grasp target's height 3 m "
        r"is 2\.\d+ m from the arm's first joint .* beyond the arm's reach of 1\.\d+ m",
    ):
        assemble_robot(robot, target, 0.0, 2)


@pytest.mark.parametrize("name", ["ur5", "panda", "tiago", "arm3", "reference"])
def test_vertical_reach_bounds_the_grasp_height_in_every_configuration(name: str) -> None:
    """Forward kinematics at 300 random configurations (inside the limits, ±π where there are
    none; platform anywhere, any heading): the grasp frame is never further above or below the
    first joint than :func:`vertical_reach` says, and random configurations alone come within
    a factor 2 of it (the bound is not so loose that it never refuses anything)."""
    if name == "reference":
        robot = li_ge_wang_2008("reference")
    else:
        robot = _on_platform(
            arm_from_urdf(*CHAINS[name]).arm, Transform.from_translation([0.2, 0, 0.4])
        )
    height, reach = vertical_reach(robot)
    lower, upper = robot.position_limits()
    lo, hi = np.maximum(lower, -np.pi), np.minimum(upper, np.pi)
    rng = np.random.default_rng(17)
    worst = 0.0
    for _ in range(300):
        q = np.concatenate(
            [rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(lo, hi)]
        )
        gap = abs(float(chain_poses(robot, q).p_W[-1][2]) - height)
        assert gap <= reach + 1e-12
        worst = max(worst, gap)
    assert np.isfinite(reach) and worst > 0.5 * reach


# --------------------------------------------------------------------------- built-ins
BUILTINS = {
    # name: (smallest singular value, joint margin: rad, or m for a prismatic joint)
    "ur5_pair": (0.2, 0.3),
    "tiago_pair": (0.3, 0.07),
    "panda_quad": (0.2, 0.3),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_builtin_assembles_along_its_trajectory_well_conditioned(name: str) -> None:
    """IK at the waypoints and midway between them (heading turned with the object's yaw),
    each robot warm-started from its previous solution: inside the limits with the margin the
    scenario's comments state, and the task Jacobian's smallest singular value above theirs."""
    sigma_min, margin_min = BUILTINS[name]
    sc = load_scenario(name)
    assert sc.payload.task_dim == 6
    robots = [build_robot(r, i) for i, r in enumerate(sc.robots)]
    payload = build_payload(sc.payload)
    traj = build_trajectory(sc.trajectory)
    times = np.array(sc.trajectory.times)
    samples = np.union1d(times, 0.5 * (times[1:] + times[:-1]))
    pairs = list(zip(robots, sc.robots, strict=True))
    previous = [_posture(rb, spec, i) for i, (rb, spec) in enumerate(pairs)]
    worst_sigma, worst_margin = np.inf, np.inf
    for t in samples:
        X, _, _ = traj.evaluate(float(t))
        R = X[3:].reshape(3, 3)
        yaw = math.atan2(R[1, 0], R[0, 0])
        targets = grasp_poses(payload, X)
        for i, (rb, spec) in enumerate(zip(robots, sc.robots, strict=True)):
            q = assemble_robot(rb, targets[i], spec.heading + yaw, i, q_arm0=previous[i])
            previous[i] = q[3:]
            lower, upper = rb.position_limits()
            worst_margin = min(
                worst_margin, float(np.min(np.minimum(q[3:] - lower, upper - q[3:])))
            )
            sv = np.linalg.svd(task_jacobian(rb, q, 6), compute_uv=False)
            worst_sigma = min(worst_sigma, float(sv[-1]))
    assert worst_sigma > sigma_min, worst_sigma
    assert worst_margin > margin_min, worst_margin


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_builtin_validates(name: str) -> None:
    out, err = io.StringIO(), io.StringIO()
    code = main(["validate", name], stdout=out, stderr=err)
    message = err.getvalue()
    if code == 2 and "task_dim" in message and ("4-DoF" in message or "6-DoF" in message):
        # The refusal of a plant or controller that implements only the 4-DoF task.
        pytest.xfail("the 6-D plant and controllers (sixplant, sixctrl) are not merged")
    assert code == 0, err.getvalue()


def test_builtins_are_listed() -> None:
    out, err = io.StringIO(), io.StringIO()
    assert main(["list"], stdout=out, stderr=err) == 0
    for name in BUILTINS:
        assert f"  {name} " in out.getvalue()


# --------------------------------------------------------------------------- trajectory
def test_rotation_log_inverts_the_exponential() -> None:
    from comanip.spatial import axis_angle

    rng = np.random.default_rng(3)
    for angle in (0.0, 1e-9, 0.3, 2.0, np.pi - 1e-3, np.pi):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        phi = rotation_log(axis_angle(axis, angle))
        assert np.linalg.norm(phi) == pytest.approx(angle, abs=1e-9)
        if angle > 1e-6:
            np.testing.assert_allclose(
                axis_angle(phi, float(np.linalg.norm(phi))), axis_angle(axis, angle), atol=1e-9
            )


def test_pose_waypoints_derivatives_match_finite_differences() -> None:
    W = [
        [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
        [0.2, 1.0, 0.6, 0.17, -0.17, 0.17],
        [0.0, 2.0, 0.7, -0.17, 0.17, 0.35],
    ]
    traj = PoseWaypoints(np.array(W), np.array([0.0, 4.0, 8.0]))
    h = 1e-5
    for t in (0.7, 2.0, 3.9, 4.5, 6.1):
        X, V, A = traj.evaluate(t)
        Xp, Vp, _ = traj.evaluate(t + h)
        Xm, Vm, _ = traj.evaluate(t - h)
        R = X[3:].reshape(3, 3)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-13)
        np.testing.assert_allclose(V[:3], (Xp[:3] - Xm[:3]) / (2 * h), rtol=1e-7, atol=1e-9)
        Rdot = (Xp[3:].reshape(3, 3) - Xm[3:].reshape(3, 3)) / (2 * h)
        omega = unskew(0.5 * (Rdot @ R.T - (Rdot @ R.T).T))
        np.testing.assert_allclose(V[3:], omega, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(A, (Vp - Vm) / (2 * h), rtol=1e-6, atol=1e-8)
    # The waypoints themselves, passed at rest.
    for j, t in enumerate((0.0, 4.0, 8.0)):
        X, V, A = traj.evaluate(t)
        np.testing.assert_allclose(X[:3], W[j][:3], atol=1e-15)
        np.testing.assert_allclose(X[3:].reshape(3, 3), rpy_matrix(W[j][3:]), atol=1e-14)
        np.testing.assert_allclose(V, np.zeros(6), atol=1e-12)
        np.testing.assert_allclose(A[:3], np.zeros(3), atol=1e-12)


def test_hold_of_a_6d_pose_has_6d_velocity() -> None:
    X, V, A = Hold(np.concatenate([[1.0, 2.0, 3.0], np.eye(3).reshape(9)])).evaluate(0.0)
    assert X.shape == (12,) and V.shape == (6,) and A.shape == (6,)
    _, V4, _ = Hold(np.array([1.0, 2.0, 3.0, 0.5])).evaluate(0.0)
    assert V4.shape == (4,)


def test_a_6d_task_needs_the_6d_trajectory_kind() -> None:
    raw = _robot_scenario({"preset": "li_ge_wang_2008"})
    raw["payload"]["task_dim"] = 6
    raw["payload"]["initial_pose"] = [1.0, 0.0, 1.0, *np.eye(3).reshape(9).tolist()]
    raw["trajectory"] = {
        "kind": "piecewise_quintic",
        "waypoints": [[0.0] * 12] * 2,
        "times": [0.0, 1.0],
    }
    with pytest.raises(ConfigError, match="expected 'pose_waypoints' or 'hold' for task_dim 6"):
        parse_scenario(raw)
