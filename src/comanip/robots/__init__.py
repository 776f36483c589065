"""Mobile manipulator descriptions, presets and kinematics."""

from __future__ import annotations

from comanip.robots.assembly import AssemblyMethod, assemble, assemble_robot, pose_residual
from comanip.robots.description import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
)
from comanip.robots.kinematics import (
    ChainMotion,
    ChainPoses,
    body_jacobians,
    chain_motion,
    chain_poses,
    grasp_pose,
    task_jacobian,
    task_jacobian_rate,
    task_selection,
    task_velocity,
)
from comanip.robots.presets import PRESETS, li_ge_wang_2008

__all__ = [
    "PRESETS",
    "Arm",
    "AssemblyMethod",
    "ChainMotion",
    "ChainPoses",
    "DifferentialDrivePlatform",
    "Joint",
    "JointType",
    "Link",
    "MobileManipulator",
    "Transform",
    "assemble",
    "assemble_robot",
    "body_jacobians",
    "chain_motion",
    "chain_poses",
    "grasp_pose",
    "li_ge_wang_2008",
    "pose_residual",
    "task_jacobian",
    "task_jacobian_rate",
    "task_selection",
    "task_velocity",
]
