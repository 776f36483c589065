"""The robot geometry of :mod:`comanip.viz.geometry` drawn on matplotlib 3-D axes.

Used by Fig. 3 (:func:`comanip.plots.fig_path`: robots at a few instants) and by
``comanip animate`` (:mod:`comanip.animate`: one frame per instant). A :class:`RobotArtist` holds
the artists of one robot and moves them with :meth:`RobotArtist.update`, so an animation changes
vertices instead of rebuilding the axes every frame.

Platform parts are filled polygons (boxes: 6 faces; cylinders: two 16-gon caps and the side
quads), the arm is one polyline through the chain of points (mount, joints, grasp point) with a
dot at every joint, the grasp frame three short lines (x red, y green, z blue). A robot that has
let go of the object is drawn grey and see-through, without its grasp frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comanip.viz.geometry import Box, Cylinder, RobotPose, RobotShape, Shape

__all__ = [
    "RELEASED_COLOUR",
    "ObjectArtist",
    "RobotArtist",
    "axis_limits",
    "shape_polygons",
]

FloatArray = NDArray[np.float64]

RELEASED_COLOUR = "#9a9a9a"
RELEASED_ALPHA = 0.35
_CIRCLE_SIDES = 16
_AXIS_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")
_WHEEL_COLOUR = "#303030"


def _orthonormal(axis: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors completing ``axis`` to an orthonormal basis."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def shape_polygons(shape: Shape, R: FloatArray, p: FloatArray) -> list[FloatArray]:
    """World-frame polygons (each (m, 3)) of a shape whose body frame is at (R, p)."""
    polys: list[FloatArray] = []
    if isinstance(shape, Box):
        h = 0.5 * shape.size
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners = shape.center + signs * h  # index = 4 ix + 2 iy + iz
        faces = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))
        for f in faces:
            polys.append(corners[list(f)])
    else:
        assert isinstance(shape, Cylinder)
        a = shape.axis / np.linalg.norm(shape.axis)
        u, v = _orthonormal(a)
        ang = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_SIDES, endpoint=False)
        ring = shape.radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
        top = shape.center + 0.5 * shape.length * a + ring
        bottom = shape.center - 0.5 * shape.length * a + ring
        polys += [top, bottom]
        for j in range(_CIRCLE_SIDES):
            k = (j + 1) % _CIRCLE_SIDES
            polys.append(np.array([top[j], top[k], bottom[k], bottom[j]]))
    return [pt @ R.T + p for pt in polys]


def _is_wheel(shape: Shape) -> bool:
    return shape.name.startswith(("wheel", "caster"))


class RobotArtist:
    """The artists of one robot on 3-D axes.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D
    shape : RobotShape
    colour : str
        The robot's colour (grey once released).
    label : str or None
        Legend label (given to the arm line).
    alpha : float
        Opacity while holding the object.
    """

    def __init__(
        self,
        ax: Any,
        shape: RobotShape,
        colour: str,
        label: str | None = None,
        alpha: float = 1.0,
    ) -> None:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.ax = ax
        self.shape = shape
        self.colour = colour
        self.alpha = alpha
        self.body = Poly3DCollection([], edgecolor="0.15", linewidths=0.3)
        self.wheels = Poly3DCollection([], edgecolor="0.1", linewidths=0.2)
        ax.add_collection3d(self.body)
        ax.add_collection3d(self.wheels)
        (self.arm,) = ax.plot([], [], [], "-", lw=3.0, solid_capstyle="round", label=label)
        (self.joints,) = ax.plot([], [], [], "o", ms=4.0, color="0.25")
        self.frame_axes = [ax.plot([], [], [], "-", lw=1.2, color=c)[0] for c in _AXIS_COLOURS]
        self.released: bool | None = None
        self.pose: RobotPose | None = None

    def update(self, pose: RobotPose, released: bool = False) -> None:
        """Move the artists to ``pose``; ``released`` draws the robot as let go."""
        self.pose = pose
        R, p = pose.platform_R, pose.platform_p
        body: list[FloatArray] = []
        wheels: list[FloatArray] = []
        for part in self.shape.platform_parts:
            (wheels if _is_wheel(part) else body).extend(shape_polygons(part, R, p))
        self.body.set_verts(body)
        self.wheels.set_verts(wheels)
        pts = pose.points
        self.arm.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
        inner = pts[1:-1]
        self.joints.set_data_3d(inner[:, 0], inner[:, 1], inner[:, 2])
        L = self.shape.frame_length
        for j, line in enumerate(self.frame_axes):
            end = pose.tip + L * pose.grasp_R[:, j]
            line.set_data_3d([pose.tip[0], end[0]], [pose.tip[1], end[1]], [pose.tip[2], end[2]])
            line.set_visible(not released)
        if released != self.released:
            self.released = released
            colour = RELEASED_COLOUR if released else self.colour
            alpha = RELEASED_ALPHA if released else self.alpha
            self.body.set_facecolor(colour)
            self.body.set_alpha(alpha)
            self.wheels.set_facecolor(RELEASED_COLOUR if released else _WHEEL_COLOUR)
            self.wheels.set_alpha(alpha)
            self.arm.set_color(colour)
            self.arm.set_alpha(alpha)
            self.joints.set_alpha(alpha)

    def tip_line(self) -> Any:
        """The arm's polyline, whose last vertex is the grasp point (tests read it back)."""
        return self.arm


class ObjectArtist:
    """The object (a box or a disc) on 3-D axes."""

    def __init__(self, ax: Any, shape: Shape, colour: str = "#d4a017", alpha: float = 0.9):
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        self.shape = shape
        self.poly = Poly3DCollection(
            [], facecolor=colour, edgecolor="0.2", linewidths=0.3, alpha=alpha
        )
        ax.add_collection3d(self.poly)

    def update(self, R: FloatArray, p: FloatArray) -> None:
        """Place the object's frame O at (R, p)."""
        self.poly.set_verts(shape_polygons(self.shape, R, p))


def axis_limits(
    ax: Any, lo: Sequence[float] | FloatArray, hi: Sequence[float] | FloatArray
) -> None:
    """Set the 3-D limits to the box (lo, hi) with equal scale on every axis (true shapes)."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    ax.set_xlim(lo_a[0], hi_a[0])
    ax.set_ylim(lo_a[1], hi_a[1])
    ax.set_zlim(lo_a[2], hi_a[2])
    ax.set_box_aspect(tuple(np.maximum(hi_a - lo_a, 1e-6)))
