"""From a resolved :class:`~comanip.scenario.model.Scenario` to the objects of a run.

:func:`build` makes the robots, the payload, the desired trajectory, the plant, the consistent
initial state (robots assembled by inverse kinematics on the object's initial pose, so that an
unreachable start is refused here, before any run; a robot with ``attached = false`` is assembled
there too, with its grasp open) and the controller's options, including the
initial estimates and bounds of DESIGN §5 computed from the TRUE inertias -- the scenario builder
reads the truth, the controller never does.

Every failure is a :class:`~comanip.errors.ConfigError` whose message starts with the dotted key
path of the scenario value that caused it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ComanipError, ConfigError, ModelError
from comanip.payload import Grasp, Payload, circular_grasps, grasp_poses, grasp_velocities
from comanip.plant import Plant, PlantState
from comanip.rigid_body import RigidBodyInertia
from comanip.robots.assembly import assemble_robot
from comanip.robots.description import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
)
from comanip.robots.presets import PRESETS
from comanip.scenario.model import (
    DescriptionSpec,
    HoldSpec,
    PayloadSpec,
    PiecewiseQuinticSpec,
    QuinticSinusoidSpec,
    RobotSpec,
    Scenario,
    TransformSpec,
)
from comanip.spatial import axis_angle, rot_x, rot_y, rot_z
from comanip.trajectories import Hold, PiecewiseQuintic, QuinticSinusoid, Trajectory

__all__ = ["BuiltScenario", "build", "build_payload", "build_robot", "build_trajectory"]

FloatArray = NDArray[np.float64]


def _rpy(rpy: tuple[float, ...]) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return np.asarray(rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0]))


def _transform(spec: TransformSpec) -> Transform:
    return Transform(_rpy(spec.rpy), np.array(spec.p, dtype=float))


def _inertia(mass: float, com: tuple[float, ...], inertia: Any, path: str) -> RigidBodyInertia:
    try:
        return RigidBodyInertia(mass, np.array(com, dtype=float), np.array(inertia, dtype=float))
    except ModelError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def _explicit_robot(name: str, d: DescriptionSpec, path: str) -> MobileManipulator:
    pf = d.platform
    platform = DifferentialDrivePlatform(
        wheel_radius=pf.wheel_radius,
        half_track=pf.half_track,
        inertia=_inertia(pf.mass, pf.com, pf.inertia, f"{path}.platform.inertia"),
        wheel_torque_limit=pf.wheel_torque_limit,
    )
    joints = tuple(
        Joint(j.name, JointType(j.kind), np.array(j.axis), _transform(j.origin), j.torque_limit)
        for j in d.joints
    )
    links = tuple(
        Link(lk.name, _inertia(lk.mass, lk.com, lk.inertia, f"{path}.links[{k}].inertia"))
        for k, lk in enumerate(d.links)
    )
    arm = Arm(joints, links, _transform(d.tip))
    return MobileManipulator(name, platform, arm, _transform(d.mount))


def build_robot(spec: RobotSpec, index: int) -> MobileManipulator:
    """The mobile manipulator of ``robots[index]``."""
    path = f"robots[{index}]"
    name = spec.name if spec.name is not None else f"robot{index + 1}"
    try:
        if spec.description is not None:
            return _explicit_robot(name, spec.description, f"{path}.description")
        assert spec.preset is not None  # checked by RobotSpec.__validate__
        return PRESETS[spec.preset](name, **spec.parameters)
    except ConfigError:
        raise
    except ModelError as exc:
        where = f"{path}.description" if spec.description is not None else f"{path}.parameters"
        raise ConfigError(f"{where}: {exc}") from exc


def build_payload(spec: PayloadSpec) -> Payload:
    """The object and its grasps."""
    inertia = _inertia(spec.mass, (0.0, 0.0, 0.0), spec.inertia, "payload.inertia")
    if spec.layout is not None:
        lay = spec.layout
        try:
            grasps = circular_grasps(lay.n, lay.radius, lay.height, lay.phase)
        except ModelError as exc:
            raise ConfigError(f"payload.layout: {exc}") from exc
    else:
        grasps = tuple(Grasp.at(np.array(g.position), g.yaw) for g in spec.grasps)
    try:
        return Payload(inertia, grasps, spec.task_dim)
    except ModelError as exc:
        raise ConfigError(f"payload: {exc}") from exc


def build_trajectory(spec: Any) -> Trajectory:
    """The desired object trajectory of ``[trajectory]``."""
    try:
        if isinstance(spec, QuinticSinusoidSpec):
            assert spec.start is not None  # filled in by Scenario.__validate__
            return QuinticSinusoid(
                np.array(spec.start),
                np.array(spec.end),
                spec.duration,
                spec.amplitude,
                spec.axis,
                spec.cycles,
            )
        if isinstance(spec, PiecewiseQuinticSpec):
            return PiecewiseQuintic(np.array(spec.waypoints), np.array(spec.times))
        if isinstance(spec, HoldSpec):
            return Hold(np.array(spec.pose))
    except ConfigError as exc:
        raise ConfigError(f"trajectory: {exc}") from exc
    raise ConfigError(f"trajectory.kind: unsupported trajectory {spec!r}")  # pragma: no cover


def _initial_pose(spec: PayloadSpec) -> FloatArray:
    X = np.array(spec.initial_pose, dtype=float)
    off = np.array(spec.initial_offset or (0.0,) * spec.task_dim, dtype=float)
    if spec.task_dim == 4:
        return np.asarray(X + off)
    # 6-DoF: a position offset and a rotation vector applied in world axes.
    X[:3] += off[:3]
    angle = float(np.linalg.norm(off[3:]))
    if angle > 0.0:
        R = axis_angle(off[3:] / angle, angle)
        X[3:] = (R @ X[3:].reshape(3, 3)).reshape(9)
    return X


@dataclasses.dataclass(frozen=True)
class BuiltScenario:
    """Everything a run needs, built from a resolved scenario.

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario it was built from.
    robots : tuple of MobileManipulator
    payload : Payload
    trajectory : Trajectory
    plant : Plant
    initial_state : PlantState
        Robots assembled on the object's initial pose, velocities consistent with V_o(0).
    controller_options : dict
        What ``comanip.control.CONTROLLERS[name]`` receives as options: the scenario's
        ``[controller]`` options, ``period`` from ``scenario.control_period`` and ``estimates``
        (built from ``[estimates]``).
    truth : TruthEstimates
        The true parameter vectors (for the controller's initial estimates and the oracle).
    estimates : (BodyEstimate, tuple of tuple of BodyEstimate)
        DESIGN §5's estimates and bounds from ``[estimates]`` (recorded with the result).
    """

    scenario: Scenario
    robots: tuple[MobileManipulator, ...]
    payload: Payload
    trajectory: Trajectory
    plant: Plant
    initial_state: PlantState
    controller_options: dict[str, Any]
    truth: Any
    estimates: Any

    @property
    def controller_name(self) -> str:
        """The controller the scenario names."""
        return self.scenario.controller.name

    def make_controller(self) -> Any:
        """A fresh controller: ``comanip.control.CONTROLLERS[name](robots, payload, trajectory,
        options, truth)``.

        Raises
        ------
        ConfigError
            If the controller refuses an option (e.g. a gain of the wrong shape for the
            robots); the message starts with ``controller.<key>``.
        """
        from comanip import control

        factory: Callable[..., Any] = control.CONTROLLERS[self.controller_name]
        try:
            return factory(
                self.robots, self.payload, self.trajectory, self.controller_options, self.truth
            )
        except ConfigError as exc:
            # The registry's refusals of an option already start with controller.<key>.
            message = str(exc)
            if message.startswith("controller"):
                raise
            raise ConfigError(f"controller: {message}") from exc


def _controller_options(sc: Scenario, estimates: Any) -> dict[str, Any]:
    """The option table the controller factory receives (see :class:`BuiltScenario`)."""
    options: dict[str, Any] = {
        k: (np.array(v, dtype=float) if isinstance(v, tuple) else v)
        for k, v in sc.controller.options.items()
        if v is not None
    }
    options["period"] = sc.scenario.control_period
    options["estimates"] = estimates
    return options


def _robot_velocities(
    plant: Plant, payload: Payload, q: tuple[FloatArray, ...], X: FloatArray, V: FloatArray
) -> tuple[FloatArray, ...]:
    """ζ_i solving ``J_i ζ_i = W_i^T V_o`` (least squares for a redundant robot): a consistent
    initial velocity of the closed chain."""
    target = grasp_velocities(payload, X, V)
    return tuple(
        np.linalg.lstsq(plant.grasp_jacobian(i, q[i]), target[i], rcond=None)[0]
        for i in range(len(q))
    )


def build(sc: Scenario) -> BuiltScenario:
    """Build a run from a resolved scenario.

    Raises
    ------
    ConfigError
        If a robot, the payload, the trajectory, the plant or the estimates cannot be built, or
        the start pose is unreachable (a robot cannot be assembled on the object's initial pose
        at its heading); the message starts with the offending key.
    """
    robots = tuple(build_robot(r, i) for i, r in enumerate(sc.robots))
    payload = build_payload(sc.payload)
    trajectory = build_trajectory(sc.trajectory)
    X0 = _initial_pose(sc.payload)
    V0 = np.array(sc.payload.initial_velocity or (0.0,) * sc.payload.task_dim, dtype=float)
    if not np.all(np.isfinite(X0)):  # pragma: no cover - the schema refuses non-finite values
        raise ConfigError(f"payload.initial_pose: must be finite, got {X0.tolist()}")
    targets = grasp_poses(payload, X0)
    q0 = []
    for i, (robot, spec) in enumerate(zip(robots, sc.robots, strict=True)):
        try:
            q0.append(assemble_robot(robot, targets[i], spec.heading, i))
        except ConfigError as exc:
            raise ConfigError(
                f"robots[{i}]: unreachable start (payload.initial_pose "
                f"{np.round(X0, 6).tolist()}, heading {spec.heading:g}): {exc}"
            ) from exc
    kwargs: dict[str, Any] = {"gravity": sc.plant.gravity}
    if sc.plant.baumgarte is not None:
        kwargs["baumgarte"] = tuple(sc.plant.baumgarte)
    if sc.plant.singularity_tolerance is not None:
        kwargs["singularity_tolerance"] = sc.plant.singularity_tolerance
    try:
        plant = Plant(robots, payload, **kwargs)
    except ModelError as exc:
        raise ConfigError(f"payload.task_dim: {exc}") from exc
    except ConfigError as exc:
        raise ConfigError(f"plant: {exc}") from exc
    qs = tuple(q0)
    zs = _robot_velocities(plant, payload, qs, X0, V0)
    try:
        # A robot with robots[i].attached = false stands assembled at its grasp pose, the grasp
        # open (it is driven alongside and may join with an attach event).
        state = plant.initial_state(qs, X0, zs, V0, attached=[r.attached for r in sc.robots])
    except ComanipError as exc:  # pragma: no cover - assembly already verified the grasps
        raise ConfigError(f"payload.initial_pose: {exc}") from exc
    from comanip import control

    est = sc.estimates
    truth = control.TruthEstimates.from_models(robots, payload)
    try:
        estimates = control.estimates_from_truth(
            truth, est.initial_factor, est.rho, est.low, est.high, est.margin
        )
    except ConfigError as exc:
        raise ConfigError(f"estimates: {exc}") from exc
    built = BuiltScenario(
        sc,
        robots,
        payload,
        trajectory,
        plant,
        state,
        _controller_options(sc, estimates),
        truth,
        estimates,
    )
    # Build one controller now so that an option it refuses is a configuration error before
    # any run (and `comanip validate` reports it).
    built.make_controller()
    return built
