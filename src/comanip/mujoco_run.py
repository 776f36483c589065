"""A built scenario run on the MuJoCo plant, with its slip and weld residuals recorded.

:func:`run_on_mujoco` is :func:`comanip.scenario.run.run_scenario` with the plant replaced by a
:class:`~comanip.mujoco_plant.MujocoPlant` started at the scenario's assembled initial state: the
same sensors, supervisor, actuators, events and settings. The plant is wrapped in a
:class:`MonitoredPlant` that reads, at the start of every plant step, what only this plant has:

* ``extras["lateral_velocity"]`` (n, N): velocity of each axle midpoint along P's y axis, m/s
  (the side slip of the nonholonomic constraint; exactly zero in the Pinocchio plant);
* ``extras["wheel_slip"]`` (n, N, 2, 2): per wheel (right, left) the velocity of its lowest
  point along P's x (longitudinal) and y (lateral) axes, m/s;
* ``extras["weld_residual"]`` (n, N, 2): per weld the distance between its sites (m) and the
  angle between their frames (rad).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any, TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.interfaces import Controller, Plant
from comanip.mujoco_plant import ACCURATE, MujocoPlant, MujocoSettings, MujocoState
from comanip.results import SimResult
from comanip.rigid_body import RigidBodyInertia
from comanip.scenario.build import BuiltScenario
from comanip.scenario.build import _initial_pose as initial_pose
from comanip.scenario.run import run_on_plant
from comanip.signals import Measurement
from comanip.sim import StopRequest

__all__ = ["MonitoredPlant", "mujoco_initial_state", "run_on_mujoco"]

FloatArray = NDArray[np.float64]
_Record = tuple[float, FloatArray, FloatArray, FloatArray]  # t, lateral, wheel slip, weld


class MonitoredPlant:
    """A :class:`MujocoPlant` that records its slip and weld residuals at every step's start.

    It satisfies :class:`comanip.interfaces.Plant` by delegation; the records live in
    :attr:`log` (one entry per ``step_with_wrenches``; :meth:`series` picks the samples of a
    result). A payload change makes a new monitored plant that shares the same log.
    """

    def __init__(self, plant: MujocoPlant, log: list[_Record] | None = None) -> None:
        self.plant = plant
        self.log: list[_Record] = log if log is not None else []

    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return self.plant.n_robots

    @property
    def payload_inertia(self) -> RigidBodyInertia:
        """The object's true inertia."""
        return self.plant.payload_inertia

    def measure(self, state: MujocoState) -> Measurement:
        """:meth:`MujocoPlant.measure`."""
        return self.plant.measure(state)

    def step_with_wrenches(
        self, state: MujocoState, tau: Sequence[FloatArray], dt: float, method: str
    ) -> tuple[MujocoState, FloatArray]:
        """:meth:`MujocoPlant.step_with_wrenches`, recording the start state's slip first."""
        p = self.plant
        self.log.append(
            (state.t, p.lateral_velocities(state), p.wheel_slip(state), p.weld_residual(state))
        )
        return p.step_with_wrenches(state, tau, dt, method)

    def grasp_wrenches(self, state: MujocoState, tau: Sequence[ArrayLike]) -> FloatArray:
        """:meth:`MujocoPlant.grasp_wrenches`."""
        return self.plant.grasp_wrenches(state, tau)

    def grasp_residual(self, state: MujocoState) -> FloatArray:
        """:meth:`MujocoPlant.grasp_residual`."""
        return self.plant.grasp_residual(state)

    def release(self, state: MujocoState, i: int) -> MujocoState:
        """:meth:`MujocoPlant.release`."""
        return self.plant.release(state, i)

    def attach(self, state: MujocoState, i: int, tolerance: float) -> MujocoState:
        """:meth:`MujocoPlant.attach`."""
        return self.plant.attach(state, i, tolerance)

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> MonitoredPlant:
        """A monitored plant with the object's inertia replaced (same log)."""
        return MonitoredPlant(self.plant.with_payload_inertia(inertia), self.log)

    def series(self, t: FloatArray) -> dict[str, FloatArray]:
        """The logged quantities at the times ``t`` (NaN where none was logged, e.g. the last
        sample, after which no step is taken)."""
        N = self.n_robots
        n = len(t)
        out = {
            "lateral_velocity": np.full((n, N), np.nan),
            "wheel_slip": np.full((n, N, 2, 2), np.nan),
            "weld_residual": np.full((n, N, 2), np.nan),
        }
        if not self.log:
            return out
        times = np.array([e[0] for e in self.log])
        j = np.searchsorted(times, t)
        for row, (k, tk) in enumerate(zip(j, t, strict=True)):
            if k < len(times) and abs(times[k] - tk) <= 1e-9 * max(1.0, abs(tk)):
                _, lat, slip, weld = self.log[k]
                out["lateral_velocity"][row] = lat
                out["wheel_slip"][row] = slip
                out["weld_residual"][row] = weld
        return out


def mujoco_initial_state(built: BuiltScenario, plant: MujocoPlant) -> MujocoState:
    """The MuJoCo plant's state at the scenario's start: the assembled configurations
    (``built.start_configurations``), the object's initial pose and velocity, robot velocities
    consistent with it from MuJoCo's own Jacobians -- no Pinocchio involved."""
    sc = built.scenario
    X0 = initial_pose(sc.payload)
    V0 = np.array(sc.payload.initial_velocity or (0.0,) * sc.payload.task_dim, dtype=float)
    qs = built.start_configurations
    zs = plant.consistent_velocities(qs, X0, V0)
    return plant.initial_state(qs, X0, zs, V0, attached=[r.attached for r in sc.robots])


def run_on_mujoco(
    built: BuiltScenario,
    controller: Controller | None = None,
    *,
    settings: MujocoSettings = ACCURATE,
    stop: StopRequest | None = None,
    progress: bool | None = None,
    progress_file: TextIO | None = None,
    meta: Mapping[str, Any] | None = None,
) -> SimResult:
    """Run a built scenario on the MuJoCo plant (module docstring).

    Parameters
    ----------
    built : BuiltScenario
        Its robots, payload, start configurations, trajectory and stages are used; its
        (Pinocchio) plant and initial state are not (:func:`mujoco_initial_state`).
    controller : Controller, optional
        Default ``built.make_controller()``.
    settings : MujocoSettings
        The MuJoCo solver settings (default :data:`~comanip.mujoco_plant.ACCURATE`).
    stop, progress, progress_file, meta
        As for :func:`comanip.scenario.run.run_scenario`.

    Returns
    -------
    SimResult
        With ``meta["plant"] = "mujoco"``, the settings in ``meta["mujoco_settings"]`` and the
        slip and weld series in ``extras``.
    """
    sc = built.scenario
    mj = MujocoPlant(built.robots, built.payload, gravity=sc.plant.gravity, settings=settings)
    monitor = MonitoredPlant(mj)
    plant: Plant[MujocoState] = monitor  # the Protocol, checked by mypy
    info: dict[str, Any] = {
        "plant": "mujoco",
        "mujoco_settings": dataclasses.asdict(settings),
        **(dict(meta) if meta else {}),
    }
    result = run_on_plant(
        built,
        plant,
        mujoco_initial_state(built, mj),
        controller,
        stop=stop,
        progress=progress,
        progress_file=progress_file,
        meta=info,
    )
    return dataclasses.replace(result, extras={**result.extras, **monitor.series(result.t)})
