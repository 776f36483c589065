"""Seeing a run: the robot geometry shared by the 3-D replay, the animations and the figures.

* :mod:`comanip.viz.geometry` -- the ONE implementation of "what a robot looks like at q": simple
  shapes (boxes, cylinders, segments) from the frozen robot descriptions, placed with the project's
  own kinematics (:func:`comanip.robots.kinematics.chain_poses`), and the scene of a saved result
  (robots, object, grasps, events, attachment) rebuilt without Pinocchio;
* :mod:`comanip.viz.mpl3d` -- that geometry drawn on matplotlib 3-D axes (Fig. 3, ``comanip
  animate``);
* :mod:`comanip.viz.chromium` -- a small driver of the system's headless Chromium over the
  DevTools pipe (tests, benchmark and the README screenshot of ``comanip replay``).
"""

from comanip.viz.geometry import (
    ReplayScene,
    RobotPose,
    RobotShape,
    load_scene,
    robot_pose,
    robot_shape,
    scene_from_result,
)

__all__ = [
    "ReplayScene",
    "RobotPose",
    "RobotShape",
    "load_scene",
    "robot_pose",
    "robot_shape",
    "scene_from_result",
]
