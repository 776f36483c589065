"""One run of a built scenario: its stages made from the scenario, then `simulate`.

:func:`run_scenario` is the convenient way to run a scenario file; it makes

* the sensors from ``[noise]`` (seeded by ``noise.seed``) and ``[sensors]`` (delay, biases, the
  grasp force sensor's delay and noise, seeded from ``scenario.seed``), with the grasp force
  sensor one plant step late;
* the supervisor: every released robot's safe stop, from the controller's estimates and model
  (:class:`comanip.control.SafeStopSupervisor`);
* the actuators: each robot's torque limits and ``[actuators]`` (torque delay, the friction of
  the true wheels and joints) (:class:`comanip.stages.Actuators`);
* the events of ``[[events]]``, the run settings of ``[scenario]`` and ``[guards]``;

and stores the resolved scenario, the seeds and the estimates' bounds and true values with the
result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import NDArray

from comanip.control.supervisor import SafeStopSupervisor
from comanip.faults import fault_seed
from comanip.interfaces import Controller, Plant, PlantStateLike
from comanip.results import SimResult
from comanip.scenario.build import BuiltScenario
from comanip.scenario.model import (
    AttachEventSpec,
    ReleaseEventSpec,
    Scenario,
)
from comanip.sim import Attach, Event, PayloadChange, Release, RunSettings, StopRequest, simulate
from comanip.spatial import GRAVITY
from comanip.stages import ActuatorFaults, Actuators, MeasurementNoise, SensorFaults, Sensors

if (
    TYPE_CHECKING
):  # the Pinocchio plant is loaded only for a run on it (not for plant.engine = mujoco)
    from comanip.plant import PlantState

__all__ = [
    "run_actuators",
    "run_events",
    "run_on_plant",
    "run_scenario",
    "run_sensors",
    "run_settings",
]

FloatArray = NDArray[np.float64]


def run_settings(sc: Scenario, controller_name: str | None = None) -> RunSettings:
    """The loop's settings from ``[scenario]`` and ``[guards]``."""
    run = sc.scenario
    name = controller_name if controller_name is not None else sc.controller.name
    return RunSettings(
        n_steps=run.n_steps,
        control_period=run.control_period,
        substeps=run.substeps,
        integrator=run.integrator,
        record_every=run.record_every,
        record_power_flows=run.record_power_flows,
        max_abs=sc.guards.max_abs,
        max_grasp_residual=sc.guards.max_grasp_residual,
        label=f"{run.name} [{name}]",
    )


def run_sensors(sc: Scenario) -> Sensors:
    """The sensor stage from ``[noise]`` (its seed defaults to ``scenario.seed``) and
    ``[sensors]`` (the force noise on its own stream of ``scenario.seed``)."""
    n = sc.noise
    seed = n.seed if n.seed is not None else sc.scenario.seed
    f = sc.sensors
    faults = SensorFaults(
        delay=f.delay,
        bias_q=f.bias_q,
        bias_zeta=f.bias_zeta,
        bias_X_o=f.bias_X_o,
        bias_V_o=f.bias_V_o,
        force_delay=f.force_delay,
        force_noise=f.force_noise,
        force_seed=fault_seed(sc.scenario.seed, "force_noise"),
    )
    return Sensors(MeasurementNoise(n.q, n.zeta, n.X_o, n.V_o, int(seed)), faults)


def run_actuators(built: BuiltScenario) -> Actuators:
    """The actuator stage: the true robots' torque limits, and ``[actuators]`` with the true
    wheel geometry (friction acts on the truth)."""
    a = built.scenario.actuators
    faults = ActuatorFaults(
        delay=a.delay,
        wheel_viscous=a.wheel_viscous,
        wheel_coulomb=a.wheel_coulomb,
        joint_viscous=a.joint_viscous,
        joint_coulomb=a.joint_coulomb,
    )
    return Actuators(
        [r.torque_limits() for r in built.robots],
        faults,
        [(r.platform.wheel_radius, r.platform.half_track) for r in built.robots],
    )


def run_events(sc: Scenario) -> tuple[Event, ...]:
    """The loop's events from ``[[events]]``, in time order."""
    out: list[Event] = []
    for ev in sc.events:
        if isinstance(ev, ReleaseEventSpec):
            out.append(Release(time=ev.time, robot=ev.robot, detection_delay=ev.detection_delay))
        elif isinstance(ev, AttachEventSpec):
            out.append(
                Attach(
                    time=ev.time,
                    robot=ev.robot,
                    tolerance=ev.tolerance,
                    detection_delay=ev.detection_delay,
                )
            )
        else:
            inertia = None if ev.inertia is None else tuple(tuple(r) for r in ev.inertia)
            out.append(
                PayloadChange(
                    time=ev.time, mass=ev.mass, mass_factor=ev.mass_factor, inertia=inertia
                )
            )
    return tuple(sorted(out, key=lambda e: e.time))


def _estimate_extras(built: BuiltScenario) -> dict[str, FloatArray]:
    extras: dict[str, FloatArray] = {}
    if built.estimates is not None:
        obj, bodies = built.estimates
        extras["theta_lower_object"] = np.asarray(obj.bounds.lower)
        extras["theta_upper_object"] = np.asarray(obj.bounds.upper)
        for i, robot_est in enumerate(bodies):
            extras[f"theta_lower_bodies_{i}"] = np.array([b.bounds.lower for b in robot_est])
            extras[f"theta_upper_bodies_{i}"] = np.array([b.bounds.upper for b in robot_est])
    if built.truth is not None:
        # The plant's object (mismatch.payload_mass_factor scales it; built.truth, what the
        # estimates were built on, is the nominal one).
        extras["theta_true_object"] = np.asarray(built.payload.inertia.theta())
        for i, th in enumerate(built.truth.theta_bodies):
            extras[f"theta_true_bodies_{i}"] = np.asarray(th)
    return extras


def run_scenario(
    built: BuiltScenario,
    controller: Controller | None = None,
    *,
    stop: StopRequest | None = None,
    progress: bool | None = None,
    progress_file: TextIO | None = None,
    meta: Mapping[str, Any] | None = None,
) -> SimResult:
    """Run a built scenario (module docstring).

    Parameters
    ----------
    built : BuiltScenario
    controller : Controller, optional
        Default: ``built.make_controller()``, the scenario's.
    stop : StopRequest, optional
        Polled every control step (set by a signal handler to stop the run and keep its data).
    progress, progress_file
        The progress bar (:func:`comanip.sim.simulate`).
    meta : mapping, optional
        Extra entries for ``SimResult.meta`` (e.g. the command line).

    Returns
    -------
    SimResult
        See :func:`comanip.sim.simulate`.
    """
    sc = built.scenario
    if sc.plant.engine == "mujoco":
        # The second engine: the same stages and settings around a MuJoCo plant.
        from comanip.mujoco_run import run_on_mujoco

        return run_on_mujoco(
            built, controller, stop=stop, progress=progress, progress_file=progress_file, meta=meta
        )
    plant: Plant[PlantState] = built.plant  # mypy checks that both own plants conform
    if sc.plant.engine == "compiled":  # recorded like the MuJoCo plant's meta["plant"]
        meta = {"plant": "compiled", **(dict(meta) if meta else {})}
    return run_on_plant(
        built,
        plant,
        built.initial_state,
        controller,
        stop=stop,
        progress=progress,
        progress_file=progress_file,
        meta=meta,
    )


def run_on_plant(
    built: BuiltScenario,
    plant: Plant[Any],
    initial_state: PlantStateLike,
    controller: Controller | None = None,
    *,
    stop: StopRequest | None = None,
    progress: bool | None = None,
    progress_file: TextIO | None = None,
    meta: Mapping[str, Any] | None = None,
    fused: bool = True,
) -> SimResult:
    """Run a built scenario's stages (module docstring) around any ``plant`` from
    ``initial_state``: what :func:`run_scenario` does with the scenario's own plant, and
    :func:`comanip.mujoco_run.run_on_mujoco` with the MuJoCo plant. ``fused = False`` keeps
    the Python loop where the compiled one would qualify (:func:`comanip.sim.simulate`)."""
    sc = built.scenario
    ctrl: Controller = controller if controller is not None else built.make_controller()
    gravity = float(built.controller_options.get("gravity", GRAVITY))
    fallback = None
    if built.estimates is not None:
        fallback = [np.array([e.theta0 for e in robot]) for robot in built.estimates[1]]
    info: dict[str, Any] = {
        "seed": sc.scenario.seed,
        "noise_seed": sc.noise.seed,
        **(dict(meta) if meta else {}),
    }
    result = simulate(
        plant,
        ctrl,
        built.trajectory,
        run_settings(sc),
        initial_state,
        sensors=run_sensors(sc),
        # The supervisor is the robots' own controller side: it knows their model, not the truth.
        supervisor=SafeStopSupervisor(built.model_robots, fallback, gravity=gravity),
        actuators=run_actuators(built),
        events=run_events(sc),
        payload=built.payload,
        stop=stop,
        progress=progress,
        progress_file=progress_file,
        controller_name=sc.controller.name,
        robot_names=tuple(r.name for r in built.robots),
        meta=info,
        extras=_estimate_extras(built),
        fused=fused,
    )
    # (made once per built scenario, or given to build() by a study's run: its plain form)
    return dataclasses.replace(result, scenario=built.plain_scenario)
