"""The supervisor stage: each robot's own reaction to losing its grasp.

A robot that lets go of the object (a failure or a release event) knows it at once, before the
team controller is told (``detection_delay`` later): from the control step of its release its
command is replaced by its :class:`~comanip.control.safe_stop.SafeStop` (platform braking, arm
held with damping and gravity compensation). The stop is built at that step, after the team
controller's step, from the controller's ESTIMATES of the robot's bodies used for that step
(``diagnostics().theta_hat_bodies[i]``; ``fallback_thetas[i]`` for a controller that reports none),
never from the plant's truth. It ends when the controller is told of an attach of that robot.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.control.safe_stop import SafeStop, SafeStopSettings
from comanip.interfaces import Controller
from comanip.robots.description import MobileManipulator
from comanip.signals import Command, Measurement
from comanip.spatial import GRAVITY

__all__ = ["SafeStopSupervisor"]

FloatArray = NDArray[np.float64]


class SafeStopSupervisor:
    """Replaces the command of every released robot by its safe stop (module docstring).

    Parameters
    ----------
    robots : sequence of MobileManipulator
        The robots (geometry only).
    fallback_thetas : sequence of array_like, optional
        Per robot, (1 + n, 13) estimates to use when the controller's diagnostics report none.
    gravity : float
        Gravity the controller's estimates assume, m/s².
    settings : SafeStopSettings, optional
        Gains of every stop.
    """

    def __init__(
        self,
        robots: Sequence[MobileManipulator],
        fallback_thetas: Sequence[ArrayLike] | None = None,
        *,
        gravity: float = GRAVITY,
        settings: SafeStopSettings | None = None,
    ) -> None:
        self.robots = tuple(robots)
        self.fallback = (
            None if fallback_thetas is None else tuple(np.asarray(t) for t in fallback_thetas)
        )
        self.gravity = float(gravity)
        self.settings = settings
        # Released robots; None: the stop is built at the next command (after that step's
        # controller step, from its estimates of that step).
        self._stops: dict[int, SafeStop | None] = {}

    @property
    def stopped(self) -> tuple[int, ...]:
        """Robots currently driven by their safe stop."""
        return tuple(self._stops)

    def reset(self) -> None:
        """No robot stopped."""
        self._stops.clear()

    def on_release(self, robot: int, t: float) -> None:
        """Robot ``robot`` let go at ``t``: its safe stop takes over from this control step."""
        self._stops[robot] = None

    def on_detected(self, kind: str, robot: int, t: float) -> None:
        """The controller was told of ``kind`` for ``robot``: after an attach it drives the robot
        again."""
        if kind == "attach":
            self._stops.pop(robot, None)

    def command(
        self, controller: Controller, measurement: Measurement, command: Command
    ) -> Command:
        """``command`` with every released robot's torques replaced by its safe stop."""
        if not self._stops:
            return command
        tau = list(command.tau)
        for i, law in self._stops.items():
            if law is None:
                theta = np.asarray(controller.diagnostics(power_flows=False).theta_hat_bodies[i])
                if theta.size == 0 and self.fallback is not None:
                    theta = self.fallback[i]
                law = SafeStop(
                    self.robots[i],
                    theta,
                    measurement.q[i],
                    settings=self.settings,
                    gravity=self.gravity,
                )
                self._stops[i] = law
            tau[i] = law.command(measurement.q[i], measurement.zeta[i])
        return Command(tuple(tau))
