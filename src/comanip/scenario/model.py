"""The scenario schema: one frozen dataclass per TOML section (see ``docs/scenario_format.md``).

Every field declares what it accepts, its default and a one-line doc (:func:`~.schema.spec`), so
the loader, the error messages and the format reference come from the same place. Parsed
scenarios are *resolved*: derived defaults (the plant step, the trajectory's start, the noise seed,
robot names, the preset's parameters, the controller's gains) are filled in, and
:func:`scenario_to_dict` gives a plain dict that parses back to an equal :class:`Scenario`.
"""

# spec() is a dataclasses.field() factory (with metadata) that ruff does not recognise as one.

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from typing import Any, Self

import numpy as np

from comanip.robots.presets import PRESETS
from comanip.scenario.schema import (
    Array,
    Boolean,
    Inertia,
    Integer,
    Kind,
    Number,
    Numeric,
    RawTable,
    String,
    Table,
    TableArray,
    Tagged,
    dump_table,
    fail,
    join_path,
    parse_table,
    show,
    spec,
)

__all__ = [
    "INTEGRATORS",
    "RESERVED_CONTROLLER_KEYS",
    "AttachEventSpec",
    "ControllerSpec",
    "DescriptionSpec",
    "EstimatesSpec",
    "EventSpec",
    "GraspLayoutSpec",
    "GraspSpec",
    "GuardsSpec",
    "HoldSpec",
    "JointSpec",
    "LinkSpec",
    "NoiseSpec",
    "PayloadChangeEventSpec",
    "PayloadSpec",
    "PiecewiseQuinticSpec",
    "PlantSpec",
    "PlatformSpec",
    "QuinticSinusoidSpec",
    "ReleaseEventSpec",
    "RobotSpec",
    "RunSpec",
    "Scenario",
    "TrajectorySpec",
    "TransformSpec",
    "controller_option_kinds",
    "parse_scenario",
    "scenario_to_dict",
]

INTEGRATORS = ("rk4", "semi_implicit_euler")
"""Plant integrators accepted by ``scenario.integrator`` (the plant's ``step`` methods)."""

_AXES = ("x", "y", "z", "beta")

VEC3 = Array(Number(), length=3)
_ZERO3 = (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------- [scenario]
@dataclasses.dataclass(frozen=True, kw_only=True)
class RunSpec:
    """``[scenario]``: name, timing and integration of the run."""

    name: str = spec(String(), "scenario name (used for the default output directory)", "scenario")
    description: str = spec(String(nonempty=False), "one line shown by `comanip list`", "")
    duration: float = spec(Number(gt=0.0), "run length, s")
    control_period: float = spec(
        Number(gt=0.0), "controller period, s (zero-order hold between control steps)", 1e-3
    )
    plant_step: float | None = spec(
        Number(gt=0.0),
        "plant integration step, s; must divide control_period (default: control_period)",
        None,
    )
    integrator: str = spec(String(INTEGRATORS), "plant integrator", "rk4")
    seed: int = spec(Integer(ge=0), "random seed (measurement noise unless noise.seed is set)", 0)
    record_every: int = spec(
        Integer(ge=1), "record every n-th control step (1: every step; the last step always)", 1
    )
    record_power_flows: bool = spec(
        Boolean(),
        "record the controller's virtual power flows (costs about one more controller step "
        "per recorded step)",
        False,
    )

    def __validate__(self, path: str) -> Self:
        h = self.control_period if self.plant_step is None else self.plant_step
        n = self.control_period / h
        if h > self.control_period * (1.0 + 1e-12) or abs(n - round(n)) > 1e-9 * n:
            raise fail(
                join_path(path, "plant_step"),
                f"must divide control_period = {self.control_period:g} s into an integer number "
                f"of steps, got {h:g} s (ratio {n:.6g})",
            )
        if self.duration < self.control_period:
            raise fail(
                join_path(path, "duration"),
                f"must be at least one control period ({self.control_period:g} s), "
                f"got {self.duration:g}",
            )
        return dataclasses.replace(self, plant_step=h)

    @property
    def substeps(self) -> int:
        """Plant steps per control step."""
        h = self.control_period if self.plant_step is None else self.plant_step
        return round(self.control_period / h)

    @property
    def n_steps(self) -> int:
        """Number of control steps in the run (``floor(duration / control_period)``)."""
        return math.floor(self.duration / self.control_period + 1e-9)


# --------------------------------------------------------------------------- [[robots]]
@dataclasses.dataclass(frozen=True, kw_only=True)
class TransformSpec:
    """A rigid transform: position ``p`` and roll-pitch-yaw angles ``rpy`` (R = Rz Ry Rx)."""

    p: tuple[float, ...] = spec(VEC3, "position, m", _ZERO3)
    rpy: tuple[float, ...] = spec(
        VEC3, "roll, pitch, yaw, rad (R = Rz(yaw) Ry(pitch) Rx(roll))", _ZERO3
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlatformSpec:
    """An explicit differential-drive platform."""

    wheel_radius: float = spec(Number(gt=0.0), "wheel radius r, m")
    half_track: float = spec(Number(gt=0.0), "half the wheel track b, m")
    mass: float = spec(Number(gt=0.0), "platform mass, kg")
    com: tuple[float, ...] = spec(VEC3, "mass centre in the platform frame P, m", _ZERO3)
    inertia: tuple[tuple[float, ...], ...] = spec(Inertia(), "inertia about the mass centre, kg·m²")
    wheel_torque_limit: float | None = spec(
        Number(gt=0.0), "wheel torque saturation, N·m (default: none)", None
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class JointSpec:
    """An explicit arm joint; ``joints[j]`` moves ``links[j]``."""

    name: str = spec(String(), "joint name")
    kind: str = spec(String(("revolute", "prismatic")), "joint type")
    axis: tuple[float, ...] = spec(VEC3, "unit axis in the child (link) frame")
    origin: TransformSpec = spec(
        Table(TransformSpec), "pose of the link frame in its parent at q = 0", TransformSpec()
    )
    torque_limit: float | None = spec(Number(gt=0.0), "actuator saturation (default: none)", None)

    def __validate__(self, path: str) -> Self:
        norm = math.sqrt(sum(a * a for a in self.axis))
        if abs(norm - 1.0) > 1e-9:
            raise fail(join_path(path, "axis"), f"expected a unit vector, got |axis| = {norm:.9g}")
        return self


@dataclasses.dataclass(frozen=True, kw_only=True)
class LinkSpec:
    """An explicit arm link (inertia in its link frame)."""

    name: str = spec(String(), "link name")
    mass: float = spec(Number(gt=0.0), "mass, kg")
    com: tuple[float, ...] = spec(VEC3, "mass centre in the link frame, m", _ZERO3)
    inertia: tuple[tuple[float, ...], ...] = spec(Inertia(), "inertia about the mass centre, kg·m²")


@dataclasses.dataclass(frozen=True, kw_only=True)
class DescriptionSpec:
    """An explicit mobile manipulator (instead of a preset)."""

    platform: PlatformSpec = spec(Table(PlatformSpec), "the platform")
    mount: TransformSpec = spec(
        Table(TransformSpec), "pose of the arm base in the platform frame", TransformSpec()
    )
    joints: tuple[JointSpec, ...] = spec(TableArray(JointSpec, min_length=1), "arm joints")
    links: tuple[LinkSpec, ...] = spec(TableArray(LinkSpec, min_length=1), "arm links")
    tip: TransformSpec = spec(
        Table(TransformSpec), "grasp frame in the last link frame", TransformSpec()
    )

    def __validate__(self, path: str) -> Self:
        if len(self.joints) != len(self.links):
            raise fail(
                join_path(path, "links"),
                f"expected one link per joint ({len(self.joints)}), got {len(self.links)}",
            )
        return self


# Ranges of preset keyword arguments by name: what must be positive; "limit"s may be inf (none).
_POSITIVE_WORDS = ("mass", "inertia", "radius", "track", "length")


def _preset_parameter_kinds(preset: str) -> dict[str, tuple[Kind, Any]]:
    """Kind and default of every keyword parameter of a preset constructor (except ``name``)."""
    out: dict[str, tuple[Kind, Any]] = {}
    for p in inspect.signature(PRESETS[preset]).parameters.values():
        if p.name == "name" or p.default is inspect.Parameter.empty:
            continue
        is_limit = "limit" in p.name
        if is_limit:
            number = Number(gt=0.0, finite=False)
        elif any(w in p.name for w in _POSITIVE_WORDS):
            number = Number(gt=0.0)
        else:
            number = Number()
        is_tuple = isinstance(p.default, tuple)
        kind: Kind = Array(number, length=len(p.default)) if is_tuple else number
        out[p.name] = (kind, p.default)
    return out


def _limit_to_none(value: Any) -> Any:
    """TOML has no null: an infinite torque limit means none."""
    if isinstance(value, tuple):
        return tuple(_limit_to_none(v) for v in value)
    if isinstance(value, float) and math.isinf(value):
        return None
    return value


def _none_to_inf(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_none_to_inf(v) for v in value]
    return math.inf if value is None else value


@dataclasses.dataclass(frozen=True, kw_only=True)
class RobotSpec:
    """``[[robots]]``: one mobile manipulator and its initial heading."""

    name: str | None = spec(String(), "robot name (default: robot1, robot2, ...)", None)
    preset: str | None = spec(
        String(lambda: PRESETS.keys()), "preset robot (give this or description)", None
    )
    parameters: dict[str, Any] = spec(
        RawTable(),
        "keyword arguments of the preset (e.g. d, link_masses); torque limits may be inf (none)",
        factory=dict,
    )
    description: DescriptionSpec | None = spec(
        Table(DescriptionSpec), "explicit robot (give this or preset)", None
    )
    heading: float = spec(Number(), "initial platform heading, rad (the task does not fix it)")
    attached: bool = spec(
        Boolean(),
        "holds its grasp at t = 0; false: assembled at its grasp pose with the grasp open, "
        "driven alongside (it can join with an attach event)",
        True,
    )

    def __validate__(self, path: str) -> Self:
        if (self.preset is None) == (self.description is None):
            raise fail(
                path,
                "expected exactly one of 'preset' or 'description', got "
                + ("both" if self.preset is not None else "neither"),
            )
        if self.preset is None:
            if self.parameters:
                raise fail(
                    join_path(path, "parameters"),
                    "only allowed with a preset (an explicit description gives every value)",
                )
            return self
        kinds = _preset_parameter_kinds(self.preset)
        params: dict[str, Any] = {}
        for key, value in self.parameters.items():
            if key not in kinds:
                raise fail(
                    join_path(join_path(path, "parameters"), key),
                    f"unknown key for preset {self.preset!r} (allowed: {', '.join(kinds)})",
                )
            params[key] = _limit_to_none(
                kinds[key][0].parse(value, join_path(join_path(path, "parameters"), key))
            )
        for key, (_, default) in kinds.items():
            params.setdefault(key, default)
        return dataclasses.replace(self, parameters=params)


def _dump_robot(robot: RobotSpec) -> dict[str, Any]:
    out = dump_table(robot)
    if "parameters" in out:
        # Leave out parameters whose default is "no limit" so the dict stays TOML/JSON friendly.
        params = {}
        for k, v in robot.parameters.items():
            if v is None or (isinstance(v, tuple) and all(x is None for x in v)):
                continue
            params[k] = _none_to_inf(list(v)) if isinstance(v, tuple) else v
        out["parameters"] = params
        if not params:
            del out["parameters"]
    return out


# --------------------------------------------------------------------------- [payload]
@dataclasses.dataclass(frozen=True, kw_only=True)
class GraspSpec:
    """``[[payload.grasps]]``: one grasp, in robot order."""

    position: tuple[float, ...] = spec(VEC3, "grasp point in the object frame O, m")
    yaw: float = spec(
        Number(), "yaw of the robot's grasp frame relative to O, rad (its x axis: the arm)", 0.0
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class GraspLayoutSpec:
    """``payload.layout``: grasps placed by a rule instead of one by one."""

    kind: str = spec(String(("circle",)), "layout rule: n grasps evenly on a horizontal circle")
    n: int = spec(Integer(ge=1), "number of grasps (must equal the number of robots)")
    radius: float = spec(Number(gt=0.0), "circle radius, m")
    height: float = spec(Number(), "height of the circle in O, m", 0.0)
    phase: float = spec(Number(), "angle of the first grasp about O's z axis, rad", 0.0)


@dataclasses.dataclass(frozen=True, kw_only=True)
class PayloadSpec:
    """``[payload]``: the object, its grasps and its initial state."""

    mass: float = spec(Number(gt=0.0), "object mass, kg")
    inertia: tuple[tuple[float, ...], ...] = spec(
        Inertia(), "inertia about the mass centre (frame O), kg·m²"
    )
    task_dim: int = spec(Integer(ge=4, le=6), "4 (x, y, z, yaw: the paper's task) or 6", 4)
    grasps: tuple[GraspSpec, ...] = spec(
        TableArray(GraspSpec), "grasps in robot order (or give layout)", ()
    )
    layout: GraspLayoutSpec | None = spec(
        Table(GraspLayoutSpec), "grasp layout rule (instead of grasps)", None
    )
    initial_pose: tuple[float, ...] = spec(
        Array(Number()), "object pose at t = 0: (x, y, z, β), m and rad"
    )
    initial_offset: tuple[float, ...] | None = spec(
        Array(Number()),
        "added to initial_pose to give the actual start (the trajectory still starts at "
        "trajectory.start); mm-scale offsets: λ = 180 turns cm into kN·m torques",
        None,
    )
    initial_velocity: tuple[float, ...] | None = spec(
        Array(Number()), "object velocity at t = 0, world-aligned (default: at rest)", None
    )

    @property
    def pose_size(self) -> int:
        """Length of a pose vector: 4 (x, y, z, β) or 12 (x, y, z, R row by row)."""
        return 4 if self.task_dim == 4 else 12

    def __validate__(self, path: str) -> Self:
        if self.task_dim not in (4, 6):
            raise fail(join_path(path, "task_dim"), f"expected 4 or 6, got {self.task_dim}")
        if self.grasps and self.layout is not None:
            raise fail(path, "expected one of 'grasps' or 'layout', got both")
        if not self.grasps and self.layout is None:
            raise fail(join_path(path, "grasps"), "missing required key (or give 'layout')")
        n, k = self.pose_size, self.task_dim
        if len(self.initial_pose) != n:
            raise fail(
                join_path(path, "initial_pose"),
                f"expected {n} numbers for task_dim {k}, got {len(self.initial_pose)}",
            )
        offset = self.initial_offset or (0.0,) * k
        velocity = self.initial_velocity or (0.0,) * k
        for key, vec in (("initial_offset", offset), ("initial_velocity", velocity)):
            if len(vec) != k:
                raise fail(
                    join_path(path, key), f"expected {k} numbers for task_dim {k}, got {len(vec)}"
                )
        return dataclasses.replace(self, initial_offset=offset, initial_velocity=velocity)

    @property
    def n_grasps(self) -> int:
        """Number of grasps."""
        return self.layout.n if self.layout is not None else len(self.grasps)


# --------------------------------------------------------------------------- [trajectory]
def _axis_kind() -> Kind:
    return Integer(ge=0, le=11)


@dataclasses.dataclass(frozen=True, kw_only=True)
class QuinticSinusoidSpec:
    """``kind = "quintic_sinusoid"``: quintic ramp start → end over duration with a sinusoid on
    one axis (DESIGN §6), then hold."""

    kind: str = spec(String(("quintic_sinusoid",)), "trajectory kind")
    start: tuple[float, ...] | None = spec(
        Array(Number()), "start pose (default: payload.initial_pose)", None
    )
    end: tuple[float, ...] = spec(Array(Number()), "end pose")
    duration: float = spec(Number(gt=0.0), "ramp duration T, s (then the end pose is held)")
    amplitude: float = spec(Number(), "sinusoid amplitude, m (or rad on β)", 0.0)
    axis: int = spec(_axis_kind(), "pose index of the sinusoid (0 = x, 1 = y, 2 = z, 3 = β)", 0)
    cycles: float = spec(Number(), "sinusoid periods over the ramp", 1.0)


@dataclasses.dataclass(frozen=True, kw_only=True)
class PiecewiseQuinticSpec:
    """``kind = "piecewise_quintic"``: rest-to-rest quintic segments through waypoints."""

    kind: str = spec(String(("piecewise_quintic",)), "trajectory kind")
    waypoints: tuple[tuple[float, ...], ...] = spec(
        Array(Array(Number()), min_length=2), "poses to pass through, at rest"
    )
    times: tuple[float, ...] = spec(
        Array(Number(ge=0.0), min_length=2), "time of each waypoint, s, strictly increasing"
    )

    def __validate__(self, path: str) -> Self:
        if len(self.times) != len(self.waypoints):
            raise fail(
                join_path(path, "times"),
                f"expected one time per waypoint ({len(self.waypoints)}), got {len(self.times)}",
            )
        for j in range(1, len(self.times)):
            if not self.times[j] > self.times[j - 1]:
                raise fail(
                    f"{join_path(path, 'times')}[{j}]",
                    f"expected strictly increasing times, got {self.times[j]:g} after "
                    f"{self.times[j - 1]:g}",
                )
        return self


@dataclasses.dataclass(frozen=True, kw_only=True)
class HoldSpec:
    """``kind = "hold"``: stay at a pose."""

    kind: str = spec(String(("hold",)), "trajectory kind")
    pose: tuple[float, ...] | None = spec(
        Array(Number()), "pose to hold (default: payload.initial_pose)", None
    )


TrajectorySpec = QuinticSinusoidSpec | PiecewiseQuinticSpec | HoldSpec
_TRAJECTORIES: dict[str, type[Any]] = {
    "quintic_sinusoid": QuinticSinusoidSpec,
    "piecewise_quintic": PiecewiseQuinticSpec,
    "hold": HoldSpec,
}


# --------------------------------------------------------------------------- [controller]
RESERVED_CONTROLLER_KEYS: dict[str, str] = {
    "period": "scenario.control_period",
    "initial_factor": "estimates.initial_factor",
    "rho": "estimates.rho",
    "low": "estimates.low",
    "high": "estimates.high",
    "margin": "estimates.margin",
    "estimates": "[estimates] (the scenario builder makes them)",
    "truth": "the robot and payload descriptions",
}
"""Controller options that come from elsewhere in the scenario (one source for each value): the
controller receives them from there, and ``[controller]`` refuses them."""


def _option_kind(default: Any) -> Kind:
    """The kind of a controller option, from its default value (None: an optional numeric)."""
    if isinstance(default, bool):
        return Boolean()
    if isinstance(default, str):
        return String()
    if isinstance(default, int):
        return Integer()
    # Numbers and arrays alike: gains such as Gamma accept one number, k numbers or N lists of
    # k; the controller checks the shape when it is built (which `comanip validate` does).
    return Numeric()


def controller_option_kinds(name: str) -> dict[str, tuple[Kind, Any]]:
    """Kind and default of every ``[controller]`` option of controller ``name``.

    The keys are the option table of ``comanip.control.CONTROLLER_OPTIONS[name]`` and the
    optional ``EXTRA_OPTIONS`` (``load_weights``, ``f_int``), less
    :data:`RESERVED_CONTROLLER_KEYS`; where ``comanip.control`` also publishes
    ``CONTROLLER_OPTION_KINDS`` (explicit kinds with ranges) those win.
    """
    from comanip import control

    defaults: Mapping[str, Mapping[str, Any]] = getattr(
        control, "CONTROLLER_OPTIONS", control.CONTROLLER_DEFAULTS
    )
    extras: tuple[str, ...] = tuple(getattr(control, "EXTRA_OPTIONS", ()))
    explicit: Mapping[str, Mapping[str, Kind]] = getattr(control, "CONTROLLER_OPTION_KINDS", {})
    table: dict[str, Any] = dict(defaults[name])
    for key in extras:
        table.setdefault(key, None)
    out: dict[str, tuple[Kind, Any]] = {}
    for key, default in table.items():
        if key in RESERVED_CONTROLLER_KEYS:
            continue
        kind = explicit.get(name, {}).get(key)
        out[key] = (kind if kind is not None else _option_kind(default), default)
    return out


def controller_names() -> list[str]:
    """Names of the controllers of ``comanip.control.CONTROLLERS``."""
    from comanip import control

    return sorted(control.CONTROLLERS)


def _freeze(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return _freeze(value.tolist())
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
    """``[controller]``: the controller's name and its options (all filled in)."""

    name: str
    options: dict[str, Any] = dataclasses.field(default_factory=dict)


class _ControllerKind(Kind):
    """``[controller]``: ``name`` plus that controller's options, validated against the
    defaults published by ``comanip.control``."""

    def describe(self) -> str:
        return "a table with name = a controller of `comanip list` and its options"

    def parse(self, value: object, path: str) -> ControllerSpec:
        if not isinstance(value, Mapping):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        if "name" not in value:
            raise fail(join_path(path, "name"), "missing required key (the controller to use)")
        name = String(controller_names).parse(value["name"], join_path(path, "name"))
        kinds = controller_option_kinds(name)
        options: dict[str, Any] = {}
        for key, raw in value.items():
            if key == "name":
                continue
            if key in RESERVED_CONTROLLER_KEYS:
                raise fail(
                    join_path(path, key),
                    f"set by {RESERVED_CONTROLLER_KEYS[key]}, not in [controller] (one source "
                    "for each value)",
                )
            if key not in kinds:
                raise fail(
                    join_path(path, key),
                    f"unknown key for controller {name!r} (allowed: name, {', '.join(kinds)})",
                )
            options[key] = kinds[key][0].parse(raw, join_path(path, key))
        for key, (_, default) in kinds.items():
            options.setdefault(key, _freeze(default))
        return ControllerSpec(name, options)

    def dump(self, value: Any) -> Any:
        out: dict[str, Any] = {"name": value.name}
        for key, v in value.options.items():
            if v is None:
                continue
            out[key] = _none_to_inf(v) if isinstance(v, tuple) else v
        return out


# --------------------------------------------------------------------------- others
@dataclasses.dataclass(frozen=True, kw_only=True)
class EstimatesSpec:
    """``[estimates]``: initial parameter estimates and projection bounds (DESIGN §5), built from
    the true inertias by the scenario builder (the controller never reads them)."""

    initial_factor: float = spec(Number(gt=0.0), "θ̂(0) = initial_factor · θ_true", 0.5)
    rho: float = spec(Number(ge=0.0), "adaptation gain ρ of every parameter", 10.0)
    low: float = spec(Number(ge=0.0, le=1.0), "lower bound factor", 0.1)
    high: float = spec(Number(ge=1.0), "upper bound factor", 3.0)
    margin: float = spec(Number(ge=0.0), "absolute bound margin", 0.05)

    def __validate__(self, path: str) -> Self:
        if not self.low <= self.initial_factor <= self.high:
            raise fail(
                join_path(path, "initial_factor"),
                f"expected a value within [low, high] = [{self.low:g}, {self.high:g}] so that "
                f"θ̂(0) lies inside the bounds, got {self.initial_factor:g}",
            )
        return self


@dataclasses.dataclass(frozen=True, kw_only=True)
class NoiseSpec:
    """``[noise]``: zero-mean Gaussian measurement noise (standard deviations, SI units)."""

    q: float = spec(Number(ge=0.0), "on every entry of each robot's q (m, rad)", 0.0)
    zeta: float = spec(Number(ge=0.0), "on every entry of each robot's ζ (m/s, rad/s)", 0.0)
    X_o: float = spec(Number(ge=0.0), "on every entry of the object pose (m, rad)", 0.0)
    V_o: float = spec(Number(ge=0.0), "on every entry of the object velocity (m/s, rad/s)", 0.0)
    seed: int | None = spec(Integer(ge=0), "noise seed (default: scenario.seed)", None)

    @property
    def enabled(self) -> bool:
        """True when any standard deviation is positive."""
        return max(self.q, self.zeta, self.X_o, self.V_o) > 0.0


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlantSpec:
    """``[plant]``: options of the simulated plant (defaults: the plant's own)."""

    gravity: float = spec(Number(ge=0.0), "gravity acceleration, m/s²", 9.81)
    baumgarte: tuple[float, ...] | None = spec(
        Array(Number(ge=0.0), length=2),
        "Baumgarte constraint stabilisation (α, β) (default: the plant's)",
        None,
    )
    singularity_tolerance: float | None = spec(
        Number(gt=0.0), "KKT singularity tolerance (default: the plant's)", None
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class GuardsSpec:
    """``[guards]``: when a run counts as diverged (SimulationDivergedError)."""

    max_abs: float = spec(
        Number(gt=0.0), "largest allowed |value| of any state entry or torque", 1e6
    )
    max_grasp_residual: float = spec(
        Number(gt=0.0), "largest allowed grasp constraint residual (m, rad)", 1e-3
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class ReleaseEventSpec:
    """``kind = "release"``: robot lets go of its grasp at ``time``."""

    kind: str = spec(String(("release",)), "event kind")
    time: float = spec(Number(ge=0.0), "when, s")
    robot: int = spec(Integer(ge=0), "robot index (0-based)")
    detection_delay: float = spec(
        Number(ge=0.0), "delay before the controller is told (if it listens), s", 0.0
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class AttachEventSpec:
    """``kind = "attach"``: robot grasps again at ``time`` (plastic impact)."""

    kind: str = spec(String(("attach",)), "event kind")
    time: float = spec(Number(ge=0.0), "when, s")
    robot: int = spec(Integer(ge=0), "robot index (0-based)")
    tolerance: float = spec(Number(gt=0.0), "largest grasp distance that can attach, m", 5e-3)
    detection_delay: float = spec(
        Number(ge=0.0), "delay before the controller is told (if it listens), s", 0.0
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class PayloadChangeEventSpec:
    """``kind = "payload_change"``: the object's true inertia changes at ``time`` (e.g. a load is
    added); the controller is not told. Give ``mass`` (and optionally ``inertia``) or
    ``mass_factor``."""

    kind: str = spec(String(("payload_change",)), "event kind")
    time: float = spec(Number(ge=0.0), "when, s")
    mass: float | None = spec(Number(gt=0.0), "new object mass, kg (or give mass_factor)", None)
    mass_factor: float | None = spec(
        Number(gt=0.0),
        "the true mass AND inertia tensor multiplied by this factor (the same body, denser), "
        "relative to the truth just before the event (or give mass)",
        None,
    )
    inertia: tuple[tuple[float, ...], ...] | None = spec(
        Inertia(),
        "new inertia about the mass centre (default: unchanged with mass, scaled with mass_factor)",
        None,
    )

    def __validate__(self, path: str) -> Self:
        if (self.mass is None) == (self.mass_factor is None):
            raise fail(
                path,
                "expected exactly one of 'mass' or 'mass_factor', got "
                + ("both" if self.mass is not None else "neither"),
            )
        return self


EventSpec = ReleaseEventSpec | AttachEventSpec | PayloadChangeEventSpec
EVENT_SPECS: dict[str, type[Any]] = {
    "release": ReleaseEventSpec,
    "attach": AttachEventSpec,
    "payload_change": PayloadChangeEventSpec,
}
"""Event kinds of ``[[events]]`` and their schema (the simulator dispatches on ``kind``)."""


class _EventArray(TableArray):
    """``[[events]]``: each table parsed by its ``kind``."""

    def __init__(self) -> None:
        super().__init__(ReleaseEventSpec)
        self._tagged = Tagged(EVENT_SPECS)

    def describe(self) -> str:
        return "an array of tables with kind = " + " | ".join(f'"{k}"' for k in EVENT_SPECS)

    def parse(self, value: object, path: str) -> tuple[Any, ...]:
        if not isinstance(value, list | tuple) or not all(isinstance(v, Mapping) for v in value):
            raise fail(path, f"expected {self.describe()}, got {show(value)}")
        return tuple(self._tagged.parse(v, f"{path}[{k}]") for k, v in enumerate(value))


# --------------------------------------------------------------------------- top level
@dataclasses.dataclass(frozen=True, kw_only=True)
class Scenario:
    """A whole scenario file, resolved (every default filled in)."""

    scenario: RunSpec = spec(Table(RunSpec), "name, timing, integrator, seed")
    robots: tuple[RobotSpec, ...] = spec(
        TableArray(RobotSpec, min_length=1), "the mobile manipulators, in grasp order"
    )
    payload: PayloadSpec = spec(Table(PayloadSpec), "the object and its grasps")
    trajectory: TrajectorySpec = spec(Tagged(_TRAJECTORIES), "desired object motion")
    controller: ControllerSpec = spec(_ControllerKind(), "controller name and options")
    estimates: EstimatesSpec = spec(
        Table(EstimatesSpec), "initial estimates and bounds", EstimatesSpec()
    )
    noise: NoiseSpec = spec(Table(NoiseSpec), "measurement noise", NoiseSpec())
    plant: PlantSpec = spec(Table(PlantSpec), "plant options", PlantSpec())
    guards: GuardsSpec = spec(Table(GuardsSpec), "divergence guards", GuardsSpec())
    events: tuple[EventSpec, ...] = spec(_EventArray(), "timed events, any order", ())

    def __validate__(self, path: str) -> Self:
        n_robots = len(self.robots)
        robots = tuple(
            r if r.name is not None else dataclasses.replace(r, name=f"robot{k + 1}")
            for k, r in enumerate(self.robots)
        )
        names = [r.name for r in robots]
        for k, nm in enumerate(names):
            if nm in names[:k]:
                raise fail(f"robots[{k}].name", f"robot names must be unique, got {nm!r} twice")
        pay = self.payload
        if pay.n_grasps != n_robots:
            key = "payload.layout.n" if pay.layout is not None else "payload.grasps"
            raise fail(key, f"expected one grasp per robot ({n_robots}), got {pay.n_grasps}")
        traj = _resolve_trajectory(self.trajectory, pay)
        noise = self.noise
        if noise.seed is None:
            noise = dataclasses.replace(noise, seed=self.scenario.seed)
        for k, ev in enumerate(self.events):
            where = f"events[{k}]"
            if ev.time > self.scenario.duration:
                raise fail(
                    f"{where}.time",
                    f"expected a time within the run [0, {self.scenario.duration:g}] s, "
                    f"got {ev.time:g}",
                )
            robot = getattr(ev, "robot", None)
            if robot is not None and robot >= n_robots:
                raise fail(
                    f"{where}.robot",
                    f"expected a robot index in 0..{n_robots - 1}, got {robot}",
                )
        events = tuple(sorted(self.events, key=lambda e: e.time))
        return dataclasses.replace(self, robots=robots, trajectory=traj, noise=noise, events=events)


def _resolve_trajectory(traj: Any, pay: PayloadSpec) -> Any:
    """Fill the trajectory's pose defaults from the payload and check vector lengths."""
    n = pay.pose_size
    base = "trajectory"
    if isinstance(traj, QuinticSinusoidSpec):
        start = traj.start if traj.start is not None else pay.initial_pose
        for key, vec in (("start", start), ("end", traj.end)):
            if len(vec) != n:
                raise fail(f"{base}.{key}", f"expected {n} numbers (pose size), got {len(vec)}")
        if traj.axis >= n:
            raise fail(f"{base}.axis", f"expected a pose index in 0..{n - 1}, got {traj.axis}")
        return dataclasses.replace(traj, start=start)
    if isinstance(traj, PiecewiseQuinticSpec):
        for j, w in enumerate(traj.waypoints):
            if len(w) != n:
                raise fail(
                    f"{base}.waypoints[{j}]", f"expected {n} numbers (pose size), got {len(w)}"
                )
        return traj
    pose = traj.pose if traj.pose is not None else pay.initial_pose
    if len(pose) != n:
        raise fail(f"{base}.pose", f"expected {n} numbers (pose size), got {len(pose)}")
    return dataclasses.replace(traj, pose=pose)


def parse_scenario(raw: Mapping[str, Any]) -> Scenario:
    """Parse and resolve a raw scenario table (as read from TOML).

    Raises
    ------
    ConfigError
        With the dotted key path of the first offending value.
    """
    return parse_table(Scenario, raw, "")


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The resolved scenario as plain TOML/JSON-able values; ``parse_scenario`` of it gives back
    an equal :class:`Scenario`."""
    out = dump_table(sc)
    out["robots"] = [_dump_robot(r) for r in sc.robots]
    return out
