"""From a resolved :class:`~comanip.scenario.model.Scenario` to the objects of a run.

:func:`build` makes the robots, the payload, the desired trajectory, the plant, the consistent
initial state (robots assembled by inverse kinematics on the object's initial pose, so that an
unreachable start is refused here, before any run; a robot with ``attached = false`` is assembled
there too, with its grasp open) and the controller's options, including the
initial estimates and bounds of DESIGN §5 computed from the TRUE inertias -- the scenario builder
reads the truth, the controller never does.

Model mismatch (``[mismatch]``, ``docs/faults.md``) is made here too: the plant gets the true
robots and the true payload (its mass scaled by ``payload_mass_factor``); the controller gets
its own copies (:attr:`BuiltScenario.controller_robots`, :attr:`BuiltScenario.controller_payload`)
with the grasp points, link offsets and wheel radius off by the given amounts, and estimates and
bounds built on the nominal payload (``[estimates]``, each body's factor drawn from
``initial_factor_range`` when given).

Every failure is a :class:`~comanip.errors.ConfigError` whose message starts with the dotted key
path of the scenario value that caused it.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import math
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ComanipError, ConfigError, ModelError
from comanip.faults import (
    controller_payload,
    controller_robot,
    estimate_factors,
    scaled_payload,
    with_initial_factors,
)
from comanip.payload import Grasp, Payload, circular_grasps, grasp_poses, grasp_velocities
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
from comanip.robots.kinematics import grasp_pose
from comanip.robots.presets import PRESETS
from comanip.scenario.model import (
    DescriptionSpec,
    HoldSpec,
    PayloadSpec,
    PiecewiseQuinticSpec,
    PlatformSpec,
    PoseWaypointsSpec,
    QuinticSinusoidSpec,
    RobotSpec,
    Scenario,
    TransformSpec,
    scenario_to_dict,
)
from comanip.spatial import axis_angle, rot_x, rot_y, rot_z
from comanip.trajectories import (
    Hold,
    PiecewiseQuintic,
    PoseWaypoints,
    QuinticSinusoid,
    Trajectory,
)

if TYPE_CHECKING:  # the plant module imports Pinocchio: only a run needs it
    from comanip.compiled import CompiledPlant
    from comanip.plant import Plant, PlantState

__all__ = [
    "MAX_CONTROL_STEPS",
    "MAX_JOINTS",
    "MAX_PLANT_STEPS",
    "MAX_ROBOTS",
    "BuildCache",
    "BuiltScenario",
    "build",
    "build_payload",
    "build_plant",
    "build_robot",
    "build_trajectory",
]

MAX_CONTROL_STEPS = 100_000_000
"""Most control steps in one run (28 h at 1 ms): a longer run is refused before it starts."""

MAX_PLANT_STEPS = 1_000_000_000
"""Most plant integration steps in one run (control steps times plant steps per control step)."""

MAX_ROBOTS = 64
"""Most robots in one scenario (the built-ins have up to 6); more are refused before any is
built (building and assembling thousands would take many seconds)."""

MAX_JOINTS = 32
"""Most arm joints of an explicitly described robot (or of a chain read from a URDF)."""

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
    platform = _platform(d.platform, f"{path}.platform")
    joints = tuple(
        Joint(
            j.name,
            JointType(j.kind),
            np.array(j.axis),
            _transform(j.origin),
            j.torque_limit,
            j.lower,
            j.upper,
        )
        for j in d.joints
    )
    links = tuple(
        Link(lk.name, _inertia(lk.mass, lk.com, lk.inertia, f"{path}.links[{k}].inertia"))
        for k, lk in enumerate(d.links)
    )
    arm = Arm(joints, links, _transform(d.tip))
    return MobileManipulator(name, platform, arm, _transform(d.mount))


def _platform(pf: PlatformSpec, path: str) -> DifferentialDrivePlatform:
    return DifferentialDrivePlatform(
        wheel_radius=pf.wheel_radius,
        half_track=pf.half_track,
        inertia=_inertia(pf.mass, pf.com, pf.inertia, f"{path}.inertia"),
        wheel_torque_limit=pf.wheel_torque_limit,
    )


def _urdf_robot(name: str, spec: RobotSpec, path: str) -> MobileManipulator:
    """A URDF arm on its platform (:mod:`comanip.robots.urdf`); converted once, here."""
    from comanip.robots import urdf

    assert spec.urdf is not None and spec.base_link is not None and spec.tip_link is not None
    tip = _transform(spec.tip) if spec.tip is not None else None
    try:
        arm = urdf.arm_from_urdf(spec.urdf, spec.base_link, spec.tip_link, tip=tip)
        if spec.platform_from_urdf:
            base = urdf.platform_from_urdf(spec.urdf, spec.base_link, arm.joint_names)
            platform, mount = base.platform, base.mount
        else:
            if spec.platform is not None:
                platform = _platform(spec.platform, f"{path}.platform")
            else:
                platform = PRESETS["li_ge_wang_2008"]("platform").platform
            mount = _transform(spec.mount) if spec.mount is not None else Transform()
    except ConfigError as exc:
        text = str(exc)
        # A bad link name is the fault of that key; anything else of the file's.
        key = "" if text.startswith(("base_link:", "tip_link:")) else "urdf: "
        if key:
            text = text.removeprefix("urdf: ")
        raise ConfigError(f"{path}.{key}{text}") from None
    if arm.arm.n_joints > MAX_JOINTS:
        raise ConfigError(
            f"{path}.urdf: the chain {spec.base_link!r} to {spec.tip_link!r} has "
            f"{arm.arm.n_joints} joints; at most {MAX_JOINTS} are allowed"
        )
    return MobileManipulator(name, platform, arm.arm, mount)


def build_robot(spec: RobotSpec, index: int) -> MobileManipulator:
    """The mobile manipulator of ``robots[index]``."""
    path = f"robots[{index}]"
    name = spec.name if spec.name is not None else f"robot{index + 1}"
    try:
        if spec.urdf is not None:
            return _urdf_robot(name, spec, path)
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
        if isinstance(spec, PoseWaypointsSpec):
            return PoseWaypoints(np.array(spec.waypoints), np.array(spec.times))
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


def _posture(robot: MobileManipulator, spec: RobotSpec, index: int) -> FloatArray | None:
    """``robots[i].posture`` checked against the arm (None: the solver's default)."""
    if spec.posture is None:
        return None
    posture = np.array(spec.posture, dtype=float)
    n = robot.n_joints
    if posture.shape != (n,):
        raise ConfigError(
            f"robots[{index}].posture: expected {n} values (one per arm joint), got {posture.size}"
        )
    lower, upper = robot.position_limits()
    for k, joint in enumerate(robot.arm.joints):
        if not lower[k] <= posture[k] <= upper[k]:
            raise ConfigError(
                f"robots[{index}].posture[{k}]: joint {joint.name!r} value {posture[k]:.6g} is "
                f"outside its limits [{lower[k]:.6g}, {upper[k]:.6g}]"
            )
    return posture


@dataclasses.dataclass(frozen=True)
class BuiltScenario:
    """Everything a run needs, built from a resolved scenario.

    The plant (Pinocchio models) and the initial state are built on first access of
    :attr:`plant` or :attr:`initial_state`, so that checking a scenario (``comanip validate``)
    does not load Pinocchio; the start pose itself is checked by :func:`build` (inverse
    kinematics, pure numpy).

    Attributes
    ----------
    scenario : Scenario
        The resolved scenario it was built from.
    robots : tuple of MobileManipulator
        The true robots (the plant's).
    payload : Payload
        The true payload (the plant's: the nominal one with ``mismatch.payload_mass_factor``).
    trajectory : Trajectory
    start_configurations : tuple of ndarray
        Per robot ``(x, y, heading, q_1..n)`` assembled on the object's initial pose.
    controller_options : dict
        What ``comanip.control.CONTROLLERS[name]`` receives as options: the scenario's
        ``[controller]`` options, ``period`` from ``scenario.control_period`` and ``estimates``
        (built from ``[estimates]``).
    truth : TruthEstimates
        The true parameter vectors (for the controller's initial estimates and the oracle).
    estimates : (BodyEstimate, tuple of tuple of BodyEstimate)
        DESIGN §5's estimates and bounds from ``[estimates]`` (recorded with the result).
    controller_robots, controller_payload : tuple of MobileManipulator, Payload or None
        The controller's model of the robots and the payload (``[mismatch]``: nominal payload
        mass, grasp points, link offsets and wheel radius as the controller believes them);
        None: the true ones.
    plant : Plant
        The simulated plant (built on first access).
    initial_state : PlantState
        Robots assembled on the object's initial pose, velocities consistent with V_o(0) (built
        on first access, with the plant).
    plain_scenario : dict
        :func:`~comanip.scenario.model.scenario_to_dict` of :attr:`scenario` (what a result
        records), made on first access unless :func:`build` was given it.
    """

    scenario: Scenario
    robots: tuple[MobileManipulator, ...]
    payload: Payload
    trajectory: Trajectory
    start_configurations: tuple[FloatArray, ...]
    controller_options: dict[str, Any]
    truth: Any
    estimates: Any
    controller_robots: tuple[MobileManipulator, ...] | None = None
    controller_payload: Payload | None = None

    @functools.cached_property
    def plain_scenario(self) -> dict[str, Any]:
        """The plain form of :attr:`scenario` (shared with :func:`build`'s caller when it gave
        it: read it, never write it)."""
        return scenario_to_dict(self.scenario)

    def _cached(
        self, key: Callable[[_CacheKeys], tuple[Any, ...] | None], make: Callable[[], _T]
    ) -> _T:
        """``make()``, or the entry of ``key(keys)`` in the :class:`BuildCache` :func:`build`
        was given. The cache and this scenario's keys are an attribute :func:`build` sets, not
        a field: a ``dataclasses.replace`` of this object (other parts, other keys) has none."""
        ref: tuple[BuildCache, _CacheKeys] | None = self.__dict__.get("_cache_ref")
        if ref is None:
            return make()
        return _cached(ref[0], key(ref[1]), make)

    @property
    def model_robots(self) -> tuple[MobileManipulator, ...]:
        """The robots as the controller knows them (:attr:`controller_robots` or the truth)."""
        return self.controller_robots if self.controller_robots is not None else self.robots

    @property
    def model_payload(self) -> Payload:
        """The payload as the controller knows it (:attr:`controller_payload` or the truth)."""
        return self.controller_payload if self.controller_payload is not None else self.payload

    @functools.cached_property
    def plant(self) -> Plant | CompiledPlant:
        """The simulated plant (:func:`build_plant`), built once on first access."""
        return build_plant(self.scenario, self.robots, self.payload)

    @functools.cached_property
    def initial_state(self) -> PlantState:
        """The plant's initial state (robots at :attr:`start_configurations`, velocities
        consistent with the object's initial velocity), built once on first access."""
        sc = self.scenario
        plant = self.plant
        X0 = _initial_pose(sc.payload)
        V0 = np.array(sc.payload.initial_velocity or (0.0,) * sc.payload.task_dim, dtype=float)
        qs = self.start_configurations

        def velocities() -> tuple[FloatArray, ...]:
            with _absurd("payload.initial_velocity"):
                out = _robot_velocities(plant, self.payload, qs, X0, V0)
            for z in out:
                z.setflags(write=False)  # shared by the cache's builds (the plant copies them)
            return out

        zs = self._cached(lambda k: k.velocities, velocities)
        try:
            # A robot with robots[i].attached = false stands assembled at its grasp pose, the
            # grasp open (it is driven alongside and may join with an attach event).
            return plant.initial_state(qs, X0, zs, V0, attached=[r.attached for r in sc.robots])
        except ComanipError as exc:  # pragma: no cover - assembly already verified the grasps
            raise ConfigError(f"payload.initial_pose: {exc}") from exc

    @property
    def controller_name(self) -> str:
        """The controller the scenario names."""
        return self.scenario.controller.name

    def make_controller(self) -> Any:
        """A fresh controller: ``comanip.control.CONTROLLERS[name](robots, payload, trajectory,
        options, truth)`` on the controller's model (:attr:`model_robots`,
        :attr:`model_payload`). With kinematic mismatch or measurement biases its start check
        tolerates the grasp gap they make at the start (:attr:`_start_gap`) on top of its
        default (the check is there to catch robots in the wrong order, not the faults asked
        for).

        Raises
        ------
        ConfigError
            If the controller refuses an option (e.g. a gain of the wrong shape for the
            robots); the message starts with ``controller.<key>``.
        """
        # The one build() constructed to check the options, if not handed out yet (the same
        # construction from the same inputs: a fresh controller either way).
        spare = self.__dict__.pop("_spare_controller", None)
        if spare is not None:
            return spare
        from comanip import control

        factory: Callable[..., Any] = control.CONTROLLERS[self.controller_name]
        try:
            ctrl = factory(
                self.model_robots,
                self.model_payload,
                self.trajectory,
                self.controller_options,
                self.truth,
            )
        except ConfigError as exc:
            # The registry's refusals of an option already start with controller.<key>.
            message = str(exc)
            if message.startswith("controller"):
                raise
            raise ConfigError(f"controller: {message}") from exc
        gap = self._start_gap
        if gap > 0.0 and hasattr(ctrl, "start_tolerance"):
            ctrl.start_tolerance = float(ctrl.start_tolerance) + gap
        return ctrl

    @functools.cached_property
    def _start_gap(self) -> float:
        """Largest distance (m, or rad of yaw) at the start between a robot's grasp frame and
        its grasp on the object, both as the CONTROLLER computes them from the start it
        measures (biased by ``sensors.bias_q``, ``sensors.bias_X_o``): 0 without kinematic
        mismatch or those biases."""
        bias_q, bias_X = self.scenario.sensors.bias_q, self.scenario.sensors.bias_X_o
        if (
            self.controller_robots is None
            and self.controller_payload is None
            and bias_q == 0.0
            and bias_X == 0.0
        ):
            return 0.0
        X0 = _initial_pose(self.scenario.payload) + bias_X
        payload = self.model_payload
        targets = grasp_poses(payload, X0)
        k = payload.task_dim

        def start_poses() -> tuple[FloatArray, ...]:
            # The controller's robots' grasp frames at the measured start: the same for every
            # grasp offset (a study's runs differ there), kept in the cache (read-only).
            poses = tuple(
                grasp_pose(robot, q + bias_q, k)
                for robot, q in zip(self.model_robots, self.start_configurations, strict=True)
            )
            for pose in poses:
                pose.setflags(write=False)
            return poses

        gap = 0.0
        for i, pose in enumerate(self._cached(lambda keys: keys.start_poses, start_poses)):
            gap = max(gap, float(np.linalg.norm(pose[:3] - targets[i, :3])))
            if k == 4:
                yaw = float(np.angle(np.exp(1j * (pose[3] - targets[i, 3]))))
                gap = max(gap, abs(yaw))
        return gap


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
    plant: Plant | CompiledPlant,
    payload: Payload,
    q: tuple[FloatArray, ...],
    X: FloatArray,
    V: FloatArray,
) -> tuple[FloatArray, ...]:
    """ζ_i solving ``J_i ζ_i = W_i^T V_o`` (least squares for a redundant robot): a consistent
    initial velocity of the closed chain."""
    target = grasp_velocities(payload, X, V)
    return tuple(
        np.linalg.lstsq(plant.grasp_jacobian(i, q[i]), target[i], rcond=None)[0]
        for i in range(len(q))
    )


@contextlib.contextmanager
def _absurd(key: str) -> Iterator[None]:
    """Turn what numerics raise on absurd-but-parsed values (an overflow, a singular or
    non-convergent linear algebra, too deep a recursion) into a ConfigError naming ``key``."""
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            yield
    except ComanipError:
        raise
    except (ArithmeticError, ValueError, RecursionError, MemoryError) as exc:
        what = str(exc).split(";")[0] or type(exc).__name__
        raise ConfigError(
            f"{key}: cannot be built from these values ({type(exc).__name__}: {what}); "
            "check them for absurd magnitudes"
        ) from exc


def _check_step_counts(sc: Scenario) -> None:
    """Refuse a run of more than :data:`MAX_CONTROL_STEPS` control steps or
    :data:`MAX_PLANT_STEPS` plant steps (e.g. ``duration = 1e308``, ``control_period =
    1e-300``), before anything else is built."""
    run = sc.scenario
    ratio = run.duration / run.control_period
    if not (math.isfinite(ratio) and ratio <= MAX_CONTROL_STEPS):
        raise ConfigError(
            f"scenario.duration: {run.duration:g} s at a control period of "
            f"{run.control_period:g} s is {ratio:.3g} control steps; at most "
            f"{MAX_CONTROL_STEPS:.0e} are allowed"
        )
    h = run.control_period if run.plant_step is None else run.plant_step
    per = run.control_period / h
    if not (math.isfinite(per) and ratio * per <= MAX_PLANT_STEPS):
        raise ConfigError(
            f"scenario.plant_step: {h:g} s gives {ratio * per:.3g} plant steps over the run; at "
            f"most {MAX_PLANT_STEPS:.0e} are allowed"
        )


def _check_sizes(sc: Scenario) -> None:
    """Refuse more than :data:`MAX_ROBOTS` robots or :data:`MAX_JOINTS` joints per robot."""
    if len(sc.robots) > MAX_ROBOTS:
        raise ConfigError(f"robots: {len(sc.robots)} robots; at most {MAX_ROBOTS} are allowed")
    for i, r in enumerate(sc.robots):
        if r.description is not None and len(r.description.joints) > MAX_JOINTS:
            raise ConfigError(
                f"robots[{i}].description.joints: {len(r.description.joints)} joints; at most "
                f"{MAX_JOINTS} are allowed"
            )


def _check_event_sequence(sc: Scenario) -> None:
    """Refuse a release of a robot that has already let go, or an attach of one that holds its
    grasp, following the events in time order from ``robots[i].attached``."""
    held = [r.attached for r in sc.robots]
    last: dict[int, tuple[int, float]] = {}
    order = sorted(range(len(sc.events)), key=lambda k: float(sc.events[k].time))
    for k in order:
        ev = sc.events[k]
        robot = getattr(ev, "robot", None)
        if ev.kind not in ("release", "attach") or not isinstance(robot, int):
            continue
        if not 0 <= robot < len(held):  # pragma: no cover - the schema checks the index
            continue
        want = ev.kind == "release"
        if held[robot] != want:
            if robot in last:
                j, t = last[robot]
                why = f"by events[{j}] at t = {t:g} s"
            else:
                why = "from the start (robots[i].attached)"
            state = "released" if want else "attached"
            raise ConfigError(
                f"events[{k}]: robots[{robot}] is already {state} at t = {float(ev.time):g} s "
                f"({why}); a {ev.kind} needs it {'attached' if want else 'released'}"
            )
        held[robot] = not want
        last[robot] = (k, float(ev.time))


def _check_plant_options(
    sc: Scenario, robots: tuple[MobileManipulator, ...], payload: Payload
) -> None:
    """The plant's own option checks, made here without building it (no Pinocchio), so that
    ``comanip validate`` refuses what the plant would. (The task dimension is the plant's own
    check: a plant without the 6-DoF payload refuses it when built, see :func:`build_plant`.)"""
    if len(robots) != payload.n_grasps:
        raise ConfigError(
            f"plant: robots: {len(robots)} given but the payload has {payload.n_grasps} grasps; "
            "one robot per grasp is required"
        )
    p = sc.plant
    if not math.isfinite(p.gravity):
        raise ConfigError(f"plant.gravity: must be finite, got {p.gravity}")
    if p.baumgarte is not None and not all(math.isfinite(g) and g >= 0.0 for g in p.baumgarte):
        raise ConfigError(f"plant.baumgarte: must be finite and >= 0, got {list(p.baumgarte)}")
    if p.singularity_tolerance is not None and not 0.0 < p.singularity_tolerance < 1.0:
        raise ConfigError(
            f"plant: singularity_tolerance must be in (0, 1), got {p.singularity_tolerance}"
        )


def build_plant(
    sc: Scenario, robots: tuple[MobileManipulator, ...], payload: Payload
) -> Plant | CompiledPlant:
    """The simulated plant of a scenario (imports Pinocchio): :class:`comanip.plant.Plant`, or
    :class:`comanip.compiled.CompiledPlant` for ``plant.engine = "compiled"``.

    Raises
    ------
    ConfigError
        If the plant refuses an option (``plant.*``) or the payload (``payload.task_dim``).
    """
    cls: type[Plant] | type[CompiledPlant]
    if sc.plant.engine == "compiled":  # without importing Pinocchio (comanip.plant)
        from comanip.compiled import CompiledPlant

        cls = CompiledPlant
    else:
        from comanip.plant import Plant

        cls = Plant
    kwargs: dict[str, Any] = {"gravity": sc.plant.gravity}
    if sc.plant.baumgarte is not None:
        kwargs["baumgarte"] = tuple(sc.plant.baumgarte)
    if sc.plant.singularity_tolerance is not None:
        kwargs["singularity_tolerance"] = sc.plant.singularity_tolerance
    try:
        with _absurd("plant"):
            return cls(robots, payload, **kwargs)
    except ModelError as exc:
        raise ConfigError(f"payload.task_dim: {exc}") from exc
    except ConfigError as exc:
        if str(exc).startswith(("plant", "payload")):
            raise
        raise ConfigError(f"plant: {exc}") from exc


def _build_robots(sc: Scenario) -> tuple[MobileManipulator, ...]:
    """The true robots of ``robots[i]``."""
    robots = []
    for i, r in enumerate(sc.robots):
        with _absurd(f"robots[{i}]"):
            robots.append(build_robot(r, i))
    return tuple(robots)


def _build_nominal_payload(sc: Scenario) -> Payload:
    """The nominal payload of ``[payload]`` (before ``[mismatch]``)."""
    with _absurd("payload"):
        return build_payload(sc.payload)


def _build_checked_trajectory(sc: Scenario) -> Trajectory:
    """The desired trajectory, checked finite over the run."""
    with _absurd("trajectory"):
        trajectory = build_trajectory(sc.trajectory)
        # Evaluated once at the start, the middle and the end of the run: an overflow there
        # (e.g. a duration of 1e308) is refused now rather than at step 0.
        for t in (0.0, 0.5 * sc.scenario.duration, sc.scenario.duration):
            X_d, V_d, A_d = trajectory.evaluate(t)
            if not (
                np.all(np.isfinite(X_d)) and np.all(np.isfinite(V_d)) and np.all(np.isfinite(A_d))
            ):
                raise ConfigError(f"trajectory: not finite at t = {t:g} s (absurd values?)")
    return trajectory


def _assemble_start(
    sc: Scenario, robots: tuple[MobileManipulator, ...], payload: Payload
) -> tuple[FloatArray, ...]:
    """Each robot assembled on the object's initial pose (inverse kinematics); read-only
    arrays (:func:`build` hands out copies)."""
    with _absurd("payload.initial_pose"):
        X0 = _initial_pose(sc.payload)
    if not np.all(np.isfinite(X0)):
        raise ConfigError(f"payload.initial_pose: must be finite, got {X0.tolist()}")
    with _absurd("payload.initial_pose"):
        targets = grasp_poses(payload, X0)
    q0 = []
    for i, (robot, spec) in enumerate(zip(robots, sc.robots, strict=True)):
        try:
            with _absurd(f"robots[{i}]"):
                q = assemble_robot(
                    robot,
                    targets[i],
                    spec.heading,
                    i,
                    q_arm0=_posture(robot, spec, i),
                )
        except ConfigError as exc:
            raise ConfigError(
                f"robots[{i}]: unreachable start (payload.initial_pose "
                f"{np.round(X0, 6).tolist()}, heading {spec.heading:g}): {exc}"
            ) from exc
        q.setflags(write=False)
        q0.append(q)
    return tuple(q0)


def _truth(robots: tuple[MobileManipulator, ...], payload: Payload) -> Any:
    """The true parameter vectors (``TruthEstimates``) of the robots and the nominal payload."""
    from comanip import control

    with _absurd("estimates"):
        # The estimates and bounds are built on the NOMINAL payload (what the controller's
        # designer knows), whatever mismatch.payload_mass_factor makes the truth.
        return control.TruthEstimates.from_models(robots, payload)


def _estimates(sc: Scenario, robots: tuple[MobileManipulator, ...], truth: Any) -> Any:
    """DESIGN §5's initial estimates and bounds from ``[estimates]``."""
    from comanip import control

    est = sc.estimates
    try:
        with _absurd("estimates"):
            estimates = control.estimates_from_truth(
                truth, est.initial_factor, est.rho, est.low, est.high, est.margin
            )
            if est.initial_factor_range is not None:
                lo, hi = est.initial_factor_range
                factors = estimate_factors(sc.scenario.seed, lo, hi, [r.n_bodies for r in robots])
                estimates = with_initial_factors(
                    estimates, truth.theta_object, truth.theta_bodies, factors
                )
    except ConfigError as exc:
        if str(exc).startswith("estimates"):
            raise
        raise ConfigError(f"estimates: {exc}") from exc
    return estimates


class BuildCache:
    """What :func:`build` made for earlier scenarios, reused for a scenario whose sections
    they depend on are the same (a study's runs differ in a few keys; their robots, payload,
    start assembly, trajectory, true parameters and, per estimate factor, estimates are the
    same). The built scenario keeps the cache for what it makes on first use: the start's
    velocities (:attr:`BuiltScenario.initial_state`; keyed on the robots, the payload, the
    ``[plant]`` section and ``mismatch.payload_mass_factor``) and the controller's robots'
    grasp frames at the start (:attr:`BuiltScenario._start_gap`; keyed on the robots, the
    payload, the mismatch's link and wheel factors and ``sensors.bias_q``), both read-only.

    Each entry is a pure function of the sections named in its key (their ``repr``, which
    shows every field: frozen pydantic models of plain values), and holds immutable objects
    (frozen descriptions with read-only arrays; the start configurations are read-only and
    copied for each build). A failure is never stored: a scenario that is refused is refused
    every time, with the same message. Robots read from a URDF file are not cached (the file
    may change between two studies on a long-lived Dask worker).

    Parameters
    ----------
    max_entries : int
        Entries kept (the oldest used dropped first): a study has a few distinct values of
        each section, a long-lived worker may see many studies.
    """

    def __init__(self, max_entries: int = 256) -> None:
        self.max_entries = max_entries
        self._entries: collections.OrderedDict[tuple[Any, ...], Any] = collections.OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, key: tuple[Any, ...], make: Callable[[], _T]) -> _T:
        """The entry of ``key``, made by ``make()`` (and stored) if absent."""
        try:
            value: _T = self._entries[key]
        except KeyError:
            value = make()  # raises: nothing stored
            self.misses += 1
            self._entries[key] = value
            if len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)
            return value
        self.hits += 1
        self._entries.move_to_end(key)
        return value

    def __len__(self) -> int:
        return len(self._entries)


_T = TypeVar("_T")


def _cached(cache: BuildCache | None, key: tuple[Any, ...] | None, make: Callable[[], _T]) -> _T:
    return make() if cache is None or key is None else cache.get(key, make)


@dataclasses.dataclass(frozen=True)
class _CacheKeys:
    """The :class:`BuildCache` keys of one scenario's parts (None: not cached)."""

    robots: tuple[Any, ...] | None
    payload: tuple[Any, ...] | None
    trajectory: tuple[Any, ...] | None
    start: tuple[Any, ...] | None
    truth: tuple[Any, ...] | None
    estimates: tuple[Any, ...] | None
    velocities: tuple[Any, ...] | None
    start_poses: tuple[Any, ...] | None

    @staticmethod
    def of(sc: Scenario) -> _CacheKeys:
        robots = None if any(r.urdf is not None for r in sc.robots) else repr(sc.robots)
        payload = repr(sc.payload)
        pair = None if robots is None else (robots, payload)
        est = sc.estimates
        mm = sc.mismatch
        return _CacheKeys(
            robots=None if robots is None else ("robots", robots),
            payload=("payload", payload),
            trajectory=("trajectory", repr(sc.trajectory), repr(sc.scenario.duration)),
            start=None if pair is None else ("start", *pair),
            truth=None if pair is None else ("truth", *pair),
            # Factors drawn from initial_factor_range depend on the run's seed: not shared.
            estimates=None
            if pair is None or est.initial_factor_range is not None
            else ("estimates", *pair, repr(est)),
            # The start's velocities solve the true plant's grasp Jacobians (its engine and
            # options; its payload scaled by payload_mass_factor) for V_o(0) at X_o(0) (both
            # in [payload]) from the start configurations.
            velocities=None
            if pair is None
            else ("velocities", *pair, repr(sc.plant), repr(mm.payload_mass_factor)),
            # The controller's robots (the robots and the link and wheel factors) at the start
            # configurations plus sensors.bias_q.
            start_poses=None
            if pair is None
            else (
                "start_poses",
                *pair,
                repr(mm.link_length_factor),
                repr(mm.wheel_radius_factor),
                repr(sc.sensors.bias_q),
            ),
        )


_NO_KEYS = _CacheKeys(None, None, None, None, None, None, None, None)


def build(
    sc: Scenario, cache: BuildCache | None = None, *, plain: dict[str, Any] | None = None
) -> BuiltScenario:
    """Build a run from a resolved scenario (the plant is built on first use, see
    :class:`BuiltScenario`).

    Parameters
    ----------
    sc : Scenario
    cache : BuildCache, optional
        Parts made for earlier scenarios with the same sections are reused (a study's runs);
        the result is the same as without it, and so is every refusal.
    plain : dict, optional
        ``scenario_to_dict(sc)`` when the caller has it (a study's ``Run.scenario``): the
        built scenario's :attr:`~BuiltScenario.plain_scenario`, not made again. Shared, not
        copied.

    Raises
    ------
    ConfigError
        If the run has too many steps, a robot, the payload, the trajectory, the plant options,
        the estimates or the controller cannot be built, or the start pose is unreachable (a
        robot cannot be assembled on the object's initial pose at its heading); the message
        starts with the offending key. Numeric failures on absurd values (overflow, linear
        algebra) are ConfigErrors too.
    """
    _check_step_counts(sc)
    _check_sizes(sc)
    _check_event_sequence(sc)
    keys = _CacheKeys.of(sc) if cache is not None else _NO_KEYS
    robots = _cached(cache, keys.robots, lambda: _build_robots(sc))
    payload = _cached(cache, keys.payload, lambda: _build_nominal_payload(sc))
    mm = sc.mismatch
    mismatch_seed = mm.seed if mm.seed is not None else sc.scenario.seed
    with _absurd("mismatch"):
        true_payload = scaled_payload(payload, mm.payload_mass_factor)
        model_payload = controller_payload(payload, mm.grasp_offset, mismatch_seed)
    trajectory = _cached(cache, keys.trajectory, lambda: _build_checked_trajectory(sc))
    start = _cached(cache, keys.start, lambda: _assemble_start(sc, robots, payload))
    # Each build gets its own copies: nothing may write into another run's start.
    q0 = [q.copy() for q in start]
    _check_plant_options(sc, robots, payload)
    truth = _cached(cache, keys.truth, lambda: _truth(robots, payload))
    estimates = _cached(cache, keys.estimates, lambda: _estimates(sc, robots, truth))
    with _absurd("mismatch"):
        model_robots = tuple(
            controller_robot(r, mm.link_length_factor, mm.wheel_radius_factor) for r in robots
        )
    mismatched = model_payload is not payload or any(
        m is not r for m, r in zip(model_robots, robots, strict=True)
    )
    built = BuiltScenario(
        sc,
        tuple(robots),
        true_payload,
        trajectory,
        tuple(q0),
        _controller_options(sc, estimates),
        truth,
        estimates,
        model_robots if mismatched else None,
        model_payload if model_payload is not true_payload else None,
    )
    if cache is not None:
        object.__setattr__(built, "_cache_ref", (cache, keys))
    if plain is not None:
        object.__setattr__(built, "plain_scenario", plain)  # the cached_property's value
    # Build one controller now so that an option it refuses is a configuration error before
    # any run (and `comanip validate` reports it); the run's first make_controller() hands it
    # out rather than constructing the same controller again.
    with _absurd("controller"):
        controller = built.make_controller()
    object.__setattr__(built, "_spare_controller", controller)
    return built
