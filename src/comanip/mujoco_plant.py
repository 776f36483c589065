r"""A second truth plant on MuJoCo: wheels on friction contacts, grasps as weld constraints.

The Pinocchio plant (:mod:`comanip.plant`) is the reference; this one computes the same scene
with another engine and another physics of the wheels and grasps, so that the controllers meet a
plant they were not written against. It uses only the frozen descriptions
(:mod:`comanip.robots.description`, :mod:`comanip.payload`) and MuJoCo (optional extra
``comanip[mujoco]``); it shares no code with the controllers or with the Pinocchio plant.

The generated MJCF (:func:`mjcf`)
---------------------------------
* A floor plane at ``z = −r`` (the platform frame P, at the axle midpoint, moves in z = 0).
* Per robot, the platform is a free body (frame P) carrying its true inertia. Two driven wheels
  -- spheres of radius r on hinges about P's y axis at ``(0, ∓b, 0)``, right wheel first -- touch
  the floor with sliding friction (``condim = 3``); one passive caster -- a frictionless sphere
  (``condim = 1``) at ``(2 c_x, 0)`` with ``c_x`` the platform's mass-centre x -- carries the rest
  of the weight. Three supports make the normal forces statically determinate, so MuJoCo's
  solution is the physical one from the first step (with four, the soft solver's share at
  t = 0 left both wheels without load, hence without friction). The platforms start 1e-10 m into
  the floor: MuJoCo drops a contact at a distance of exactly 0. Unlike the Pinocchio plant's
  planar joint, the platform can tip: with zero torques the falling arms lift a wheel after
  about 0.1 s. No-slip is therefore NOT a constraint here: it holds while the friction cone
  does, and the lateral slip is measured (:meth:`MujocoPlant.wheel_slip`).
* Wheels are massless in the descriptions (DESIGN §3); MuJoCo needs an inertia on every moving
  DoF, so each wheel has ``wheel_armature`` (1e-4 kg·m², i.e. 8e-4 kg of extra forward mass and
  2e-4 kg·m² of extra yaw inertia for r = b = 0.5 m, against 8 kg and 19 kg·m²) and a 1e-9 kg
  body. The contacts are explicit ``<pair>`` s (wheels, caster with the floor), so that the
  friction rows can have their own ``solreffriction``.
* The arm chain: one body per link at ``mount ∘ origin`` (first joint) or ``origin``, a hinge or
  slide about the description's axis, the link's true inertia; a site ``r{i}_tip`` at
  ``arm.tip``.
* The object moves in 4 DoF (DESIGN §4): slide x, y, z and a hinge about z at its mass centre,
  i.e. roll and pitch held by an ideal (joint-space) constraint, as in the Pinocchio plant. A free
  joint would leave the rotation about the line through two grasps unconstrained, since the
  wrists are passive.
* The passive wrist of the 4-DoF grasp: for grasp i, two light bodies hang from the object at the
  grasp point, level and turned by the grasp yaw -- a hinge about x (roll) then one about the new
  y (pitch) -- and the last one's site is welded to the robot's tip site
  (``<weld site1 site2>``). The weld's 6 rows with the 2 passive hinges leave the 4 constraints
  of the grasp task: position and the moment about the vertical pass, roll and pitch moments
  do not. For a tip frame without roll (a yaw joint followed by pitch joints, as the reference
  arm) this is the Pinocchio plant's grasp constraint exactly. The wrist bodies have 1e-9 kg and
  ``wrist_armature`` (1e-4 kg·m²) on their hinges: MuJoCo scales a row's softness by a per-body
  estimate of its inverse inertia, so a wrist much lighter makes the weld's yaw row soft, and
  a much heavier one carries a pitch moment I q̈ the 4-DoF model does not have (1e-2 kg·m²
  put the oracle's z error at 16× the Pinocchio plant's).

Conventions (equal to the Pinocchio plant's; tested)
-----------------------------------------------------
``q_i = (x, y, heading, q_1..n)``: (x, y) the position of P's origin (axle midpoint), heading the
yaw of P's x axis, kept continuous (unwrapped) from step to step; ``ζ_i = (v, ω, q̇_1..n)``: v the
velocity of P's origin along P's x axis, ω the world-z angular velocity of P. Torques
``(τ_R, τ_L, τ_1..n)`` are applied as generalized forces on the right wheel's, the left wheel's
and the arm's joints (positive wheel torque drives forward). ``X_o = (x, y, z, β)`` and
``V_o = (ẋ, ẏ, ż, β̇)`` are the object's joint positions and velocities. Grasp wrenches are the
wrenches each robot applies to the object, world-aligned at the grasp point ``(f_x, f_y, f_z,
m_z)``: the weld's share of the object's generalized constraint force, ``Σ_rows J_rowᵀ λ_row`` on
the object's 4 joints (which is ``W_i f_i``), moved from the mass centre to the grasp point.

Solver settings
---------------
:class:`MujocoSettings` holds every choice that decides the accuracy; :data:`ACCURATE` is the
default and :data:`MUJOCO_DEFAULTS` are MuJoCo's own values (docs/mujoco.md compares them). Two
properties of MuJoCo's soft constraints set the numbers:

* A constraint row settles where its stiffness balances the fraction ``(1 − d)`` of the load
  that the impedance d lets through: a position residual of about ``(1 − d)/d · a₀ · tc²`` (a₀
  the acceleration the row holds back, tc the time constant). MuJoCo's defaults (tc = 20 ms,
  d = 0.9–0.95) leave grasp errors of 1e-4 m; d = 0.9999 (MuJoCo's largest) and tc = 1 ms
  leave 1e-9 m.
* MuJoCo's constraint accelerations omit the ``J̇ q̇`` term and rely on the reference
  acceleration ``−b v − k r`` to pull the drift back. A friction row has no position term, so a
  wheel rolling on a turning platform creeps sideways at ``J̇q̇ / b ≈ v ω / b``: with b = 2/tc
  = 1000/s (tc = 2 ms at 1 ms steps) this is 2e-5 m/s and doubles the oracle's tracking error;
  noslip iterations, friction coefficients and impratio do not change it. The friction rows
  therefore get a direct damping ``b = friction_damping`` = 4000/s (``solreffriction``), which
  explicit RK4 integrates stably at 0.5 ms steps (b h = 2 < 2.78).

:data:`ACCURATE`: RK4 at ``max_timestep`` = 0.5 ms (two MuJoCo steps per 1 ms plant step),
welds and contacts at solref (1 ms, 1) and solimp (0.9999, 0.9999, …), friction damping 4000/s,
Newton solver to 1e-12, elliptic cones with impratio 10, 20 noslip iterations (they remove the
longitudinal creep of the wheels, 2e-9 → 3e-11 m/s), μ = 1.

States are immutable values: a :class:`MujocoState` holds copies of ``qpos``, ``qvel`` and the
solver's warm start, so a step from the same state always gives the same result. A plant owns one
``MjData`` as scratch and is not thread-safe.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.errors import ConfigError, DimensionError, ModelError
from comanip.interfaces import PlantStateLike
from comanip.payload import Payload
from comanip.rigid_body import RigidBodyInertia
from comanip.robots.description import MobileManipulator, Transform
from comanip.signals import Measurement
from comanip.spatial import rot_z, wrap_angle

__all__ = [
    "ACCURATE",
    "MUJOCO_DEFAULTS",
    "MujocoPlant",
    "MujocoSettings",
    "MujocoState",
    "mjcf",
]

FloatArray = NDArray[np.float64]

_K = 4  # task dimension (x, y, z, yaw)
_METHODS = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "semi_implicit_euler": mujoco.mjtIntegrator.mjINT_EULER,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
_LIGHT_MASS = 1e-9  # kg: bodies that only carry a DoF (wheels, wrists)
_INITIAL_SINK = 1e-10  # m: initial penetration of the wheels and casters into the floor


@dataclass(frozen=True)
class MujocoSettings:
    """The MuJoCo options that decide how close the plant is to ideal welds and rolling.

    Attributes
    ----------
    max_timestep : float
        Largest MuJoCo step, s; a plant step of dt takes ``ceil(dt / max_timestep)`` of them.
    solver : {"newton", "cg", "pgs"}
    iterations, tolerance : int, float
        Main constraint solver iterations and tolerance.
    weld_solref, weld_solimp : tuple of float
        ``solref`` (timeconst, dampratio) and ``solimp`` (dmin, dmax, width, mid, power) of the
        grasp welds.
    contact_solref, contact_solimp : tuple of float
        The same for the wheel and caster contacts.
    friction : float
        Sliding friction coefficient μ of the wheels on the floor.
    cone : {"pyramidal", "elliptic"}
    impratio : float
        Ratio of friction to normal impedance (elliptic cones only).
    noslip_iterations, noslip_tolerance : int, float
        MuJoCo's noslip post-solve of the friction forces (0: off).
    wheel_armature, wrist_armature : float
        Rotational inertia on the wheel and wrist hinges, kg·m².
    """

    max_timestep: float = 5e-4
    solver: str = "newton"
    iterations: int = 200
    tolerance: float = 1e-12
    weld_solref: tuple[float, float] = (0.001, 1.0)
    weld_solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)
    contact_solref: tuple[float, float] = (0.001, 1.0)
    contact_solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)
    friction: float = 1.0
    friction_damping: float | None = 4000.0
    cone: str = "elliptic"
    impratio: float = 10.0
    refsafe: bool = True
    noslip_iterations: int = 20
    noslip_tolerance: float = 1e-12
    wheel_armature: float = 1e-4
    wrist_armature: float = 1e-4

    def __post_init__(self) -> None:
        positive = ("max_timestep", "tolerance", "friction", "impratio", "noslip_tolerance")
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ConfigError(f"MujocoSettings.{name}: expected a number > 0, got {value!r}")
        damping = self.friction_damping
        if damping is not None and not (np.isfinite(damping) and damping > 0.0):
            raise ConfigError(
                f"MujocoSettings.friction_damping: expected None or a number > 0, got {damping!r}"
            )
        for name in ("wheel_armature", "wrist_armature"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ConfigError(f"MujocoSettings.{name}: expected a number > 0, got {value!r}")
        if self.solver not in ("newton", "cg", "pgs"):
            raise ConfigError(
                f"MujocoSettings.solver: expected 'newton', 'cg' or 'pgs', got {self.solver!r}"
            )
        if self.cone not in ("pyramidal", "elliptic"):
            raise ConfigError(
                f"MujocoSettings.cone: expected 'pyramidal' or 'elliptic', got {self.cone!r}"
            )
        if self.iterations < 1 or self.noslip_iterations < 0:
            raise ConfigError(
                "MujocoSettings.iterations / noslip_iterations: expected >= 1 / >= 0, got "
                f"{self.iterations} / {self.noslip_iterations}"
            )


ACCURATE = MujocoSettings()
"""The settings this project uses: welds and contacts stiff to the 1e-8 m level (module
docstring, docs/mujoco.md)."""

MUJOCO_DEFAULTS = MujocoSettings(
    max_timestep=0.002,
    solver="newton",
    iterations=100,
    tolerance=1e-8,
    weld_solref=(0.02, 1.0),
    weld_solimp=(0.9, 0.95, 0.001, 0.5, 2.0),
    contact_solref=(0.02, 1.0),
    contact_solimp=(0.9, 0.95, 0.001, 0.5, 2.0),
    friction=1.0,
    cone="pyramidal",
    impratio=1.0,
    friction_damping=None,
    noslip_iterations=0,
    noslip_tolerance=1e-6,
)
"""MuJoCo's own defaults (timestep 2 ms; its default integrator, Euler, is chosen by the run's
``integrator = "semi_implicit_euler"``); the wheel and wrist armatures stay ours."""


@dataclass(frozen=True)
class MujocoState:
    """One state of the MuJoCo plant (an immutable value; :meth:`MujocoPlant.step` returns a new
    one).

    Attributes
    ----------
    t : float
        Time, s.
    q, zeta : tuple of ndarray
        Per robot ``(x, y, heading, q_1..n)`` (heading continuous) and ``(v, ω, q̇_1..n)``.
    X_o, V_o : ndarray, shape (4,)
        Object pose ``(x, y, z, β)`` and world-aligned velocity.
    attached : tuple of bool
        Which grasps (welds) are active.
    qpos, qvel : ndarray
        MuJoCo's generalized positions and velocities (wheels and wrists included).
    qacc_warmstart : ndarray
        The constraint solver's warm start, kept so that a step is a function of the state.
    """

    t: float
    q: tuple[FloatArray, ...]
    zeta: tuple[FloatArray, ...]
    X_o: FloatArray
    V_o: FloatArray
    attached: tuple[bool, ...]
    qpos: FloatArray = field(repr=False)
    qvel: FloatArray = field(repr=False)
    qacc_warmstart: FloatArray = field(repr=False)


# --------------------------------------------------------------------------- MJCF
def _fmt(values: ArrayLike) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _quat(R: FloatArray) -> str:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return _fmt(q)


def _inertial(inertia: RigidBodyInertia) -> str:
    I = np.asarray(inertia.inertia, dtype=float)
    full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
    return (
        f'<inertial pos="{_fmt(inertia.com)}" mass="{float(inertia.mass)!r}" '
        f'fullinertia="{_fmt(full)}"/>'
    )


def _light_inertial() -> str:
    m = _LIGHT_MASS
    return f'<inertial pos="0 0 0" mass="{m!r}" diaginertia="{m!r} {m!r} {m!r}"/>'


def _compose(a: Transform, b: Transform) -> Transform:
    return Transform(a.R @ b.R, a.p + a.R @ b.p)


def _robot_xml(i: int, robot: MobileManipulator, s: MujocoSettings) -> str:
    pf = robot.platform
    r, b = pf.wheel_radius, pf.half_track
    cx = float(pf.inertia.com[0])
    # Casters symmetric about the mass centre, so the platform's weight rests on all four.
    caster_x = 2.0 * cx if abs(cx) > 1e-9 else r
    rc = 0.1 * r

    lines = [
        f'<body name="r{i}_platform">',
        f'<freejoint name="r{i}_root"/>',
        _inertial(pf.inertia),
        f'<site name="r{i}_P" pos="0 0 0"/>',
    ]
    for side, y in (("R", -b), ("L", b)):
        lines += [
            f'<body name="r{i}_wheel_{side}" pos="0 {y!r} 0">',
            f'<joint name="r{i}_wheel_{side}" type="hinge" axis="0 1 0" '
            f'armature="{s.wheel_armature!r}"/>',
            _light_inertial(),
            f'<geom name="r{i}_wheel_{side}" type="sphere" size="{r!r}" contype="0" '
            'conaffinity="0"/>',
            "</body>",
        ]
    lines.append(
        f'<geom name="r{i}_caster" type="sphere" size="{rc!r}" '
        f'pos="{caster_x!r} 0 {-(r - rc)!r}" contype="0" conaffinity="0"/>'
    )
    depth = 0
    for k, (joint, link) in enumerate(zip(robot.arm.joints, robot.arm.links, strict=True)):
        placement = _compose(robot.mount, joint.origin) if k == 0 else joint.origin
        kind = "slide" if joint.prismatic else "hinge"
        lines += [
            f'<body name="r{i}_{link.name}" pos="{_fmt(placement.p)}" quat="{_quat(placement.R)}">',
            f'<joint name="r{i}_{joint.name}" type="{kind}" axis="{_fmt(joint.axis)}"/>',
            _inertial(link.inertia),
        ]
        depth += 1
    tip = robot.arm.tip
    lines.append(f'<site name="r{i}_tip" pos="{_fmt(tip.p)}" quat="{_quat(tip.R)}"/>')
    lines += ["</body>"] * depth
    lines.append("</body>")
    return "\n".join(lines)


def _object_xml(payload: Payload, s: MujocoSettings) -> str:
    lines = [
        '<body name="object">',
        '<joint name="object_x" type="slide" axis="1 0 0"/>',
        '<joint name="object_y" type="slide" axis="0 1 0"/>',
        '<joint name="object_z" type="slide" axis="0 0 1"/>',
        '<joint name="object_yaw" type="hinge" axis="0 0 1"/>',
        _inertial(payload.inertia),
    ]
    for i, g in enumerate(payload.grasps):
        lines += [
            f'<body name="g{i}_roll" pos="{_fmt(g.position)}" quat="{_quat(rot_z(g.yaw))}">',
            f'<joint name="g{i}_roll" type="hinge" axis="1 0 0" armature="{s.wrist_armature!r}"/>',
            _light_inertial(),
            f'<body name="g{i}_pitch">',
            f'<joint name="g{i}_pitch" type="hinge" axis="0 1 0" armature="{s.wrist_armature!r}"/>',
            _light_inertial(),
            f'<site name="g{i}_wrist" pos="0 0 0"/>',
            "</body>",
            "</body>",
        ]
    lines.append("</body>")
    return "\n".join(lines)


def mjcf(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    gravity: float = 9.81,
    settings: MujocoSettings = ACCURATE,
) -> str:
    """The MJCF text of the scene (module docstring): robots, object, wrists, welds, floor."""
    s = settings
    floor_z = -robots[0].platform.wheel_radius if robots else 0.0
    for robot in robots:
        if robot.platform.wheel_radius != -floor_z:
            raise ModelError(
                f"robot {robot.name!r}: wheel_radius {robot.platform.wheel_radius} differs from "
                f"{-floor_z}; the MuJoCo plant needs one floor for every platform plane z = 0"
            )
    soft = f'solref="{_fmt(s.contact_solref)}" solimp="{_fmt(s.contact_solimp)}"'
    if s.friction_damping is not None:
        # Direct (negative) solref for the friction rows: reference acceleration −b·v_slip.
        soft += f' solreffriction="0 {-s.friction_damping!r}"'
    mu = f'friction="{s.friction!r} {s.friction!r} 0 0 0"'
    pairs = "\n".join(
        line
        for i in range(len(robots))
        for line in (
            f'<pair geom1="floor" geom2="r{i}_wheel_R" condim="3" {mu} {soft}/>',
            f'<pair geom1="floor" geom2="r{i}_wheel_L" condim="3" {mu} {soft}/>',
            f'<pair geom1="floor" geom2="r{i}_caster" condim="1" {soft}/>',
        )
    )
    welds = "\n".join(
        f'<weld name="grasp{i}" site1="g{i}_wrist" site2="r{i}_tip" '
        f'solref="{_fmt(s.weld_solref)}" solimp="{_fmt(s.weld_solimp)}"/>'
        for i in range(len(robots))
    )
    return f"""<mujoco model="comanip">
<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
<option timestep="{s.max_timestep!r}" gravity="0 0 {-gravity!r}" integrator="RK4"
  solver="{s.solver.upper() if s.solver != "newton" else "Newton"}"
  iterations="{s.iterations}" tolerance="{s.tolerance!r}"
  cone="{s.cone}" impratio="{s.impratio!r}" jacobian="dense"
  noslip_iterations="{s.noslip_iterations}" noslip_tolerance="{s.noslip_tolerance!r}"/>
{"" if s.refsafe else '<option><flag refsafe="disable"/></option>'}
<worldbody>
<geom name="floor" type="plane" size="0 0 1" pos="0 0 {floor_z!r}" contype="0" conaffinity="0"/>
{chr(10).join(_robot_xml(i, r, s) for i, r in enumerate(robots))}
{_object_xml(payload, s)}
</worldbody>
<contact>
{pairs}
</contact>
<equality>
{welds}
</equality>
</mujoco>
"""


# --------------------------------------------------------------------------- the plant
def _yaw(R: FloatArray) -> float:
    """Yaw of the z-rotation closest to R (the Pinocchio plant's grasp yaw, see its docs)."""
    return float(math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))


def _check_array(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise DimensionError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class _RobotIndex:
    """Where robot i lives in MuJoCo's arrays."""

    root_qpos: int  # free joint: (x, y, z, qw, qx, qy, qz)
    root_dof: int  # free joint: (v_world (3), ω_local (3))
    wheel_dof: tuple[int, int]  # right, left
    wheel_qpos: tuple[int, int]
    arm_qpos: tuple[int, ...]
    arm_dof: tuple[int, ...]
    tip_site: int
    platform_body: int
    wheel_body: tuple[int, int]


class MujocoPlant:
    """N mobile manipulators and one object on MuJoCo (module docstring).

    Satisfies :class:`comanip.interfaces.Plant` with :class:`MujocoState` states.

    Parameters
    ----------
    robots : sequence of MobileManipulator
        One per grasp of ``payload``, in grasp order (true inertias).
    payload : Payload
        The object (``task_dim`` must be 4).
    gravity : float
        Magnitude of gravity, m/s².
    settings : MujocoSettings
        Solver options (default :data:`ACCURATE`).

    Raises
    ------
    ModelError
        If ``payload.task_dim`` is not 4 or MuJoCo refuses the generated model.
    ConfigError
        If the number of robots differs from the number of grasps.
    """

    def __init__(
        self,
        robots: Sequence[MobileManipulator],
        payload: Payload,
        *,
        gravity: float = 9.81,
        settings: MujocoSettings = ACCURATE,
    ) -> None:
        robots = tuple(robots)
        if payload.task_dim != 4:
            raise ModelError(
                f"payload.task_dim = {payload.task_dim}: the MuJoCo plant implements only the "
                "4-DoF task (x, y, z, yaw)"
            )
        if len(robots) != payload.n_grasps or not robots:
            raise ConfigError(
                f"robots: {len(robots)} given but the payload has {payload.n_grasps} grasps; "
                "one robot per grasp is required"
            )
        if not np.isfinite(gravity):
            raise ConfigError(f"gravity must be finite, got {gravity}")
        self.robots = robots
        self.payload = payload
        self.gravity = float(gravity)
        self.settings = settings
        self.xml = mjcf(robots, payload, self.gravity, settings)
        try:
            self.model = mujoco.MjModel.from_xml_string(self.xml)
        except ValueError as exc:
            raise ModelError(f"MuJoCo refused the generated model: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = mujoco.mj_name2id
        J = mujoco.mjtObj.mjOBJ_JOINT

        def jnt(n: str) -> int:
            return int(name(m, J, n))

        index = []
        for i, robot in enumerate(robots):
            root = jnt(f"r{i}_root")
            wheels = (jnt(f"r{i}_wheel_R"), jnt(f"r{i}_wheel_L"))
            arm = tuple(jnt(f"r{i}_{j.name}") for j in robot.arm.joints)
            index.append(
                _RobotIndex(
                    root_qpos=int(m.jnt_qposadr[root]),
                    root_dof=int(m.jnt_dofadr[root]),
                    wheel_dof=(int(m.jnt_dofadr[wheels[0]]), int(m.jnt_dofadr[wheels[1]])),
                    wheel_qpos=(int(m.jnt_qposadr[wheels[0]]), int(m.jnt_qposadr[wheels[1]])),
                    arm_qpos=tuple(int(m.jnt_qposadr[a]) for a in arm),
                    arm_dof=tuple(int(m.jnt_dofadr[a]) for a in arm),
                    tip_site=int(name(m, mujoco.mjtObj.mjOBJ_SITE, f"r{i}_tip")),
                    platform_body=int(name(m, mujoco.mjtObj.mjOBJ_BODY, f"r{i}_platform")),
                    wheel_body=(
                        int(name(m, mujoco.mjtObj.mjOBJ_BODY, f"r{i}_wheel_R")),
                        int(name(m, mujoco.mjtObj.mjOBJ_BODY, f"r{i}_wheel_L")),
                    ),
                )
            )
        self._index = tuple(index)
        obj = [jnt(n) for n in ("object_x", "object_y", "object_z", "object_yaw")]
        self._obj_qpos = np.array([m.jnt_qposadr[j] for j in obj])
        self._obj_dof = np.array([m.jnt_dofadr[j] for j in obj])
        self._wrist_joints = tuple(
            (jnt(f"g{i}_roll"), jnt(f"g{i}_pitch")) for i in range(len(robots))
        )
        self._wrist_site = tuple(
            int(name(m, mujoco.mjtObj.mjOBJ_SITE, f"g{i}_wrist")) for i in range(len(robots))
        )
        self._weld = tuple(
            int(name(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp{i}")) for i in range(len(robots))
        )
        self._p_grasp = np.array([g.position for g in payload.grasps])
        self._yaw_grasp = np.array([g.yaw for g in payload.grasps])

    # ------------------------------------------------------------------ protocol basics
    @property
    def n_robots(self) -> int:
        """Number of robots (and grasps)."""
        return len(self.robots)

    @property
    def payload_inertia(self) -> RigidBodyInertia:
        """The object's true inertia."""
        return self.payload.inertia

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> MujocoPlant:
        """A new plant with the same robots and settings and the object's inertia replaced (the
        states of this plant are states of the new one: the layout is unchanged)."""
        payload = Payload(inertia, self.payload.grasps, self.payload.task_dim)
        return MujocoPlant(self.robots, payload, gravity=self.gravity, settings=self.settings)

    # ------------------------------------------------------------------ state <-> MuJoCo
    def _load(self, state: MujocoState) -> None:
        """Copy the state into the scratch MjData (positions, velocities, warm start, welds)."""
        d = self.data
        if np.shape(state.qpos) != (self.model.nq,) or np.shape(state.qvel) != (self.model.nv,):
            raise DimensionError(
                f"state.qpos / state.qvel must have shapes ({self.model.nq},) / "
                f"({self.model.nv},), got {np.shape(state.qpos)} / {np.shape(state.qvel)}"
            )
        if len(state.attached) != self.n_robots:
            raise DimensionError(
                f"state.attached must hold {self.n_robots} flags, got {len(state.attached)}"
            )
        d.time = state.t
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        d.qacc_warmstart[:] = state.qacc_warmstart
        for i, a in enumerate(state.attached):
            d.eq_active[self._weld[i]] = 1 if a else 0

    def _platform_frame(self, i: int, qpos: FloatArray) -> FloatArray:
        R = np.zeros(9)
        a = self._index[i].root_qpos
        mujoco.mju_quat2Mat(R, qpos[a + 3 : a + 7])
        return R.reshape(3, 3)

    def _freeze(
        self,
        t: float,
        qpos: FloatArray,
        qvel: FloatArray,
        warm: FloatArray,
        attached: tuple[bool, ...],
        headings: Sequence[float],
    ) -> MujocoState:
        """A state from MuJoCo's arrays; ``headings`` are the references the new headings are
        unwrapped against (the previous state's)."""
        qs = []
        zs = []
        for i, (robot, ix) in enumerate(zip(self.robots, self._index, strict=True)):
            R = self._platform_frame(i, qpos)
            yaw = math.atan2(R[1, 0], R[0, 0])
            heading = headings[i] + float(wrap_angle(yaw - headings[i]))
            v_world = qvel[ix.root_dof : ix.root_dof + 3]
            w_world = R @ qvel[ix.root_dof + 3 : ix.root_dof + 6]
            q = np.empty(robot.nq)
            q[0] = qpos[ix.root_qpos]
            q[1] = qpos[ix.root_qpos + 1]
            q[2] = heading
            q[3:] = qpos[list(ix.arm_qpos)]
            z = np.empty(robot.n_dof)
            z[0] = float(R[:, 0] @ v_world)
            z[1] = float(w_world[2])
            z[2:] = qvel[list(ix.arm_dof)]
            q.setflags(write=False)
            z.setflags(write=False)
            qs.append(q)
            zs.append(z)
        X = qpos[self._obj_qpos].copy()
        V = qvel[self._obj_dof].copy()
        arrays = [qpos.copy(), qvel.copy(), warm.copy(), X, V]
        for a in arrays:
            a.setflags(write=False)
        return MujocoState(
            float(t), tuple(qs), tuple(zs), arrays[3], arrays[4], attached, *arrays[:3]
        )

    def initial_state(
        self,
        q: Sequence[ArrayLike],
        X_o: ArrayLike,
        zeta: Sequence[ArrayLike] | None = None,
        V_o: ArrayLike | None = None,
        t: float = 0.0,
        attached: Sequence[bool] | None = None,
        *,
        tolerance: float | None = 5e-3,
    ) -> MujocoState:
        """The state at the given configuration (the Pinocchio plant's ``initial_state``).

        Platforms stand on the floor (wheels touching it, no penetration), wheel rates roll
        without slip, and each wrist takes the angles (and rates) that make its weld exact.

        Raises
        ------
        DimensionError, ConfigError
            On a wrong shape or non-finite value, or an attached grasp farther than
            ``tolerance`` (m and rad) from its robot's tip.
        """
        N = self.n_robots
        if len(q) != N:
            raise DimensionError(f"q must hold one configuration per robot ({N}), got {len(q)}")
        qs = [
            _check_array(qi, (r.nq,), f"q[{i}]")
            for i, (qi, r) in enumerate(zip(q, self.robots, strict=True))
        ]
        if zeta is None:
            zs = [np.zeros(r.n_dof) for r in self.robots]
        else:
            if len(zeta) != N:
                raise DimensionError(f"zeta must hold one vector per robot ({N}), got {len(zeta)}")
            zs = [
                _check_array(zi, (r.n_dof,), f"zeta[{i}]")
                for i, (zi, r) in enumerate(zip(zeta, self.robots, strict=True))
            ]
        X = _check_array(X_o, (_K,), "X_o")
        V = np.zeros(_K) if V_o is None else _check_array(V_o, (_K,), "V_o")
        att = (True,) * N if attached is None else tuple(bool(a) for a in attached)
        if len(att) != N:
            raise DimensionError(f"attached must hold one flag per robot ({N}), got {len(att)}")
        if not np.isfinite(t):
            raise ConfigError(f"t must be finite, got {t}")
        m, d = self.model, self.data
        qpos = m.qpos0.copy()
        qvel = np.zeros(m.nv)
        for robot, ix, qi, zi in zip(self.robots, self._index, qs, zs, strict=True):
            th = float(qi[2])
            a, v = ix.root_qpos, ix.root_dof
            # A touch below the floor: MuJoCo drops contacts at distance exactly 0, and a wheel
            # that starts without contact starts without friction.
            qpos[a : a + 3] = (qi[0], qi[1], -_INITIAL_SINK)
            qpos[a + 3 : a + 7] = (math.cos(0.5 * th), 0.0, 0.0, math.sin(0.5 * th))
            qvel[v : v + 3] = (zi[0] * math.cos(th), zi[0] * math.sin(th), 0.0)
            qvel[v + 3 : v + 6] = (0.0, 0.0, zi[1])  # local = world: the platform is level
            r, b = robot.platform.wheel_radius, robot.platform.half_track
            qvel[ix.wheel_dof[0]] = (zi[0] + b * zi[1]) / r  # right wheel at y = -b
            qvel[ix.wheel_dof[1]] = (zi[0] - b * zi[1]) / r
            qpos[list(ix.arm_qpos)] = qi[3:]
            qvel[list(ix.arm_dof)] = zi[2:]
        qpos[self._obj_qpos] = X
        qvel[self._obj_dof] = V
        for i in range(N):
            self._align_wrist(qpos, qvel, i)
        state = self._freeze(t, qpos, qvel, np.zeros(m.nv), att, [float(qi[2]) for qi in qs])
        del d
        if tolerance is not None:
            res = self.grasp_residual(state)
            for i in range(N):
                err = max(float(np.linalg.norm(res[i, :3])), abs(float(res[i, 3])))
                if att[i] and err > tolerance:
                    raise ConfigError(
                        f"initial_state: grasp {i} is attached but robot {self.robots[i].name!r}"
                        f"'s grasp frame is {err:.3g} (m or rad) from it; allowed tolerance "
                        f"{tolerance:g} (assemble the robots on the object first)"
                    )
        return state

    def from_state(self, state: PlantStateLike) -> MujocoState:
        """The MuJoCo state at another plant's state (t, q, zeta, X_o, V_o, attached, e.g. a
        :class:`comanip.plant.PlantState`)."""
        return self.initial_state(
            state.q,
            state.X_o,
            state.zeta,
            state.V_o,
            float(state.t),
            state.attached,
            tolerance=None,
        )

    def grasp_jacobian(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Task Jacobian (4, n_dof) of robot i's tip, rows (ẋ, ẏ, ż, ω_z) world-aligned, columns
        ζ = (v, ω, q̇_1..n), from MuJoCo's site Jacobian and the map ζ → qvel of a level,
        rolling platform (what :meth:`initial_state` sets)."""
        self._check_robot(i)
        robot, ix = self.robots[int(i)], self._index[int(i)]
        q = _check_array(q_i, (robot.nq,), "q_i")
        m, d = self.model, self.data
        qpos = m.qpos0.copy()
        th = float(q[2])
        a = ix.root_qpos
        qpos[a : a + 3] = (q[0], q[1], 0.0)
        qpos[a + 3 : a + 7] = (math.cos(0.5 * th), 0.0, 0.0, math.sin(0.5 * th))
        qpos[list(ix.arm_qpos)] = q[3:]
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, ix.tip_site)
        r, b = robot.platform.wheel_radius, robot.platform.half_track
        S = np.zeros((m.nv, robot.n_dof))
        v = ix.root_dof
        S[v : v + 3, 0] = (math.cos(th), math.sin(th), 0.0)
        S[v + 5, 1] = 1.0  # body-z angular velocity = world z for a level platform
        S[ix.wheel_dof[0], :2] = (1.0 / r, b / r)
        S[ix.wheel_dof[1], :2] = (1.0 / r, -b / r)
        for k, dof in enumerate(ix.arm_dof):
            S[dof, 2 + k] = 1.0
        return np.vstack((jacp, jacr[2:3])) @ S

    def consistent_velocities(
        self, q: Sequence[ArrayLike], X_o: ArrayLike, V_o: ArrayLike
    ) -> tuple[FloatArray, ...]:
        """Per robot the ζ_i that moves its tip with the object's grasp,
        ``J_i ζ_i = W_iᵀ V_o`` (least squares for a redundant robot)."""
        X = _check_array(X_o, (_K,), "X_o")
        V = _check_array(V_o, (_K,), "V_o")
        Rz = rot_z(float(X[3]))
        out = []
        for i in range(self.n_robots):
            r = Rz @ self._p_grasp[i]
            target = np.array([V[0] - V[3] * r[1], V[1] + V[3] * r[0], V[2], V[3]])
            J = self.grasp_jacobian(i, q[i])
            out.append(np.linalg.lstsq(J, target, rcond=None)[0])
        return tuple(out)

    def _align_wrist(self, qpos: FloatArray, qvel: FloatArray, i: int) -> None:
        """Set grasp i's wrist angles and rates (in place) so that its weld holds exactly in
        roll and pitch: the wrist frame takes the tip's orientation up to the yaw."""
        m, d = self.model, self.data
        roll, pitch = self._wrist_joints[i]
        qa, qb = int(m.jnt_qposadr[roll]), int(m.jnt_qposadr[pitch])
        va, vb = int(m.jnt_dofadr[roll]), int(m.jnt_dofadr[pitch])
        qpos[qa] = qpos[qb] = 0.0
        qvel[va] = qvel[vb] = 0.0
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        R_g = d.site_xmat[self._wrist_site[i]].reshape(3, 3)
        R_tip = d.site_xmat[self._index[i].tip_site].reshape(3, 3)
        # R_gᵀ R_tip = Rx(a) Ry(b) = [[cb, 0, sb], [sa sb, ca, −sa cb], [−ca sb, sa, ca cb]].
        R = R_g.T @ R_tip
        qpos[qa] = math.atan2(R[2, 1], R[1, 1])
        qpos[qb] = math.atan2(R[0, 2], R[0, 0])
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)  # mj_objectVelocity reads cvel
        w_tip = np.zeros(6)
        w_wrist = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._index[i].tip_site, w_tip, 0)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._wrist_site[i], w_wrist, 0)
        axes = np.column_stack((d.xaxis[roll], d.xaxis[pitch]))
        rates = np.linalg.lstsq(axes, w_tip[:3] - w_wrist[:3], rcond=None)[0]
        qvel[va], qvel[vb] = rates

    # ------------------------------------------------------------------ measurement
    def measure(self, state: MujocoState) -> Measurement:
        """What a perfect sensor would read (no grasp wrenches): the Pinocchio plant's
        conventions (module docstring)."""
        return Measurement(
            t=state.t,
            q=tuple(np.array(qi, dtype=float) for qi in state.q),
            zeta=tuple(np.array(zi, dtype=float) for zi in state.zeta),
            X_o=np.array(state.X_o, dtype=float),
            V_o=np.array(state.V_o, dtype=float),
        )

    # ------------------------------------------------------------------ dynamics
    def _apply(self, tau: Sequence[ArrayLike]) -> None:
        if len(tau) != self.n_robots:
            raise DimensionError(
                f"tau must hold one torque vector per robot ({self.n_robots}), got {len(tau)}"
            )
        f = self.data.qfrc_applied
        f[:] = 0.0
        for i, (ti, robot, ix) in enumerate(zip(tau, self.robots, self._index, strict=True)):
            t = np.asarray(ti, dtype=float)
            if t.shape != (robot.n_dof,):
                raise DimensionError(f"tau[{i}] must have shape ({robot.n_dof},), got {t.shape}")
            if not np.all(np.isfinite(t)):
                raise ConfigError(f"tau[{i}] must be finite, got {t.tolist()}")
            f[ix.wheel_dof[0]] = t[0]
            f[ix.wheel_dof[1]] = t[1]
            f[list(ix.arm_dof)] = t[2:]

    def _wrenches_from_data(self) -> FloatArray:
        """Grasp wrenches (N, 4) from the constraint forces in the scratch data (after
        ``mj_forward``): each weld's generalized force on the object's 4 joints is ``W_i f_i``."""
        m, d = self.model, self.data
        nv = m.nv
        F = np.zeros((self.n_robots, _K))
        if d.nefc == 0:
            return F
        efc_J = d.efc_J[: d.nefc * nv].reshape(d.nefc, nv)
        eq_rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        beta = float(d.qpos[self._obj_qpos[3]])
        Rz = rot_z(beta)
        for i, eq in enumerate(self._weld):
            rows = np.flatnonzero(eq_rows & (d.efc_id == eq))
            if rows.size == 0:
                continue
            G = efc_J[rows][:, self._obj_dof].T @ d.efc_force[rows]
            r = Rz @ self._p_grasp[i]
            F[i, :3] = G[:3]
            F[i, 3] = G[3] - (r[0] * G[1] - r[1] * G[0])
        return F

    def grasp_wrenches(self, state: MujocoState, tau: Sequence[ArrayLike]) -> FloatArray:
        """The grasp wrenches (N, 4) at ``state`` under ``tau`` (module docstring)."""
        self._load(state)
        self._apply(tau)
        mujoco.mj_forward(self.model, self.data)
        return self._wrenches_from_data()

    def step(
        self, state: MujocoState, tau: Sequence[ArrayLike], dt: float, method: str = "rk4"
    ) -> MujocoState:
        """Advance by ``dt`` with ``tau`` held (:meth:`step_with_wrenches`)."""
        return self.step_with_wrenches(state, tau, dt, method)[0]

    def step_with_wrenches(
        self, state: MujocoState, tau: Sequence[ArrayLike], dt: float, method: str = "rk4"
    ) -> tuple[MujocoState, FloatArray]:
        """Advance by ``dt`` with ``tau`` held; also the grasp wrenches at the start (N, 4).

        Parameters
        ----------
        method : {"rk4", "semi_implicit_euler", "euler", "implicit", "implicitfast"}
            MuJoCo's integrator (``"semi_implicit_euler"`` is MuJoCo's Euler, which is
            semi-implicit). ``dt`` is split into ``ceil(dt / settings.max_timestep)`` equal
            MuJoCo steps.
        """
        if not (np.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"dt must be > 0 and finite, got {dt}")
        integrator = _METHODS.get(method)
        if integrator is None:
            raise ConfigError(f"method must be one of {tuple(_METHODS)}, got {method!r}")
        m, d = self.model, self.data
        n = max(1, math.ceil(dt / self.settings.max_timestep - 1e-9))
        m.opt.timestep = dt / n
        m.opt.integrator = integrator
        self._load(state)
        self._apply(tau)
        mujoco.mj_forward(m, d)
        F0 = self._wrenches_from_data()
        for k in range(n):
            if k:
                mujoco.mj_forward(m, d)
            if integrator == mujoco.mjtIntegrator.mjINT_RK4:
                mujoco.mj_RungeKutta(m, d, 4)
            elif integrator == mujoco.mjtIntegrator.mjINT_EULER:
                mujoco.mj_Euler(m, d)
            else:
                mujoco.mj_implicit(m, d)
        new = self._freeze(
            state.t + dt,
            d.qpos,
            d.qvel,
            d.qacc_warmstart,
            state.attached,
            [float(qi[2]) for qi in state.q],
        )
        return new, F0

    # ------------------------------------------------------------------ constraint reports
    def grasp_residual(self, state: MujocoState) -> FloatArray:
        """(N, 4): robot tip pose minus the object's grasp pose ``(x, y, z, yaw)``, yaw wrapped,
        as in the Pinocchio plant; zero rows for released grasps."""
        m, d = self.model, self.data
        d.qpos[:] = state.qpos
        mujoco.mj_kinematics(m, d)
        X = np.asarray(state.X_o, dtype=float)
        Rz = rot_z(float(X[3]))
        res = np.zeros((self.n_robots, _K))
        for i, ix in enumerate(self._index):
            if not state.attached[i]:
                continue
            p_obj = X[:3] + Rz @ self._p_grasp[i]
            res[i, :3] = d.site_xpos[ix.tip_site] - p_obj
            yaw = _yaw(d.site_xmat[ix.tip_site].reshape(3, 3))
            res[i, 3] = float(wrap_angle(yaw - X[3] - self._yaw_grasp[i]))
        return res

    def weld_residual(self, state: MujocoState) -> FloatArray:
        """(N, 2): per weld, the distance between its two sites (m) and the angle between
        their frames (rad), wrist included; zero rows for released grasps."""
        m, d = self.model, self.data
        d.qpos[:] = state.qpos
        mujoco.mj_kinematics(m, d)
        out = np.zeros((self.n_robots, 2))
        for i, ix in enumerate(self._index):
            if not state.attached[i]:
                continue
            a, b = self._wrist_site[i], ix.tip_site
            out[i, 0] = float(np.linalg.norm(d.site_xpos[a] - d.site_xpos[b]))
            R = d.site_xmat[a].reshape(3, 3).T @ d.site_xmat[b].reshape(3, 3)
            # atan2 of (sin, cos) of the rotation angle: acos of the trace alone loses the
            # small angles below ~1e-8 rad to rounding.
            sin = 0.5 * math.hypot(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
            out[i, 1] = math.atan2(sin, 0.5 * (float(np.trace(R)) - 1.0))
        return out

    def lateral_velocities(self, state: MujocoState) -> FloatArray:
        """(N,) velocity of each platform frame's origin along P's y axis, m/s (the Pinocchio
        plant's is zero by construction; here it is the side slip)."""
        out = np.empty(self.n_robots)
        for i, ix in enumerate(self._index):
            R = self._platform_frame(i, np.asarray(state.qpos))
            out[i] = float(R[:, 1] @ state.qvel[ix.root_dof : ix.root_dof + 3])
        return out

    def wheel_slip(self, state: MujocoState) -> FloatArray:
        """(N, 2, 2): per robot and wheel (right, left), the velocity of the wheel's lowest
        point along P's x axis (longitudinal slip) and y axis (lateral slip), m/s."""
        m, d = self.model, self.data
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)  # mj_objectVelocity reads cvel
        out = np.zeros((self.n_robots, 2, 2))
        vel = np.zeros(6)
        for i, (robot, ix) in enumerate(zip(self.robots, self._index, strict=True)):
            R = d.xmat[ix.platform_body].reshape(3, 3)
            r = robot.platform.wheel_radius
            for w, body in enumerate(ix.wheel_body):
                mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 0)
                # Velocity of the wheel's point at the floor: v_centre + ω × (−r ẑ).
                contact = vel[3:] + np.cross(vel[:3], np.array([0.0, 0.0, -r]))
                out[i, w] = (float(R[:, 0] @ contact), float(R[:, 1] @ contact))
        return out

    # ------------------------------------------------------------------ grasp events
    def release(self, state: MujocoState, i: int) -> MujocoState:
        """The same state with weld i off."""
        self._check_robot(i)
        att = list(state.attached)
        att[int(i)] = False
        return replace(state, attached=tuple(att))

    def attach(self, state: MujocoState, i: int, tolerance: float = 5e-3) -> MujocoState:
        """Weld grasp i again.

        The wrist takes the angles and rates that match the tip; the remaining position and yaw
        error and velocity mismatch are then pulled in by the (stiff, critically damped) weld
        within a few time constants -- a soft version of the Pinocchio plant's plastic impact.

        Raises
        ------
        ConfigError
            If robot i's tip is farther than ``tolerance`` (m for the position, rad for the yaw)
            from the object's grasp i.
        """
        self._check_robot(int(i))
        att = list(state.attached)
        att[int(i)] = True
        res = self.grasp_residual(replace(state, attached=tuple(att)))[int(i)]
        err = max(float(np.linalg.norm(res[:3])), abs(float(res[3])))
        if not err <= tolerance:
            raise ConfigError(
                f"attach: robot {self.robots[int(i)].name!r}'s grasp frame is {err:.3g} "
                f"(m or rad) from grasp {i}; allowed tolerance {tolerance:g}"
            )
        qpos = np.array(state.qpos)
        qvel = np.array(state.qvel)
        self._align_wrist(qpos, qvel, int(i))
        return self._freeze(
            state.t,
            qpos,
            qvel,
            np.asarray(state.qacc_warmstart),
            tuple(att),
            [float(qi[2]) for qi in state.q],
        )

    def _check_robot(self, i: int) -> None:
        if not (isinstance(i, int | np.integer) and 0 <= i < self.n_robots):
            raise ConfigError(f"robot index i must be an int in [0, {self.n_robots}), got {i!r}")

    # ------------------------------------------------------------------ energy
    def energy(self, state: MujocoState) -> float:
        """Total mechanical energy (kinetic + potential, wheels and wrists included), J."""
        m, d = self.model, self.data
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        enabled = m.opt.enableflags
        m.opt.enableflags = enabled | mujoco.mjtEnableBit.mjENBL_ENERGY
        try:
            mujoco.mj_forward(m, d)
            return float(d.energy[0] + d.energy[1])
        finally:
            m.opt.enableflags = enabled
