"""Frozen descriptions of nonholonomic mobile manipulators.

A :class:`MobileManipulator` is a differential-drive :class:`DifferentialDrivePlatform` carrying an
:class:`Arm` -- a serial chain of 1-DoF :class:`Joint` s and :class:`Link` s of any length --
through
a fixed mount transform. Frames (DESIGN §3):

* P, the platform frame, at the axle midpoint, x forward, z up, moving in the plane z = 0.
* The arm base frame, fixed in P by ``mount``.
* B_j, the frame of link j: its pose in the parent frame (P's arm base for j = 1, B_{j-1}
  otherwise) is ``joint.origin`` followed by the joint motion (a rotation ``axis_angle(axis, q)``
  for a revolute joint, a translation ``axis q`` for a prismatic one). The axis is expressed in B_j.
* E, the grasp (end-effector) frame, fixed in the last link frame by ``arm.tip``.

The configuration is ``q = (x, y, heading, q_1, ..., q_n)`` and the reduced velocity
``ζ = (v, ω, q̇_1, ..., q̇_n)``; actuators are ``τ = (τ_R, τ_L, τ_1, ..., τ_n)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ModelError
from comanip.rigid_body import RigidBodyInertia

__all__ = [
    "Arm",
    "DifferentialDrivePlatform",
    "Joint",
    "JointType",
    "Link",
    "MobileManipulator",
    "Transform",
]

FloatArray = NDArray[np.float64]

_UNIT_TOL = 1e-9


def _frozen(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise ModelError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Transform:
    """A rigid transform: orientation ``R`` (3×3 rotation) and position ``p`` of a child frame.

    Raises
    ------
    ModelError
        If R is not a rotation matrix (orthonormal, det +1, to 1e-9) or a value is not finite.
    """

    R: FloatArray = field(default_factory=lambda: np.eye(3))
    p: FloatArray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        R = _frozen(self.R, (3, 3), "Transform.R")
        p = _frozen(self.p, (3,), "Transform.p")
        ortho = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if ortho > 1e-9 or np.linalg.det(R) < 0.0:
            raise ModelError(
                f"Transform.R must be a rotation matrix: max |R^T R - I| = {ortho:.3g}, "
                f"det = {np.linalg.det(R):.6g}"
            )
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "p", p)

    @staticmethod
    def from_translation(p: ArrayLike) -> Transform:
        """A pure translation."""
        return Transform(np.eye(3), np.asarray(p, dtype=float))


class JointType(Enum):
    """Kind of a 1-DoF joint."""

    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


@dataclass(frozen=True)
class Joint:
    """A 1-DoF joint.

    Parameters
    ----------
    name : str
    kind : JointType
    axis : array_like, shape (3,)
        Unit axis, expressed in the child (link) frame.
    origin : Transform
        Pose of the joint (child) frame in the parent frame at q = 0.
    torque_limit : float or None
        Optional actuator saturation |τ| <= torque_limit (N·m or N).
    lower, upper : float or None
        Optional position limits ``lower <= q <= upper`` (rad or m; None: unlimited on that
        side). Inverse kinematics keeps start poses inside them (:mod:`comanip.robots.assembly`).
    """

    name: str
    kind: JointType
    axis: FloatArray
    origin: Transform = field(default_factory=Transform)
    torque_limit: float | None = None
    lower: float | None = None
    upper: float | None = None

    def __post_init__(self) -> None:
        axis = _frozen(self.axis, (3,), f"joint {self.name!r}: axis")
        norm = float(np.linalg.norm(axis))
        if abs(norm - 1.0) > _UNIT_TOL:
            raise ModelError(
                f"joint {self.name!r}: axis must be a unit vector, |axis| = {norm:.9g}"
            )
        if not isinstance(self.kind, JointType):
            raise ModelError(f"joint {self.name!r}: kind must be a JointType, got {self.kind!r}")
        if self.torque_limit is not None and not (
            np.isfinite(self.torque_limit) and self.torque_limit > 0.0
        ):
            raise ModelError(
                f"joint {self.name!r}: torque_limit must be > 0 and finite or None, "
                f"got {self.torque_limit}"
            )
        for side in ("lower", "upper"):
            value = getattr(self, side)
            if value is None:
                continue
            if not np.isfinite(value):
                raise ModelError(
                    f"joint {self.name!r}: {side} limit must be finite or None, got {value}"
                )
            object.__setattr__(self, side, float(value))
        if self.lower is not None and self.upper is not None and not self.lower <= self.upper:
            raise ModelError(
                f"joint {self.name!r}: lower limit {self.lower} must be <= upper limit {self.upper}"
            )
        object.__setattr__(self, "axis", axis)

    @property
    def prismatic(self) -> bool:
        """True for a prismatic joint."""
        return self.kind is JointType.PRISMATIC

    def motion_vector(self) -> FloatArray:
        """The 6-D joint motion vector z in the child frame: [0; a] or [a; 0]."""
        z = np.zeros(6)
        if self.prismatic:
            z[:3] = self.axis
        else:
            z[3:] = self.axis
        return z


@dataclass(frozen=True)
class Link:
    """A rigid link: its inertia expressed in the link frame B_j."""

    name: str
    inertia: RigidBodyInertia

    def __post_init__(self) -> None:
        if not isinstance(self.inertia, RigidBodyInertia):
            raise ModelError(f"link {self.name!r}: inertia must be a RigidBodyInertia")


@dataclass(frozen=True)
class Arm:
    """A serial chain: ``joints[j]`` moves ``links[j]``; ``tip``: grasp frame in the last link."""

    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    tip: Transform = field(default_factory=Transform)

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "links", tuple(self.links))
        if len(self.joints) == 0:
            raise ModelError("arm.joints must hold at least one joint")
        if len(self.joints) != len(self.links):
            raise ModelError(
                f"arm: {len(self.joints)} joints but {len(self.links)} links; "
                "every joint moves exactly one link"
            )
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            raise ModelError(f"arm.joints: names must be unique, got {names}")

    @property
    def n_joints(self) -> int:
        """Number of arm joints."""
        return len(self.joints)


@dataclass(frozen=True)
class DifferentialDrivePlatform:
    """A differential-drive platform without side slip (massless wheels).

    Parameters
    ----------
    wheel_radius : float
        r, m (> 0).
    half_track : float
        b, half the distance between the wheels, m (> 0).
    inertia : RigidBodyInertia
        Body inertia in the platform frame P (at the axle midpoint).
    wheel_torque_limit : float or None
        Optional saturation |τ_R|, |τ_L| <= limit, N·m.
    """

    wheel_radius: float
    half_track: float
    inertia: RigidBodyInertia
    wheel_torque_limit: float | None = None

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "half_track"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ModelError(f"platform.{name} must be > 0 and finite, got {value}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.inertia, RigidBodyInertia):
            raise ModelError("platform.inertia must be a RigidBodyInertia")
        lim = self.wheel_torque_limit
        if lim is not None and not (np.isfinite(lim) and lim > 0.0):
            raise ModelError(f"platform.wheel_torque_limit must be > 0 or None, got {lim}")

    def wheel_map(self) -> FloatArray:
        """2×2 matrix mapping wheel torques (τ_R, τ_L) to (F_v, M_ω) (DESIGN §3)."""
        r, b = self.wheel_radius, self.half_track
        return np.array([[1.0 / r, 1.0 / r], [b / r, -b / r]])

    def wheel_torques(self, F_v: float, M_omega: float) -> tuple[float, float]:
        """Wheel torques ``τ_R,L = (r/2)(F_v ± M_ω/b)`` for forward force F_v, yaw moment M_ω."""
        r, b = self.wheel_radius, self.half_track
        return 0.5 * r * (F_v + M_omega / b), 0.5 * r * (F_v - M_omega / b)


@dataclass(frozen=True)
class MobileManipulator:
    """A differential-drive platform carrying a serial arm.

    Parameters
    ----------
    name : str
    platform : DifferentialDrivePlatform
    arm : Arm
    mount : Transform
        Pose of the arm base frame in the platform frame P.
    """

    name: str
    platform: DifferentialDrivePlatform
    arm: Arm
    mount: Transform = field(default_factory=Transform)

    @property
    def n_joints(self) -> int:
        """Number of arm joints n."""
        return self.arm.n_joints

    @property
    def n_dof(self) -> int:
        """Length of the reduced velocity ζ = (v, ω, q̇_1..n): 2 + n."""
        return 2 + self.arm.n_joints

    @property
    def nq(self) -> int:
        """Length of the configuration q = (x, y, heading, q_1..n): 3 + n."""
        return 3 + self.arm.n_joints

    @property
    def n_bodies(self) -> int:
        """Number of rigid bodies with inertia: the platform and the links (1 + n)."""
        return 1 + self.arm.n_joints

    def body_inertias(self) -> tuple[RigidBodyInertia, ...]:
        """True inertias of (platform, link 1, ..., link n), each in its own frame."""
        return (self.platform.inertia, *(link.inertia for link in self.arm.links))

    def input_matrix(self) -> FloatArray:
        """``B^T``: maps actuator torques τ = (τ_R, τ_L, τ_1..n) to generalized forces
        (F_v, M_ω, τ_1..n) dual to ζ."""
        Bt = np.eye(self.n_dof)
        Bt[:2, :2] = self.platform.wheel_map()
        return Bt

    def position_limits(self) -> tuple[FloatArray, FloatArray]:
        """Arm joint position limits (lower, upper), each shape (n,); ∓inf where none."""
        lower = np.array([-np.inf if j.lower is None else j.lower for j in self.arm.joints])
        upper = np.array([np.inf if j.upper is None else j.upper for j in self.arm.joints])
        return lower, upper

    def torque_limits(self) -> FloatArray:
        """Per-actuator saturation limits (inf where none)."""
        lim = np.full(self.n_dof, np.inf)
        if self.platform.wheel_torque_limit is not None:
            lim[:2] = self.platform.wheel_torque_limit
        for k, joint in enumerate(self.arm.joints):
            if joint.torque_limit is not None:
                lim[2 + k] = joint.torque_limit
        return lim
