r"""Arms and differential-drive platforms read from URDF files through Pinocchio's parser.

:func:`arm_from_urdf` converts the chain of joints between two named links of any URDF into a
frozen :class:`comanip.robots.description.Arm`; :func:`platform_from_urdf` reads a
differential-drive base (TIAGo) from the same file. The conversion runs once, when a scenario is
built: kinematics, controllers and the plant read the converted description, never the URDF.

Conversion (``arm_from_urdf``):

* The file is parsed by ``pinocchio.buildModelFromXML`` (kinematic tree and inertias only; no
  meshes are loaded). Pinocchio already merges links attached by *fixed* joints into their
  parent joint's body (``appendBodyToJoint``: inertias summed about a common point, frames kept).
* Every movable joint that is not on the chain (Panda's fingers, TIAGo's head and wheels, any
  joint above ``base_link``) is frozen at its neutral configuration with
  ``pinocchio.buildReducedModel``, which lumps the frozen subtrees into the chain bodies they
  hang from. Link k of the arm is therefore the rigid union of the chain's k-th child link and
  everything rigidly (or frozen) attached to it.
* Joint k: ``origin`` = the joint's placement in the previous joint's frame (for the first
  joint: in ``base_link``'s frame); axis from the joint's motion subspace in its own frame;
  revolute (URDF ``revolute`` and ``continuous``) or prismatic; anything else on the chain
  (``floating``, ``planar``, Pinocchio's ``spherical``, a helical or mimic joint) is refused,
  naming the joint. Position limits become ``Joint.lower/upper`` (none for ``continuous``),
  effort limits ``Joint.torque_limit`` (an effort of 0, "not given", means no limit).
* The link frame B_k is the joint's frame (Pinocchio's and URDF's convention: the child link
  frame is the joint frame), so ``Link.inertia`` is Pinocchio's lumped body inertia as is.
* The tip: the placement of ``tip_link`` in the last joint's frame, followed by an optional
  extra transform (the grasp frame on the flange).

Links with zero (lumped) mass on the chain are refused: every VDC body needs a positive mass
(DESIGN §2) and a massless link usually means a URDF written for kinematics only.

The platform (``platform_from_urdf``): the two wheel joints are the 1-DoF revolute joints whose
child link hangs from ``base_link`` with an axis parallel to base_link's y axis, one on each
side. The platform frame P is ``base_link``'s orientation at the axle midpoint (the mean of the
wheel joints' origins); ``half_track`` is half the distance between the wheel origins, the wheel
radius that of the wheel link's collision ``<cylinder>`` (read from the XML text: Pinocchio's
kinematic model carries no geometry). The platform inertia is everything that is not the arm --
``base_link`` and all links attached to it, the casters and the wheels -- lumped rigidly
(Pinocchio's reduced model with every joint but the arm's frozen), expressed in P. The wheels'
masses and their inertias as rigid parts of the base are thus included; only their spin about
the axle is neglected (the description's wheels are massless: DESIGN §3). The wheel torque limit
is the smaller of the wheel joints' effort limits.

``example-robot-data:NAME`` names a robot of the ``example-robot-data`` package (PyPI, installed
with ``pip install comanip[robots]``), which installs only data under
``site-packages/cmeel.prefix/share/example-robot-data/robots``: it is resolved from the
distribution's file list (:data:`KNOWN_ROBOTS`).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ConfigError, ModelError
from comanip.rigid_body import RigidBodyInertia
from comanip.robots.description import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    Transform,
)

__all__ = [
    "KNOWN_ROBOTS",
    "PACKAGE_PREFIX",
    "UrdfArm",
    "arm_from_urdf",
    "platform_from_urdf",
    "read_urdf",
    "resolve_urdf",
]

FloatArray = NDArray[np.float64]

PACKAGE_PREFIX = "example-robot-data:"
"""Prefix of a packaged robot name in ``robots[i].urdf``."""

KNOWN_ROBOTS: dict[str, str] = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur5_limited": "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "tiago": "tiago_description/robots/tiago_no_hand.urdf",
    "tiago_hand": "tiago_description/robots/tiago.urdf",
    "kinova": "kinova_description/robots/kinova.urdf",
    "z1": "z1_description/urdf/z1.urdf",
    "xarm": "xarm_description/urdf/xarm7.urdf",
}
"""Packaged robots by name: paths under example-robot-data's ``robots`` folder."""

_DATA_DIR = "share/example-robot-data/robots"
# Pinocchio's joint model names of the joints the description cannot hold, by URDF word.
_UNSUPPORTED = {
    "FreeFlyer": "floating",
    "Planar": "planar",
    "Spherical": "spherical",
    "SphericalZYX": "spherical",
    "Translation": "translation",
    "Helical": "helical",
    "Mimic": "mimic",
    "Composite": "composite",
    "Universal": "universal",
}
_AXIS_TOL = 1e-9
# Most link names listed in an "unknown link" message.
_MAX_LISTED = 12


def _robots_dir() -> Path:
    """example-robot-data's ``robots`` folder (ConfigError if the package is not installed)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ConfigError(
            "urdf: the example-robot-data package is not installed (install comanip[robots], "
            "i.e. pip install 'comanip[robots]')"
        ) from None
    for f in dist.files or ():
        text = str(f).replace("\\", "/")
        at = text.find(_DATA_DIR)
        if at >= 0:
            return Path(str(dist.locate_file(text[: at + len(_DATA_DIR)])))
    raise ConfigError(  # pragma: no cover - a broken installation
        "urdf: the example-robot-data distribution holds no share/example-robot-data/robots "
        "folder (reinstall comanip[robots])"
    )


def resolve_urdf(source: str, relative_to: Path | None = None) -> Path:
    """The URDF file named by ``source``.

    Parameters
    ----------
    source : str
        ``"example-robot-data:NAME"`` (a key of :data:`KNOWN_ROBOTS`) or a file path.
    relative_to : Path, optional
        Folder a relative file path is taken from (the scenario file's); default: the working
        directory.

    Raises
    ------
    ConfigError
        Unknown packaged robot (the message lists the known ones), package not installed, or
        missing file.
    """
    if source.startswith(PACKAGE_PREFIX):
        name = source[len(PACKAGE_PREFIX) :]
        if name not in KNOWN_ROBOTS:
            raise ConfigError(
                f"urdf: unknown robot {name!r} of example-robot-data "
                f"(known: {', '.join(sorted(KNOWN_ROBOTS))})"
            )
        path = _robots_dir() / KNOWN_ROBOTS[name]
    else:
        path = Path(source).expanduser()
        if not path.is_absolute() and relative_to is not None:
            path = relative_to / path
    if not path.is_file():
        raise ConfigError(f"urdf: file not found: {str(path)!r} (from {source!r})")
    return path


def read_urdf(source: str, relative_to: Path | None = None) -> tuple[Path, str]:
    """Resolve and read a URDF: ``(path, text)``."""
    path = resolve_urdf(source, relative_to)
    try:
        return path, path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"urdf: cannot read {str(path)!r}: {exc}") from None


def _pin() -> Any:
    import pinocchio

    return pinocchio


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Capture what C++ code (urdfdom) writes to file descriptor 2 while the block runs: the CLI
    prints exactly one error line, so the parser's own diagnostics are collected and the first
    one is put into the message instead."""
    lines: list[str] = []
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # pragma: no cover - no stderr descriptor: nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())


def _model(text: str, path: Path) -> Any:
    pin = _pin()
    try:
        with _captured_stderr() as diagnostics:
            return pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        errors = [d for d in diagnostics if d.startswith("Error:")]
        detail = errors[0].removeprefix("Error:").strip() if errors else first
        raise ConfigError(f"urdf: {str(path)!r} is not a valid URDF: {detail}") from None


def _link_names(model: Any) -> list[str]:
    pin = _pin()
    return [f.name for f in model.frames if f.type == pin.FrameType.BODY]


def _body_frame(model: Any, link: str, key: str, path: Path) -> Any:
    pin = _pin()
    if not model.existFrame(link, pin.FrameType.BODY):
        names = _link_names(model)
        shown = ", ".join(names[:_MAX_LISTED]) + (
            f", ... ({len(names)} links)" if len(names) > _MAX_LISTED else ""
        )
        raise ConfigError(f"{key}: unknown link {link!r} in {path.name} (links: {shown})")
    return model.frames[model.getFrameId(link, pin.FrameType.BODY)]


def _joint_word(model: Any, jid: int) -> str | None:
    """The URDF word of an unsupported joint type, or None for a 1-DoF joint."""
    short = model.joints[jid].shortname()
    for key, word in _UNSUPPORTED.items():
        if short == f"JointModel{key}":
            return word
    if model.joints[jid].nv != 1:
        return str(short)
    return None


def _chain(model: Any, base: Any, tip: Any, base_link: str, tip_link: str, path: Path) -> list[int]:
    """Joint ids from base_link (exclusive) to tip_link (inclusive), in order."""
    chain: list[int] = []
    jid = int(tip.parentJoint)
    while jid != int(base.parentJoint):
        if jid == 0:
            raise ConfigError(
                f"tip_link: link {tip_link!r} is not below base_link {base_link!r} in "
                f"{path.name} (no chain of joints leads from one to the other)"
            )
        chain.append(jid)
        jid = int(model.parents[jid])
    chain.reverse()
    if not chain:
        raise ConfigError(
            f"tip_link: no movable joint between base_link {base_link!r} and tip_link "
            f"{tip_link!r} in {path.name}"
        )
    return chain


def _check_types(model: Any, chain: Sequence[int], path: Path) -> None:
    for jid in chain:
        word = _joint_word(model, jid)
        if word is not None:
            raise ConfigError(
                f"urdf: joint {model.names[jid]!r} in {path.name} is a {word} joint; only "
                "revolute, continuous and prismatic joints can be on the chain"
            )


def _reduced(model: Any, keep: Sequence[int]) -> Any:
    """The model with every joint but ``keep`` frozen at its neutral configuration."""
    pin = _pin()
    lock = [j for j in range(1, model.njoints) if j not in set(keep)]
    if not lock:
        return model
    return pin.buildReducedModel(model, lock, pin.neutral(model))


def _transform(M: Any) -> Transform:
    R = np.array(M.rotation, dtype=float)
    # Re-orthonormalise the parser's rotation (built from rpy in double precision; this only
    # removes rounding so that Transform's 1e-9 check never trips on a long chain of fixed joints).
    u, _, vt = np.linalg.svd(R)
    return Transform(u @ vt, np.array(M.translation, dtype=float))


def _joint_axis(model: Any, jid: int) -> tuple[JointType, FloatArray]:
    """Kind and unit axis (in the joint frame) of a 1-DoF joint, from its motion subspace."""
    pin = _pin()
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    col = np.array(pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL))[
        :, model.joints[jid].idx_v
    ]
    lin, ang = col[:3], col[3:]
    if np.linalg.norm(lin) < _AXIS_TOL and abs(np.linalg.norm(ang) - 1.0) < _AXIS_TOL:
        return JointType.REVOLUTE, ang / np.linalg.norm(ang)
    if np.linalg.norm(ang) < _AXIS_TOL and abs(np.linalg.norm(lin) - 1.0) < _AXIS_TOL:
        return JointType.PRISMATIC, lin / np.linalg.norm(lin)
    raise ConfigError(  # pragma: no cover - the type check refuses such joints first
        f"urdf: joint {model.names[jid]!r}: motion subspace {col.tolist()} is neither a "
        "rotation nor a translation"
    )


def _child_link(model: Any, jid: int) -> str:
    """The URDF child link of joint ``jid`` (the first body frame on it)."""
    pin = _pin()
    for f in model.frames:
        if f.type == pin.FrameType.BODY and int(f.parentJoint) == jid:
            return str(f.name)
    return str(model.names[jid])  # pragma: no cover - the parser always makes the body frame


def _rigid_inertia(I: Any, where: str) -> RigidBodyInertia:
    try:
        return RigidBodyInertia(
            float(I.mass), np.array(I.lever, dtype=float), np.array(I.inertia, dtype=float)
        )
    except ModelError as exc:
        raise ConfigError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class UrdfArm:
    """An arm converted from a URDF and where it came from.

    Attributes
    ----------
    arm : Arm
        The converted chain (its ``tip`` includes the extra tip transform).
    path : Path
        The URDF file.
    base_link, tip_link : str
        The chain's end links.
    joint_names : tuple of str
        The chain's joints in order (the URDF names, also ``arm.joints[k].name``).
    """

    arm: Arm
    path: Path
    base_link: str
    tip_link: str
    joint_names: tuple[str, ...]


def arm_from_urdf(
    source: str,
    base_link: str,
    tip_link: str,
    *,
    tip: Transform | None = None,
    relative_to: Path | None = None,
) -> UrdfArm:
    """Convert the chain between two links of a URDF into an :class:`Arm` (module docstring).

    Parameters
    ----------
    source : str
        ``"example-robot-data:NAME"`` or a URDF file path.
    base_link, tip_link : str
        Names of the chain's first (fixed, the arm base) and last links.
    tip : Transform, optional
        Grasp frame in ``tip_link``'s frame (default: the identity).
    relative_to : Path, optional
        Folder of a relative path (the scenario file's).

    Raises
    ------
    ConfigError
        A missing file, an unknown packaged robot, unknown link names (the message lists the
        file's links), a tip not below the base, an unsupported joint on the chain, a chain
        link of zero mass.
    """
    path, text = read_urdf(source, relative_to)
    model = _model(text, path)
    base = _body_frame(model, base_link, "base_link", path)
    tip_frame = _body_frame(model, tip_link, "tip_link", path)
    chain = _chain(model, base, tip_frame, base_link, tip_link, path)
    _check_types(model, chain, path)
    names = tuple(str(model.names[j]) for j in chain)
    child_links = [_child_link(model, j) for j in chain]
    reduced = _reduced(model, chain)
    rids = [int(reduced.getJointId(n)) for n in names]
    rbase = reduced.frames[reduced.getFrameId(base_link, _pin().FrameType.BODY)]
    rtip = reduced.frames[reduced.getFrameId(tip_link, _pin().FrameType.BODY)]

    joints: list[Joint] = []
    links: list[Link] = []
    for k, (jid, name, child) in enumerate(zip(rids, names, child_links, strict=True)):
        placement = reduced.jointPlacements[jid]
        if k == 0:
            placement = rbase.placement.inverse() * placement
        kind, axis = _joint_axis(reduced, jid)
        jm = reduced.joints[jid]
        effort = float(reduced.effortLimit[jm.idx_v])
        lower: float | None = None
        upper: float | None = None
        if jm.nq == 1:  # continuous joints (nq = 2: cos, sin) have no position limits
            lo, hi = (
                float(reduced.lowerPositionLimit[jm.idx_q]),
                float(reduced.upperPositionLimit[jm.idx_q]),
            )
            lower = lo if math.isfinite(lo) and abs(lo) < 1e300 else None
            upper = hi if math.isfinite(hi) and abs(hi) < 1e300 else None
        torque = effort if math.isfinite(effort) and effort > 0.0 else None
        joints.append(Joint(name, kind, axis, _transform(placement), torque, lower, upper))
        inertia = reduced.inertias[jid]
        if not float(inertia.mass) > 0.0:
            raise ConfigError(
                f"urdf: link {child!r} (moved by joint {name!r}) in {path.name} has zero mass "
                "(with everything attached to it); every link on the chain needs a mass > 0"
            )
        links.append(Link(child, _rigid_inertia(inertia, f"urdf: link {child!r}")))
    tip_in_last = _transform(rtip.placement)
    if tip is not None:
        tip_in_last = Transform(tip_in_last.R @ tip.R, tip_in_last.p + tip_in_last.R @ tip.p)
    try:
        arm = Arm(tuple(joints), tuple(links), tip_in_last)
    except ModelError as exc:  # pragma: no cover - names are unique in a URDF
        raise ConfigError(f"urdf: {exc}") from None
    return UrdfArm(arm, path, base_link, tip_link, names)


def _wheel_radius(text: str, link: str, path: Path) -> float:
    """Radius of the first collision cylinder of ``link`` in the URDF text."""
    root = ET.fromstring(text)
    for el in root.iter("link"):
        if el.get("name") != link:
            continue
        for cyl in el.findall("collision/geometry/cylinder"):
            radius = cyl.get("radius")
            if radius is not None:
                return float(radius)
    raise ConfigError(
        f"urdf: wheel link {link!r} in {path.name} has no collision <cylinder> to read its "
        "radius from"
    )


@dataclass(frozen=True)
class UrdfPlatform:
    """A platform read from a URDF and the arm mount it implies.

    Attributes
    ----------
    platform : DifferentialDrivePlatform
    mount : Transform
        Pose of ``base_link`` (the arm base) in the platform frame P.
    wheel_joints : tuple of str
        (right, left) wheel joint names.
    """

    platform: DifferentialDrivePlatform
    mount: Transform
    wheel_joints: tuple[str, str]


def platform_from_urdf(
    source: str,
    base_link: str,
    arm_joints: Sequence[str],
    *,
    relative_to: Path | None = None,
) -> UrdfPlatform:
    """Read a differential-drive platform from a mobile manipulator's URDF (module docstring).

    Parameters
    ----------
    source : str
        ``"example-robot-data:NAME"`` or a URDF file path.
    base_link : str
        The platform body's link (also the arm's base link).
    arm_joints : sequence of str
        The arm chain's joints (not frozen into the platform: their subtree is the arm).
    relative_to : Path, optional
        Folder of a relative path.

    Raises
    ------
    ConfigError
        If base_link is unknown, or there are not exactly two wheel joints on it (1-DoF revolute
        joints whose axis is base_link's ±y, on either side), or a wheel has no collision
        cylinder.
    """
    pin = _pin()
    path, text = read_urdf(source, relative_to)
    model = _model(text, path)
    base = _body_frame(model, base_link, "base_link", path)
    base_joint = int(base.parentJoint)
    # The wheel joints: children of base_link's body, 1-DoF revolute, axis along base_link's y.
    wheels: list[tuple[float, str, FloatArray]] = []
    for jid in range(1, model.njoints):
        if int(model.parents[jid]) != base_joint or _joint_word(model, jid) is not None:
            continue
        if model.names[jid] in arm_joints:
            continue
        kind, axis = _joint_axis(model, jid)
        in_base = base.placement.inverse() * model.jointPlacements[jid]
        axis_base = np.array(in_base.rotation) @ axis
        if kind is JointType.REVOLUTE and abs(abs(axis_base[1]) - 1.0) < 1e-9:
            wheels.append(
                (
                    float(in_base.translation[1]),
                    str(model.names[jid]),
                    np.array(in_base.translation),
                )
            )
    wheels.sort()
    if len(wheels) != 2 or not wheels[0][0] < 0.0 < wheels[1][0]:
        found = [w[1] for w in wheels]
        raise ConfigError(
            f"platform_from_urdf: {path.name} has no differential drive on {base_link!r}: "
            "expected two revolute wheel joints with axes along its y axis, one on each side, "
            f"found {found}"
        )
    (_, right, p_right), (_, left, p_left) = wheels
    if abs(p_right[0] - p_left[0]) > 1e-9 or abs(p_right[2] - p_left[2]) > 1e-9:
        raise ConfigError(
            f"platform_from_urdf: wheel joints {right!r} and {left!r} in {path.name} are not on "
            f"one axle (origins {p_right.tolist()} and {p_left.tolist()} in {base_link!r})"
        )
    axle_mid = 0.5 * (p_right + p_left)
    half_track = 0.5 * float(np.linalg.norm(p_left - p_right))
    radii = [
        _wheel_radius(text, _child_link(model, model.getJointId(w)), path) for w in (right, left)
    ]
    if abs(radii[0] - radii[1]) > 1e-12:
        raise ConfigError(f"platform_from_urdf: wheels of different radii {radii} in {path.name}")
    # Everything but the arm frozen: the universe body then holds base_link, the wheels and all
    # fixed parts (in the root link's frame).
    arm_ids = [int(model.getJointId(n)) for n in arm_joints]
    reduced = _reduced(model, arm_ids)
    body = reduced.inertias[0]
    # base_link in the reduced root frame: all joints above it are frozen, so its placement is
    # a fixed transform.
    rdata = reduced.createData()
    pin.forwardKinematics(reduced, rdata, pin.neutral(reduced))
    pin.updateFramePlacements(reduced, rdata)
    oMb = rdata.oMf[reduced.getFrameId(base_link, pin.FrameType.BODY)]
    oMp = oMb * pin.SE3(np.eye(3), axle_mid)
    in_P = oMp.actInv(body)
    efforts = [
        float(model.effortLimit[model.joints[model.getJointId(w)].idx_v]) for w in (right, left)
    ]
    limit = min(efforts)
    try:
        platform = DifferentialDrivePlatform(
            wheel_radius=radii[0],
            half_track=half_track,
            inertia=_rigid_inertia(in_P, f"platform_from_urdf: {base_link!r}"),
            wheel_torque_limit=limit if math.isfinite(limit) and limit > 0.0 else None,
        )
    except ModelError as exc:
        raise ConfigError(f"platform_from_urdf: {exc}") from None
    mount = Transform.from_translation(-axle_mid)
    return UrdfPlatform(platform, mount, (right, left))
