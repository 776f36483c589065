r"""The simulated plant: N mobile manipulators holding one rigid object (DESIGN §7).

This is the truth model. Everything kinematic and dynamic about the robots comes from Pinocchio
(PyPI package ``pin``); from comanip it uses only the frozen descriptions (geometry and true
inertias), the pure helpers of :mod:`comanip.spatial` and the object-side grasp geometry of
:mod:`comanip.payload` (re-implemented inline here for speed, and tested against it). It shares no
code with the controllers.

Pinocchio model of a robot
--------------------------
* Root joint ``JointModelPlanar`` carrying the platform inertia. Its configuration is
  ``(x, y, cos θ, sin θ)`` and its velocity ``(v_x, v_y, ω_z)`` is expressed in the platform frame
  P (heading π/2 with v_x > 0 moves along +y). No side slip is therefore the *constant* condition
  ``v_y = 0``.
* Arm joints: revolute or prismatic about the description's axis (aligned joint models when the
  axis is a positive unit axis, ``*Unaligned`` ones otherwise), placed at ``mount ∘ origin`` for
  joint 1 and ``origin`` for the others, each carrying its link's inertia.
* An operational frame ``grasp`` at ``arm.tip`` on the last joint.

The plant's configuration of robot i is ``q_i = (x, y, θ, q_1..n)`` and its reduced velocity
``ζ_i = (v, ω, q̇_1..n)``; Pinocchio's velocity is ``S ζ_i`` with the constant selection S
(``v_x = v``, ``v_y = 0``, ``ω_z = ω``). The configuration evolves by
``ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω`` and ``q̇_arm``.

Reduced dynamics of one robot (d'Alembert: the ideal no-slip force does no work along S)::

    M_r ζ̇ + b_r = Bᵀ τ − J_iᵀ f_i,    M_r = Sᵀ M(q) S,   b_r = Sᵀ nle(q, S ζ)        (1)

with ``Bᵀ = robot.input_matrix()`` (``F_v = (τ_R + τ_L)/r``, ``M_ω = b (τ_R − τ_L)/r``) and
f_i the wrench robot i applies to the object. Gravity is in ``nle`` (Pinocchio's
``model.gravity`` is set to ``(0, 0, −gravity)``).

Grasp task (4-DoF, DESIGN §4): the task velocity of robot i's grasp frame is the world-aligned
linear velocity of the grasp point and the world-z angular velocity, rows (x, y, z, ω_z) of
Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian, times S::

    J_i = Σ4 J_frame(q_i) S,      J̇_i ζ_i = Σ4 (classical frame acceleration at ζ̇ = 0)        (2)

and the task pose is ``(p, ψ)`` of the grasp frame with ``ψ = atan2(R10 − R01, R00 + R11)``, the
yaw of the z-rotation closest to R. For a frame without roll (a yaw joint followed by pitch
joints, as the reference arm) ψ is the yaw for every pitch, its rate is ω_z, and it equals
:func:`comanip.spatial.yaw_of` (the yaw of the x axis) while the x axis is not past the
vertical; unlike ``yaw_of`` it does not jump by π when an arm falls through q2 = −π/2, which
would make the Baumgarte term below see a spurious yaw error of π and wreck the run.

Object (4-DoF: roll and pitch held by an ideal constraint), frame O at the mass centre::

    M_o dV_o + b_o = Σ_i W_i f_i,     M_o = diag(m, m, m, I_zz),   b_o = (0, 0, m g, 0)       (3)

(the gyroscopic moment of a pure yaw rotation has no z component; its roll/pitch part is taken by
the ideal constraint). ``W_i = [[I, 0], [(−r_y, r_x, 0), 1]]`` with r_i the world-aligned lever arm
from the mass centre to grasp i (``payload.grasp_map_blocks``).

Grasp constraints
-----------------
For every attached grasp, velocity level ``J_i ζ_i = W_iᵀ V_o``. With ``e_i`` the grasp residual
(robot grasp-frame pose minus the object's grasp pose, yaw wrapped, :meth:`Plant.grasp_residual`)
and ``ė_i = J_i ζ_i − W_iᵀ V_o`` its rate, the acceleration-level constraint with Baumgarte
stabilisation ``ë + 2 α ė + β² e = 0`` reads::

    J_i ζ̇_i − W_iᵀ dV_o = γ_i,   γ_i = −J̇_i ζ_i + (d/dt W_iᵀ) V_o − 2 α ė_i − β² e_i        (4)

with ``(d/dt W_iᵀ) V_o = (−β̇² r_x, −β̇² r_y, 0, 0)`` (``payload.grasp_velocity_drift``).
Default gains ``α = β = 20 1/s`` (critically damped, time constant 50 ms): with consistent
initial conditions e and ė stay at the integrator's truncation level (≪ 1e-10), so the
stabilisation injects no measurable energy; the gains are small against the RK4 stability limit
(|λ dt| = 0.02 at 1 ms) and large enough to pull a few-mm grasp error (e.g. after
:meth:`Plant.attach`) back within a fraction of a second.

The KKT system
--------------
Unknowns: the reduced accelerations ``ζ̇_i``, ``dV_o`` and the grasp wrenches ``f_i`` (the Lagrange
multipliers of the attached grasps)::

    [ H   Aᵀ ] [acc]   [ h ]        H = blockdiag(M_r,1 .. M_r,N, M_o)
    [ A   0  ] [ f ] = [ γ ],       A = rows [0 .. J_i .. 0, −W_iᵀ] per attached grasp
                                    h = (Bᵀτ_1 − b_r,1, .., Bᵀτ_N − b_r,N, −b_o)

It is solved in the range space: ``G f = A H⁻¹ h − γ`` with the symmetric positive (semi-)definite
``G = A H⁻¹ Aᵀ = blockdiag(J_i M_r,i⁻¹ J_iᵀ) + Wᵀ M_o⁻¹ W`` (size k·N_attached), then
``acc = H⁻¹ (h − Aᵀ f)``. H is block diagonal (one small Cholesky per robot) and G is factorised by
Cholesky after symmetric Jacobi scaling (``D G D`` with ``D = diag(G)^{-1/2}``, which removes the
mixed units m vs rad). The closed chain is singular when A loses row rank -- for the reference
robots when both arms point straight down or up (q2 = ±π/2) together, the vertical squeeze between
the grips is then undetermined -- and G becomes singular. (With identical robots the object's
height forces sin q2 to be equal for both, so the two arms always reach q2 = ±π/2 together; the
configuration space is a crossing of two branches there.) The LAPACK estimate of the reciprocal
condition number of the scaled G is compared with ``singularity_tolerance``; below it (or when the
Cholesky factorisation fails, or any result is not finite) :class:`~comanip.errors.SingularityError`
is raised with the time. NaN is never returned. The default tolerance (1e-12) lets the passive
fall of the reference scenario pass through q2 = −π/2 (its RK4 samples at 1 ms come within
rcond ≈ 1e-9 of the singular point) with the energy drift still at the 1e-11 level: the motion on
the branch is smooth and only the undetermined squeeze, which does no work, is ill-conditioned. A
larger tolerance (e.g. 1e-3) makes the plant stop near such configurations instead.

Implementation: per evaluation one Pinocchio pass per robot (``computeAllTerms`` then the frame
Jacobian and the classical frame acceleration) fills stacked, preallocated buffers (padded to the
largest n_dof); the rest is array code over all robots. A :class:`Plant` is therefore not
thread-safe (one plant per thread).

The cost is dominated by N Pinocchio evaluations; the dense Cholesky of G grows as (kN)³ but is
negligible for N ≤ 8. Eliminating instead onto the payload block
(``(M_o + Σ W_i Λ_i W_iᵀ) dV_o = ...`` with ``Λ_i = (J_i M_r,i⁻¹ J_iᵀ)⁻¹``) is linear in N but needs
every robot's J_i to have full row rank on its own, which fails where a single arm is singular
while the closed chain is not.

Sign conventions
----------------
f_i (``PlantAccelerations.grasp_wrenches[i]``) is the wrench robot i applies to the object,
world-aligned, at the grasp point, ordered (f_x, f_y, f_z, m_z); the robot feels −f_i through
``J_iᵀ`` in (1). Generalized forces u are dual to ζ: ``(F_v, M_ω, τ_1..n)``. Energies: kinetic
``½ Σ ζ_iᵀ M_r,i ζ_i + ½ V_oᵀ M_o V_o``, potential from Pinocchio plus ``m g z`` of the object, so
``dE/dt = Σ ζ_iᵀ Bᵀ τ_i`` (the constraint forces do no work on the constraint manifold).

Grasp events: :meth:`Plant.release` drops a grasp's rows from the KKT system (its wrench is zero
from then on and the robot moves on its own); :meth:`Plant.attach` adds them back as a plastic
impact: the velocities are projected, in the kinetic-energy metric H, onto the null space of the
new A (``vel⁺ = vel − H⁻¹Aᵀ (A H⁻¹ Aᵀ)⁻¹ A vel``).

The 6-DoF payload (``task_dim = 6``): ``Plant(robots, payload)`` builds a :class:`SixDofPlant`
(free object on R³ × SO(3), integrated by RKMK RK4; a weld of 6 rows per grasp; 6-D grasp
wrenches; its class docstring and docs/sixdof_plant.md). The 4-DoF code path above is untouched
by it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from comanip.errors import ConfigError, DimensionError, ModelError, SingularityError
from comanip.payload import Payload
from comanip.plant_types import (
    DEFAULT_BAUMGARTE,
    DEFAULT_SINGULARITY_TOLERANCE,
    Energy,
    PlantAccelerations,
    PlantState,
)
from comanip.rigid_body import RigidBodyInertia
from comanip.robots.description import Joint, MobileManipulator, Transform
from comanip.signals import Measurement
from comanip.spatial import wrap_angle

__all__ = [
    "DEFAULT_BAUMGARTE",
    "DEFAULT_SINGULARITY_TOLERANCE",
    "Energy",
    "Plant",
    "PlantAccelerations",
    "PlantState",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

# Rows (x, y, z, ω_z) of a 6-D (linear-first) frame quantity: the 4-DoF task.
_TASK_ROWS = np.array([0, 1, 2, 5])
_K = 4  # task dimension
_METHODS = ("rk4", "semi_implicit_euler")


def _yaw(R: FloatArray) -> float:
    """Yaw of the rotation about z closest to R: ``atan2(R10 − R01, R00 + R11)``.

    For a frame without roll, ``R = R_z(ψ) R_y(θ)``, this is ψ for every pitch θ ≠ ±π, and its
    rate is the world-z angular velocity. It equals :func:`comanip.spatial.yaw_of` (the yaw of
    the x axis) while cos θ > 0, but unlike it does not jump by π when the x axis passes through
    the vertical (an arm falling through q2 = −π/2), which would make the Baumgarte term see a
    spurious error of π.
    """
    return float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))


def _se3(T: Transform) -> pin.SE3:
    return pin.SE3(np.array(T.R, dtype=float), np.array(T.p, dtype=float))


def _joint_model(joint: Joint) -> object:
    """Pinocchio joint model for a description joint; aligned models are faster."""
    a = np.asarray(joint.axis, dtype=float)
    for k, name in enumerate("XYZ"):
        e = np.zeros(3)
        e[k] = 1.0
        if np.array_equal(a, e):
            return getattr(pin, ("JointModelP" if joint.prismatic else "JointModelR") + name)()
    if joint.prismatic:
        return pin.JointModelPrismaticUnaligned(a)
    return pin.JointModelRevoluteUnaligned(a)


def _pin_inertia(inertia: RigidBodyInertia) -> pin.Inertia:
    return pin.Inertia(
        float(inertia.mass), np.array(inertia.com, dtype=float), np.array(inertia.inertia)
    )


class _RobotModel:
    """One robot's Pinocchio model, its reusable data and the constant maps S, Bᵀ."""

    def __init__(self, robot: MobileManipulator, gravity: float, task_dim: int = 4) -> None:
        model = pin.Model()
        model.name = robot.name
        root = model.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "platform")
        model.appendBodyToJoint(root, _pin_inertia(robot.platform.inertia), pin.SE3.Identity())
        parent = root
        for k, (joint, link) in enumerate(zip(robot.arm.joints, robot.arm.links, strict=True)):
            placement = _se3(robot.mount) * _se3(joint.origin) if k == 0 else _se3(joint.origin)
            parent = model.addJoint(parent, _joint_model(joint), placement, joint.name)
            model.appendBodyToJoint(parent, _pin_inertia(link.inertia), pin.SE3.Identity())
        self.frame_id = model.addFrame(
            pin.Frame("grasp", parent, _se3(robot.arm.tip), pin.FrameType.OP_FRAME)
        )
        model.gravity = pin.Motion(np.array([0.0, 0.0, -gravity, 0.0, 0.0, 0.0]))
        self.model = model
        self.data = model.createData()
        self.robot = robot
        self.n = robot.n_dof
        self.nq = robot.nq
        self.n_arm = robot.n_joints
        # ζ → Pinocchio v: v = S ζ; S picks columns (v_x, ω_z, q̇_arm) = v indices 0, 2, 3, ...
        self.idx = np.array([0, *range(2, model.nv)])
        self.ix = np.ix_(self.idx, self.idx)
        # Task rows of the 6-D (linear-first) world-aligned frame quantities: (x, y, z, ω_z) for
        # the 4-DoF task, all six for the 6-DoF one; the pose buffer holds (p, yaw) or (p, R).
        self.task_dim = task_dim
        self.task_rows = _TASK_ROWS if task_dim == 4 else np.arange(6)
        self.task_cols = np.ix_(self.task_rows, self.idx)
        self.Bt = robot.input_matrix()
        self._q = np.zeros(model.nq)
        self._v = np.zeros(model.nv)
        # Views into the plant's stacked buffers, set by bind().
        self._M_out = np.zeros((self.n, self.n))
        self._b_out = np.zeros(self.n)
        k = len(self.task_rows)
        self._J_out = np.zeros((k, self.n))
        self._a_out = np.zeros(k)
        self._pose_out = np.zeros(4 if task_dim == 4 else 12)

    def bind(
        self, M: FloatArray, b: FloatArray, J: FloatArray, a: FloatArray, pose: FloatArray
    ) -> None:
        """Give the views of the plant's stacked buffers that :meth:`evaluate` fills."""
        self._M_out, self._b_out, self._J_out, self._a_out, self._pose_out = M, b, J, a, pose

    def _all_terms(self, y: FloatArray, o: int) -> tuple[Any, Any]:
        """Pinocchio's computeAllTerms at the robot's (q, ζ) in the flat state y (offset o):
        the heading as (cos, sin) of the free-flyer-in-the-plane joint, ζ's (v, ω, q̇) as
        Pinocchio's velocity with no lateral component. Returns (model, data)."""
        nq = self.nq
        qp = self._q
        vp = self._v
        th = float(y[o + 2])
        qp[0] = y[o]
        qp[1] = y[o + 1]
        qp[2] = math.cos(th)
        qp[3] = math.sin(th)
        qp[4:] = y[o + 3 : o + nq]
        vp[0] = y[o + nq]
        vp[2:] = y[o + nq + 1 : o + nq + self.n]
        pin.computeAllTerms(self.model, self.data, qp, vp)
        return self.model, self.data

    def evaluate(self, y: FloatArray, o: int) -> None:
        """One Pinocchio pass at the robot's (q, ζ) in the flat state y (offset o); writes
        M_r, b_r, J, J̇ζ and the grasp pose (x, y, z, yaw) into the bound views."""
        model, data = self._all_terms(y, o)
        self._M_out[...] = data.M[self.ix]
        self._b_out[...] = data.nle[self.idx]
        self._J_out[...] = pin.getFrameJacobian(
            model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED
        )[self.task_cols]
        # computeAllTerms leaves data.a at the zero-acceleration value, so this is J̇ Sζ.
        self._a_out[...] = pin.getFrameClassicalAcceleration(
            model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED
        ).vector[self.task_rows]
        oMf = data.oMf[self.frame_id]  # updated by getFrameJacobian
        pose = self._pose_out
        pose[:3] = oMf.translation
        if self.task_dim == 4:
            pose[3] = _yaw(oMf.rotation)
        else:
            pose[3:] = oMf.rotation.ravel()

    def evaluate_full(
        self,
        y: FloatArray,
        o: int,
        M: FloatArray,
        b: FloatArray,
        J: FloatArray,
        a: FloatArray,
        pose: FloatArray,
    ) -> None:
        """The 6-DoF plant's Pinocchio pass at the robot's (q, ζ) in y (offset o): Pinocchio's
        FULL mass matrix, bias, grasp-frame Jacobian (6 × nv, LOCAL_WORLD_ALIGNED), classical
        drift J̇ Sζ and the grasp pose (p, R row by row) into the given views; the selection S
        is applied by :func:`comanip.plant_sixdof_kernels.robot_solves`."""
        model, data = self._all_terms(y, o)
        M[...] = data.M
        b[...] = data.nle
        J[...] = pin.getFrameJacobian(model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        # computeAllTerms leaves data.a at the zero-acceleration value, so this is J̇ Sζ.
        a[...] = pin.getFrameClassicalAcceleration(
            model, data, self.frame_id, pin.LOCAL_WORLD_ALIGNED
        ).vector
        oMf = data.oMf[self.frame_id]  # updated by getFrameJacobian
        pose[:3] = oMf.translation
        pose[3:] = oMf.rotation.reshape(9)

    def set_state(self, q: FloatArray, zeta: FloatArray | None) -> None:
        """Fill the Pinocchio q (and v) buffers from the plant's (q, ζ)."""
        qp = self._q
        qp[0] = q[0]
        qp[1] = q[1]
        qp[2] = np.cos(q[2])
        qp[3] = np.sin(q[2])
        qp[4:] = q[3:]
        if zeta is not None:
            vp = self._v
            vp[0] = zeta[0]
            vp[2:] = zeta[1:]

    def terms(
        self, q: FloatArray, zeta: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, float]:
        """Copies of (M_r, b_r, J, J̇ζ, grasp position, grasp yaw) by :meth:`evaluate` (the
        same code path as the dynamics; it overwrites the bound scratch views)."""
        self.evaluate(np.concatenate((q, zeta)), 0)
        pose = self._pose_out
        return (
            self._M_out.copy(),
            self._b_out.copy(),
            self._J_out.copy(),
            self._a_out.copy(),
            pose[:3].copy(),
            float(pose[3]),
        )


def _as_array(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise DimensionError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class Plant:
    """N mobile manipulators rigidly constrained to one object at their grasps (DESIGN §7).

    Parameters
    ----------
    robots : sequence of MobileManipulator
        One per grasp of ``payload``, in grasp order. True inertias are used.
    payload : Payload
        The object; ``task_dim`` 4 here, 6 builds a :class:`SixDofPlant`.
    gravity : float
        Magnitude of the gravity acceleration, m/s² (world gravity is (0, 0, −gravity)).
    baumgarte : (float, float)
        Gains (α, β) ≥ 0 of the constraint stabilisation ``ë + 2 α ė + β² e = 0``, 1/s
        (default :data:`DEFAULT_BAUMGARTE` = (20, 20), see the module docstring).
    singularity_tolerance : float
        Lower bound on the estimated reciprocal condition number of the Jacobi-scaled constraint
        matrix ``G = A H⁻¹ Aᵀ``; below it :class:`SingularityError` is raised (in (0, 1)).

    Raises
    ------
    ModelError
        If ``Plant.__init__`` is given a 6-D payload directly (``Plant(...)`` dispatches it).
    ConfigError
        If the number of robots differs from the number of grasps or an option is out of range.
    """

    def __new__(cls, *args: Any, **options: Any) -> Plant:
        """``Plant(robots, payload)`` with ``payload.task_dim == 6`` builds a
        :class:`SixDofPlant` (same interface, 6-D object and rigid grasps). Arguments are
        optional here so that copy and pickle (which call ``__new__`` bare) still work."""
        payload = args[1] if len(args) > 1 else options.get("payload")
        if cls is Plant and getattr(payload, "task_dim", 4) == 6:
            return super().__new__(SixDofPlant)
        return super().__new__(cls)

    def __init__(
        self,
        robots: Sequence[MobileManipulator],
        payload: Payload,
        *,
        gravity: float = 9.81,
        baumgarte: tuple[float, float] = DEFAULT_BAUMGARTE,
        singularity_tolerance: float = DEFAULT_SINGULARITY_TOLERANCE,
    ) -> None:
        if payload.task_dim != 4:
            raise ModelError(
                f"payload.task_dim = {payload.task_dim}: this plant class implements the 4-DoF "
                "task (x, y, z, yaw); build Plant(...) or SixDofPlant for task_dim 6"
            )
        self._common_init(robots, payload, gravity, baumgarte, singularity_tolerance)
        self._models = tuple(_RobotModel(r, self.gravity) for r in self.robots)
        # Object side (4-DoF): diagonal mass matrix, bias, grasp points and yaw offsets in O.
        m = payload.inertia.mass
        self._M_o = np.array([m, m, m, payload.inertia.inertia[2, 2]])
        self._b_o = np.array([0.0, 0.0, m * self.gravity, 0.0])
        self._M_o_inv = 1.0 / self._M_o
        self._p_grasp = np.array([g.position for g in payload.grasps])
        self._yaw_grasp = np.array([g.yaw for g in payload.grasps])
        # Layout of the flat state y = [q_1, ζ_1, ..., q_N, ζ_N, X_o, V_o].
        offsets = []
        o = 0
        for rm in self._models:
            offsets.append(o)
            o += rm.nq + rm.n
        self._offsets = tuple(offsets)
        self._o_payload = o
        self._size = o + 2 * _K
        self._alloc_buffers()

    def _common_init(
        self,
        robots: Sequence[MobileManipulator],
        payload: Payload,
        gravity: float,
        baumgarte: tuple[float, float],
        singularity_tolerance: float,
    ) -> None:
        """Checks and attributes shared by the 4-DoF and the 6-DoF plant."""
        robots = tuple(robots)
        if len(robots) != payload.n_grasps:
            raise ConfigError(
                f"robots: {len(robots)} given but the payload has {payload.n_grasps} grasps; "
                "one robot per grasp is required"
            )
        if len(robots) == 0:
            raise ConfigError("robots must hold at least one robot")
        if not np.isfinite(gravity):
            raise ConfigError(f"gravity must be finite, got {gravity}")
        alpha, beta = (float(g) for g in baumgarte)
        if not (np.isfinite(alpha) and np.isfinite(beta) and alpha >= 0.0 and beta >= 0.0):
            raise ConfigError(f"baumgarte gains (α, β) must be finite and >= 0, got {baumgarte}")
        if not (0.0 < singularity_tolerance < 1.0):
            raise ConfigError(
                f"singularity_tolerance must be in (0, 1), got {singularity_tolerance}"
            )
        self.robots: tuple[MobileManipulator, ...] = robots
        self.payload: Payload = payload
        self.n_robots: int = len(robots)
        self.gravity = float(gravity)
        self.baumgarte = (alpha, beta)
        self.singularity_tolerance = float(singularity_tolerance)
        # Lengths of the object's pose and velocity in the flat state (4, 4) or (12, 6).
        self._pose_len = payload.pose_size
        self._vel_len = payload.task_dim

    def _alloc_buffers(self) -> None:
        """Stacked per-robot buffers (padded to the largest n_dof) and the index maps between
        them and the flat state; the evaluation is then array code over all robots at once.

        Padding: a robot with fewer DoF has identity mass-matrix rows, zero bias, zero Jacobian
        columns and zero inputs there, so its padded accelerations are exactly zero and unused.
        """
        N = self.n_robots
        nmax = max(rm.n for rm in self._models)
        self._nmax = nmax
        self._Mst = np.zeros((N, nmax, nmax))
        self._bst = np.zeros((N, nmax))
        self._Jst = np.zeros((N, _K, nmax))
        self._ast = np.zeros((N, _K))
        self._pst = np.zeros((N, _K))
        self._Rst = np.zeros((N, nmax, _K + 1))
        self._bind_models()
        z_idx = np.full((N, nmax), self._size)  # padded entries read the appended zero
        z_dst: list[int] = []
        z_rows: list[int] = []
        z_cols: list[int] = []
        qrest_dst: list[int] = []
        qrest_src: list[int] = []
        for i, (o, rm) in enumerate(zip(self._offsets, self._models, strict=True)):
            n, nq = rm.n, rm.nq
            self._Mst[i, n:, n:] = np.eye(nmax - n)
            z_idx[i, :n] = np.arange(o + nq, o + nq + n)
            z_dst.extend(range(o + nq, o + nq + n))
            z_rows.extend([i] * n)
            z_cols.extend(range(n))
            # θ̇ = ω and q̇_arm: configuration entries o+2.. take ζ entries o+nq+1..
            qrest_dst.extend(range(o + 2, o + nq))
            qrest_src.extend(range(o + nq + 1, o + nq + n))
        self._z_idx = z_idx
        self._z_dst = np.array(z_dst)
        self._z_rows = np.array(z_rows)
        self._z_cols = np.array(z_cols)
        self._x_idx = np.array(self._offsets)
        self._qrest_dst = np.array(qrest_dst)
        self._qrest_src = np.array(qrest_src)
        self._W_template = np.tile(np.eye(_K), (1, N))
        self._y_ext = np.zeros(self._size + 1)
        self._th_idx = self._x_idx + 2
        self._y_idx = self._x_idx + 1
        self._P4 = np.column_stack((self._p_grasp, self._yaw_grasp))
        self._Rb = np.eye(_K)  # (R_z(β)ᵀ ⊕ 1) so that P4 @ Rb has rows (R_z(β) p_i, yaw_i)
        self._Mx = np.zeros((_K, _K))
        self._att_cache: dict[tuple[bool, ...], tuple[bool, IntArray]] = {}

    def _attached_index(self, attached: tuple[bool, ...]) -> tuple[bool, IntArray]:
        """(all attached?, indices of the attached grasps), cached per pattern."""
        hit = self._att_cache.get(attached)
        if hit is None:
            idx = np.flatnonzero(np.array(attached, dtype=bool)).astype(np.intp)
            hit = (len(idx) == self.n_robots, idx)
            self._att_cache[attached] = hit
        return hit

    # ------------------------------------------------------------------ construction
    def _bind_models(self) -> None:
        """Point each robot model's outputs at its rows of the stacked buffers."""
        for i, rm in enumerate(self._models):
            n = rm.n
            rm.bind(
                self._Mst[i, :n, :n],
                self._bst[i, :n],
                self._Jst[i, :, :n],
                self._ast[i],
                self._pst[i],
            )

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        # pickle keeps whole arrays, not views into them: point the models at the buffers again
        self._bind_models()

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
    ) -> PlantState:
        """A validated state; velocities default to rest and every grasp to attached.

        Parameters
        ----------
        q : sequence of array_like
            Per robot ``(x, y, heading, q_1..n)``.
        X_o : array_like, shape (4,)
            Object pose.
        zeta, V_o : optional
            Per-robot reduced velocities and the object velocity (default zero). They are not
            projected: pass consistent ones (see :meth:`project_velocities`).
        t : float
            Initial time.
        attached : sequence of bool, optional
            Which grasps are held (default all).
        tolerance : float or None
            Largest admissible grasp residual (m and rad) of an attached grasp; None skips the
            check.

        Raises
        ------
        DimensionError, ConfigError
            On a wrong shape or non-finite value, or an attached grasp farther than
            ``tolerance`` from the robot's grasp frame.
        """
        N = self.n_robots
        if len(q) != N:
            raise DimensionError(f"q must hold one configuration per robot ({N}), got {len(q)}")
        qs = tuple(
            _as_array(qi, (rm.nq,), f"q[{i}]")
            for i, (qi, rm) in enumerate(zip(q, self._models, strict=True))
        )
        if zeta is None:
            zs = tuple(np.zeros(rm.n) for rm in self._models)
        else:
            if len(zeta) != N:
                raise DimensionError(f"zeta must hold one vector per robot ({N}), got {len(zeta)}")
            zs = tuple(
                _as_array(zi, (rm.n,), f"zeta[{i}]")
                for i, (zi, rm) in enumerate(zip(zeta, self._models, strict=True))
            )
        X = _as_array(X_o, (_K,), "X_o")
        V = np.zeros(_K) if V_o is None else _as_array(V_o, (_K,), "V_o")
        if attached is None:
            att = (True,) * N
        else:
            att = tuple(bool(a) for a in attached)
            if len(att) != N:
                raise DimensionError(f"attached must hold one flag per robot ({N}), got {len(att)}")
        if not np.isfinite(t):
            raise ConfigError(f"t must be finite, got {t}")
        state = self._freeze(float(t), qs, zs, X, V, att)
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

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> Plant:
        """A new plant with the same robots and options and the object's inertia replaced."""
        payload = Payload(inertia, self.payload.grasps, self.payload.task_dim)
        return Plant(
            self.robots,
            payload,
            gravity=self.gravity,
            baumgarte=self.baumgarte,
            singularity_tolerance=self.singularity_tolerance,
        )

    # ------------------------------------------------------------------ per-robot truth
    def _robot(self, i: int) -> _RobotModel:
        if not (isinstance(i, int | np.integer) and 0 <= i < self.n_robots):
            raise ConfigError(f"robot index i must be an int in [0, {self.n_robots}), got {i!r}")
        return self._models[int(i)]

    def reduced_dynamics(
        self, i: int, q_i: ArrayLike, zeta_i: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """``(M_r, b_r)`` of robot i (eq. 1): ``M_r ζ̇ + b_r = Bᵀτ − J_iᵀ f_i``.

        ``M_r = Sᵀ M S``, ``b_r = Sᵀ nle(q, S ζ)`` from Pinocchio, gravity included.
        """
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        z = _as_array(zeta_i, (rm.n,), "zeta_i")
        M_r, b_r, *_ = rm.terms(q, z)
        return M_r, b_r

    def grasp_jacobian(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Task Jacobian J_i (4, n_dof) of robot i's grasp frame (eq. 2): rows (x, y, z, ω_z),
        world-aligned, columns ζ."""
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        rm.set_state(q, None)
        pin.computeJointJacobians(rm.model, rm.data, rm._q)
        J6 = pin.getFrameJacobian(rm.model, rm.data, rm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.asarray(J6[rm.task_cols])

    def grasp_drift(self, i: int, q_i: ArrayLike, zeta_i: ArrayLike) -> FloatArray:
        """``J̇_i ζ_i`` (4,): the grasp point's classical acceleration and ω̇_z at ζ̇ = 0 (eq. 2)."""
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        z = _as_array(zeta_i, (rm.n,), "zeta_i")
        rm.set_state(q, z)
        pin.forwardKinematics(rm.model, rm.data, rm._q, rm._v, np.zeros(rm.model.nv))
        acc = pin.getFrameClassicalAcceleration(
            rm.model, rm.data, rm.frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        return np.asarray(acc.vector[_TASK_ROWS])

    def grasp_pose(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Task pose ``(x, y, z, yaw)`` of robot i's grasp frame (world)."""
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        rm.set_state(q, None)
        pin.framesForwardKinematics(rm.model, rm.data, rm._q)
        oMf = rm.data.oMf[rm.frame_id]
        return np.array([*oMf.translation, _yaw(oMf.rotation)])

    def inverse_dynamics(
        self,
        i: int,
        q_i: ArrayLike,
        zeta_i: ArrayLike,
        dzeta_i: ArrayLike,
        f_i: ArrayLike,
    ) -> FloatArray:
        """Generalized forces ``u = M_r ζ̇ + b_r + J_iᵀ f_i`` dual to ζ: ``(F_v, M_ω, τ_1..n)``.

        Computed by Pinocchio's RNEA at ``(q, S ζ, S ζ̇)`` projected on S, plus ``J_iᵀ f_i``.
        """
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        z = _as_array(zeta_i, (rm.n,), "zeta_i")
        dz = _as_array(dzeta_i, (rm.n,), "dzeta_i")
        f = _as_array(f_i, (_K,), "f_i")
        rm.set_state(q, z)
        a = np.zeros(rm.model.nv)
        a[rm.idx] = dz
        tau = pin.rnea(rm.model, rm.data, rm._q, rm._v, a)
        return np.asarray(tau[rm.idx] + self.grasp_jacobian(i, q).T @ f)

    def actuator_torques(self, i: int, u: ArrayLike) -> FloatArray:
        """Actuator torques ``τ = (τ_R, τ_L, τ_1..n)`` with ``Bᵀ τ = u`` (DESIGN §3):
        ``τ_R,L = (r/2)(F_v ± M_ω/b)``."""
        rm = self._robot(i)
        uu = _as_array(u, (rm.n,), "u")
        tau = uu.copy()
        tau[0], tau[1] = rm.robot.platform.wheel_torques(float(uu[0]), float(uu[1]))
        return tau

    def _checked_torques(self, tau: Sequence[ArrayLike]) -> tuple[FloatArray, ...]:
        """The torques as arrays, checked for count, shape and finiteness (they arrive already
        saturated by the actuator stage, :class:`comanip.stages.Actuators`)."""
        if len(tau) != self.n_robots:
            raise DimensionError(
                f"tau must hold one torque vector per robot ({self.n_robots}), got {len(tau)}"
            )
        out = []
        for i, (ti, rm) in enumerate(zip(tau, self._models, strict=True)):
            t = np.asarray(ti, dtype=float)
            if t.shape != (rm.n,):
                raise DimensionError(f"tau[{i}] must have shape ({rm.n},), got {t.shape}")
            if not np.all(np.isfinite(t)):
                raise ConfigError(f"tau[{i}] must be finite, got {t.tolist()}")
            out.append(t)
        return tuple(out)

    # ------------------------------------------------------------------ state packing
    def _freeze(
        self,
        t: float,
        q: tuple[FloatArray, ...],
        zeta: tuple[FloatArray, ...],
        X_o: FloatArray,
        V_o: FloatArray,
        attached: tuple[bool, ...],
    ) -> PlantState:
        y = np.empty(self._size)
        for o, rm, qi, zi in zip(self._offsets, self._models, q, zeta, strict=True):
            y[o : o + rm.nq] = qi
            y[o + rm.nq : o + rm.nq + rm.n] = zi
        p = self._o_payload
        y[p : p + self._pose_len] = X_o
        y[p + self._pose_len :] = V_o
        return self._unpack(t, y, attached)

    def _unpack(self, t: float, y: FloatArray, attached: tuple[bool, ...]) -> PlantState:
        """A state whose arrays are read-only views of the fresh flat vector y."""
        y.setflags(write=False)
        qs = []
        zs = []
        for o, rm in zip(self._offsets, self._models, strict=True):
            qs.append(y[o : o + rm.nq])
            zs.append(y[o + rm.nq : o + rm.nq + rm.n])
        p = self._o_payload
        px = self._pose_len
        return PlantState(t, tuple(qs), tuple(zs), y[p : p + px], y[p + px :], attached)

    def _pack(self, state: PlantState) -> FloatArray:
        N = self.n_robots
        if len(state.q) != N or len(state.zeta) != N or len(state.attached) != N:
            raise DimensionError(
                f"state must hold {N} robots (q, zeta, attached), got "
                f"{len(state.q)}, {len(state.zeta)}, {len(state.attached)}"
            )
        y = np.empty(self._size)
        for i, (o, rm) in enumerate(zip(self._offsets, self._models, strict=True)):
            qi, zi = state.q[i], state.zeta[i]
            if np.shape(qi) != (rm.nq,) or np.shape(zi) != (rm.n,):
                raise DimensionError(
                    f"state.q[{i}] / state.zeta[{i}] must have shapes ({rm.nq},) / ({rm.n},), "
                    f"got {np.shape(qi)} / {np.shape(zi)}"
                )
            y[o : o + rm.nq] = qi
            y[o + rm.nq : o + rm.nq + rm.n] = zi
        p = self._o_payload
        px, pv = self._pose_len, self._vel_len
        if np.shape(state.X_o) != (px,) or np.shape(state.V_o) != (pv,):
            raise DimensionError(
                f"state.X_o and state.V_o must have shapes ({px},) and ({pv},), got "
                f"{np.shape(state.X_o)}, {np.shape(state.V_o)}"
            )
        y[p : p + px] = state.X_o
        y[p + px :] = state.V_o
        return y

    def _inputs(self, tau: Sequence[ArrayLike]) -> FloatArray:
        """Generalized forces u_i = Bᵀ τ_i, stacked (N, n_max), zero-padded."""
        U = np.zeros((self.n_robots, self._nmax))
        for i, (rm, t) in enumerate(zip(self._models, self._checked_torques(tau), strict=True)):
            U[i, : rm.n] = rm.Bt @ t
        return U

    # ------------------------------------------------------------------ object geometry
    def _object_geometry(
        self, X: FloatArray, V: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lever arms r_i (N, 3), grasp poses (N, 4), object-side grasp velocities W_iᵀ V_o
        (N, 4), 4-DoF (the inline, vectorised form of payload.grasp_map_blocks/grasp_poses)."""
        c, s = np.cos(X[3]), np.sin(X[3])
        P = self._p_grasp
        r = np.empty_like(P)
        r[:, 0] = c * P[:, 0] - s * P[:, 1]
        r[:, 1] = s * P[:, 0] + c * P[:, 1]
        r[:, 2] = P[:, 2]
        poses = np.empty((self.n_robots, _K))
        poses[:, :3] = X[:3] + r
        poses[:, 3] = X[3] + self._yaw_grasp
        vel = np.empty((self.n_robots, _K))
        vel[:, :3] = V[:3]
        vel[:, 0] -= V[3] * r[:, 1]
        vel[:, 1] += V[3] * r[:, 0]
        vel[:, 3] = V[3]
        return r, poses, vel

    # ------------------------------------------------------------------ dynamics
    def _solve(
        self, t: float, y: FloatArray, U: FloatArray, attached: tuple[bool, ...]
    ) -> tuple[FloatArray, FloatArray]:
        """State derivative dy and grasp wrenches F (N, 4) at the flat state y (the KKT solve).

        One Pinocchio pass per robot fills the stacked buffers; everything else is array code
        over all robots at once (the cost per step matters: 4 calls per RK4 step).
        """
        N = self.n_robots
        K = _K
        for o, rm in zip(self._offsets, self._models, strict=True):
            rm.evaluate(y, o)
        p = self._o_payload
        X = y[p : p + K]
        V = y[p + K :]
        beta = float(X[3])
        wz = float(V[3])
        y_ext = self._y_ext
        y_ext[:-1] = y
        Z = y_ext[self._z_idx]  # (N, n_max) reduced velocities, zero-padded
        dy = np.empty(self._size)
        # Configuration kinematics: ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, q̇_arm.
        th = y[self._th_idx]
        dy[self._x_idx] = Z[:, 0] * np.cos(th)
        dy[self._y_idx] = Z[:, 0] * np.sin(th)
        dy[self._qrest_dst] = y[self._qrest_src]
        # Unconstrained solves with M_r for [J_iᵀ | h_i], h_i = Bᵀτ_i − b_r,i (eq. 1).
        Rst = self._Rst
        Rst[:, :, :K] = self._Jst.transpose(0, 2, 1)
        Rst[:, :, K] = U - self._bst
        Xs = np.empty_like(Rst)
        for i in range(N):
            _, Xs[i], info = lapack.dposv(self._Mst[i], Rst[i])
            if info != 0:
                raise SingularityError(
                    f"robot {i}'s reduced mass matrix is not positive definite at t = {t:.6g} s",
                    time=t,
                )
        dz = Xs[:, :, K].copy()
        F = np.zeros((N, K))
        minv = self._M_o_inv
        all_attached, a = self._attached_index(attached)
        na = N if all_attached else len(a)
        if na:
            alpha2 = 2.0 * self.baumgarte[0]
            beta_sq = self.baumgarte[1] ** 2
            c = math.cos(beta)
            s = math.sin(beta)
            # T = rows (r_x, r_y, r_z, grasp yaw offset): lever arms r_i = R_z(β) p_i.
            Rb = self._Rb
            Rb[0, 0] = c
            Rb[0, 1] = s
            Rb[1, 0] = -s
            Rb[1, 1] = c
            T = self._P4 @ Rb
            rx = T[:, 0]
            ry = T[:, 1]
            # Pose error e (robot grasp frame minus object grasp pose, yaw wrapped).
            e = self._pst - T
            e -= X
            e[:, 3] = (e[:, 3] + math.pi) % (2.0 * math.pi) - math.pi
            # γ_i of eq. (4): −J̇ζ + (d/dt W_iᵀ)V_o − 2α ė − β² e with ė = Jζ − W_iᵀV_o,
            # W_iᵀV_o = V_o + ω_z (−r_y, r_x, 0, 0) and (d/dt W_iᵀ)V_o = −ω_z² (r_x, r_y, 0, 0):
            # the terms in r are T @ Mx.
            Mx = self._Mx
            Mx[0, 0] = Mx[1, 1] = -wz * wz
            Mx[0, 1] = alpha2 * wz
            Mx[1, 0] = -alpha2 * wz
            Jz = (self._Jst @ Z[:, :, None])[:, :, 0]
            Jz -= V
            gamma = T @ Mx
            gamma -= self._ast
            gamma -= alpha2 * Jz
            gamma -= beta_sq * e
            if all_attached:
                J_a, X_a, g_a, rx_a, ry_a = self._Jst, Xs, gamma, rx, ry
            else:
                J_a, X_a, g_a, rx_a, ry_a = self._Jst[a], Xs[a], gamma[a], rx[a], ry[a]
            kk = K * na
            ar = np.arange(na)
            # G = blockdiag(J_i M_r,i⁻¹ J_iᵀ) + Wᵀ M_o⁻¹ W, rhs = A H⁻¹ h − γ.
            G = np.zeros((kk, kk))
            G.reshape(na, K, na, K)[ar, :, ar, :] = J_a @ X_a[:, :, :K]
            W = self._W_template[:, :kk].copy()
            W[3, 0:kk:K] = -ry_a
            W[3, 1:kk:K] = rx_a
            WtM = W.T * minv
            G += WtM @ W
            rhs = ((J_a @ X_a[:, :, K : K + 1])[:, :, 0] - g_a).ravel()
            rhs += WtM @ self._b_o
            f = self._solve_constraint(G, rhs, t)
            fa = f.reshape(na, K)
            corr = (X_a[:, :, :K] @ fa[:, :, None])[:, :, 0]
            if all_attached:
                dz -= corr
                F[...] = fa
            else:
                dz[a] -= corr
                F[a] = fa
            dy[p + K :] = (W @ f - self._b_o) * minv
        else:
            dy[p + K :] = -self._b_o * minv
        dy[self._z_dst] = dz[self._z_rows, self._z_cols]
        dy[p : p + K] = V
        if not np.isfinite(dy).all():
            raise SingularityError(
                f"the constrained dynamics gave non-finite accelerations at t = {t:.6g} s", time=t
            )
        return dy, F

    def _solve_constraint(self, G: FloatArray, rhs: FloatArray, t: float) -> FloatArray:
        """Solve G f = rhs (G = A H⁻¹ Aᵀ) by Jacobi-scaled Cholesky, checking its condition."""
        d = G.diagonal()
        if not d.min() > 0.0:
            raise SingularityError(
                f"closed-chain constraint matrix is degenerate at t = {t:.6g} s "
                f"(diagonal {d.tolist()})",
                time=t,
            )
        sc = 1.0 / np.sqrt(d)
        Gs = G * sc[:, None] * sc
        cf, info = lapack.dpotrf(Gs)
        rcond = 0.0
        if info == 0:
            rcond, info = lapack.dpocon(cf, float(np.abs(Gs).sum(axis=0).max()))
        if info != 0 or not rcond >= self.singularity_tolerance:
            raise SingularityError(
                f"closed-chain singularity at t = {t:.6g} s: reciprocal condition number of the "
                f"scaled constraint matrix {rcond:.3g} < singularity_tolerance "
                f"{self.singularity_tolerance:g} (grasp constraints not independent, e.g. arms "
                "at q2 = ±π/2 together)",
                time=t,
            )
        x, _ = lapack.dpotrs(cf, rhs * sc)
        return np.asarray(x * sc)

    def forward_dynamics(self, state: PlantState, tau: Sequence[ArrayLike]) -> PlantAccelerations:
        """Solve the KKT system (module docstring) at ``state`` with actuator torques ``tau``
        (applied as given: saturation is the actuator stage's, :class:`comanip.stages.Actuators`).

        Raises
        ------
        SingularityError
            At a closed-chain singularity (``.time`` is ``state.t``).
        """
        y = self._pack(state)
        dy, F = self._solve(state.t, y, self._inputs(tau), state.attached)
        dz = tuple(
            dy[o + rm.nq : o + rm.nq + rm.n].copy()
            for o, rm in zip(self._offsets, self._models, strict=True)
        )
        p = self._o_payload
        return PlantAccelerations(dz, dy[p + _K :].copy(), F)

    def grasp_wrenches(self, state: PlantState, tau: Sequence[ArrayLike]) -> FloatArray:
        """The grasp wrenches (N, 4) at ``state`` under ``tau``: what each robot applies to the
        object (:meth:`forward_dynamics`)."""
        return self.forward_dynamics(state, tau).grasp_wrenches

    @property
    def payload_inertia(self) -> RigidBodyInertia:
        """The object's true inertia."""
        return self.payload.inertia

    def step(
        self,
        state: PlantState,
        tau: Sequence[ArrayLike],
        dt: float,
        method: str = "rk4",
    ) -> PlantState:
        """Advance by ``dt`` with the torques held constant over the step.

        Parameters
        ----------
        method : {"rk4", "semi_implicit_euler"}
            Classic fixed-step Runge–Kutta 4, or symplectic Euler (velocities first, then the
            configuration with the new velocities).

        Raises
        ------
        SingularityError
            From any stage (``.time`` is the stage time).
        """
        return self.step_with_wrenches(state, tau, dt, method)[0]

    def step_with_wrenches(
        self,
        state: PlantState,
        tau: Sequence[ArrayLike],
        dt: float,
        method: str = "rk4",
    ) -> tuple[PlantState, FloatArray]:
        """:meth:`step`, also returning the grasp wrenches at the START of the step, shape (N, k).

        They are the first stage's multipliers, equal to
        ``forward_dynamics(state, tau).grasp_wrenches``, at no extra cost (a runner that records
        the grasp wrenches would otherwise solve the KKT system once more per step).
        """
        if not (np.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"dt must be > 0 and finite, got {dt}")
        if method not in _METHODS:
            raise ConfigError(f"method must be one of {_METHODS}, got {method!r}")
        y = self._pack(state)
        u = self._inputs(tau)
        att = state.attached
        t = state.t
        if method == "rk4":
            k1, F0 = self._solve(t, y, u, att)
            k2, _ = self._solve(t + 0.5 * dt, y + (0.5 * dt) * k1, u, att)
            k3, _ = self._solve(t + 0.5 * dt, y + (0.5 * dt) * k2, u, att)
            k4, _ = self._solve(t + dt, y + dt * k3, u, att)
            y_new = y + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        else:
            k1, F0 = self._solve(t, y, u, att)
            y_new = y.copy()
            for o, rm in zip(self._offsets, self._models, strict=True):
                zs = slice(o + rm.nq, o + rm.nq + rm.n)
                y_new[zs] += dt * k1[zs]
                z = y_new[zs]
                th = y[o + 2]
                y_new[o] += dt * z[0] * np.cos(th)
                y_new[o + 1] += dt * z[0] * np.sin(th)
                y_new[o + 2 : o + rm.nq] += dt * z[1:]
            p = self._o_payload
            y_new[p + _K :] += dt * k1[p + _K :]
            y_new[p : p + _K] += dt * y_new[p + _K :]
        return self._unpack(t + dt, y_new, att), F0

    # ------------------------------------------------------------------ energy and power
    def energy(self, state: PlantState) -> Energy:
        """Kinetic ``½Σζᵀ M_r ζ + ½V_oᵀ M_o V_o`` and potential energy (Pinocchio's plus
        ``m g z`` of the object) of the whole system."""
        y = self._pack(state)
        kin = 0.0
        pot = 0.0
        for o, rm in zip(self._offsets, self._models, strict=True):
            rm.set_state(y[o : o + rm.nq], y[o + rm.nq : o + rm.nq + rm.n])
            kin += float(pin.computeKineticEnergy(rm.model, rm.data, rm._q, rm._v))
            pot += float(pin.computePotentialEnergy(rm.model, rm.data, rm._q))
        V = np.asarray(state.V_o, dtype=float)
        kin += 0.5 * float(np.sum(self._M_o * V * V))
        pot += self.payload.inertia.mass * self.gravity * float(state.X_o[2])
        return Energy(kin, pot)

    def actuator_power(self, state: PlantState, tau: Sequence[ArrayLike]) -> float:
        """Power ``Σ_i ζ_iᵀ Bᵀ τ_i`` of the actuators at torques ``tau``, W."""
        U = self._inputs(tau)
        return float(sum(float(np.dot(z, U[i, : len(z)])) for i, z in enumerate(state.zeta)))

    # ------------------------------------------------------------------ constraint reports
    def grasp_residual(self, state: PlantState) -> FloatArray:
        """(N, 4): robot grasp-frame pose minus the object's grasp pose (yaw wrapped to [−π, π));
        zero rows for released grasps."""
        X = np.asarray(state.X_o, dtype=float)
        _, poses, _ = self._object_geometry(X, np.zeros(_K))
        res = np.zeros((self.n_robots, _K))
        for i in range(self.n_robots):
            if state.attached[i]:
                res[i] = self.grasp_pose(i, state.q[i]) - poses[i]
                res[i, 3] = float(wrap_angle(res[i, 3]))
        return res

    def grasp_velocity_error(self, state: PlantState) -> FloatArray:
        """(N, 4): ``J_i ζ_i − W_iᵀ V_o`` per attached grasp (zero rows for released ones)."""
        X = np.asarray(state.X_o, dtype=float)
        V = np.asarray(state.V_o, dtype=float)
        _, _, vel_o = self._object_geometry(X, V)
        err = np.zeros((self.n_robots, _K))
        for i in range(self.n_robots):
            if state.attached[i]:
                err[i] = self.grasp_jacobian(i, state.q[i]) @ state.zeta[i] - vel_o[i]
        return err

    def lateral_velocities(self, state: PlantState) -> FloatArray:
        """(N,) lateral velocity of each platform frame's origin, read from Pinocchio's joint
        velocity (exactly zero by construction of S)."""
        out = np.empty(self.n_robots)
        for i, rm in enumerate(self._models):
            rm.set_state(np.asarray(state.q[i], float), np.asarray(state.zeta[i], float))
            pin.forwardKinematics(rm.model, rm.data, rm._q, rm._v)
            out[i] = rm.data.v[1].linear[1]
        return out

    # ------------------------------------------------------------------ grasp events
    def release(self, state: PlantState, i: int) -> PlantState:
        """The same state with grasp i released (its constraint rows leave the KKT system)."""
        self._robot(i)
        att = list(state.attached)
        att[int(i)] = False
        return replace(state, attached=tuple(att))

    def attach(self, state: PlantState, i: int, tolerance: float = 5e-3) -> PlantState:
        """Attach grasp i as a plastic impact.

        The velocities are projected, in the kinetic-energy metric, onto the constraint of every
        attached grasp (including i); the remaining pose error is removed by the Baumgarte terms.

        Raises
        ------
        ConfigError
            If robot i's grasp frame is farther than ``tolerance`` (m for the position, rad for
            the yaw) from the object's grasp i.
        """
        self._robot(i)
        att = list(state.attached)
        att[int(i)] = True
        new = replace(state, attached=tuple(att))
        res = self.grasp_residual(new)[int(i)]
        err = max(float(np.linalg.norm(res[:3])), abs(float(res[3])))
        if not err <= tolerance:
            raise ConfigError(
                f"attach: robot {self.robots[int(i)].name!r}'s grasp frame is {err:.3g} "
                f"(m or rad) from grasp {i}; allowed tolerance {tolerance:g}"
            )
        return self.project_velocities(new)

    def project_velocities(self, state: PlantState) -> PlantState:
        """Velocities projected onto the attached grasps' velocity constraints in the
        kinetic-energy metric H: ``vel⁺ = vel − H⁻¹Aᵀ (A H⁻¹ Aᵀ)⁻¹ A vel`` (a plastic impact;
        it never raises the kinetic energy)."""
        y = self._pack(state)
        att = [i for i in range(self.n_robots) if state.attached[i]]
        if not att:
            return self._unpack(state.t, y, state.attached)
        p = self._o_payload
        X, V = y[p : p + _K], y[p + _K :]
        r, _, vel_o = self._object_geometry(X, V)
        kk = _K * len(att)
        G = np.zeros((kk, kk))
        W = np.zeros((_K, kk))
        err = np.empty(kk)
        MJ: list[FloatArray] = []
        for n, i in enumerate(att):
            rm, o = self._models[i], self._offsets[i]
            q, z = y[o : o + rm.nq], y[o + rm.nq : o + rm.nq + rm.n]
            M_r, _, J, *_ = rm.terms(q, z)
            MiJt = np.asarray(np.linalg.solve(M_r, J.T), dtype=np.float64)
            sl = slice(_K * n, _K * n + _K)
            G[sl, sl] = J @ MiJt
            err[sl] = J @ z - vel_o[i]
            MJ.append(MiJt)
            c = _K * n
            W[0, c] = W[1, c + 1] = W[2, c + 2] = W[3, c + 3] = 1.0
            W[3, c] = -r[i, 1]
            W[3, c + 1] = r[i, 0]
        minv = 1.0 / self._M_o
        G += (W.T * minv) @ W
        lam = self._solve_constraint(G, err, state.t)
        for n, i in enumerate(att):
            rm, o = self._models[i], self._offsets[i]
            y[o + rm.nq : o + rm.nq + rm.n] -= MJ[n] @ lam[_K * n : _K * n + _K]
        # Object row of A is −W_iᵀ, so H⁻¹Aᵀλ on the object is −M_o⁻¹ W λ.
        y[p + _K :] += minv * (W @ lam)
        return self._unpack(state.t, y, state.attached)

    # ------------------------------------------------------------------ measurement
    def measure(self, state: PlantState, tau: Sequence[ArrayLike] | None = None) -> Measurement:
        """What a controller may measure; grasp wrenches are filled when ``tau`` is given."""
        wrenches = None if tau is None else self.forward_dynamics(state, tau).grasp_wrenches
        return Measurement(
            t=state.t,
            q=tuple(np.array(qi, dtype=float) for qi in state.q),
            zeta=tuple(np.array(zi, dtype=float) for zi in state.zeta),
            X_o=np.array(state.X_o, dtype=float),
            V_o=np.array(state.V_o, dtype=float),
            grasp_wrenches=wrenches,
        )


# ---------------------------------------------------------------------- the 6-DoF payload
def _so3_exp(sigma: FloatArray) -> FloatArray:
    """``exp(S(σ))``: the rotation by |σ| about σ/|σ| (Rodrigues, series below 1e-4 rad)."""
    th2 = float(sigma @ sigma)
    S = _skew3(sigma)
    if th2 < 1e-8:
        a = 1.0 - th2 / 6.0 + th2 * th2 / 120.0
        b = 0.5 - th2 / 24.0 + th2 * th2 / 720.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    return np.asarray(np.eye(3) + a * S + b * (S @ S))


def _so3_log(R: FloatArray) -> FloatArray:
    """Rotation vector φ with ``exp(S(φ)) = R`` (|φ| ≤ π), accurate near the identity."""
    cos_th = min(1.0, max(-1.0, 0.5 * (float(np.trace(R)) - 1.0)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin_th = 0.5 * float(np.linalg.norm(w))
    th = math.atan2(sin_th, cos_th)
    if th < 1e-6:
        return np.asarray(0.5 * (1.0 + th * th / 6.0) * w)
    if th < math.pi - 1e-6:
        return np.asarray(0.5 * th / sin_th * w)
    # Near π: the axis from the symmetric part R + Rᵀ = 2 (cos θ I + (1 − cos θ) a aᵀ).
    B = 0.5 * (R + R.T) - cos_th * np.eye(3)
    k = int(np.argmax(B.diagonal()))
    a = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
    a /= float(np.linalg.norm(a))
    if float(a @ w) < 0.0:
        a = -a
    return np.asarray(th * a)


def _so3_dexp_inv(sigma: FloatArray) -> FloatArray:
    """Inverse of the left Jacobian of exp on SO(3): ``σ̇ = J_l(σ)⁻¹ ω`` for
    ``R(t) = exp(S(σ(t))) R_0`` with world (spatial) angular velocity ω (``Ṙ = S(ω) R``)::

        J_l(σ)⁻¹ = I − ½ S(σ) + c(θ) S(σ)²,   c = (1 − (θ/2) cot(θ/2)) / θ²,   θ = |σ|
    """
    th2 = float(sigma @ sigma)
    S = _skew3(sigma)
    if th2 < 1e-6:
        c = 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0
    else:
        th = math.sqrt(th2)
        c = (1.0 - 0.5 * th / math.tan(0.5 * th)) / th2
    return np.asarray(np.eye(3) - 0.5 * S + c * (S @ S))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a × b`` for 3-vectors (b may be stacked, shape (n, 3)); np.cross costs ~20× more."""
    out = np.empty(np.shape(b))
    out[..., 0] = a[1] * b[..., 2] - a[2] * b[..., 1]
    out[..., 1] = a[2] * b[..., 0] - a[0] * b[..., 2]
    out[..., 2] = a[0] * b[..., 1] - a[1] * b[..., 0]
    return out


def _skew3(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class SixDofPlant(Plant):
    r"""The plant with a free 6-DoF object held by rigid grasps (``payload.task_dim == 6``,
    DESIGN §10); ``Plant(robots, payload)`` builds it for such a payload.

    Object state: ``X_o = (p, R_WO row by row)`` (12 numbers; p the mass centre, the origin of
    O) and the world-aligned twist ``V_o = (v, ω)`` (v = ṗ, ω the world angular velocity,
    ``Ṙ = S(ω) R``). Newton–Euler at the mass centre, world-aligned::

        M_o(R) dV_o + b_o = Σ_i W_i f_i,   M_o = blockdiag(m I, R I_c Rᵀ),
        b_o = (−m g_W, ω × (R I_c Rᵀ) ω),   W_i = [[I, 0], [S(r_i), I]],  r_i = R p_i     (5)

    Robots: the full 6-row ``LOCAL_WORLD_ALIGNED`` frame Jacobian of the grasp frame,
    ``J_i = J_frame S`` (6 × n_dof). A weld per attached grasp: the robot's grasp frame
    ``(p_E, R_E)`` equals the object's grasp frame ``(p + R p_i, R R_G,i)`` (6 rows). Pose error
    ``e_i = (p_E − p_G, log(R_E R_Gᵀ))`` (world-aligned rotation vector, robot minus object as
    in the 4-DoF plant), rate ``ė_i = J_i ζ_i − W_iᵀ V_o``; Baumgarte
    ``ë + 2α ė + β² e = 0`` with the same gains, so eq. (4) becomes::

        γ_i = −J̇_i ζ_i + (ω × (ω × r_i), 0) − 2α ė_i − β² e_i                               (6)

    (``d/dt log(R_E R_Gᵀ)`` equals the angular part of ė to first order in e; the linearised
    error dynamics are the critically damped ones). The KKT system and its range-space solve
    are those of the 4-DoF plant with k = 6 (the object block M_o is full, not diagonal).

    Integration on the group (:meth:`step`): the configuration is R^{robots} × R³ × SO(3); the
    rotation is advanced by Runge–Kutta–Munthe-Kaas (RKMK) with classical RK4 in the chart
    ``R = exp(S(σ)) R_n`` centred at the step's start, ``σ̇ = J_l(σ)⁻¹ ω`` (exact inverse left
    Jacobian), then ``R_{n+1} = exp(S(σ_{n+1})) R_n``. In the chart the system is a smooth ODE
    integrated by plain RK4, so the method is 4th order; R stays on SO(3) to rounding (no
    renormalisation). ``semi_implicit_euler`` uses ``R_{n+1} = exp(S(dt ω_{n+1})) R_n``.
    """

    def __init__(
        self,
        robots: Sequence[MobileManipulator],
        payload: Payload,
        *,
        gravity: float = 9.81,
        baumgarte: tuple[float, float] = DEFAULT_BAUMGARTE,
        singularity_tolerance: float = DEFAULT_SINGULARITY_TOLERANCE,
    ) -> None:
        if payload.task_dim != 6:
            raise ModelError(f"payload.task_dim = {payload.task_dim}: SixDofPlant needs task_dim 6")
        self._common_init(robots, payload, gravity, baumgarte, singularity_tolerance)
        self._models = tuple(_RobotModel(r, self.gravity, task_dim=6) for r in self.robots)
        self._bufs = []
        for rm in self._models:
            n = rm.n
            buf = (np.zeros((n, n)), np.zeros(n), np.zeros((6, n)), np.zeros(6), np.zeros(12))
            rm.bind(*buf)
            self._bufs.append(buf)
        self._nmax = max(rm.n for rm in self._models)
        inertia = payload.inertia
        self._mass = float(inertia.mass)
        self._I_c = np.array(inertia.inertia, dtype=float)
        self._I_c_inv = np.linalg.inv(self._I_c)
        self._p_grasp = np.array([g.position for g in payload.grasps])
        self._R_grasp = np.array([g.rotation for g in payload.grasps])
        offsets = []
        o = 0
        for rm in self._models:
            offsets.append(o)
            o += rm.nq + rm.n
        self._offsets = tuple(offsets)
        self._o_payload = o
        self._size = o + 18
        self._rot = slice(o + 3, o + 12)
        self._omega = slice(o + 15, o + 18)
        self._att_cache = {}
        self._alloc_kernel_buffers()

    def _alloc_kernel_buffers(self) -> None:
        """Stacked buffers of the compiled evaluation (:mod:`comanip.plant_sixdof_kernels`):
        Pinocchio's full per-robot terms (padded to the largest nv) and the kernels' work
        arrays, allocated once."""
        N = self.n_robots
        nv_max = max(rm.model.nv for rm in self._models)
        nmax = self._nmax
        self._Mf = np.zeros((N, nv_max, nv_max))
        self._bf = np.zeros((N, nv_max))
        self._Jf = np.zeros((N, 6, nv_max))
        self._af = np.zeros((N, 6))
        self._posef = np.zeros((N, 12))
        self._posef_res = np.zeros((N, 12))  # grasp_residual's poses (not the dynamics')
        self._full_views = tuple(
            (
                self._Mf[i, : rm.model.nv, : rm.model.nv],
                self._bf[i, : rm.model.nv],
                self._Jf[i, :, : rm.model.nv],
                self._af[i],
                self._posef[i],
            )
            for i, rm in enumerate(self._models)
        )
        self._k_off = np.array(self._offsets, dtype=np.int64)
        self._k_nq = np.array([rm.nq for rm in self._models], dtype=np.int64)
        self._k_n = np.array([rm.n for rm in self._models], dtype=np.int64)
        self._Jr = np.zeros((N, 6, nmax))
        self._Xk = np.zeros((N, nmax, 7))
        self._info = np.zeros(1, dtype=np.int64)
        self._r_k = np.zeros((N, 3))
        self._Rg_k = np.zeros((N, 3, 3))
        self._vel_k = np.zeros((N, 6))
        self._Minv_k = np.zeros((6, 6))
        self._bo_k = np.zeros(6)
        self._kernels: Any = None  # comanip.plant_sixdof_kernels, imported on first use

    def _kernel_module(self) -> Any:
        """:mod:`comanip.plant_sixdof_kernels`, imported on first use (it imports numba, which a
        plant that is only built, e.g. by ``comanip validate``, need not pay for)."""
        if self._kernels is None:
            import comanip.plant_sixdof_kernels

            self._kernels = comanip.plant_sixdof_kernels
        return self._kernels

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_kernels"] = None  # a module does not pickle; re-imported on first use
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        # copy and pickle keep whole arrays, not views into them: rebuild the stacked buffers
        self._alloc_kernel_buffers()

    # ------------------------------------------------------------------ construction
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
    ) -> PlantState:
        """A validated state (:meth:`Plant.initial_state`); ``X_o`` is ``(p, R row by row)``
        (12,) with R a rotation matrix (to 1e-9), ``V_o`` the world-aligned twist (6,).

        Raises
        ------
        DimensionError, ConfigError
            On a wrong shape, a non-finite value, an R that is not a rotation, or an attached
            grasp farther than ``tolerance`` (m for the position, rad for the rotation angle).
        """
        N = self.n_robots
        if len(q) != N:
            raise DimensionError(f"q must hold one configuration per robot ({N}), got {len(q)}")
        qs = tuple(
            _as_array(qi, (rm.nq,), f"q[{i}]")
            for i, (qi, rm) in enumerate(zip(q, self._models, strict=True))
        )
        if zeta is None:
            zs = tuple(np.zeros(rm.n) for rm in self._models)
        else:
            if len(zeta) != N:
                raise DimensionError(f"zeta must hold one vector per robot ({N}), got {len(zeta)}")
            zs = tuple(
                _as_array(zi, (rm.n,), f"zeta[{i}]")
                for i, (zi, rm) in enumerate(zip(zeta, self._models, strict=True))
            )
        X = _as_array(X_o, (12,), "X_o")
        R = X[3:].reshape(3, 3)
        orth = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if not (orth <= 1e-9 and np.linalg.det(R) > 0.0):
            raise ConfigError(
                "X_o[3:] must be a rotation matrix row by row (RᵀR = I to 1e-9, det R = +1), "
                f"got max|RᵀR − I| = {orth:.3g}, det = {float(np.linalg.det(R)):.6g}"
            )
        V = np.zeros(6) if V_o is None else _as_array(V_o, (6,), "V_o")
        if attached is None:
            att = (True,) * N
        else:
            att = tuple(bool(a) for a in attached)
            if len(att) != N:
                raise DimensionError(f"attached must hold one flag per robot ({N}), got {len(att)}")
        if not np.isfinite(t):
            raise ConfigError(f"t must be finite, got {t}")
        state = self._freeze(float(t), qs, zs, X, V, att)
        if tolerance is not None:
            res = self.grasp_residual(state)
            for i in range(N):
                err = max(float(np.linalg.norm(res[i, :3])), float(np.linalg.norm(res[i, 3:])))
                if att[i] and err > tolerance:
                    raise ConfigError(
                        f"initial_state: grasp {i} is attached but robot {self.robots[i].name!r}"
                        f"'s grasp frame is {err:.3g} (m or rad) from it; allowed tolerance "
                        f"{tolerance:g} (assemble the robots on the object first)"
                    )
        return state

    # ------------------------------------------------------------------ per-robot truth
    def grasp_jacobian(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Grasp-frame Jacobian J_i (6, n_dof): world-aligned (v; ω) of the grasp frame per ζ."""
        return super().grasp_jacobian(i, q_i)

    def grasp_drift(self, i: int, q_i: ArrayLike, zeta_i: ArrayLike) -> FloatArray:
        """``J̇_i ζ_i`` (6,): the grasp frame's classical acceleration and ω̇ at ζ̇ = 0."""
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        z = _as_array(zeta_i, (rm.n,), "zeta_i")
        rm.set_state(q, z)
        pin.forwardKinematics(rm.model, rm.data, rm._q, rm._v, np.zeros(rm.model.nv))
        acc = pin.getFrameClassicalAcceleration(
            rm.model, rm.data, rm.frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        return np.array(acc.vector)

    def grasp_pose(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Pose ``(x, y, z, R_WE row by row)`` (12,) of robot i's grasp frame (world)."""
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        rm.set_state(q, None)
        pin.framesForwardKinematics(rm.model, rm.data, rm._q)
        oMf = rm.data.oMf[rm.frame_id]
        return np.concatenate((oMf.translation, oMf.rotation.ravel()))

    def inverse_dynamics(
        self,
        i: int,
        q_i: ArrayLike,
        zeta_i: ArrayLike,
        dzeta_i: ArrayLike,
        f_i: ArrayLike,
    ) -> FloatArray:
        """Generalized forces ``u = M_r ζ̇ + b_r + J_iᵀ f_i`` with the 6-D grasp wrench f_i
        (Pinocchio's RNEA, :meth:`Plant.inverse_dynamics`)."""
        rm = self._robot(i)
        q = _as_array(q_i, (rm.nq,), "q_i")
        z = _as_array(zeta_i, (rm.n,), "zeta_i")
        dz = _as_array(dzeta_i, (rm.n,), "dzeta_i")
        f = _as_array(f_i, (6,), "f_i")
        rm.set_state(q, z)
        a = np.zeros(rm.model.nv)
        a[rm.idx] = dz
        tau = pin.rnea(rm.model, rm.data, rm._q, rm._v, a)
        return np.asarray(tau[rm.idx] + self.grasp_jacobian(i, q).T @ f)

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> Plant:
        """A new 6-DoF plant with the same robots and options and the object's inertia
        replaced (a payload change)."""
        payload = Payload(inertia, self.payload.grasps, 6)
        return SixDofPlant(
            self.robots,
            payload,
            gravity=self.gravity,
            baumgarte=self.baumgarte,
            singularity_tolerance=self.singularity_tolerance,
        )

    # ------------------------------------------------------------------ object
    def _object_terms(
        self, X: FloatArray, V: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Lever arms r_i (N, 3), grasp rotations R R_G,i (N, 3, 3), W_iᵀ V_o (N, 6), M_o⁻¹ and
        b_o of eq. (5) at pose X and twist V."""
        R = X[3:].reshape(3, 3)
        r = self._p_grasp @ R.T
        Rg = np.einsum("ij,njk->nik", R, self._R_grasp)
        w = V[3:]
        vel = np.empty((self.n_robots, 6))
        vel[:, :3] = V[:3] + _cross(w, r)
        vel[:, 3:] = w
        M_inv = np.zeros((6, 6))
        M_inv[:3, :3] = np.eye(3) / self._mass
        M_inv[3:, 3:] = R @ self._I_c_inv @ R.T
        I_w = R @ self._I_c @ R.T
        b_o = np.zeros(6)
        b_o[2] = self._mass * self.gravity
        b_o[3:] = _cross(w, I_w @ w)
        return r, Rg, vel, M_inv, b_o

    @staticmethod
    def _grasp_map(r: FloatArray) -> FloatArray:
        """W = [W_1 … W_n] (6, 6n) for lever arms r (n, 3): ``W_i = [[I, 0], [S(r_i), I]]``."""
        n = r.shape[0]
        W = np.zeros((6, 6 * n))
        for k in range(n):
            c = 6 * k
            W[:, c : c + 6] = np.eye(6)
            W[3:, c : c + 3] = _skew3(r[k])
        return W

    # ------------------------------------------------------------------ dynamics
    def _solve(
        self, t: float, y: FloatArray, U: FloatArray, attached: tuple[bool, ...]
    ) -> tuple[FloatArray, FloatArray]:
        """State derivative dy and grasp wrenches F (N, 6) at the flat state y (eqs. 1, 5, 6).

        The rotation slot of dy holds ``Ṙ = S(ω) R`` (row by row); :meth:`step` advances the
        rotation on SO(3) instead of adding it. One Pinocchio pass per robot, then the compiled
        algebra of :mod:`comanip.plant_sixdof_kernels` (the same mathematics as
        :meth:`_solve_reference`, its oracle in the tests) around the unchanged Jacobi-scaled
        Cholesky of :meth:`Plant._solve_constraint`.
        """
        K = self._kernel_module()
        for o, rm, views in zip(self._offsets, self._models, self._full_views, strict=True):
            rm.evaluate_full(y, o, *views)
        dy = np.empty(self._size)
        Xs = self._Xk
        status = K.robot_solves(
            y, self._k_off, self._k_nq, self._k_n, self._Mf, self._bf, self._Jf, U, self._Jr,
            Xs, dy, self._info,
        )  # fmt: skip
        if status != K.OK:
            raise SingularityError(
                f"robot {int(self._info[0])}'s reduced mass matrix is not positive definite at "
                f"t = {t:.6g} s",
                time=t,
            )
        p = self._o_payload
        r, M_inv, b_o = self._r_k, self._Minv_k, self._bo_k
        K.object_terms(
            y[p : p + 12], y[p + 12 :], self._p_grasp, self._R_grasp, self._mass, self._I_c,
            self._I_c_inv, self.gravity, r, self._Rg_k, self._vel_k, M_inv, b_o,
        )  # fmt: skip
        _, a_idx = self._attached_index(attached)
        kk = 6 * len(a_idx)
        sc = np.empty(kk)
        if kk:
            G = np.empty((kk, kk))
            rhs = np.empty(kk)
            anorm = K.constraint_system(
                y, p, self._k_off, self._k_nq, self._k_n, self._Jr, self._af, self._posef, Xs,
                a_idx, r, self._Rg_k, self._vel_k, M_inv, b_o, 2.0 * self.baumgarte[0],
                self.baumgarte[1] ** 2, G, rhs, sc,
            )  # fmt: skip
            if anorm < 0.0:
                self._solve_constraint(G, rhs, t)  # raises, naming the diagonal
            x = self._solve_scaled(G, rhs, anorm, t)
        else:
            x = sc
        F = np.empty((self.n_robots, 6))
        finite = K.finish(
            y, p, self._k_off, self._k_nq, self._k_n, Xs, a_idx, x, sc, r, M_inv, b_o, dy, F
        )
        if not finite:
            raise SingularityError(
                f"the constrained dynamics gave non-finite accelerations at t = {t:.6g} s", time=t
            )
        return dy, F

    def _solve_scaled(
        self, Gs: FloatArray, rhs_s: FloatArray, anorm: float, t: float
    ) -> FloatArray:
        """The LAPACK part of :meth:`Plant._solve_constraint` on the already Jacobi-scaled
        system (``Gs = D G D``, ``rhs_s = D rhs``, ``anorm = ‖Gs‖₁``): Cholesky, the condition
        estimate against ``singularity_tolerance``, the solution of the scaled system."""
        cf, info = lapack.dpotrf(Gs)
        rcond = 0.0
        if info == 0:
            rcond, info = lapack.dpocon(cf, anorm)
        if info != 0 or not rcond >= self.singularity_tolerance:
            raise SingularityError(
                f"closed-chain singularity at t = {t:.6g} s: reciprocal condition number of the "
                f"scaled constraint matrix {rcond:.3g} < singularity_tolerance "
                f"{self.singularity_tolerance:g} (grasp constraints not independent)",
                time=t,
            )
        x, _ = lapack.dpotrs(cf, rhs_s)
        return np.asarray(x)

    def _solve_reference(
        self, t: float, y: FloatArray, U: FloatArray, attached: tuple[bool, ...]
    ) -> tuple[FloatArray, FloatArray]:
        """The readable form of :meth:`_solve` (numpy, robot by robot), kept as the oracle the
        tests compare the compiled evaluation with; the same results to rounding."""
        N = self.n_robots
        dy = np.empty(self._size)
        Xs: list[FloatArray] = []
        for i, (o, rm) in enumerate(zip(self._offsets, self._models, strict=True)):
            rm.evaluate(y, o)
            M, b, J, _, _ = self._bufs[i]
            n, nq = rm.n, rm.nq
            z = y[o + nq : o + nq + n]
            th = float(y[o + 2])
            dy[o] = z[0] * math.cos(th)
            dy[o + 1] = z[0] * math.sin(th)
            dy[o + 2 : o + nq] = z[1:]
            rhs = np.empty((n, 7))
            rhs[:, :6] = J.T
            rhs[:, 6] = U[i, :n] - b
            _, sol, info = lapack.dposv(M, rhs)
            if info != 0:
                raise SingularityError(
                    f"robot {i}'s reduced mass matrix is not positive definite at t = {t:.6g} s",
                    time=t,
                )
            Xs.append(sol)
        p = self._o_payload
        X = y[p : p + 12]
        V = y[p + 12 :]
        r, Rg, vel, M_inv, b_o = self._object_terms(X, V)
        F = np.zeros((N, 6))
        dz = [sol[:, 6].copy() for sol in Xs]
        _, a_idx = self._attached_index(attached)
        na = len(a_idx)
        if na:
            alpha2 = 2.0 * self.baumgarte[0]
            beta_sq = self.baumgarte[1] ** 2
            w = V[3:]
            kk = 6 * na
            G = np.zeros((kk, kk))
            rhs_f = np.empty(kk)
            for n_, i in enumerate(a_idx):
                o, rm = self._offsets[i], self._models[i]
                _, _, J, a, pose = self._bufs[i]
                z = y[o + rm.nq : o + rm.nq + rm.n]
                e = np.empty(6)
                e[:3] = pose[:3] - (X[:3] + r[i])
                e[3:] = _so3_log(pose[3:].reshape(3, 3) @ Rg[i].T)
                e_dot = J @ z - vel[i]
                gamma = -a - alpha2 * e_dot - beta_sq * e
                gamma[:3] += _cross(w, _cross(w, r[i]))
                sl = slice(6 * n_, 6 * n_ + 6)
                G[sl, sl] = J @ Xs[i][:, :6]
                rhs_f[sl] = J @ Xs[i][:, 6] - gamma
            W = self._grasp_map(r[a_idx])
            WtM = W.T @ M_inv
            G += WtM @ W
            rhs_f += WtM @ b_o
            f = self._solve_constraint(G, rhs_f, t)
            for n_, i in enumerate(a_idx):
                fi = f[6 * n_ : 6 * n_ + 6]
                dz[i] -= Xs[i][:, :6] @ fi
                F[i] = fi
            dV = M_inv @ (W @ f - b_o)
        else:
            dV = -(M_inv @ b_o)
        for o, rm, dzi in zip(self._offsets, self._models, dz, strict=True):
            dy[o + rm.nq : o + rm.nq + rm.n] = dzi
        dy[p : p + 3] = V[:3]
        dy[self._rot] = (_skew3(V[3:]) @ X[3:].reshape(3, 3)).ravel()
        dy[p + 12 :] = dV
        if not np.isfinite(dy).all():
            raise SingularityError(
                f"the constrained dynamics gave non-finite accelerations at t = {t:.6g} s", time=t
            )
        return dy, F

    def forward_dynamics(self, state: PlantState, tau: Sequence[ArrayLike]) -> PlantAccelerations:
        """Accelerations ζ̇_i, ``dV_o = (v̇, ω̇)`` (world-aligned) and grasp wrenches (N, 6)
        at ``state`` under ``tau`` (:meth:`Plant.forward_dynamics`)."""
        y = self._pack(state)
        dy, F = self._solve(state.t, y, self._inputs(tau), state.attached)
        dz = tuple(
            dy[o + rm.nq : o + rm.nq + rm.n].copy()
            for o, rm in zip(self._offsets, self._models, strict=True)
        )
        p = self._o_payload
        return PlantAccelerations(dz, dy[p + 12 :].copy(), F)

    def step_with_wrenches(
        self,
        state: PlantState,
        tau: Sequence[ArrayLike],
        dt: float,
        method: str = "rk4",
    ) -> tuple[PlantState, FloatArray]:
        """:meth:`Plant.step_with_wrenches` with the object's rotation advanced on SO(3) (RKMK
        RK4, class docstring)."""
        if not (np.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"dt must be > 0 and finite, got {dt}")
        if method not in _METHODS:
            raise ConfigError(f"method must be one of {_METHODS}, got {method!r}")
        y = self._pack(state)
        u = self._inputs(tau)
        att = state.attached
        t = state.t
        rot, om = self._rot, self._omega
        R0 = y[rot].reshape(3, 3).copy()

        def at(y_base: FloatArray, sigma: FloatArray) -> FloatArray:
            y_base[rot] = (_so3_exp(sigma) @ R0).ravel()
            return y_base

        if method == "rk4":
            # RKMK stages (class docstring) by the kernels of comanip.plant_sixdof_kernels;
            # _rk4_reference is the readable form they are tested against.
            K = self._kernel_module()
            p = self._o_payload
            h = 0.5 * dt
            S = np.empty((4, 3))  # chart velocities s1..s4
            sig = np.empty(3)
            ys = np.empty(self._size)
            k1, F0 = self._solve(t, y, u, att)
            S[0] = y[om]
            K.rk_stage(y, k1, S[0], h, p, R0, ys, sig)
            k2, _ = self._solve(t + h, ys, u, att)
            K.chart_velocity(sig, ys, p, S[1])
            K.rk_stage(y, k2, S[1], h, p, R0, ys, sig)
            k3, _ = self._solve(t + h, ys, u, att)
            K.chart_velocity(sig, ys, p, S[2])
            K.rk_stage(y, k3, S[2], dt, p, R0, ys, sig)
            k4, _ = self._solve(t + dt, ys, u, att)
            K.chart_velocity(sig, ys, p, S[3])
            y_new = np.empty(self._size)
            K.rk_combine(y, k1, k2, k3, k4, S, dt, p, R0, y_new)
        else:
            k1, F0 = self._solve(t, y, u, att)
            y_new = y.copy()
            for o, rm in zip(self._offsets, self._models, strict=True):
                zs = slice(o + rm.nq, o + rm.nq + rm.n)
                y_new[zs] += dt * k1[zs]
                z = y_new[zs]
                th = y[o + 2]
                y_new[o] += dt * z[0] * np.cos(th)
                y_new[o + 1] += dt * z[0] * np.sin(th)
                y_new[o + 2 : o + rm.nq] += dt * z[1:]
            p = self._o_payload
            y_new[p + 12 :] += dt * k1[p + 12 :]
            y_new[p : p + 3] += dt * y_new[p + 12 : p + 15]
            at(y_new, dt * y_new[om])
        return self._unpack(t + dt, y_new, att), F0

    def _rk4_reference(
        self, state: PlantState, tau: Sequence[ArrayLike], dt: float
    ) -> tuple[PlantState, FloatArray]:
        """The readable RKMK RK4 step with the readable evaluation (:meth:`_solve_reference`):
        the oracle the tests compare :meth:`step_with_wrenches` with."""
        y = self._pack(state)
        u = self._inputs(tau)
        att = state.attached
        t = state.t
        rot, om = self._rot, self._omega
        R0 = y[rot].reshape(3, 3).copy()

        def at(y_base: FloatArray, sigma: FloatArray) -> FloatArray:
            y_base[rot] = (_so3_exp(sigma) @ R0).ravel()
            return y_base

        solve = self._solve_reference
        h = 0.5 * dt
        k1, F0 = solve(t, y, u, att)
        s1 = y[om].copy()
        sig2 = h * s1
        y2 = at(y + h * k1, sig2)
        k2, _ = solve(t + h, y2, u, att)
        s2 = _so3_dexp_inv(sig2) @ y2[om]
        sig3 = h * s2
        y3 = at(y + h * k2, sig3)
        k3, _ = solve(t + h, y3, u, att)
        s3 = _so3_dexp_inv(sig3) @ y3[om]
        sig4 = dt * s3
        y4 = at(y + dt * k3, sig4)
        k4, _ = solve(t + dt, y4, u, att)
        s4 = _so3_dexp_inv(sig4) @ y4[om]
        y_new = y + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        at(y_new, (dt / 6.0) * (s1 + 2.0 * (s2 + s3) + s4))
        return self._unpack(t + dt, y_new, att), F0

    # ------------------------------------------------------------------ energy
    def energy(self, state: PlantState) -> Energy:
        """Kinetic ``½Σζᵀ M_r ζ + ½ m |v|² + ½ ωᵀ R I_c Rᵀ ω`` and potential energy
        (Pinocchio's plus ``m g z`` of the object)."""
        y = self._pack(state)
        kin = 0.0
        pot = 0.0
        for o, rm in zip(self._offsets, self._models, strict=True):
            rm.set_state(y[o : o + rm.nq], y[o + rm.nq : o + rm.nq + rm.n])
            kin += float(pin.computeKineticEnergy(rm.model, rm.data, rm._q, rm._v))
            pot += float(pin.computePotentialEnergy(rm.model, rm.data, rm._q))
        X = np.asarray(state.X_o, dtype=float)
        V = np.asarray(state.V_o, dtype=float)
        R = X[3:].reshape(3, 3)
        w = V[3:]
        kin += 0.5 * self._mass * float(V[:3] @ V[:3]) + 0.5 * float(w @ (R @ self._I_c @ R.T @ w))
        pot += self._mass * self.gravity * float(X[2])
        return Energy(kin, pot)

    # ------------------------------------------------------------------ constraint reports
    def grasp_residual(self, state: PlantState) -> FloatArray:
        """(N, 6): ``(p_E − p_G, log(R_E R_Gᵀ))`` per attached grasp (world-aligned rotation
        vector of the robot's grasp frame relative to the object's); zero rows when open.

        The run loop's guard calls this every step: one Pinocchio frame placement per robot,
        the rest by :func:`comanip.plant_sixdof_kernels.grasp_residual`
        (:meth:`_grasp_residual_reference` is the readable form)."""
        K = self._kernel_module()
        poses = self._posef_res
        for i, rm in enumerate(self._models):
            if state.attached[i]:
                rm.set_state(np.asarray(state.q[i], dtype=float), None)
                pin.framesForwardKinematics(rm.model, rm.data, rm._q)
                oMf = rm.data.oMf[rm.frame_id]
                poses[i, :3] = oMf.translation
                poses[i, 3:] = oMf.rotation.reshape(9)
        res = np.zeros((self.n_robots, 6))
        K.grasp_residual(
            np.asarray(state.X_o, dtype=float),
            self._p_grasp,
            self._R_grasp,
            poses,
            np.array(state.attached, dtype=np.bool_),
            res,
        )
        return res

    def _grasp_residual_reference(self, state: PlantState) -> FloatArray:
        """The readable :meth:`grasp_residual` (the oracle of the tests)."""
        X = np.asarray(state.X_o, dtype=float)
        r, Rg, _, _, _ = self._object_terms(X, np.zeros(6))
        res = np.zeros((self.n_robots, 6))
        for i in range(self.n_robots):
            if state.attached[i]:
                pose = self.grasp_pose(i, state.q[i])
                res[i, :3] = pose[:3] - (X[:3] + r[i])
                res[i, 3:] = _so3_log(pose[3:].reshape(3, 3) @ Rg[i].T)
        return res

    def grasp_velocity_error(self, state: PlantState) -> FloatArray:
        """(N, 6): ``J_i ζ_i − W_iᵀ V_o`` per attached grasp (zero rows for open ones)."""
        X = np.asarray(state.X_o, dtype=float)
        V = np.asarray(state.V_o, dtype=float)
        _, _, vel, _, _ = self._object_terms(X, V)
        err = np.zeros((self.n_robots, 6))
        for i in range(self.n_robots):
            if state.attached[i]:
                err[i] = self.grasp_jacobian(i, state.q[i]) @ state.zeta[i] - vel[i]
        return err

    # ------------------------------------------------------------------ grasp events
    def attach(self, state: PlantState, i: int, tolerance: float = 5e-3) -> PlantState:
        """Attach grasp i as a plastic impact (:meth:`Plant.attach`); the tolerance bounds the
        position error (m) and the rotation angle (rad) of the weld."""
        self._robot(i)
        att = list(state.attached)
        att[int(i)] = True
        new = replace(state, attached=tuple(att))
        res = self.grasp_residual(new)[int(i)]
        err = max(float(np.linalg.norm(res[:3])), float(np.linalg.norm(res[3:])))
        if not err <= tolerance:
            raise ConfigError(
                f"attach: robot {self.robots[int(i)].name!r}'s grasp frame is {err:.3g} "
                f"(m or rad) from grasp {i}; allowed tolerance {tolerance:g}"
            )
        return self.project_velocities(new)

    def project_velocities(self, state: PlantState) -> PlantState:
        """Velocities projected onto the attached welds in the kinetic-energy metric
        (:meth:`Plant.project_velocities`, 6 rows per grasp)."""
        y = self._pack(state)
        att = [i for i in range(self.n_robots) if state.attached[i]]
        if not att:
            return self._unpack(state.t, y, state.attached)
        p = self._o_payload
        X, V = y[p : p + 12], y[p + 12 :]
        r, _, vel, M_inv, _ = self._object_terms(X, V)
        kk = 6 * len(att)
        G = np.zeros((kk, kk))
        err = np.empty(kk)
        MJ: list[FloatArray] = []
        for n_, i in enumerate(att):
            rm, o = self._models[i], self._offsets[i]
            q, z = y[o : o + rm.nq], y[o + rm.nq : o + rm.nq + rm.n]
            M_r, _, J, *_ = rm.terms(q, z)
            MiJt = np.asarray(np.linalg.solve(M_r, J.T), dtype=np.float64)
            sl = slice(6 * n_, 6 * n_ + 6)
            G[sl, sl] = J @ MiJt
            err[sl] = J @ z - vel[i]
            MJ.append(MiJt)
        W = self._grasp_map(r[att])
        G += W.T @ M_inv @ W
        lam = self._solve_constraint(G, err, state.t)
        for n_, i in enumerate(att):
            rm, o = self._models[i], self._offsets[i]
            y[o + rm.nq : o + rm.nq + rm.n] -= MJ[n_] @ lam[6 * n_ : 6 * n_ + 6]
        y[p + 12 :] += M_inv @ (W @ lam)
        return self._unpack(state.t, y, state.attached)
