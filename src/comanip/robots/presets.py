"""Preset robots.

:func:`li_ge_wang_2008` is the 2-DoF mobile manipulator of the paper's simulation (Brahmi et al.
2013, Table 1, after Li, Ge and Wang, Mechatronics 18 (2008)), completed as in DESIGN §3. Values
the paper does not give are choices (documented in ``docs/deviations.md``); each is a parameter.
"""

from __future__ import annotations

import numpy as np

from comanip.rigid_body import RigidBodyInertia
from comanip.robots.description import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
)

__all__ = ["PRESETS", "li_ge_wang_2008"]


def li_ge_wang_2008(
    name: str = "robot",
    *,
    wheel_radius: float = 0.5,
    half_track: float = 0.5,
    platform_mass: float = 6.0,
    platform_yaw_inertia: float = 19.0,
    platform_roll_pitch_inertia: float = 10.0,
    d: float = 1.0,
    h: float = 0.0,
    link_lengths: tuple[float, float] = (1.0, 1.0),
    link_masses: tuple[float, float] = (1.0, 1.0),
    link_inertias: tuple[float, float] = (1.0, 1.0),
    wheel_torque_limit: float | None = None,
    joint_torque_limits: tuple[float | None, float | None] = (None, None),
) -> MobileManipulator:
    """The reference mobile manipulator (DESIGN §3).

    Platform: frame P at the axle midpoint; mass centre at (d, 0, 0) with inertia
    diag(roll_pitch, roll_pitch, yaw) about it. Arm mounted at (d, 0, h): joint 1 revolute about
    the vertical, link 1 a vertical column of length L1 (mass centre at its middle); joint 2
    revolute about the horizontal axis -y of link 1's frame at its top (so positive q2 raises the
    tip), link 2 of length L2 along its x axis; the grasp at link 2's tip. Link inertias are
    ``link_inertias[j] * I3`` about their mass centres.

    Parameters
    ----------
    name : str
        Robot name, used in error messages.
    wheel_radius, half_track : float
        r = 0.5 m (paper), b = 0.5 m (choice).
    platform_mass, platform_yaw_inertia : float
        6 kg, 19 kg·m² (paper).
    platform_roll_pitch_inertia : float
        10 kg·m² (choice; does not act in planar motion).
    d : float
        Axle midpoint to the platform's mass centre and arm mount, 1 m (paper).
    h : float
        Mount height above P, 0 m (choice).
    link_lengths, link_masses, link_inertias : tuple of float
        L = (1, 1) m, m = (1, 1) kg, I = (1, 1) kg·m² (paper; isotropic inertia is a choice).
    wheel_torque_limit, joint_torque_limits : float or None
        Optional actuator saturation (none by default).
    """
    L1, L2 = link_lengths
    platform = DifferentialDrivePlatform(
        wheel_radius=wheel_radius,
        half_track=half_track,
        inertia=RigidBodyInertia(
            platform_mass,
            np.array([d, 0.0, 0.0]),
            np.diag(
                [platform_roll_pitch_inertia, platform_roll_pitch_inertia, platform_yaw_inertia]
            ),
        ),
        wheel_torque_limit=wheel_torque_limit,
    )
    joints = (
        Joint(
            "joint1",
            JointType.REVOLUTE,
            np.array([0.0, 0.0, 1.0]),
            Transform(),
            joint_torque_limits[0],
        ),
        Joint(
            "joint2",
            JointType.REVOLUTE,
            np.array([0.0, -1.0, 0.0]),
            Transform.from_translation([0.0, 0.0, L1]),
            joint_torque_limits[1],
        ),
    )
    links = (
        Link(
            "link1",
            RigidBodyInertia(
                link_masses[0], np.array([0.0, 0.0, 0.5 * L1]), link_inertias[0] * np.eye(3)
            ),
        ),
        Link(
            "link2",
            RigidBodyInertia(
                link_masses[1], np.array([0.5 * L2, 0.0, 0.0]), link_inertias[1] * np.eye(3)
            ),
        ),
    )
    arm = Arm(joints, links, tip=Transform.from_translation([L2, 0.0, 0.0]))
    return MobileManipulator(name, platform, arm, mount=Transform.from_translation([d, 0.0, h]))


PRESETS = {"li_ge_wang_2008": li_ge_wang_2008}
"""Preset constructors by name (used by scenario files)."""
