"""What a run looks like: robot shapes from the descriptions, placed by the project's kinematics.

This module is the one implementation of "the robot geometry at q" that the browser replay
(:mod:`comanip.replay`), the animations (:mod:`comanip.animate`) and Fig. 3
(:func:`comanip.plots.fig_path`) all draw.

Shapes. The descriptions carry kinematics and inertia only, so the shapes are simple and derived
from them: per robot,

* the platform (rigid in P): two wheels (cylinders of the wheel radius r, axis along P's y, at
  y = ±b), a chassis box from behind the axle to past the arm mount, and -- when the mount is more
  than a wheel radius ahead of the axle -- a caster wheel under the front, so the body visibly
  rests on the floor;
* the arm: one cylinder per link from its joint to the next joint (or to the grasp frame), and a
  sphere at every joint; a fixed offset from the mount to the first joint is drawn the same way;
* the grasp frame E: a small triad of axes.

The object is a disc when its grasps lie on a circle about O (the circular layouts), else a box
around its grasp points.

The floor. P moves in the plane z = 0 at the axle (DESIGN §3), so the wheels' lowest points are a
wheel radius below it: the floor is drawn there, at ``z = -max(wheel radius)``. This changes no
coordinate of the model or the results; it only puts the ground where the drawn wheels touch it.

Poses come from :func:`comanip.robots.kinematics.chain_poses` on the recorded q (no Pinocchio), the
object's from the recorded X_o, the recorded grasp points from
:func:`comanip.payload.grasp_poses`; the robots come from the resolved scenario saved in
``meta.json`` (:func:`comanip.scenario.model.parse_scenario`,
:func:`comanip.scenario.build.build_robot`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ComanipError, ConfigError
from comanip.payload import Payload, grasp_poses, object_rotation
from comanip.results import SimResult, load_result
from comanip.robots.description import MobileManipulator
from comanip.robots.kinematics import chain_poses

__all__ = [
    "ROBOT_COLOURS",
    "Box",
    "Cylinder",
    "ReplayScene",
    "RobotPose",
    "RobotShape",
    "SceneEvent",
    "Shape",
    "frame_times",
    "load_scene",
    "object_shape",
    "robot_pose",
    "robot_shape",
    "scene_from_result",
    "shape_json",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ROBOT_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
)
"""Robot colours, in robot order, in every drawing (matplotlib's tab10 without its red, which
marks the actual object path)."""

# Below this a segment (e.g. a mount that coincides with the first joint) is not drawn.
_MIN_SEGMENT = 1e-9


@dataclasses.dataclass(frozen=True)
class Box:
    """A box aligned with its body frame: ``center`` and full edge lengths ``size`` (m)."""

    name: str
    center: FloatArray
    size: FloatArray


@dataclasses.dataclass(frozen=True)
class Cylinder:
    """A cylinder in its body frame: ``center``, unit ``axis``, ``radius`` and ``length`` (m)."""

    name: str
    center: FloatArray
    axis: FloatArray
    radius: float
    length: float


Shape = Box | Cylinder


@dataclasses.dataclass(frozen=True)
class RobotShape:
    """The drawn shape of one robot.

    Attributes
    ----------
    platform_parts : tuple of Box or Cylinder
        Parts rigid in the platform frame P (coordinates in P).
    link_radius, joint_radius : float
        Radius of the link cylinders and of the joint spheres, m.
    frame_length : float
        Length of the axes drawn at the grasp frame, m.
    wheel_radius : float
        r, m: where the floor is (a wheel radius below P).
    """

    platform_parts: tuple[Shape, ...]
    link_radius: float
    joint_radius: float
    frame_length: float
    wheel_radius: float

    def to_json(self) -> dict[str, Any]:
        """Plain values for the browser replay."""
        return {
            "platform_parts": [shape_json(s) for s in self.platform_parts],
            "link_radius": self.link_radius,
            "joint_radius": self.joint_radius,
            "frame_length": self.frame_length,
        }


def shape_json(shape: Shape) -> dict[str, Any]:
    """Plain values of a shape (for the browser replay)."""
    if isinstance(shape, Box):
        return {
            "kind": "box",
            "name": shape.name,
            "center": _rounded(shape.center),
            "size": _rounded(shape.size),
        }
    return {
        "kind": "cylinder",
        "name": shape.name,
        "center": _rounded(shape.center),
        "axis": _rounded(shape.axis),
        "radius": round(shape.radius, 6),
        "length": round(shape.length, 6),
    }


def _rounded(a: FloatArray) -> list[float]:
    return [round(float(v), 6) for v in a]


def robot_shape(robot: MobileManipulator) -> RobotShape:
    """The drawn shape of ``robot`` (see the module docstring), scaled by its wheel size."""
    r = robot.platform.wheel_radius
    b = robot.platform.half_track
    size = max(r, b)
    wheel_width = min(0.3 * b, 0.25 * size)
    mount_x = float(robot.mount.p[0])
    margin = 0.5 * size
    x_lo = min(0.0, mount_x) - margin
    x_hi = max(0.0, mount_x) + margin
    chassis_width = 2.0 * max(b - 0.5 * wheel_width - 0.05 * size, 0.2 * b)
    chassis_height = 0.4 * size
    across = np.array([0.0, 1.0, 0.0])  # wheel axles are along P's y
    parts: list[Shape] = [
        Box(
            "chassis",
            np.array([0.5 * (x_lo + x_hi), 0.0, 0.0]),
            np.array([x_hi - x_lo, chassis_width, chassis_height]),
        ),
        Cylinder(
            "wheel_right", np.array([0.0, -b, 0.0]), np.array([0.0, 1.0, 0.0]), r, wheel_width
        ),
        Cylinder("wheel_left", np.array([0.0, b, 0.0]), np.array([0.0, 1.0, 0.0]), r, wheel_width),
    ]
    if mount_x > r:
        # A differential drive with its body ahead of the axle needs a third support.
        caster_r = 0.25 * r
        x_c = x_hi - 0.5 * margin
        parts.append(
            Cylinder(
                "caster",
                np.array([x_c, 0.0, -r + caster_r]),
                across,
                caster_r,
                0.5 * wheel_width,
            )
        )
        strut_height = r - caster_r
        parts.append(
            Box(
                "caster_strut",
                np.array([x_c, 0.0, -0.5 * strut_height]),
                np.array([0.3 * caster_r, 0.3 * caster_r, strut_height]),
            )
        )
    return RobotShape(
        platform_parts=tuple(parts),
        link_radius=0.12 * size,
        joint_radius=0.18 * size,
        frame_length=0.5 * size,
        wheel_radius=r,
    )


@dataclasses.dataclass(frozen=True)
class RobotPose:
    """World placement of one robot at one configuration.

    Attributes
    ----------
    platform_R, platform_p : ndarray, shapes (3, 3), (3,)
        Pose of the platform frame P.
    points : ndarray, shape (n + 2, 3)
        The arm's chain of points: the mount, the origin of every link frame (its joint), and the
        grasp frame E. Segment j joins ``points[j]`` and ``points[j + 1]``: segment 0 is the fixed
        offset from the mount to joint 1, segment j >= 1 is link j.
    grasp_R : ndarray, shape (3, 3)
        Orientation of the grasp frame E; ``points[-1]`` is its origin (the tip).
    """

    platform_R: FloatArray
    platform_p: FloatArray
    points: FloatArray
    grasp_R: FloatArray

    @property
    def tip(self) -> FloatArray:
        """The grasp point (origin of E), world coordinates."""
        return np.asarray(self.points[-1])

    def segments(self) -> list[tuple[FloatArray, FloatArray]]:
        """(start, end) of every drawn arm segment (zero-length ones left out)."""
        out = []
        for a, b in zip(self.points[:-1], self.points[1:], strict=True):
            if float(np.linalg.norm(b - a)) > _MIN_SEGMENT:
                out.append((a, b))
        return out


def robot_pose(robot: MobileManipulator, q: ArrayLike) -> RobotPose:
    """Where every part of ``robot`` is at ``q = (x, y, heading, q_1..n)``.

    Uses :func:`comanip.robots.kinematics.chain_poses`: the same forward kinematics as the
    controllers.
    """
    poses = chain_poses(robot, q)
    mount = poses.p_W[0] + poses.R_W[0] @ robot.mount.p
    points = np.vstack([mount[None, :], poses.p_W[1:]])
    return RobotPose(poses.R_W[0].copy(), poses.p_W[0].copy(), points, poses.R_W[-1].copy())


def object_shape(payload: Payload) -> Shape:
    """The drawn object: a disc through grasps on a circle about O (3 or more), else a box
    around the grasp points (at least 0.3 m wide and 0.15 m thick)."""
    pts = np.array([g.position for g in payload.grasps])
    radii = np.linalg.norm(pts[:, :2], axis=1)
    flat = float(np.ptp(pts[:, 2])) < 1e-9
    if len(pts) >= 3 and flat and float(np.ptp(radii)) < 1e-9 and float(radii[0]) > 0.0:
        return Cylinder(
            "object",
            np.array([0.0, 0.0, float(pts[0, 2])]),
            np.array([0.0, 0.0, 1.0]),
            float(radii[0]),
            0.15,
        )
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = np.maximum(hi - lo, [0.3, 0.3, 0.15])
    return Box("object", 0.5 * (lo + hi), size)


@dataclasses.dataclass(frozen=True)
class SceneEvent:
    """An applied event of a run: ``kind`` is release, attach or payload_change."""

    time: float
    kind: str
    robot: int | None

    def label(self, names: tuple[str, ...]) -> str:
        """E.g. "release robot2 at 5.000 s"."""
        who = ""
        if self.robot is not None:
            who = f" {names[self.robot] if self.robot < len(names) else self.robot}"
        return f"{self.kind}{who} at {self.time:.3f} s"


def frame_times(t: FloatArray, fps: float) -> FloatArray:
    """Instants of the frames of a video or replay at ``fps`` frames per simulated second.

    ``round(duration × fps)`` frames (at least 2) evenly spread from the first to the last
    recorded instant, so the first frame shows the start and the last the final pose.

    Raises
    ------
    ConfigError
        If fps is not a positive finite number, or there are fewer than 2 samples.
    """
    if not (np.isfinite(fps) and fps > 0.0):
        raise ConfigError(f"--fps: must be a positive number of frames per second, got {fps}")
    if t.shape[0] < 2:
        raise ConfigError(f"result has {t.shape[0]} samples; a replay needs at least 2")
    duration = float(t[-1] - t[0])
    n = max(2, round(duration * fps))
    return np.linspace(float(t[0]), float(t[-1]), n)


@dataclasses.dataclass(frozen=True)
class ReplayScene:
    """A saved result with what is needed to draw it.

    Attributes
    ----------
    result : SimResult
    robots : tuple of MobileManipulator
        Rebuilt from the resolved scenario in ``meta.json``.
    payload : Payload
    shapes : tuple of RobotShape
    object_shape : Box or Cylinder
    events : tuple of SceneEvent
        The applied events (``meta.json`` "events"), in time order.
    attached : ndarray of bool, shape (n_samples, N)
        Whether robot i holds the object at sample k (``extras["attached"]``; all True for a run
        without events, where every grasp is closed throughout).
    drawable : ndarray of int, shape (n_samples,)
        For each sample, the last sample at or before it whose q and X_o are all finite (the
        first finite one before any), which is what is drawn for it.
    """

    result: SimResult
    robots: tuple[MobileManipulator, ...]
    payload: Payload
    shapes: tuple[RobotShape, ...]
    object_shape: Shape
    events: tuple[SceneEvent, ...]
    attached: BoolArray
    drawable: NDArray[np.intp]

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.robots)

    @property
    def floor_z(self) -> float:
        """Height of the drawn floor: where the largest wheels touch it."""
        return -max(s.wheel_radius for s in self.shapes)

    @property
    def names(self) -> tuple[str, ...]:
        """Robot names (from the result, else from the descriptions)."""
        if len(self.result.robot_names) == self.n_robots:
            return tuple(self.result.robot_names)
        return tuple(r.name for r in self.robots)

    def sample_at(self, time: float) -> int:
        """Index of the recorded sample nearest to ``time`` that can be drawn.

        A run that diverged may end on samples with non-finite q or X_o; those show the last
        drawable sample before them (the picture freezes where the numbers stop).
        """
        t = self.result.t
        k = int(np.searchsorted(t, time))
        if k <= 0:
            k = 0
        elif k >= t.shape[0]:
            k = int(t.shape[0] - 1)
        elif (t[k] - time) >= (time - t[k - 1]):
            k -= 1
        return int(self.drawable[k])

    def robot_pose(self, i: int, k: int) -> RobotPose:
        """Pose of robot i at sample k."""
        return robot_pose(self.robots[i], self.result.q[i][k])

    def object_pose(self, k: int) -> tuple[FloatArray, FloatArray]:
        """(R_WO, p) of the object at sample k."""
        X = self.result.X_o[k]
        return object_rotation(self.payload, X), np.asarray(X[:3], dtype=float)

    def grasp_points(self, k: int) -> FloatArray:
        """The recorded grasp points at sample k (from the object pose), shape (N, 3)."""
        return np.asarray(grasp_poses(self.payload, self.result.X_o[k])[:, :3])

    def released(self, i: int, k: int) -> bool:
        """True when robot i does not hold the object at sample k."""
        return not bool(self.attached[k, i])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Axis-aligned box (lo, hi) holding every robot point and the object path."""
        pts = [self.result.X_o[:, :3], self.result.X_d[:, :3]]
        stride = max(1, self.result.n_samples // 200)
        for i in range(self.n_robots):
            for k in np.unique(self.drawable[::stride]):
                pose = self.robot_pose(i, int(k))
                pts.append(pose.points)
                pts.append(pose.platform_p[None, :])
        allp = np.vstack(pts)
        allp = allp[np.all(np.isfinite(allp), axis=1)]
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        pad = max(s.wheel_radius + s.frame_length for s in self.shapes)
        lo = lo - pad
        hi = hi + pad
        lo[2] = self.floor_z
        return lo, hi


def _events(meta: Mapping[str, Any], n_robots: int) -> tuple[SceneEvent, ...]:
    out = []
    for ev in meta.get("events", []) or []:
        if not (isinstance(ev, Mapping) and "time" in ev):
            continue
        robot = ev.get("robot")
        robot_index = int(robot) if robot is not None and 0 <= int(robot) < n_robots else None
        out.append(SceneEvent(float(ev["time"]), str(ev.get("kind", "")), robot_index))
    return tuple(sorted(out, key=lambda e: e.time))


def scene_from_result(result: SimResult, where: str = "result") -> ReplayScene:
    """Rebuild the robots and the object of a result from its resolved scenario.

    Parameters
    ----------
    result : SimResult
    where : str
        Names the result in error messages (e.g. its directory).

    Raises
    ------
    ConfigError
        If the saved scenario cannot be rebuilt, or it disagrees with the recorded arrays.
    """
    from comanip.scenario.build import build_payload, build_robot
    from comanip.scenario.model import parse_scenario

    try:
        sc = parse_scenario(result.scenario)
        robots = tuple(build_robot(spec, i) for i, spec in enumerate(sc.robots))
        payload = build_payload(sc.payload)
    except ComanipError as exc:
        raise ConfigError(f"{where}/meta.json: scenario cannot be rebuilt: {exc}") from exc
    if len(robots) != result.n_robots:
        raise ConfigError(
            f"{where}/meta.json: the scenario has {len(robots)} robots but result.npz holds "
            f"q for {result.n_robots}"
        )
    for i, (robot, q) in enumerate(zip(robots, result.q, strict=True)):
        if q.ndim != 2 or q.shape[1] != robot.nq:
            raise ConfigError(
                f"{where}/result.npz: q_{i} has shape {q.shape}; robot {robot.name!r} needs "
                f"(n, {robot.nq})"
            )
    n, N = result.n_samples, len(robots)
    mask = result.extras.get("attached")
    if mask is not None and np.shape(mask) == (n, N):
        attached = np.asarray(mask).astype(bool)
    else:
        attached = np.ones((n, N), dtype=bool)
    finite = np.all(np.isfinite(result.X_o), axis=1)
    for q in result.q:
        finite &= np.all(np.isfinite(q), axis=1)
    if not finite.any():
        raise ConfigError(f"{where}/result.npz: no sample with finite q and X_o to draw")
    index = np.where(finite, np.arange(n), -1)
    drawable = np.maximum.accumulate(index)
    drawable[drawable < 0] = int(np.argmax(finite))
    return ReplayScene(
        result=result,
        robots=robots,
        payload=payload,
        shapes=tuple(robot_shape(r) for r in robots),
        object_shape=object_shape(payload),
        events=_events(result.meta, N),
        attached=attached,
        drawable=drawable,
    )


def load_scene(directory: str | os.PathLike[str]) -> ReplayScene:
    """:func:`scene_from_result` of the result saved in ``directory``.

    Raises
    ------
    ConfigError
        If the directory holds no readable result, or its scenario cannot be rebuilt.
    """
    result = load_result(directory)
    if result.n_samples < 2:
        raise ConfigError(
            f"{directory}: the result has {result.n_samples} samples; drawing it needs at least 2"
        )
    return scene_from_result(result, str(directory))
