"""The contracts between the stages of a run: what a controller and a plant must offer.

The runner (:func:`comanip.sim.simulate`) knows a controller and a plant only through these
Protocols, so a controller can be driven by another simulator or a robot, and another plant (a
second physics engine, a compiled backend) plugs into the same loop::

    trajectory -> sensors -> controller -> supervisor -> actuators -> plant -> recorder

Everything that passes between them is plain data (:mod:`comanip.signals`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from comanip.rigid_body import RigidBodyInertia
from comanip.signals import Command, ControllerDiagnostics, Measurement

__all__ = [
    "Controller",
    "Plant",
    "PlantStateLike",
    "ReconfigurableController",
]

FloatArray = NDArray[np.float64]


@runtime_checkable
class Controller(Protocol):
    """What every comanip controller offers (and all a simulator may use)."""

    @property
    def period(self) -> float:
        """Control period, s; the command is held constant over it (zero-order hold)."""
        ...

    def reset(self, measurement: Measurement) -> None:
        """Return to the initial estimates and forget the past; check the measurement's shapes."""
        ...

    def step(self, t: float, measurement: Measurement) -> Command:
        """The actuator command for time t from the measurement taken at t."""
        ...

    def diagnostics(self, power_flows: bool = True) -> ControllerDiagnostics:
        """Internal quantities of the last :meth:`step`; ``power_flows=False`` may skip the
        (costly) virtual power flows, leaving empty arrays in their place."""
        ...


@runtime_checkable
class ReconfigurableController(Controller, Protocol):
    """A controller that can be told of grasps that open and close at run time (optional).

    Every built-in controller implements it (:class:`comanip.control.reconfig.GraspActivity`).
    The simulator calls :meth:`on_event` ``detection_delay`` after a release or attach, and
    :meth:`set_grasp_active` ``(i, False)`` after :meth:`reset` for every robot whose grasp is
    open at the start; a controller without these methods cannot run such scenarios.
    """

    def set_grasp_active(self, i: int, active: bool) -> None:
        """Include or leave out grasp i from the load distribution (only the distribution
        changes: ``f_d,i = 0``, W⁺ over the active grasps)."""
        ...

    def set_robot_commanded(self, i: int, commanded: bool) -> None:
        """Drive robot i or not (zero torques and frozen estimates when not)."""
        ...

    def on_event(self, kind: str, robot: int, t: float) -> None:
        """A detected ``"release"`` (drop grasp i, stop commanding robot i) or ``"attach"``
        (take it back); other kinds are ignored."""
        ...


class PlantStateLike(Protocol):
    """The state of a plant as the runner reads it (guards and recording).

    Attributes
    ----------
    t : float
        Time, s.
    q, zeta : tuple of ndarray
        Per robot, the configuration ``(x, y, heading, q_1..n)`` and the reduced velocity
        ``(v, ω, q̇_1..n)``.
    X_o, V_o : ndarray
        Object pose and world-aligned velocity.
    attached : tuple of bool
        Which grasps are held.
    """

    @property
    def t(self) -> float: ...

    @property
    def q(self) -> tuple[FloatArray, ...]: ...

    @property
    def zeta(self) -> tuple[FloatArray, ...]: ...

    @property
    def X_o(self) -> FloatArray: ...

    @property
    def V_o(self) -> FloatArray: ...

    @property
    def attached(self) -> tuple[bool, ...]: ...


S = TypeVar("S", bound=PlantStateLike)


class Plant(Protocol[S]):
    """A simulated plant: N robots and the object they hold, advanced by actuator torques.

    States are immutable values (``step`` returns a new one); a plant whose parameters change
    (a payload change) is replaced by a new plant. Torques arrive already through the actuator
    stage (saturated): the plant applies them as given.
    """

    @property
    def n_robots(self) -> int:
        """Number of robots (and grasps)."""
        ...

    def measure(self, state: S) -> Measurement:
        """What a perfect sensor would read at ``state`` (no grasp wrenches)."""
        ...

    def step_with_wrenches(
        self, state: S, tau: Sequence[FloatArray], dt: float, method: str
    ) -> tuple[S, FloatArray]:
        """Advance by ``dt`` with ``tau`` held; also the grasp wrenches (N, k) at the start."""
        ...

    def grasp_wrenches(self, state: S, tau: Sequence[FloatArray]) -> FloatArray:
        """The grasp wrenches (N, k) at ``state`` under ``tau`` (what each robot applies)."""
        ...

    def grasp_residual(self, state: S) -> FloatArray:
        """Per grasp, the constraint residual (N, k): zero rows for open grasps."""
        ...

    def release(self, state: S, i: int) -> S:
        """The state with grasp ``i`` open."""
        ...

    def attach(self, state: S, i: int, tolerance: float) -> S:
        """The state with grasp ``i`` closed (raises ConfigError if farther than tolerance)."""
        ...

    @property
    def payload_inertia(self) -> RigidBodyInertia:
        """The object's true inertia."""
        ...

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> Plant[S]:
        """A plant identical but for the object's inertia."""
        ...
