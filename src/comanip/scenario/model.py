"""The scenario schema: one frozen pydantic model per TOML section (``docs/scenario_format.md``).

Every field declares what it accepts (a strict kind of :mod:`comanip.config.kinds` with a
physically meaningful range), its default and a one-line doc, so the loader, the error messages,
the format reference and the JSON Schema (:func:`scenario_json_schema`) come from the same place.
Trajectory kinds, events and the controller are discriminated unions (on ``kind``, ``kind`` and
``name``); every controller has its own options model (:mod:`comanip.config.controllers`).

Parsed scenarios are *resolved*: derived defaults (the plant step, the trajectory's start, the
noise seed, robot names, the preset's parameters, the controller's gains) are filled in, and
:func:`scenario_to_dict` gives a plain dict that parses back to an equal :class:`Scenario`.

Ranges (each field's doc gives its own): lengths, positions and poses within ±1e3 m (angles
±1e3 rad); masses 1e-6 to 1e5 kg; inertias up to 1e5 kg·m²; durations up to 1e6 s; the control
period 1e-6 to 1 s; gains within [0, 1e9]; at most 1e8 control steps and 1e9 plant steps.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import Field, TypeAdapter, ValidationError, model_validator
from pydantic.dataclasses import dataclass

from comanip.config.controllers import (
    CONTROLLER_OPTION_MODELS,
    GAMMA_4DOF,
    RESERVED_CONTROLLER_KEYS,
    ControllerOptions,
    ControllerSpec,
)
from comanip.config.kinds import (
    DATACLASS_CONFIG,
    Boolean,
    Choice,
    Inertia,
    Integer,
    Kind,
    Real,
    Section,
    Text,
    Vector,
    config_error,
    refuse,
    section_fields,
    show,
)
from comanip.errors import ConfigError
from comanip.robots.presets import PRESETS

__all__ = [
    "EVENT_SPECS",
    "FAULT_SECTIONS",
    "INTEGRATORS",
    "MAX_CONTROL_STEPS",
    "MAX_PLANT_STEPS",
    "PLANT_ENGINES",
    "RESERVED_CONTROLLER_KEYS",
    "ActuatorsSpec",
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
    "MismatchSpec",
    "NoiseSpec",
    "PayloadChangeEventSpec",
    "PayloadSpec",
    "PiecewiseQuinticSpec",
    "PlantSpec",
    "PlatformSpec",
    "PoseWaypointsSpec",
    "QuinticSinusoidSpec",
    "ReleaseEventSpec",
    "RobotSpec",
    "RunSpec",
    "Scenario",
    "SensorsSpec",
    "TrajectorySpec",
    "TransformSpec",
    "controller_names",
    "controller_option_defaults",
    "controller_options_model",
    "parse_scenario",
    "scenario_json_schema",
    "scenario_to_dict",
]

INTEGRATORS = ("rk4", "semi_implicit_euler")
"""Plant integrators accepted by ``scenario.integrator`` (the plant's ``step`` methods)."""

# Physically meaningful ranges: a value outside cannot be simulated (or is a typo by orders of
# magnitude), and is refused when the file is read rather than at step 0.
LENGTH = 1e3
"""Largest |position| or length, m; also the largest |angle|, rad (poses mix both)."""
LENGTH_MIN = 1e-4
"""Smallest positive length (a wheel radius, a track, a link, a circle radius), m: 0.1 mm."""
MASS_MIN, MASS_MAX = 1e-6, 1e5
"""Mass range, kg: a milligram to a hundred tonnes."""
INERTIA_MAX = 1e5
"""Largest inertia tensor entry, kg·m²."""
DURATION_MAX = 1e6
"""Longest run, trajectory or delay, s (eleven days)."""
TORQUE_MAX = 1e9
"""Largest finite torque limit, N·m (inf: none, where allowed)."""
MAX_CONTROL_STEPS = 10**8
"""Most control steps in a run (duration / control_period)."""
MAX_PLANT_STEPS = 10**9
"""Most plant steps in a run (control steps × substeps)."""

_POSITION = Real(ge=-LENGTH, le=LENGTH)
_ANGLE = Real(ge=-LENGTH, le=LENGTH)
_LENGTH = Real(ge=LENGTH_MIN, le=LENGTH)
_MASS = Real(ge=MASS_MIN, le=MASS_MAX)
_VEC3 = Vector(_POSITION, length=3)
_POSE = Vector(_POSITION, min_length=1, max_length=12)
_ZERO3 = (0.0, 0.0, 0.0)


def _count(n: float) -> str:
    """A step count as a reader writes it: 2e8, 1.5e10, 12000."""
    return f"{n:.3g}".replace("e+0", "e").replace("e+", "e")


def _doc(text: str) -> Any:
    return Field(description=text)


# --------------------------------------------------------------------------- [scenario]
class RunSpec(Section):
    """``[scenario]``: name, timing and integration of the run."""

    name: Annotated[
        str, Text(max_length=200), _doc("scenario name (used for the default output directory)")
    ] = "scenario"
    description: Annotated[str, Text(nonempty=False), _doc("one line shown by `comanip list`")] = ""
    duration: Annotated[float, Real(gt=0.0, le=DURATION_MAX), _doc("run length, s (<= 1e6)")]
    control_period: Annotated[
        float,
        Real(ge=1e-6, le=1.0),
        _doc("controller period, s, 1e-6 to 1 (zero-order hold between control steps)"),
    ] = 1e-3
    plant_step: Annotated[
        float | None,
        Real(ge=1e-9, le=1.0),
        _doc("plant integration step, s; must divide control_period (default: control_period)"),
    ] = None
    integrator: Annotated[str, Choice(INTEGRATORS), _doc("plant integrator")] = "rk4"
    seed: Annotated[
        int,
        Integer(ge=0, le=10**18),
        _doc("random seed (measurement noise unless noise.seed is set)"),
    ] = 0
    record_every: Annotated[
        int,
        Integer(ge=1, le=MAX_CONTROL_STEPS),
        _doc("record every n-th control step (1: every step; the last step always)"),
    ] = 1
    record_power_flows: Annotated[
        bool,
        Boolean(),
        _doc(
            "record the controller's virtual power flows (costs about one more controller step "
            "per recorded step)"
        ),
    ] = False

    @model_validator(mode="after")
    def _timing_is_consistent(self) -> RunSpec:
        h = self.control_period if self.plant_step is None else self.plant_step
        n = self.control_period / h
        if h > self.control_period * (1.0 + 1e-12) or abs(n - round(n)) > 1e-9 * n:
            raise refuse(
                "plant_step",
                f"must divide control_period = {self.control_period:g} s into an integer number "
                f"of steps, got {h:g} s (ratio {n:.6g})",
            )
        if self.duration < self.control_period:
            raise refuse(
                "duration",
                f"must be at least one control period ({self.control_period:g} s), "
                f"got {self.duration:g}",
            )
        if self.n_steps > MAX_CONTROL_STEPS:
            raise refuse(
                "duration",
                f"{self.duration:g} s at control_period {self.control_period:g} s is "
                f"{_count(self.n_steps)} control steps, more than the {_count(MAX_CONTROL_STEPS)} "
                "allowed "
                "(shorten the run or lengthen control_period)",
            )
        if self.n_steps * self.substeps > MAX_PLANT_STEPS:
            raise refuse(
                "plant_step",
                f"{self.n_steps} control steps of {self.substeps} plant steps each is "
                f"{_count(self.n_steps * self.substeps)} plant steps, more than the "
                f"{_count(MAX_PLANT_STEPS)} allowed (lengthen plant_step or shorten the run)",
            )
        return self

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
class TransformSpec(Section):
    """A rigid transform: position ``p`` and roll-pitch-yaw angles ``rpy`` (R = Rz Ry Rx)."""

    p: Annotated[tuple[float, ...], _VEC3, _doc("position, m (|·| <= 1e3)")] = _ZERO3
    rpy: Annotated[
        tuple[float, ...],
        Vector(_ANGLE, length=3),
        _doc("roll, pitch, yaw, rad (R = Rz(yaw) Ry(pitch) Rx(roll)); |·| <= 1e3"),
    ] = _ZERO3


_INERTIA_DOC = "inertia about the mass centre, kg·m² (entries up to 1e5)"


class PlatformSpec(Section):
    """An explicit differential-drive platform."""

    wheel_radius: Annotated[float, _LENGTH, _doc("wheel radius r, m (1e-4 to 1e3)")]
    half_track: Annotated[float, _LENGTH, _doc("half the wheel track b, m (1e-4 to 1e3)")]
    mass: Annotated[float, _MASS, _doc("platform mass, kg (1e-6 to 1e5)")]
    com: Annotated[tuple[float, ...], _VEC3, _doc("mass centre in the platform frame P, m")] = (
        _ZERO3
    )
    inertia: Annotated[tuple[tuple[float, ...], ...], Inertia(INERTIA_MAX), _doc(_INERTIA_DOC)]
    wheel_torque_limit: Annotated[
        float | None,
        Real(gt=0.0, le=TORQUE_MAX),
        _doc("wheel torque saturation, N·m, up to 1e9 (default: none)"),
    ] = None


class JointSpec(Section):
    """An explicit arm joint; ``joints[j]`` moves ``links[j]``."""

    name: Annotated[str, Text(max_length=200), _doc("joint name")]
    kind: Annotated[str, Choice(("revolute", "prismatic")), _doc("joint type")]
    axis: Annotated[
        tuple[float, ...],
        Vector(Real(ge=-1.0, le=1.0), length=3),
        _doc("unit axis in the child (link) frame"),
    ]
    origin: Annotated[TransformSpec, _doc("pose of the link frame in its parent at q = 0")] = (
        TransformSpec()
    )
    torque_limit: Annotated[
        float | None,
        Real(gt=0.0, le=TORQUE_MAX),
        _doc("actuator saturation, N·m or N, up to 1e9 (default: none)"),
    ] = None
    lower: Annotated[
        float | None,
        _ANGLE,
        _doc("lower position limit, rad or m (default: none); start poses keep inside"),
    ] = None
    upper: Annotated[
        float | None,
        _ANGLE,
        _doc("upper position limit, rad or m (default: none); start poses keep inside"),
    ] = None

    @model_validator(mode="after")
    def _axis_is_unit(self) -> JointSpec:
        norm = math.sqrt(sum(a * a for a in self.axis))
        if abs(norm - 1.0) > 1e-9:
            raise refuse("axis", f"expected a unit vector, got |axis| = {norm:.9g}")
        if self.lower is not None and self.upper is not None and not self.lower <= self.upper:
            raise refuse("upper", f"expected upper >= lower ({self.lower:g}), got {self.upper:g}")
        return self


class LinkSpec(Section):
    """An explicit arm link (inertia in its link frame)."""

    name: Annotated[str, Text(max_length=200), _doc("link name")]
    mass: Annotated[float, _MASS, _doc("mass, kg (1e-6 to 1e5)")]
    com: Annotated[tuple[float, ...], _VEC3, _doc("mass centre in the link frame, m")] = _ZERO3
    inertia: Annotated[tuple[tuple[float, ...], ...], Inertia(INERTIA_MAX), _doc(_INERTIA_DOC)]


class DescriptionSpec(Section):
    """An explicit mobile manipulator (instead of a preset)."""

    platform: Annotated[PlatformSpec, _doc("the platform")]
    mount: Annotated[TransformSpec, _doc("pose of the arm base in the platform frame")] = (
        TransformSpec()
    )
    joints: Annotated[tuple[JointSpec, ...], Field(min_length=1, description="arm joints")]
    links: Annotated[tuple[LinkSpec, ...], Field(min_length=1, description="arm links")]
    tip: Annotated[TransformSpec, _doc("grasp frame in the last link frame")] = TransformSpec()

    @model_validator(mode="after")
    def _one_link_per_joint(self) -> DescriptionSpec:
        if len(self.joints) != len(self.links):
            raise refuse(
                "links",
                f"expected one link per joint ({len(self.joints)}), got {len(self.links)}",
            )
        return self


# Ranges of preset keyword arguments by name: masses, inertias and lengths are positive;
# torque "limit"s may be inf (none); anything else is a position.
_MASS_WORDS = ("mass",)
_INERTIA_WORDS = ("inertia",)
_LENGTH_WORDS = ("radius", "track", "length")


def _preset_parameter_kind(name: str, default: Any) -> Kind:
    if "limit" in name:
        number = Real(gt=0.0, le=TORQUE_MAX, infinite_ok=True)
    elif any(w in name for w in _MASS_WORDS):
        number = _MASS
    elif any(w in name for w in _INERTIA_WORDS):
        number = Real(gt=0.0, le=INERTIA_MAX)
    elif any(w in name for w in _LENGTH_WORDS):
        number = _LENGTH
    else:
        number = _POSITION
    return Vector(number, length=len(default)) if isinstance(default, tuple) else number


def _preset_parameter_kinds(preset: str) -> dict[str, tuple[Kind, Any]]:
    """Kind and default of every keyword parameter of a preset constructor (except ``name``)."""
    out: dict[str, tuple[Kind, Any]] = {}
    for p in inspect.signature(PRESETS[preset]).parameters.values():
        if p.name == "name" or p.default is inspect.Parameter.empty:
            continue
        out[p.name] = (_preset_parameter_kind(p.name, p.default), p.default)
    return out


_PRESET_KINDS = {preset: _preset_parameter_kinds(preset) for preset in PRESETS}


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


class _Parameters(Kind):
    """A table of preset keyword arguments (checked against the preset by the robot)."""

    def describe(self) -> str:
        return "a table of the preset's keyword arguments"

    def check(self, value: object) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            raise self.bad(value)
        return dict(value)

    def json_schema(self) -> dict[str, Any]:
        # Every preset's keyword arguments (which preset applies is a sibling key, so the
        # schema offers their union; the loader checks them against the named preset).
        properties: dict[str, Any] = {}
        for kinds in _PRESET_KINDS.values():
            for key, (kind, _) in kinds.items():
                properties.setdefault(key, kind.json_schema())
        return {"type": "object", "properties": properties, "additionalProperties": False}


class RobotSpec(Section):
    """``[[robots]]``: one mobile manipulator and its initial heading."""

    name: Annotated[
        str | None, Text(max_length=200), _doc("robot name (default: robot1, robot2, ...)")
    ] = None
    preset: Annotated[
        str | None,
        Choice(lambda: PRESETS.keys()),
        _doc("preset robot (give one of preset, description or urdf)"),
    ] = None
    parameters: Annotated[
        dict[str, Any],
        _Parameters(),
        _doc(
            "keyword arguments of the preset (e.g. d, link_masses); masses 1e-6 to 1e5 kg, "
            "inertias up to 1e5 kg·m², lengths 1e-4 to 1e3 m, torque limits up to 1e9 or inf (none)"
        ),
    ] = Field(default_factory=dict)
    description: Annotated[
        DescriptionSpec | None, _doc("explicit robot (give one of preset, description or urdf)")
    ] = None
    # ---- an arm read from a URDF (comanip.robots.urdf), mounted on a platform
    urdf: Annotated[
        str | None,
        Text(max_length=4096),
        _doc(
            "arm from a URDF: 'example-robot-data:NAME' (ur5, panda, tiago, ...: "
            "pip install comanip[robots]) or a file path (relative to the scenario file)"
        ),
    ] = None
    base_link: Annotated[
        str | None, Text(max_length=200), _doc("URDF link the arm chain starts from (with urdf)")
    ] = None
    tip_link: Annotated[
        str | None, Text(max_length=200), _doc("URDF link the arm chain ends at (with urdf)")
    ] = None
    tip: Annotated[
        TransformSpec | None, _doc("grasp frame in tip_link's frame (with urdf; default: identity)")
    ] = None
    mount: Annotated[
        TransformSpec | None,
        _doc(
            "pose of base_link in the platform frame P (with urdf and platform or the default "
            "platform; default: identity)"
        ),
    ] = None
    platform: Annotated[
        PlatformSpec | None,
        _doc("the platform carrying a URDF arm (default: the li_ge_wang_2008 preset's platform)"),
    ] = None
    platform_from_urdf: Annotated[
        bool,
        Boolean(),
        _doc(
            "with urdf: read the differential-drive platform (mass, inertia, wheel radius, half "
            "track) from the same file, base_link being the platform body (TIAGo)"
        ),
    ] = False
    posture: Annotated[
        tuple[float, ...] | None,
        Vector(_POSITION, min_length=1, max_length=64),
        _doc(
            "arm joint values the start-pose inverse kinematics starts from and stays near (a "
            "redundant arm has many solutions), rad or m; default: the middle of each joint's "
            "limits (0 where unlimited)"
        ),
    ] = None
    heading: Annotated[
        float,
        _ANGLE,
        _doc("initial platform heading, rad, |·| <= 1e3 (the task does not fix it)"),
    ]
    attached: Annotated[
        bool,
        Boolean(),
        _doc(
            "holds its grasp at t = 0; false: assembled at its grasp pose with the grasp open, "
            "driven alongside (it can join with an attach event)"
        ),
    ] = True

    @model_validator(mode="after")
    def _preset_or_description(self) -> RobotSpec:
        given = [k for k in ("preset", "description", "urdf") if getattr(self, k) is not None]
        if len(given) != 1:
            raise refuse(
                "",
                "expected exactly one of 'preset', 'description' or 'urdf', got "
                + (" and ".join(repr(k) for k in given) if given else "none"),
            )
        urdf_keys = ("base_link", "tip_link", "tip", "mount", "platform")
        if self.urdf is None:
            for key in (*urdf_keys, "platform_from_urdf"):
                if getattr(self, key) not in (None, False):
                    raise refuse(key, "only allowed with 'urdf'")
        else:
            for key in ("base_link", "tip_link"):
                if getattr(self, key) is None:
                    raise refuse(key, "missing required key (with 'urdf')")
            if self.platform_from_urdf and self.platform is not None:
                raise refuse(
                    "platform", "expected one of 'platform' or 'platform_from_urdf', got both"
                )
            if self.platform_from_urdf and self.mount is not None:
                raise refuse(
                    "mount",
                    "not allowed with 'platform_from_urdf' (the file places base_link on the "
                    "platform)",
                )
            if self.parameters:
                raise refuse("parameters", "only allowed with a preset")
            return self
        if self.preset is None:
            if self.parameters:
                raise refuse(
                    "parameters",
                    "only allowed with a preset (an explicit description gives every value)",
                )
            return self
        kinds = _PRESET_KINDS[self.preset]
        for key, value in self.parameters.items():
            if key not in kinds:
                raise refuse(
                    f"parameters.{key}",
                    f"unknown key for preset {self.preset!r} (allowed: {', '.join(kinds)})",
                )
            try:
                kinds[key][0].check(value)
            except Exception as exc:
                ctx = getattr(exc, "context", None) or {}
                raise refuse(
                    f"parameters.{key}{ctx.get('key', '')}", str(ctx.get("message", exc))
                ) from None
        return self

    def resolved(self, index: int) -> RobotSpec:
        """This robot with its name and every preset parameter filled in."""
        update: dict[str, Any] = {}
        if self.name is None:
            update["name"] = f"robot{index + 1}"
        if self.preset is not None:
            kinds = _PRESET_KINDS[self.preset]
            params = {
                key: _limit_to_none(kinds[key][0].check(value))
                for key, value in self.parameters.items()
            }
            for key, (_, default) in kinds.items():
                params.setdefault(key, default)
            update["parameters"] = params
        return self.model_copy(update=update)


def _dump_robot(robot: RobotSpec) -> dict[str, Any]:
    out = _dump(robot)
    # Leave out parameters whose default is "no limit" so the dict stays TOML/JSON friendly.
    params = {}
    for k, v in robot.parameters.items():
        if v is None or (isinstance(v, tuple) and all(x is None for x in v)):
            continue
        params[k] = _none_to_inf(list(v)) if isinstance(v, tuple) else v
    out["parameters"] = params
    if not params:
        del out["parameters"]
    if not robot.platform_from_urdf:
        del out["platform_from_urdf"]  # the default: robots without a URDF dump as before
    return out


# --------------------------------------------------------------------------- [payload]
class GraspSpec(Section):
    """``[[payload.grasps]]``: one grasp, in robot order."""

    position: Annotated[
        tuple[float, ...], _VEC3, _doc("grasp point in the object frame O, m (|·| <= 1e3)")
    ]
    yaw: Annotated[
        float,
        _ANGLE,
        _doc("yaw of the robot's grasp frame relative to O, rad (its x axis: the arm)"),
    ] = 0.0


class GraspLayoutSpec(Section):
    """``payload.layout``: grasps placed by a rule instead of one by one."""

    kind: Annotated[
        str, Choice(("circle",)), _doc("layout rule: n grasps evenly on a horizontal circle")
    ]
    n: Annotated[
        int, Integer(ge=1, le=1000), _doc("number of grasps (must equal the number of robots)")
    ]
    radius: Annotated[float, _LENGTH, _doc("circle radius, m (1e-4 to 1e3)")]
    height: Annotated[float, _POSITION, _doc("height of the circle in O, m")] = 0.0
    phase: Annotated[float, _ANGLE, _doc("angle of the first grasp about O's z axis, rad")] = 0.0


class PayloadSpec(Section):
    """``[payload]``: the object, its grasps and its initial state."""

    mass: Annotated[float, _MASS, _doc("object mass, kg (1e-6 to 1e5)")]
    inertia: Annotated[
        tuple[tuple[float, ...], ...],
        Inertia(INERTIA_MAX),
        _doc("inertia about the mass centre (frame O), kg·m² (entries up to 1e5)"),
    ]
    task_dim: Annotated[
        int, Integer(ge=4, le=6), _doc("4 (x, y, z, yaw: the paper's task) or 6")
    ] = 4
    grasps: Annotated[
        tuple[GraspSpec, ...],
        Field(max_length=1000, description="grasps in robot order (or give layout)"),
    ] = ()
    layout: Annotated[GraspLayoutSpec | None, _doc("grasp layout rule (instead of grasps)")] = None
    initial_pose: Annotated[
        tuple[float, ...],
        _POSE,
        _doc("object pose at t = 0: (x, y, z, β), m and rad (|·| <= 1e3)"),
    ]
    initial_offset: Annotated[
        tuple[float, ...] | None,
        _POSE,
        _doc(
            "added to initial_pose to give the actual start (the trajectory still starts at "
            "trajectory.start); mm-scale offsets: λ = 180 turns cm into kN·m torques"
        ),
    ] = None
    initial_velocity: Annotated[
        tuple[float, ...] | None,
        _POSE,
        _doc("object velocity at t = 0, world-aligned, m/s and rad/s (default: at rest)"),
    ] = None

    @property
    def pose_size(self) -> int:
        """Length of a pose vector: 4 (x, y, z, β) or 12 (x, y, z, R row by row)."""
        return 4 if self.task_dim == 4 else 12

    @model_validator(mode="after")
    def _grasps_and_lengths(self) -> PayloadSpec:
        if self.task_dim not in (4, 6):
            raise refuse("task_dim", f"expected 4 or 6, got {self.task_dim}")
        if self.grasps and self.layout is not None:
            raise refuse("", "expected one of 'grasps' or 'layout', got both")
        if not self.grasps and self.layout is None:
            raise refuse("grasps", "missing required key (or give 'layout')")
        n, k = self.pose_size, self.task_dim
        if len(self.initial_pose) != n:
            raise refuse(
                "initial_pose",
                f"expected {n} numbers for task_dim {k}, got {len(self.initial_pose)}",
            )
        for key in ("initial_offset", "initial_velocity"):
            vec = getattr(self, key)
            if vec is not None and len(vec) != k:
                raise refuse(key, f"expected {k} numbers for task_dim {k}, got {len(vec)}")
        return self

    def resolved(self) -> PayloadSpec:
        """The payload with its initial offset and velocity filled in (zeros)."""
        k = self.task_dim
        return self.model_copy(
            update={
                "initial_offset": self.initial_offset or (0.0,) * k,
                "initial_velocity": self.initial_velocity or (0.0,) * k,
            }
        )

    @property
    def n_grasps(self) -> int:
        """Number of grasps."""
        return self.layout.n if self.layout is not None else len(self.grasps)


# --------------------------------------------------------------------------- [trajectory]
class QuinticSinusoidSpec(Section):
    """``kind = "quintic_sinusoid"``: quintic ramp start → end over duration with a sinusoid on
    one axis (DESIGN §6), then hold."""

    kind: Annotated[Literal["quintic_sinusoid"], _doc("trajectory kind")]
    start: Annotated[
        tuple[float, ...] | None, _POSE, _doc("start pose (default: payload.initial_pose)")
    ] = None
    end: Annotated[tuple[float, ...], _POSE, _doc("end pose (|·| <= 1e3)")]
    duration: Annotated[
        float,
        Real(gt=0.0, le=DURATION_MAX),
        _doc("ramp duration T, s, <= 1e6 (then the end pose is held)"),
    ]
    amplitude: Annotated[float, _POSITION, _doc("sinusoid amplitude, m (or rad on β)")] = 0.0
    axis: Annotated[
        int, Integer(ge=0, le=11), _doc("pose index of the sinusoid (0 = x, 1 = y, 2 = z, 3 = β)")
    ] = 0
    cycles: Annotated[
        float, Real(ge=-1e6, le=1e6), _doc("sinusoid periods over the ramp (|·| <= 1e6)")
    ] = 1.0


class PiecewiseQuinticSpec(Section):
    """``kind = "piecewise_quintic"``: rest-to-rest quintic segments through waypoints."""

    kind: Annotated[Literal["piecewise_quintic"], _doc("trajectory kind")]
    waypoints: Annotated[
        tuple[tuple[float, ...], ...],
        Vector(_POSE, min_length=2),
        _doc("poses to pass through, at rest"),
    ]
    times: Annotated[
        tuple[float, ...],
        Vector(Real(ge=0.0, le=DURATION_MAX), min_length=2),
        _doc("time of each waypoint, s, strictly increasing, <= 1e6"),
    ]

    @model_validator(mode="after")
    def _times_increase(self) -> PiecewiseQuinticSpec:
        if len(self.times) != len(self.waypoints):
            raise refuse(
                "times",
                f"expected one time per waypoint ({len(self.waypoints)}), got {len(self.times)}",
            )
        for j in range(1, len(self.times)):
            if not self.times[j] > self.times[j - 1]:
                raise refuse(
                    f"times[{j}]",
                    f"expected strictly increasing times, got {self.times[j]:g} after "
                    f"{self.times[j - 1]:g}",
                )
        return self


class PoseWaypointsSpec(Section):
    """``kind = "pose_waypoints"``: the 6-DoF task's rest-to-rest motion through poses (x, y, z,
    roll, pitch, yaw): straight in position, along the SO(3) geodesic in orientation
    (:class:`comanip.trajectories.PoseWaypoints`)."""

    kind: Annotated[Literal["pose_waypoints"], _doc("trajectory kind (task_dim = 6 only)")]
    waypoints: Annotated[
        tuple[tuple[float, ...], ...],
        Vector(Vector(_POSITION, length=6), min_length=2),
        _doc("poses (x, y, z, roll, pitch, yaw), m and rad (R = Rz Ry Rx), passed at rest"),
    ]
    times: Annotated[
        tuple[float, ...],
        Vector(Real(ge=0.0, le=DURATION_MAX), min_length=2),
        _doc("time of each waypoint, s, strictly increasing, <= 1e6"),
    ]

    @model_validator(mode="after")
    def _times_increase(self) -> PoseWaypointsSpec:
        if len(self.times) != len(self.waypoints):
            raise refuse(
                "times",
                f"expected one time per waypoint ({len(self.waypoints)}), got {len(self.times)}",
            )
        for j in range(1, len(self.times)):
            if not self.times[j] > self.times[j - 1]:
                raise refuse(
                    f"times[{j}]",
                    f"expected strictly increasing times, got {self.times[j]:g} after "
                    f"{self.times[j - 1]:g}",
                )
        return self


class HoldSpec(Section):
    """``kind = "hold"``: stay at a pose."""

    kind: Annotated[Literal["hold"], _doc("trajectory kind")]
    pose: Annotated[
        tuple[float, ...] | None, _POSE, _doc("pose to hold (default: payload.initial_pose)")
    ] = None


TrajectorySpec = Annotated[
    QuinticSinusoidSpec | PiecewiseQuinticSpec | PoseWaypointsSpec | HoldSpec,
    Field(discriminator="kind"),
]
"""``[trajectory]``: one of the trajectory kinds, selected by ``kind``."""


# --------------------------------------------------------------------------- [controller]
def controller_names() -> list[str]:
    """Names of the controllers (the ``[controller]`` option models)."""
    return sorted(CONTROLLER_OPTION_MODELS)


def controller_options_model(name: str) -> type[ControllerOptions]:
    """The options model of controller ``name``."""
    return CONTROLLER_OPTION_MODELS[name]


def controller_option_defaults(name: str) -> dict[str, Any]:
    """Every ``[controller]`` option of controller ``name`` (not ``name``) and its default
    (None: optional)."""
    model = CONTROLLER_OPTION_MODELS[name]
    return {
        k: info.get_default(call_default_factory=True)
        for k, info in model.model_fields.items()
        if k != "name"
    }


# --------------------------------------------------------------------------- others
class EstimatesSpec(Section):
    """``[estimates]``: initial parameter estimates and projection bounds (DESIGN §5), built from
    the true inertias by the scenario builder (the controller never reads them)."""

    initial_factor: Annotated[
        float, Real(gt=0.0, le=1e3), _doc("θ̂(0) = initial_factor · θ_true (<= 1e3)")
    ] = 0.5
    rho: Annotated[
        float, Real(ge=0.0, le=1e9), _doc("adaptation gain ρ of every parameter (<= 1e9)")
    ] = 10.0
    low: Annotated[float, Real(ge=0.0, le=1.0), _doc("lower bound factor")] = 0.1
    high: Annotated[float, Real(ge=1.0, le=1e3), _doc("upper bound factor (<= 1e3)")] = 3.0
    margin: Annotated[
        float, Real(ge=0.0, le=INERTIA_MAX), _doc("absolute bound margin (<= 1e5)")
    ] = 0.05

    initial_factor_range: Annotated[
        tuple[float, ...] | None,
        Vector(Real(gt=0.0, le=1e3), max_length=2),
        _doc(
            "[lo, hi]: each body's θ̂(0) = factor · θ_true with its factor drawn uniformly in "
            "[lo, hi] (seeded from scenario.seed) instead of initial_factor; within [low, high] "
            "(default, or []: none)"
        ),
    ] = None

    @model_validator(mode="before")
    @classmethod
    def _empty_range_is_none(cls, data: Any) -> Any:
        # TOML has no null: an empty initial_factor_range means none.
        if isinstance(data, Mapping) and data.get("initial_factor_range") in ([], ()):
            data = {k: v for k, v in data.items() if k != "initial_factor_range"}
        return data

    @model_validator(mode="after")
    def _initial_within_bounds(self) -> EstimatesSpec:
        if not self.low <= self.initial_factor <= self.high:
            raise refuse(
                "initial_factor",
                f"expected a value within [low, high] = [{self.low:g}, {self.high:g}] so that "
                f"θ̂(0) lies inside the bounds, got {self.initial_factor:g}",
            )
        rng = self.initial_factor_range
        if rng is not None:
            if len(rng) != 2 or not rng[0] <= rng[1]:
                raise refuse(
                    "initial_factor_range",
                    f"expected [lo, hi] with lo <= hi (or []), got {show(list(rng))}",
                )
            if not (self.low <= rng[0] and rng[1] <= self.high):
                raise refuse(
                    "initial_factor_range",
                    f"expected [lo, hi] within [low, high] = [{self.low:g}, {self.high:g}] so "
                    f"that θ̂(0) lies inside the bounds, got {show(list(rng))}",
                )
        return self


_STD_POSITION = Real(ge=0.0, le=10.0)
_STD_VELOCITY = Real(ge=0.0, le=100.0)


class NoiseSpec(Section):
    """``[noise]``: zero-mean Gaussian measurement noise (standard deviations, SI units)."""

    q: Annotated[float, _STD_POSITION, _doc("on every entry of each robot's q (m, rad), <= 10")] = (
        0.0
    )
    zeta: Annotated[
        float, _STD_VELOCITY, _doc("on every entry of each robot's ζ (m/s, rad/s), <= 100")
    ] = 0.0
    X_o: Annotated[
        float, _STD_POSITION, _doc("on every entry of the object pose (m, rad), <= 10")
    ] = 0.0
    V_o: Annotated[
        float, _STD_VELOCITY, _doc("on every entry of the object velocity (m/s, rad/s), <= 100")
    ] = 0.0
    seed: Annotated[
        int | None, Integer(ge=0, le=10**18), _doc("noise seed (default: scenario.seed)")
    ] = None

    @property
    def enabled(self) -> bool:
        """True when any standard deviation is positive."""
        return max(self.q, self.zeta, self.X_o, self.V_o) > 0.0


_DELAY_PERIODS = Integer(ge=0, le=10_000)
_BIAS_POSITION = Real(ge=-10.0, le=10.0)
_BIAS_VELOCITY = Real(ge=-100.0, le=100.0)
_FRICTION = Real(ge=0.0, le=1e6)


class SensorsSpec(Section):
    """``[sensors]``: measurement faults (``docs/faults.md``); noise is ``[noise]``."""

    delay: Annotated[
        int,
        _DELAY_PERIODS,
        _doc(
            "measurement delay, whole control periods (<= 10000): each robot's q, ζ and the "
            "object's X_o, V_o are the plant's values that many periods ago (the first sample "
            "before)"
        ),
    ] = 0
    bias_q: Annotated[
        float, _BIAS_POSITION, _doc("constant bias on every entry of each robot's q (m, rad)")
    ] = 0.0
    bias_zeta: Annotated[
        float, _BIAS_VELOCITY, _doc("constant bias on every entry of each robot's ζ (m/s, rad/s)")
    ] = 0.0
    bias_X_o: Annotated[
        float, _BIAS_POSITION, _doc("constant bias on every entry of the object pose (m, rad)")
    ] = 0.0
    bias_V_o: Annotated[
        float,
        _BIAS_VELOCITY,
        _doc("constant bias on every entry of the object velocity (m/s, rad/s)"),
    ] = 0.0
    force_delay: Annotated[
        int,
        _DELAY_PERIODS,
        _doc(
            "extra delay of the grasp force sensor, control periods (on top of its "
            "one-plant-step lag), <= 10000"
        ),
    ] = 0
    force_noise: Annotated[
        float,
        Real(ge=0.0, le=1e6),
        _doc("std of Gaussian noise on every entry of the measured grasp wrenches (N, N·m)"),
    ] = 0.0


class ActuatorsSpec(Section):
    """``[actuators]``: actuator faults (``docs/faults.md``); saturation comes from the robots'
    torque limits. Friction is part of the truth the controller does not know."""

    delay: Annotated[
        int,
        _DELAY_PERIODS,
        _doc(
            "torque delay, whole control periods (<= 10000): the plant gets the command of that "
            "many periods ago (zero torque before the first)"
        ),
    ] = 0
    wheel_viscous: Annotated[
        float, _FRICTION, _doc("viscous friction at each wheel, N·m·s/rad (<= 1e6)")
    ] = 0.0
    wheel_coulomb: Annotated[
        float, _FRICTION, _doc("Coulomb friction at each wheel, N·m (smoothed sign, <= 1e6)")
    ] = 0.0
    joint_viscous: Annotated[
        float,
        _FRICTION,
        _doc("viscous friction at every arm joint, N·m·s/rad (N·s/m prismatic), <= 1e6"),
    ] = 0.0
    joint_coulomb: Annotated[
        float,
        _FRICTION,
        _doc("Coulomb friction at every arm joint, N·m (N prismatic; smoothed sign), <= 1e6"),
    ] = 0.0


class MismatchSpec(Section):
    """``[mismatch]``: kinematic and payload model mismatch, the controller's model against the
    truth (``docs/faults.md``)."""

    grasp_offset: Annotated[
        float,
        Real(ge=0.0, le=LENGTH),
        _doc(
            "m: each grasp point the controller believes is this far from the true one, in a "
            "seeded random direction (<= 1e3)"
        ),
    ] = 0.0
    link_length_factor: Annotated[
        float,
        Real(gt=0.0, le=10.0),
        _doc("the controller's arm joint origins' positions and tip scaled by this (<= 10)"),
    ] = 1.0
    wheel_radius_factor: Annotated[
        float,
        Real(gt=0.0, le=10.0),
        _doc("the controller's wheel radius = factor · true radius (<= 10)"),
    ] = 1.0
    payload_mass_factor: Annotated[
        float,
        Real(gt=0.0, le=1e6),
        _doc(
            "the TRUE payload mass and inertia = factor · the nominal payload (the controller, "
            "its estimates and bounds keep the nominal one), <= 1e6"
        ),
    ] = 1.0
    seed: Annotated[
        int | None,
        Integer(ge=0, le=10**18),
        _doc("seed of the mismatch draws (default: scenario.seed; its own stream either way)"),
    ] = None


FAULT_SECTIONS = ("sensors", "actuators", "mismatch")
"""Sections left out of :func:`scenario_to_dict` when at their defaults (faults off), so a
fault-free scenario's resolved form is what it was before faults existed."""


PLANT_ENGINES = ("compiled", "mujoco", "pinocchio")
"""Physics engines of ``plant.engine`` (issue 12's ``backend``: one key, not two): the Pinocchio
truth (``comanip.plant``, the reference), the same model compiled with numba
(``comanip.compiled``, equal to it to rounding) or the MuJoCo plant (``comanip.mujoco_plant``,
extra ``comanip[mujoco]``)."""


class PlantSpec(Section):
    """``[plant]``: options of the simulated plant (defaults: the plant's own)."""

    engine: Annotated[
        str,
        Choice(PLANT_ENGINES),
        _doc(
            "physics engine (the backend): pinocchio (the reference: ideal rolling and grasps), "
            "compiled (the same model compiled with numba) or mujoco (friction wheels, weld "
            "grasps; needs comanip[mujoco])"
        ),
    ] = "compiled"
    gravity: Annotated[
        float, Real(ge=0.0, le=100.0), _doc("gravity acceleration, m/s² (0 to 100)")
    ] = 9.81
    baumgarte: Annotated[
        tuple[float, ...] | None,
        Vector(Real(ge=0.0, le=1e6), length=2),
        _doc("Baumgarte constraint stabilisation (α, β), each <= 1e6 (default: the plant's)"),
    ] = None
    singularity_tolerance: Annotated[
        float | None,
        Real(gt=0.0, le=1.0),
        _doc("KKT singularity tolerance, (0, 1] (default: the plant's)"),
    ] = None


class GuardsSpec(Section):
    """``[guards]``: when a run counts as diverged (SimulationDivergedError)."""

    max_abs: Annotated[
        float,
        Real(ge=1.0, le=1e12),
        # Below 1 the guard would fire on an ordinary pose or torque of the reference scenario.
        _doc("largest allowed |value| of any state entry or torque, 1 to 1e12"),
    ] = 1e6
    max_grasp_residual: Annotated[
        float,
        Real(gt=0.0, le=LENGTH),
        _doc("largest allowed grasp constraint residual (m, rad), <= 1e3"),
    ] = 1e-3


_TIME = Annotated[
    float, Real(ge=0.0, le=DURATION_MAX), _doc("when, s (within the run: 0 to scenario.duration)")
]
_ROBOT = Annotated[int, Integer(ge=0, le=999), _doc("robot index (0-based)")]
_DELAY = Annotated[
    float,
    Real(ge=0.0, le=DURATION_MAX),
    _doc("delay before the controller is told (if it listens), s"),
]


@dataclass(config=DATACLASS_CONFIG, frozen=True, kw_only=True)
class ReleaseEventSpec:
    """``kind = "release"``: robot lets go of its grasp at ``time``."""

    kind: Annotated[Literal["release"], _doc("event kind")]
    time: _TIME
    robot: _ROBOT
    detection_delay: _DELAY = 0.0


@dataclass(config=DATACLASS_CONFIG, frozen=True, kw_only=True)
class AttachEventSpec:
    """``kind = "attach"``: robot grasps again at ``time`` (plastic impact)."""

    kind: Annotated[Literal["attach"], _doc("event kind")]
    time: _TIME
    robot: _ROBOT
    tolerance: Annotated[
        float, Real(gt=0.0, le=LENGTH), _doc("largest grasp distance that can attach, m")
    ] = 5e-3
    detection_delay: _DELAY = 0.0


@dataclass(config=DATACLASS_CONFIG, frozen=True, kw_only=True)
class PayloadChangeEventSpec:
    """``kind = "payload_change"``: the object's true inertia changes at ``time`` (e.g. a load is
    added); the controller is not told. Give ``mass`` (and optionally ``inertia``) or
    ``mass_factor``."""

    kind: Annotated[Literal["payload_change"], _doc("event kind")]
    time: _TIME
    mass: Annotated[
        float | None, _MASS, _doc("new object mass, kg, 1e-6 to 1e5 (or give mass_factor)")
    ] = None
    mass_factor: Annotated[
        float | None,
        Real(gt=0.0, le=1e6),
        _doc(
            "the true mass AND inertia tensor multiplied by this factor (the same body, denser), "
            "relative to the truth just before the event, <= 1e6 (or give mass)"
        ),
    ] = None
    inertia: Annotated[
        tuple[tuple[float, ...], ...] | None,
        Inertia(INERTIA_MAX),
        _doc(
            "new inertia about the mass centre (default: unchanged with mass, scaled with "
            "mass_factor)"
        ),
    ] = None

    @model_validator(mode="after")
    def _mass_or_factor(self) -> PayloadChangeEventSpec:
        if (self.mass is None) == (self.mass_factor is None):
            raise refuse(
                "",
                "expected exactly one of 'mass' or 'mass_factor', got "
                + ("both" if self.mass is not None else "neither"),
            )
        return self


EventSpec = Annotated[
    ReleaseEventSpec | AttachEventSpec | PayloadChangeEventSpec, Field(discriminator="kind")
]
"""``[[events]]``: one timed event, selected by ``kind``."""

EVENT_SPECS: dict[str, type[Any]] = {
    "release": ReleaseEventSpec,
    "attach": AttachEventSpec,
    "payload_change": PayloadChangeEventSpec,
}
"""Event kinds of ``[[events]]`` and their schema (the simulator dispatches on ``kind``)."""


# --------------------------------------------------------------------------- top level
class Scenario(Section):
    """A whole scenario file, resolved (every default filled in)."""

    scenario: Annotated[RunSpec, _doc("name, timing, integrator, seed")]
    robots: Annotated[
        tuple[RobotSpec, ...],
        Field(min_length=1, max_length=1000, description="the mobile manipulators, in grasp order"),
    ]
    payload: Annotated[PayloadSpec, _doc("the object and its grasps")]
    trajectory: Annotated[TrajectorySpec, _doc("desired object motion")]
    controller: Annotated[ControllerSpec, _doc("controller name and options")]
    estimates: Annotated[EstimatesSpec, _doc("initial estimates and bounds")] = EstimatesSpec()
    noise: Annotated[NoiseSpec, _doc("measurement noise")] = NoiseSpec()
    sensors: Annotated[SensorsSpec, _doc("measurement faults")] = SensorsSpec()
    actuators: Annotated[ActuatorsSpec, _doc("actuator faults")] = ActuatorsSpec()
    mismatch: Annotated[MismatchSpec, _doc("model mismatch")] = MismatchSpec()
    plant: Annotated[PlantSpec, _doc("plant options")] = PlantSpec()
    guards: Annotated[GuardsSpec, _doc("divergence guards")] = GuardsSpec()
    events: Annotated[
        tuple[EventSpec, ...], Field(max_length=10_000, description="timed events, any order")
    ] = ()

    @model_validator(mode="after")
    def _sections_agree(self) -> Scenario:
        n_robots = len(self.robots)
        names = [
            r.name if r.name is not None else f"robot{k + 1}" for k, r in enumerate(self.robots)
        ]
        for k, nm in enumerate(names):
            if nm in names[:k]:
                raise refuse(f"robots[{k}].name", f"robot names must be unique, got {nm!r} twice")
        pay = self.payload
        if pay.n_grasps != n_robots:
            key = "payload.layout.n" if pay.layout is not None else "payload.grasps"
            raise refuse(key, f"expected one grasp per robot ({n_robots}), got {pay.n_grasps}")
        _check_trajectory(self.trajectory, pay)
        _check_controller(self.controller, n_robots, pay.task_dim)
        duration = self.scenario.duration
        for k, ev in enumerate(self.events):
            if ev.time > duration:
                raise refuse(
                    f"events[{k}].time",
                    f"expected a time within the run [0, {duration:g}] s, got {ev.time:g}",
                )
            robot = getattr(ev, "robot", None)
            if robot is not None and robot >= n_robots:
                raise refuse(
                    f"events[{k}].robot",
                    f"expected a robot index in 0..{n_robots - 1}, got {robot}",
                )
        return self


def _check_trajectory(traj: Any, pay: PayloadSpec) -> None:
    """Vector lengths of the trajectory against the payload's pose size."""
    n = pay.pose_size
    six = pay.task_dim == 6
    if isinstance(traj, PoseWaypointsSpec) != six and not isinstance(traj, HoldSpec):
        raise refuse(
            "trajectory.kind",
            "expected 'pose_waypoints' or 'hold' for task_dim 6"
            if six
            else f"'pose_waypoints' needs payload.task_dim = 6, got {pay.task_dim}",
        )
    if isinstance(traj, PoseWaypointsSpec):
        return
    if isinstance(traj, QuinticSinusoidSpec):
        for key, vec in (("start", traj.start), ("end", traj.end)):
            if vec is not None and len(vec) != n:
                raise refuse(
                    f"trajectory.{key}", f"expected {n} numbers (pose size), got {len(vec)}"
                )
        if traj.axis >= n:
            raise refuse("trajectory.axis", f"expected a pose index in 0..{n - 1}, got {traj.axis}")
    elif isinstance(traj, PiecewiseQuinticSpec):
        for j, w in enumerate(traj.waypoints):
            if len(w) != n:
                raise refuse(
                    f"trajectory.waypoints[{j}]", f"expected {n} numbers (pose size), got {len(w)}"
                )
    elif traj.pose is not None and len(traj.pose) != n:
        raise refuse("trajectory.pose", f"expected {n} numbers (pose size), got {len(traj.pose)}")


def _gain_lengths(value: Any) -> tuple[int, ...]:
    """() for a number, (n,) for a flat array, (rows, n) for an array of arrays."""
    if not isinstance(value, tuple):
        return ()
    if value and isinstance(value[0], tuple):
        return (len(value), len(value[0]))
    return (len(value),)


def _check_controller(ctrl: ControllerOptions, n_robots: int, k: int) -> None:
    """The option shapes that the robots' number and the task dimension fix: per-robot task
    gains (a number, k values, or N lists of k), task vectors (a number or k), one load weight
    per robot, N rows of k internal wrench setpoints."""
    options = ctrl.options
    per_robot_task = {"Gamma"}
    task = {"Kp", "Kd"}
    for key, value in options.items():
        if value is None:
            continue
        shape = _gain_lengths(value)
        where = f"controller.{key}"
        if key == "Gamma" and k == 6 and value == GAMMA_4DOF:
            continue  # the default stands for GAMMA_6DOF in the 6-DoF task
        if key in per_robot_task and shape not in ((), (k,), (n_robots, k)):
            raise refuse(
                where,
                f"expected a number, {k} values (task_dim) or {n_robots} lists of {k} (one per "
                f"robot), got {show(value)}",
            )
        if key in task and shape not in ((), (k,)):
            raise refuse(where, f"expected a number or {k} values (task_dim), got {show(value)}")
        if key == "load_weights" and shape != (n_robots,):
            raise refuse(where, f"expected {n_robots} values (one per robot), got {show(value)}")
        if key == "f_int" and shape != (n_robots, k):
            raise refuse(
                where, f"expected {n_robots} lists of {k} values (one per robot), got {show(value)}"
            )
        if key == "posture" and len(shape) == 2 and shape[0] != n_robots:
            raise refuse(where, f"expected {n_robots} lists (one per robot), got {show(value)}")
        if key == "joint_damping" and len(shape) == 2 and shape[0] != n_robots:
            raise refuse(where, f"expected {n_robots} lists (one per robot), got {show(value)}")


# Built once: validating a scenario reuses the compiled validator.
_ADAPTER: TypeAdapter[Scenario] = TypeAdapter(Scenario)


def _resolve(sc: Scenario) -> Scenario:
    """Fill in the derived defaults of a validated scenario."""
    run = sc.scenario
    if run.plant_step is None:
        run = run.model_copy(update={"plant_step": run.control_period})
    pay = sc.payload.resolved()
    traj: Any = sc.trajectory
    if isinstance(traj, QuinticSinusoidSpec) and traj.start is None:
        traj = traj.model_copy(update={"start": pay.initial_pose})
    elif isinstance(traj, HoldSpec) and traj.pose is None:
        traj = traj.model_copy(update={"pose": pay.initial_pose})
    noise = sc.noise
    if noise.seed is None:
        noise = noise.model_copy(update={"seed": run.seed})
    return sc.model_copy(
        update={
            "scenario": run,
            "robots": tuple(r.resolved(k) for k, r in enumerate(sc.robots)),
            "payload": pay,
            "trajectory": traj,
            "noise": noise,
            "events": tuple(sorted(sc.events, key=lambda e: e.time)),
        }
    )


def parse_scenario(raw: Mapping[str, Any]) -> Scenario:
    """Parse and resolve a raw scenario table (as read from TOML).

    Raises
    ------
    ConfigError
        With the dotted key path of the first offending value, the value and what is allowed.
    """
    if not isinstance(raw, Mapping):
        raise ConfigError(f"expected a table at the top level, got {show(raw)}")
    try:
        sc = _ADAPTER.validate_python(raw)
    except ValidationError as exc:
        raise config_error(exc, raw, Scenario) from None
    except RecursionError:
        raise ConfigError("tables or arrays nested too deeply") from None
    return _resolve(sc)


_FIELD_NAMES: dict[type, tuple[str, ...] | None] = {}


def _field_names(tp: type) -> tuple[str, ...] | None:
    """The field names of a section type (None: not a section), looked up once per type
    (``section_fields`` copies the field table at every call; a study dumps thousands)."""
    try:
        return _FIELD_NAMES[tp]
    except KeyError:
        fields = section_fields(tp)
        names = None if fields is None else tuple(fields)
        _FIELD_NAMES[tp] = names
        return names


def _is_section(value: Any) -> bool:
    return _field_names(type(value)) is not None


_SCALARS = frozenset({bool, int, float, str})


def _dump(section: Any) -> dict[str, Any]:
    """A section as plain TOML/JSON-able values (None fields left out: TOML has no null)."""
    out: dict[str, Any] = {}
    for key in _field_names(type(section)) or ():
        value = getattr(section, key)
        if value is None:
            continue
        if type(value) in _SCALARS:  # most fields: kept as they are (the last branch below)
            out[key] = value
        elif _is_section(value):
            out[key] = _dump(value)
        elif isinstance(value, tuple) and value and _is_section(value[0]):
            out[key] = [_dump(v) for v in value]
        elif isinstance(value, tuple | list):
            out[key] = _plain_inf(value)
        elif isinstance(value, dict):
            out[key] = {k: _plain(v) for k, v in value.items()}
        else:
            out[key] = value
    return out


def _plain_inf(value: tuple[Any, ...] | list[Any]) -> list[Any]:
    """``_none_to_inf(_plain(value))`` in one pass: nested lists, None (no limit) as inf."""
    return [
        math.inf if v is None else _plain_inf(v) if isinstance(v, tuple | list) else v
        for v in value
    ]


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The resolved scenario as plain TOML/JSON-able values; ``parse_scenario`` of it gives back
    an equal :class:`Scenario`."""
    out = _dump(sc)
    out["robots"] = [_dump_robot(r) for r in sc.robots]
    for key in FAULT_SECTIONS:
        section = getattr(sc, key)
        if section == _default_section(type(section)):
            del out[key]
    return out


_DEFAULT_SECTIONS: dict[type, Any] = {}


def _default_section(tp: type) -> Any:
    """A section type's all-defaults instance, made once (frozen)."""
    if tp not in _DEFAULT_SECTIONS:
        _DEFAULT_SECTIONS[tp] = tp()
    return _DEFAULT_SECTIONS[tp]


def scenario_json_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (for editors: taplo / Even Better TOML, VS Code)."""
    schema = _ADAPTER.json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "comanip scenario"
    schema["description"] = (
        "A comanip scenario file (docs/scenario_format.md): robots, payload, trajectory, "
        "controller, estimates, noise, sensor and actuator faults, model mismatch, plant, "
        "guards and timed events."
    )
    return schema


def _reference_sections() -> list[tuple[str, type[Any]]]:
    """The sections of the format reference, in the order of the docs."""
    return [
        ("[scenario]", RunSpec),
        ("[[robots]]", RobotSpec),
        ("robots[i].description", DescriptionSpec),
        ("robots[i].description.platform", PlatformSpec),
        ("robots[i].description.joints[j]", JointSpec),
        ("robots[i].description.links[j]", LinkSpec),
        ("robots[i].platform (with urdf)", PlatformSpec),
        ("transforms (mount, tip, joints[j].origin)", TransformSpec),
        ("[payload]", PayloadSpec),
        ("[[payload.grasps]]", GraspSpec),
        ("payload.layout", GraspLayoutSpec),
        ('[trajectory] kind = "quintic_sinusoid"', QuinticSinusoidSpec),
        ('[trajectory] kind = "piecewise_quintic"', PiecewiseQuinticSpec),
        ('[trajectory] kind = "pose_waypoints"', PoseWaypointsSpec),
        ('[trajectory] kind = "hold"', HoldSpec),
        ("[estimates]", EstimatesSpec),
        ("[noise]", NoiseSpec),
        ("[sensors]", SensorsSpec),
        ("[actuators]", ActuatorsSpec),
        ("[mismatch]", MismatchSpec),
        ("[plant]", PlantSpec),
        ("[guards]", GuardsSpec),
        ('[[events]] kind = "release"', ReleaseEventSpec),
        ('[[events]] kind = "attach"', AttachEventSpec),
        ('[[events]] kind = "payload_change"', PayloadChangeEventSpec),
    ]
