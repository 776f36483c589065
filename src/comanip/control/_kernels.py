r"""Compiled (numba) kernels of the controllers' step: one call per control period.

Every controller of the 4-DoF task (``paper``, ``zhu``, ``fixed``, ``oracle``: :mod:`vdc`;
``pd``: :mod:`baselines`; the release stop: :mod:`safe_stop`) runs its whole step in one kernel
over three flat buffers built once at construction from the descriptions (geometry only; the
estimates come in the settings). The kernels are the same mathematics as the readable functions,
which stay as the oracles the tests compare against (tests/test_control_kernels.py):

* the chain's forward recursion -- :func:`comanip.robots.kinematics.chain_motion` (poses,
  velocity transforms ``U_{k-1,k}^T``, body velocities, the drift ``dJ ζ_r`` along the measured
  motion) and the task Jacobian and its rate (``task_jacobian``, ``task_jacobian_rate``);
* the 13-parameter regressor Y (DESIGN §2, :func:`comanip.rigid_body.regressor`), applied as
  ``Y θ̂ = M dV_r + C(ω) V_r + G`` and ``Y^T (V_r - V)`` in closed form without forming Y
  (:func:`_regress`);
* the backward recursion, generalized forces and actuator torques
  (:func:`comanip.control.recursion.backward_recursion`, ``generalized_forces``,
  ``actuator_torques``; DESIGN §5.5, paper eqs. 20-23);
* the 4-DoF grasp kinematics and load distribution (:mod:`comanip.payload`: grasp-map blocks,
  the weighted right inverse ``Λ W^T (W Λ W^T)^{-1}`` of eq. 8 over the active grasps, the
  equal-sharing internal part; :mod:`comanip.control.reconfig`);
* the projected adaptation (:func:`comanip.adaptation.projected_step`), body by body in the
  regressor's pass (its ``Y^T (V_r - V)`` still in cache).

Why the kernels look the way they do (issue 12: a step of a few µs, a compile of seconds).
Every function takes the flat buffers themselves -- the layout table ``lay`` (int64, one row
per field: offset and shape), the int64 buffer ``ib``, the float64 buffers ``fb`` (constants
and work arrays) and ``fr`` (the step's frame) -- plus integer offsets and scalars, and indexes
them directly: no array views, no NamedTuples of arrays, no allocation inside a step (a view or
an allocation costs a reference-counted struct each, which for the ~100 arrays of a step cost
more than the arithmetic), and every function has one type signature (each further
specialisation would be compiled again: no constant int or bool arguments, which numba
specialises on). Small fixed-size vectors are tuples of floats. ``error_model="numpy"``: a
division by zero gives inf/nan instead of raising (no divisor here can be zero for valid
inputs), which spares a branch per division. numba wraps negative indices (``a[-1]``), which
costs a compare and a select per access unless LLVM can prove the index non-negative: the hot
kernels therefore return early if an offset read from the layout is negative (it never is),
after which every ``offset + k`` index is known non-negative and the wraparound code goes
(about half the instructions of an access-heavy kernel).

The module is controller-side only: it never imports comanip.plant, comanip.compiled or
pinocchio (tests check it). It imports numba, so the controllers import it on their first step,
not at construction (``comanip validate`` builds a controller and must stay light).

Fused use from another compiled function: :func:`controller_advance` documents the array
contract.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from comanip.rigid_body import N_PARAMETERS
from comanip.robots.description import MobileManipulator

FASTMATH = {"contract"}
"""numba's fast-math flags of the controller's kernels: only ``contract`` (a multiply and an
add fused into one FMA: results move in the last bits; the plant's kernels use the same flag,
compiled._kernels.FASTMATH, declared there separately: the two sides share no code). Not
``nnan``/``ninf``: the kernels test for NaN and ±inf."""

__all__ = [
    "Chains",
    "Packed",
    "build_chains",
    "controller_advance",
    "internal_part",
    "load_share",
    "pack_chains",
    "pack_pd",
    "pack_safe_stop",
    "pack_vdc",
    "pd_step",
    "regress",
    "safe_stop_command",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
MaskArray = NDArray[Any]  # bool or int64: nonzero entries are set

# Status codes of the step kernels (the Python side raises the matching comanip error).
OK = 0
SINGULAR = 1  # info[0]: the robot; cond[robot] its condition number
NOT_FINITE = 2  # info[0]: the first non-finite entry of Y^T (V_r - V) (flat index)


# --------------------------------------------------------------------------------------------
# the buffers: fields, layout rows, packing
# --------------------------------------------------------------------------------------------
#
# Calling a compiled function from Python costs a type check per argument (about a µs for an
# array), and inside a kernel every array view is a reference-counted struct. So every array
# lives in one of three flat buffers -- int64 constants and masks (ib), float64 constants and
# work arrays (fb), and a float64 "frame" per step (the packed measurement and everything the
# step writes: fr) -- and a layout table says where each named field is (row k: offset and up
# to three dimensions). Python keeps numpy views into the buffers (:class:`Packed`); the kernels
# index the buffers directly.

INT_FIELDS = (
    "n_joints", "joint_start", "body_start", "dof_start", "q_start", "prismatic",
    "theta_row", "body_row", "flags", "active", "commanded", "frozen", "info",
)  # fmt: skip
FLOAT_FIELDS = (
    "R0", "p0", "axis", "tip_R", "tip_p", "wheel_radius", "half_track",
    "R_rel", "r_rel", "R_W", "p_W", "V", "V_r", "dV_r", "drift_c", "Jinv",
    "p_grasp", "grasp_yaw", "alpha", "gamma", "K_diag", "damping", "f_int", "rho", "lower",
    "upper", "scalars", "X_o", "V_o", "X_d", "V_d", "A_d",
    "body_theta", "Kp", "Kd", "q_hold", "f_tmp", "scratch",
)  # fmt: skip
FRAME_FIELDS = (
    "q", "zeta", "f_meas", "tau", "u", "zeta_r", "dzeta_r", "J_i", "s", "object_side_error",
    "V_o_r", "dV_o_r", "f_d", "tip", "F_cut", "F_star", "s_theta", "cond", "r", "theta_used",
)  # fmt: skip
# Rows of the layout table (INT_FIELDS, then FLOAT_FIELDS, then FRAME_FIELDS), spelled out
# because numba reads them as compile-time constants.
(
    I_N_JOINTS, I_JOINT_START, I_BODY_START, I_DOF_START, I_Q_START, I_PRISMATIC, I_THETA_ROW,
    I_BODY_ROW, I_FLAGS, I_ACTIVE, I_COMMANDED, I_FROZEN, I_INFO,
) = range(13)  # fmt: skip
(
    F_R0, F_P0, F_AXIS, F_TIP_R, F_TIP_P, F_WHEEL_RADIUS, F_HALF_TRACK,
    F_R_REL, F_R_REL_P, F_R_W, F_P_W, F_V, F_V_R, F_DV_R, F_DRIFT_C, F_JINV,
    F_P_GRASP, F_GRASP_YAW, F_ALPHA, F_GAMMA, F_K_DIAG, F_DAMPING, F_F_INT, F_RHO, F_LOWER,
    F_UPPER, F_SCALARS, F_X_O, F_V_O, F_X_D, F_V_D, F_A_D,
    F_BODY_THETA, F_KP, F_KD, F_Q_HOLD, F_F_TMP, F_SCRATCH,
) = range(13, 13 + 38)  # fmt: skip
(
    R_Q, R_ZETA, R_F_MEAS, R_TAU, R_U, R_ZETA_R, R_DZETA_R, R_J_I, R_S, R_OSE,
    R_V_O_R, R_DV_O_R, R_F_D, R_TIP, R_F_CUT, R_F_STAR, R_S_THETA, R_COND, R_R, R_THETA_USED,
) = range(51, 51 + 20)  # fmt: skip
# flags (ib "flags"): which terms exist, and the per-step switches
FLAG_ADAPT, FLAG_GAMMA, FLAG_K, FLAG_DAMPING, FLAG_F_INT, FLAG_NOMINAL, FLAG_F_MEAS = range(7)
# scalars (fb "scalars")
S_LAM, S_GRAVITY, S_MAX_CONDITION, S_PERIOD, S_INTERNAL_GAIN, S_WEIGHT = range(6)
S_K_V, S_K_OMEGA, S_KP, S_KD = range(6, 10)
N_FLAGS, N_SCALARS = 7, 10
# fb "scratch": the Gauss-Jordan tableau (4 x 8), three 4 x 4 matrices, then N load weights
SCRATCH_SIZE = 32 + 3 * 16  # + N
_SC_M, _SC_G, _SC_GINV, _SC_EIG, _SC_W = 0, 32, 48, 64, 80

assert len(INT_FIELDS) == 13 and len(FLOAT_FIELDS) == 38 and len(FRAME_FIELDS) == 20


class Chains(NamedTuple):
    """The geometry of N robots as flat arrays (packed into the buffers by :func:`pack_chains`).

    Chain bodies per robot i: P, links 1..n_i, E (``n_i + 2``), rows ``body_start[i]`` on;
    joints rows ``joint_start[i]`` on; velocity coordinates ``(v, ω, q̇_1..n)`` at
    ``dof_start[i]``; configuration ``(x, y, heading, q_1..n)`` at ``q_start[i]``. The mount is
    folded into the first joint's fixed transform, as in :mod:`comanip.robots.kinematics`.
    """

    n_joints: IntArray  # (N,)
    joint_start: IntArray  # (N + 1,)
    body_start: IntArray  # (N + 1,)
    dof_start: IntArray  # (N + 1,)
    q_start: IntArray  # (N + 1,)
    R0: FloatArray  # (J, 3, 3) fixed rotation before each joint
    p0: FloatArray  # (J, 3) fixed translation before each joint
    axis: FloatArray  # (J, 3)
    prismatic: MaskArray  # (J,)
    tip_R: FloatArray  # (N, 3, 3)
    tip_p: FloatArray  # (N, 3)
    wheel_radius: FloatArray  # (N,)
    half_track: FloatArray  # (N,)


def build_chains(robots: tuple[MobileManipulator, ...]) -> Chains:
    """The flat geometry arrays of ``robots`` (their inertias are not read)."""
    n = np.array([r.n_joints for r in robots], dtype=np.int64)
    N = len(robots)

    def starts(sizes: IntArray) -> IntArray:
        out = np.zeros(N + 1, dtype=np.int64)
        out[1:] = np.cumsum(sizes)
        return out

    R0, p0, axis, pris = [], [], [], []
    for robot in robots:
        for j, joint in enumerate(robot.arm.joints):
            R_, p_ = joint.origin.R, joint.origin.p
            if j == 0:  # the mount is folded into the first joint's fixed transform
                R_, p_ = robot.mount.R @ R_, robot.mount.p + robot.mount.R @ p_
            R0.append(R_)
            p0.append(p_)
            axis.append(joint.axis)
            pris.append(bool(joint.prismatic))
    J = len(R0)
    return Chains(
        n_joints=n,
        joint_start=starts(n),
        body_start=starts(n + 2),
        dof_start=starts(n + 2),
        q_start=starts(n + 3),
        R0=np.array(R0, dtype=float).reshape(J, 3, 3),
        p0=np.array(p0, dtype=float).reshape(J, 3),
        axis=np.array(axis, dtype=float).reshape(J, 3),
        prismatic=np.array(pris, dtype=np.bool_).reshape(J),
        tip_R=np.array([r.arm.tip.R for r in robots], dtype=float),
        tip_p=np.array([r.arm.tip.p for r in robots], dtype=float),
        wheel_radius=np.array([r.platform.wheel_radius for r in robots], dtype=float),
        half_track=np.array([r.platform.half_track for r in robots], dtype=float),
    )


def _shape(value: Any) -> tuple[int, ...]:
    """A field's shape: ``value`` itself if a tuple (a field of zeros), else its array shape."""
    return value if isinstance(value, tuple) else np.shape(value)


_Layout = tuple[tuple[tuple[int, int, tuple[int, ...]], ...], int, IntArray]


@functools.lru_cache(maxsize=64)  # a study's controllers have the same shapes run after run
def _layout(shapes: tuple[tuple[int, ...], ...]) -> _Layout:
    """Each field's (start, stop, shape) in the flat buffer, the buffer's size and the layout
    rows ``(offset, d0, d1, d2)`` (unused dimensions 1; read-only): a function of the shapes
    alone, kept for the last 64 sets of shapes."""
    slots = []
    rows_list = []
    offset = 0
    for sh in shapes:
        size = math.prod(sh)
        slots.append((offset, offset + size, sh))
        rows_list.append((offset, *sh, *(1,) * (3 - len(sh))))
        offset += size
    rows = np.array(rows_list, dtype=np.int64)
    rows.setflags(write=False)
    return tuple(slots), offset, rows


def _pack(
    fields: tuple[str, ...], arrays: dict[str, Any], dtype: type
) -> tuple[NDArray[np.generic], dict[str, NDArray[np.generic]], IntArray]:
    """One flat buffer holding ``arrays`` (missing fields: empty), its views, layout rows
    ``(offset, d0, d1, d2)`` (unused dimensions 1; read-only, shared by the buffers of the
    same shapes).

    Plain Python on shapes (math.prod, one list of rows): numpy's per-call overhead on ~40
    tiny shapes was most of a controller's set-up (pack_vdc ~1.7 ms at N = 2). The layout is
    kept per shapes (:func:`_layout`); the buffer is new and every value written each time."""
    shapes = tuple(_shape(arrays[f]) if f in arrays else (0,) for f in fields)
    slots, total, rows = _layout(shapes)
    buf: NDArray[np.generic] = np.zeros(total, dtype=dtype)
    views = {}
    for f, (start, stop, sh) in zip(fields, slots, strict=True):
        view = buf[start:stop].reshape(sh)
        value = arrays.get(f)
        if value is not None and not isinstance(value, tuple):
            view[...] = value
        views[f] = view
    return buf, views, rows


class Packed:
    """The buffers of one controller: ``layout``, ``ib``, ``fb`` and two frames, with named
    views (``i``, ``f``, ``frames[k]``) that Python reads and writes. A field's value is
    its array, or its shape (a tuple) for a field of zeros."""

    def __init__(self, ints: dict[str, Any], floats: dict[str, Any], frame: dict[str, Any]) -> None:
        self.ib, self.i, rows_i = _pack(INT_FIELDS, ints, np.int64)
        self.fb, self.f, rows_f = _pack(FLOAT_FIELDS, floats, np.float64)
        packed = [_pack(FRAME_FIELDS, frame, np.float64) for _ in range(2)]
        self.frame_buffers = tuple(p[0] for p in packed)
        self.frames = tuple(p[1] for p in packed)
        self.layout = np.vstack([rows_i, rows_f, packed[0][2]])


def _chain_arrays(chains: Chains) -> tuple[dict[str, Any], dict[str, Any]]:
    """The Chains fields and the per-body work arrays as (int, float) buffer contents."""
    C = int(chains.body_start[-1])
    N = chains.n_joints.shape[0]
    nd_max = int(chains.n_joints.max()) + 2
    ints = {
        "n_joints": chains.n_joints,
        "joint_start": chains.joint_start,
        "body_start": chains.body_start,
        "dof_start": chains.dof_start,
        "q_start": chains.q_start,
        "prismatic": chains.prismatic.astype(np.int64),
        "flags": np.zeros(N_FLAGS, dtype=np.int64),
        "active": np.ones(N, dtype=np.int64),
        "commanded": np.ones(N, dtype=np.int64),
        "info": np.zeros(1, dtype=np.int64),
    }
    floats = {
        "R0": chains.R0,
        "p0": chains.p0,
        "axis": chains.axis,
        "tip_R": chains.tip_R,
        "tip_p": chains.tip_p,
        "wheel_radius": chains.wheel_radius,
        "half_track": chains.half_track,
        "R_rel": (C, 3, 3),
        "r_rel": (C, 3),
        # one row more: the object's (a VDC controller's body 0)
        "R_W": (C + 1, 3, 3),
        "p_W": (C, 3),
        "V": (C + 1, 6),
        "V_r": (C + 1, 6),
        "dV_r": (C + 1, 6),
        "drift_c": (C, 6),
        "Jinv": (N, nd_max, 4),
        "scalars": np.zeros(N_SCALARS),  # filled in by the pack_* functions
        "X_o": (4,),
        "V_o": (4,),
        "X_d": (4,),
        "V_d": (4,),
        "A_d": (4,),
        "f_tmp": (2, N, 4),
        "scratch": (SCRATCH_SIZE + N,),
    }
    return ints, floats


def _frame_arrays(chains: Chains, n_bodies: int) -> dict[str, Any]:
    """The frame's fields; ``n_bodies`` rows of F_star, s_theta, theta_used (the estimates'
    bodies of a VDC controller, the robots' bodies of the PD and the safe stop)."""
    N = chains.n_joints.shape[0]
    nq, nz = int(chains.q_start[-1]), int(chains.dof_start[-1])
    C = int(chains.body_start[-1])
    nd_max = int(chains.n_joints.max()) + 2
    B = n_bodies
    return {
        "q": (nq,),
        "zeta": (nz,),
        "f_meas": (N, 4),
        "tau": (nz,),
        "u": (nz,),
        "zeta_r": (nz,),
        "dzeta_r": (nz,),
        "J_i": (N, 4, nd_max),
        "s": (N, 4),
        "object_side_error": (N, 4),
        "V_o_r": (4,),
        "dV_o_r": (4,),
        "f_d": (N, 4),
        "tip": (N, 4),
        "F_cut": (C, 6),
        "F_star": (B, 6),
        "s_theta": (B, N_PARAMETERS),
        "cond": (N,),
        "r": (N, 3),
        "theta_used": (B, N_PARAMETERS),
    }


def pack_chains(robots: tuple[MobileManipulator, ...]) -> Packed:
    """The buffers of ``robots``' chains alone (what :func:`_kinematics` reads and writes)."""
    chains = build_chains(robots)
    ints, floats = _chain_arrays(chains)
    return Packed(ints, floats, _frame_arrays(chains, 0))


def pack_vdc(
    robots: tuple[MobileManipulator, ...],
    *,
    p_grasp: FloatArray,
    grasp_yaw: FloatArray,
    alpha: FloatArray,
    theta_row: IntArray,
    lam: float,
    gravity: float,
    max_condition: float,
    period: float,
    adapt: bool,
    gamma: FloatArray | None,
    K_diag: FloatArray | None,
    damping: FloatArray | None,
    f_int: FloatArray | None,
    internal_gain: float,
    rho: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
) -> Packed:
    """The buffers of a VDC controller (vdc._VDCBase): geometry, constants, work arrays."""
    chains = build_chains(robots)
    ints, floats = _chain_arrays(chains)
    N = len(robots)
    B = int(theta_row[-1])
    flags = ints["flags"]
    flags[FLAG_ADAPT] = adapt
    flags[FLAG_GAMMA] = gamma is not None
    flags[FLAG_K] = K_diag is not None
    flags[FLAG_DAMPING] = damping is not None
    flags[FLAG_F_INT] = f_int is not None
    scalars = floats["scalars"]
    scalars[S_LAM], scalars[S_GRAVITY], scalars[S_MAX_CONDITION] = lam, gravity, max_condition
    scalars[S_PERIOD], scalars[S_INTERNAL_GAIN] = period, internal_gain
    nz = int(chains.dof_start[-1])
    # the chain row of each estimate's body: the object in the extra last row, then robot i's
    # bodies P, links 1..n at theta_row[i]..
    body_row = np.zeros(B, dtype=np.int64)
    body_row[0] = chains.body_start[-1]
    for i in range(N):
        nb = int(chains.n_joints[i]) + 1
        body_row[theta_row[i] : theta_row[i] + nb] = chains.body_start[i] + np.arange(nb)
    ints.update(theta_row=theta_row, body_row=body_row, frozen=np.zeros(B, dtype=np.int64))
    floats.update(
        p_grasp=p_grasp,
        grasp_yaw=grasp_yaw,
        alpha=alpha,
        gamma=(N, 4) if gamma is None else gamma,
        K_diag=(B, 6) if K_diag is None else K_diag,
        damping=(nz,) if damping is None else damping,
        f_int=(N, 4) if f_int is None else f_int,
        rho=rho,
        lower=lower,
        upper=upper,
    )
    return Packed(ints, floats, _frame_arrays(chains, B))


def pack_pd(
    robots: tuple[MobileManipulator, ...],
    *,
    p_grasp: FloatArray,
    grasp_yaw: FloatArray,
    alpha: FloatArray,
    body_theta: FloatArray,
    theta_row: IntArray,
    weight: float,
    Kp: FloatArray,
    Kd: FloatArray,
    gravity: float,
) -> Packed:
    """The buffers of the grasp PD (baselines.GraspPD)."""
    chains = build_chains(robots)
    ints, floats = _chain_arrays(chains)
    scalars = floats["scalars"]
    scalars[S_GRAVITY], scalars[S_WEIGHT] = gravity, weight
    ints.update(theta_row=theta_row)
    floats.update(
        p_grasp=p_grasp, grasp_yaw=grasp_yaw, alpha=alpha, body_theta=body_theta, Kp=Kp, Kd=Kd
    )
    return Packed(ints, floats, _frame_arrays(chains, int(np.shape(body_theta)[0])))


def pack_safe_stop(
    robot: MobileManipulator,
    *,
    body_theta: FloatArray,
    q_hold: FloatArray,
    gravity: float,
    k_v: float,
    k_omega: float,
    Kp: float,
    Kd: float,
) -> Packed:
    """The buffers of one robot's safe stop (safe_stop.SafeStop)."""
    chains = build_chains((robot,))
    ints, floats = _chain_arrays(chains)
    scalars = floats["scalars"]
    scalars[S_GRAVITY], scalars[S_K_V], scalars[S_K_OMEGA] = gravity, k_v, k_omega
    scalars[S_KP], scalars[S_KD] = Kp, Kd
    floats.update(body_theta=body_theta, q_hold=q_hold)
    ints.update(theta_row=np.array([0, robot.n_joints + 1], dtype=np.int64))
    return Packed(ints, floats, _frame_arrays(chains, int(np.shape(body_theta)[0])))


# --------------------------------------------------------------------------------------------
# small dense helpers (buffers and offsets in, tuples of floats out)
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _ut(
    b: FloatArray,
    oR: int,
    orr: int,
    x0: float,
    x1: float,
    x2: float,
    x3: float,
    x4: float,
    x5: float,
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover
    """``U^T x`` with ``U^T = [[R^T, -R^T S(r)], [0, R^T]]``, R (3x3) at b[oR], r at b[orr]."""
    if oR < 0 or orr < 0:
        return x0, x1, x2, x3, x4, x5  # offsets are never negative: tells LLVM (module docstring)
    r0, r1, r2 = b[orr], b[orr + 1], b[orr + 2]
    d0 = x0 - (r1 * x5 - r2 * x4)
    d1 = x1 - (r2 * x3 - r0 * x5)
    d2 = x2 - (r0 * x4 - r1 * x3)
    return (
        b[oR] * d0 + b[oR + 3] * d1 + b[oR + 6] * d2,
        b[oR + 1] * d0 + b[oR + 4] * d1 + b[oR + 7] * d2,
        b[oR + 2] * d0 + b[oR + 5] * d1 + b[oR + 8] * d2,
        b[oR] * x3 + b[oR + 3] * x4 + b[oR + 6] * x5,
        b[oR + 1] * x3 + b[oR + 4] * x4 + b[oR + 7] * x5,
        b[oR + 2] * x3 + b[oR + 5] * x4 + b[oR + 8] * x5,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _u(
    b: FloatArray,
    oR: int,
    orr: int,
    F0: float,
    F1: float,
    F2: float,
    F3: float,
    F4: float,
    F5: float,
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover
    """``U F = [R f; r × (R f) + R n]`` (the transpose of :func:`_ut`)."""
    if oR < 0 or orr < 0:
        return F0, F1, F2, F3, F4, F5  # offsets are never negative: tells LLVM (module docstring)
    r0, r1, r2 = b[orr], b[orr + 1], b[orr + 2]
    f0 = b[oR] * F0 + b[oR + 1] * F1 + b[oR + 2] * F2
    f1 = b[oR + 3] * F0 + b[oR + 4] * F1 + b[oR + 5] * F2
    f2 = b[oR + 6] * F0 + b[oR + 7] * F1 + b[oR + 8] * F2
    n0 = b[oR] * F3 + b[oR + 1] * F4 + b[oR + 2] * F5
    n1 = b[oR + 3] * F3 + b[oR + 4] * F4 + b[oR + 5] * F5
    n2 = b[oR + 6] * F3 + b[oR + 7] * F4 + b[oR + 8] * F5
    return f0, f1, f2, r1 * f2 - r2 * f1 + n0, r2 * f0 - r0 * f2 + n1, r0 * f1 - r1 * f0 + n2


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _invert(W: FloatArray, oA: int, oM: int, out: FloatArray, oO: int) -> bool:  # pragma: no cover
    """Gauss-Jordan inverse with partial pivoting of the 4 x 4 matrix at W[oA:oA + 16] (rows
    contiguous) into out[oO:oO + 16], on the tableau W[oM:oM + 32]; False if singular."""
    if oA < 0 or oM < 0 or oO < 0:
        return False  # offsets are never negative: tells LLVM (module docstring)
    for i in range(4):
        for j in range(4):
            W[oM + 8 * i + j] = W[oA + 4 * i + j]
            W[oM + 8 * i + 4 + j] = 1.0 if i == j else 0.0
    for col in range(4):
        piv = col
        best = abs(W[oM + 8 * col + col])
        for i in range(col + 1, 4):
            v = abs(W[oM + 8 * i + col])
            if v > best:
                best = v
                piv = i
        if not best > 0.0:
            return False
        if piv != col:
            for j in range(8):
                tmp = W[oM + 8 * col + j]
                W[oM + 8 * col + j] = W[oM + 8 * piv + j]
                W[oM + 8 * piv + j] = tmp
        d = 1.0 / W[oM + 8 * col + col]
        for j in range(8):
            W[oM + 8 * col + j] *= d
        for i in range(4):
            if i != col:
                f = W[oM + 8 * i + col]
                if f != 0.0:
                    for j in range(8):
                        W[oM + 8 * i + j] -= f * W[oM + 8 * col + j]
    for i in range(4):
        for j in range(4):
            out[oO + 4 * i + j] = W[oM + 8 * i + 4 + j]
    return True


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _sym_eig_extremes(W: FloatArray, oA: int, oM: int) -> tuple[float, float]:  # pragma: no cover
    """Largest and smallest eigenvalue of the symmetric 4 x 4 matrix at W[oA:oA + 16] (cyclic
    Jacobi on a copy at W[oM:oM + 16])."""
    if oA < 0 or oM < 0:
        return 0.0, 0.0  # offsets are never negative: tells LLVM (module docstring)
    n = 4
    for k in range(n * n):
        W[oM + k] = W[oA + k]
    for _sweep in range(100):
        off = 0.0
        scale = 0.0
        for i in range(n):
            scale += W[oM + i * n + i] * W[oM + i * n + i]
            for j in range(i + 1, n):
                off += W[oM + i * n + j] * W[oM + i * n + j]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                mpq = W[oM + p * n + q]
                if mpq == 0.0:
                    continue
                theta = (W[oM + q * n + q] - W[oM + p * n + p]) / (2.0 * mpq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    mkp, mkq = W[oM + k * n + p], W[oM + k * n + q]
                    W[oM + k * n + p] = c * mkp - s * mkq
                    W[oM + k * n + q] = s * mkp + c * mkq
                for k in range(n):
                    mpk, mqk = W[oM + p * n + k], W[oM + q * n + k]
                    W[oM + p * n + k] = c * mpk - s * mqk
                    W[oM + q * n + k] = s * mpk + c * mqk
    lo = W[oM]
    hi = W[oM]
    for i in range(1, n):
        lo = min(lo, W[oM + i * n + i])
        hi = max(hi, W[oM + i * n + i])
    return hi, lo


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, inline="always")
def _wrap(a: float) -> float:  # pragma: no cover
    """comanip.spatial.wrap_angle: to [-π, π)."""
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    if w >= np.pi:
        w -= 2.0 * np.pi
    return w


# --------------------------------------------------------------------------------------------
# robot chains
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _kinematics(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray, i: int
) -> None:  # pragma: no cover
    """Poses, measured body velocities (fb) and the 4-DoF
    task Jacobian J_i (the frame's, rows x, y, z, ω_z world-aligned) of robot i at the frame's
    q, ζ (kinematics.chain_poses, body_jacobians, chain_motion's V, task_jacobian)."""
    n = ib[lay[I_N_JOINTS, 0] + i]
    b0 = ib[lay[I_BODY_START, 0] + i]
    j0 = ib[lay[I_JOINT_START, 0] + i]
    oq = lay[R_Q, 0] + ib[lay[I_Q_START, 0] + i]
    oz = lay[R_ZETA, 0] + ib[lay[I_DOF_START, 0] + i]
    opr = lay[I_PRISMATIC, 0]
    oR0, op0, oax = lay[F_R0, 0], lay[F_P0, 0], lay[F_AXIS, 0]
    oRr, orr = lay[F_R_REL, 0], lay[F_R_REL_P, 0]
    oRW, opW, oV = lay[F_R_W, 0], lay[F_P_W, 0], lay[F_V, 0]
    ndm = lay[R_J_I, 3]
    oJi = lay[R_J_I, 0] + i * 4 * ndm
    if (
        i < 0
        or n < 0
        or b0 < 0
        or j0 < 0
        or oq < 0
        or oz < 0
        or opr < 0
        or oR0 < 0
        or op0 < 0
        or oax < 0
        or oRr < 0
        or orr < 0
        or oRW < 0
        or opW < 0
        or oV < 0
        or ndm < 0
        or oJi < 0
    ):
        return  # offsets are never negative: tells LLVM (module docstring)
    # relative transforms: the platform (heading about z, axle midpoint), the joints, the tip
    ct, st = np.cos(fr[oq + 2]), np.sin(fr[oq + 2])
    k = oRr + 9 * b0
    fb[k], fb[k + 1], fb[k + 2] = ct, -st, 0.0
    fb[k + 3], fb[k + 4], fb[k + 5] = st, ct, 0.0
    fb[k + 6], fb[k + 7], fb[k + 8] = 0.0, 0.0, 1.0
    k = orr + 3 * b0
    fb[k], fb[k + 1], fb[k + 2] = fr[oq], fr[oq + 1], 0.0
    for j in range(n):
        jj = j0 + j
        oR = oR0 + 9 * jj
        a0, a1, a2 = fb[oax + 3 * jj], fb[oax + 3 * jj + 1], fb[oax + 3 * jj + 2]
        qa = fr[oq + 3 + j]
        kR = oRr + 9 * (b0 + 1 + j)
        kr = orr + 3 * (b0 + 1 + j)
        if ib[opr + jj]:
            for c in range(9):
                fb[kR + c] = fb[oR + c]
            for c in range(3):
                Ra = fb[oR + 3 * c] * a0 + fb[oR + 3 * c + 1] * a1 + fb[oR + 3 * c + 2] * a2
                fb[kr + c] = fb[op0 + 3 * jj + c] + qa * Ra
        else:
            s, c_ = np.sin(qa), np.cos(qa)
            # Rodrigues: Rq = I + s K + (1 - c) K², K = S(a), K² = a a^T - |a|² I
            v = 1.0 - c_
            aa = a0 * a0 + a1 * a1 + a2 * a2
            q00 = 1.0 + v * (a0 * a0 - aa)
            q11 = 1.0 + v * (a1 * a1 - aa)
            q22 = 1.0 + v * (a2 * a2 - aa)
            q01 = -s * a2 + v * a0 * a1
            q10 = s * a2 + v * a0 * a1
            q02 = s * a1 + v * a0 * a2
            q20 = -s * a1 + v * a0 * a2
            q12 = -s * a0 + v * a1 * a2
            q21 = s * a0 + v * a1 * a2
            for r in range(3):
                x, y, z = fb[oR + 3 * r], fb[oR + 3 * r + 1], fb[oR + 3 * r + 2]
                fb[kR + 3 * r] = x * q00 + y * q10 + z * q20
                fb[kR + 3 * r + 1] = x * q01 + y * q11 + z * q21
                fb[kR + 3 * r + 2] = x * q02 + y * q12 + z * q22
            for c in range(3):
                fb[kr + c] = fb[op0 + 3 * jj + c]
    e = b0 + n + 1
    otR, otp = lay[F_TIP_R, 0] + 9 * i, lay[F_TIP_P, 0] + 3 * i
    for c in range(9):
        fb[oRr + 9 * e + c] = fb[otR + c]
    for c in range(3):
        fb[orr + 3 * e + c] = fb[otp + c]
    # world poses
    for c in range(9):
        fb[oRW + 9 * b0 + c] = fb[oRr + 9 * b0 + c]
    for c in range(3):
        fb[opW + 3 * b0 + c] = fb[orr + 3 * b0 + c]
    for k in range(b0 + 1, e + 1):
        oP, oC, oO = oRW + 9 * (k - 1), oRr + 9 * k, oRW + 9 * k
        for a in range(3):
            x, y, z = fb[oP + 3 * a], fb[oP + 3 * a + 1], fb[oP + 3 * a + 2]
            for b in range(3):
                fb[oO + 3 * a + b] = x * fb[oC + b] + y * fb[oC + 3 + b] + z * fb[oC + 6 + b]
            fb[opW + 3 * k + a] = fb[opW + 3 * (k - 1) + a] + (
                x * fb[orr + 3 * k] + y * fb[orr + 3 * k + 1] + z * fb[orr + 3 * k + 2]
            )
    # velocities: V_0 = (v, 0, 0, 0, 0, ω), V_k = U^T V_{k-1} + z_k q̇_k
    v0, v1, v2, v3, v4, v5 = fr[oz], 0.0, 0.0, 0.0, 0.0, fr[oz + 1]
    fb[oV + 6 * b0], fb[oV + 6 * b0 + 1], fb[oV + 6 * b0 + 2] = v0, v1, v2
    fb[oV + 6 * b0 + 3], fb[oV + 6 * b0 + 4], fb[oV + 6 * b0 + 5] = v3, v4, v5
    for k in range(1, n + 2):
        c = b0 + k
        v0, v1, v2, v3, v4, v5 = _ut(fb, oRr + 9 * c, orr + 3 * c, v0, v1, v2, v3, v4, v5)
        if k <= n:
            jj = j0 + k - 1
            qd = fr[oz + 1 + k]
            a0, a1, a2 = fb[oax + 3 * jj] * qd, fb[oax + 3 * jj + 1] * qd, fb[oax + 3 * jj + 2] * qd
            if ib[opr + jj]:
                v0, v1, v2 = v0 + a0, v1 + a1, v2 + a2
            else:
                v3, v4, v5 = v3 + a0, v4 + a1, v5 + a2
        o = oV + 6 * c
        fb[o], fb[o + 1], fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = v0, v1, v2, v3, v4, v5
    # the task Jacobian from the world poses (geometric Jacobian of E's origin): column v is
    # the heading e_x,P; ω turns about e_z through P's origin; a revolute joint about its world
    # axis z_j through its frame's origin o_j gives (z_j × (p_E - o_j), z_j,z), a prismatic
    # one (z_j, 0)
    pe0, pe1, pe2 = fb[opW + 3 * e], fb[opW + 3 * e + 1], fb[opW + 3 * e + 2]
    fr[oJi], fr[oJi + ndm], fr[oJi + 2 * ndm], fr[oJi + 3 * ndm] = ct, st, 0.0, 0.0
    fr[oJi + 1] = -(pe1 - fb[opW + 3 * b0 + 1])
    fr[oJi + ndm + 1] = pe0 - fb[opW + 3 * b0]
    fr[oJi + 2 * ndm + 1] = 0.0
    fr[oJi + 3 * ndm + 1] = 1.0
    for j in range(n):
        jj = j0 + j
        c = b0 + 1 + j
        oR = oRW + 9 * c
        a0, a1, a2 = fb[oax + 3 * jj], fb[oax + 3 * jj + 1], fb[oax + 3 * jj + 2]
        z0 = fb[oR] * a0 + fb[oR + 1] * a1 + fb[oR + 2] * a2
        z1 = fb[oR + 3] * a0 + fb[oR + 4] * a1 + fb[oR + 5] * a2
        z2 = fb[oR + 6] * a0 + fb[oR + 7] * a1 + fb[oR + 8] * a2
        o = oJi + 2 + j
        if ib[opr + jj]:
            fr[o], fr[o + ndm], fr[o + 2 * ndm], fr[o + 3 * ndm] = z0, z1, z2, 0.0
        else:
            d0 = pe0 - fb[opW + 3 * c]
            d1 = pe1 - fb[opW + 3 * c + 1]
            d2 = pe2 - fb[opW + 3 * c + 2]
            fr[o] = z1 * d2 - z2 * d1
            fr[o + ndm] = z2 * d0 - z0 * d2
            fr[o + 2 * ndm] = z0 * d1 - z1 * d0
            fr[o + 3 * ndm] = z2


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _right_inverse(
    lay: IntArray, fb: FloatArray, fr: FloatArray, i: int, nd: int
) -> float:  # pragma: no cover
    """Robot i's ``J_i⁻¹`` (square) or ``J_i⁺ = J^T (J J^T)⁻¹`` (wide, full row rank) into fb's
    Jinv; returns the condition number (1-norm for a square J, the ratio of the singular values
    otherwise, as :func:`comanip.control.recursion.required_reduced_motion`); inf if singular."""
    ndm = lay[R_J_I, 3]
    oJ = lay[R_J_I, 0] + i * 4 * ndm
    oX = lay[F_JINV, 0] + i * ndm * 4
    oS = lay[F_SCRATCH, 0]
    # offsets are never negative: clamped, which tells LLVM (module docstring) without a
    # second exit (which would keep numba's reference counting of the arrays)
    ndm, oJ, oX, oS = max(ndm, 0), max(oJ, 0), max(oX, 0), max(oS, 0)
    oG, oGi = oS + _SC_G, oS + _SC_GINV
    # one exit (a return per case would keep numba's reference counting of the arrays)
    cond = np.inf
    if nd == 4:
        for a in range(4):
            for j in range(4):
                fb[oG + 4 * a + j] = fr[oJ + a * ndm + j]
        if not _invert(fb, oG, oS + _SC_M, fb, oX):
            for k in range(16):
                fb[oX + k] = np.nan
        else:
            n1 = 0.0
            n2 = 0.0
            for j in range(4):
                c1 = 0.0
                c2 = 0.0
                for a in range(4):
                    c1 += abs(fr[oJ + a * ndm + j])
                    c2 += abs(fb[oX + 4 * a + j])
                n1 = max(n1, c1)
                n2 = max(n2, c2)
            cond = n1 * n2
    else:
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for j in range(nd):
                    acc += fr[oJ + a * ndm + j] * fr[oJ + b * ndm + j]
                fb[oG + 4 * a + b] = acc
        hi, lo = _sym_eig_extremes(fb, oG, oS + _SC_EIG)
        if not (lo > 0.0 and _invert(fb, oG, oS + _SC_M, fb, oGi)):
            for k in range(4 * nd):
                fb[oX + k] = np.nan
        else:
            for j in range(nd):
                for b in range(4):
                    acc = 0.0
                    for a in range(4):
                        acc += fr[oJ + a * ndm + j] * fb[oGi + 4 * a + b]
                    fb[oX + 4 * j + b] = acc
            cond = float(np.sqrt(hi / lo))
    return cond


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _required(
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    i: int,
    g0: float,
    g1: float,
    g2: float,
    g3: float,
    dg0: float,
    dg1: float,
    dg2: float,
    dg3: float,
) -> None:  # pragma: no cover
    """Robot i's ``ζ_r = J_i⁻¹ V_g_r``, V_r = J ζ_r along the chain, the drift dJ ζ_r along the
    measured motion, the task drift dJ_i ζ_r, then ``dζ_r = J_i⁻¹ (dV_g_r - dJ_i ζ_r)`` and
    ``dV_r = J dζ_r + dJ ζ_r`` (DESIGN §5.4, eq. 14); ``(g0..g3)`` the required grasp velocity
    V_g_r, ``(dg0..dg3)`` its derivative. Needs :func:`_kinematics` and :func:`_right_inverse`
    of the same state first."""
    n = ib[lay[I_N_JOINTS, 0] + i]
    b0 = ib[lay[I_BODY_START, 0] + i]
    j0 = ib[lay[I_JOINT_START, 0] + i]
    d0 = ib[lay[I_DOF_START, 0] + i]
    oz = lay[R_ZETA, 0] + d0
    ozr = lay[R_ZETA_R, 0] + d0
    odzr = lay[R_DZETA_R, 0] + d0
    opr, oax = lay[I_PRISMATIC, 0], lay[F_AXIS, 0]
    oRr, orr, oRW, oV = lay[F_R_REL, 0], lay[F_R_REL_P, 0], lay[F_R_W, 0], lay[F_V, 0]
    oVr, odVr, occ = lay[F_V_R, 0], lay[F_DV_R, 0], lay[F_DRIFT_C, 0]
    ndm = lay[F_JINV, 2]
    oX = lay[F_JINV, 0] + i * ndm * 4
    nd = n + 2
    if (
        i < 0
        or n < 0
        or b0 < 0
        or j0 < 0
        or d0 < 0
        or oz < 0
        or ozr < 0
        or odzr < 0
        or opr < 0
        or oax < 0
        or oRr < 0
        or orr < 0
        or oRW < 0
        or oV < 0
        or oVr < 0
        or odVr < 0
        or occ < 0
        or ndm < 0
        or oX < 0
    ):
        return  # offsets are never negative: tells LLVM (module docstring)
    for j in range(nd):
        x = oX + 4 * j
        fr[ozr + j] = fb[x] * g0 + fb[x + 1] * g1 + fb[x + 2] * g2 + fb[x + 3] * g3
    # V_r and the drift: V_r,k = U^T V_r,k-1 + z_k q̇_r,k; c_k = (d/dt U^T) V_r,k-1 along the
    # measured q̇_k (revolute -[w × y_l; w × y_a], prismatic [-w × y_a; 0], w = a q̇_k);
    # D_k = U^T D_{k-1} + c_k
    y0, y1, y2, y3, y4, y5 = fr[ozr], 0.0, 0.0, 0.0, 0.0, fr[ozr + 1]
    o = oVr + 6 * b0
    fb[o], fb[o + 1], fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = y0, y1, y2, y3, y4, y5
    D0, D1, D2, D3, D4, D5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(1, n + 2):
        c = b0 + k
        oR, orc = oRr + 9 * c, orr + 3 * c
        y0, y1, y2, y3, y4, y5 = _ut(fb, oR, orc, y0, y1, y2, y3, y4, y5)
        D0, D1, D2, D3, D4, D5 = _ut(fb, oR, orc, D0, D1, D2, D3, D4, D5)
        c0, c1, c2, c3, c4, c5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if k <= n:
            jj = j0 + k - 1
            a0, a1, a2 = fb[oax + 3 * jj], fb[oax + 3 * jj + 1], fb[oax + 3 * jj + 2]
            qd = fr[oz + 1 + k]
            w0, w1, w2 = a0 * qd, a1 * qd, a2 * qd
            qr = fr[ozr + 1 + k]
            if ib[opr + jj]:
                c0 = -(w1 * y5 - w2 * y4)
                c1 = -(w2 * y3 - w0 * y5)
                c2 = -(w0 * y4 - w1 * y3)
                y0, y1, y2 = y0 + a0 * qr, y1 + a1 * qr, y2 + a2 * qr
            else:
                c0 = -(w1 * y2 - w2 * y1)
                c1 = -(w2 * y0 - w0 * y2)
                c2 = -(w0 * y1 - w1 * y0)
                c3 = -(w1 * y5 - w2 * y4)
                c4 = -(w2 * y3 - w0 * y5)
                c5 = -(w0 * y4 - w1 * y3)
                y3, y4, y5 = y3 + a0 * qr, y4 + a1 * qr, y5 + a2 * qr
        o = oVr + 6 * c
        fb[o], fb[o + 1], fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = y0, y1, y2, y3, y4, y5
        o = occ + 6 * c
        fb[o], fb[o + 1], fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = c0, c1, c2, c3, c4, c5
        D0, D1, D2, D3, D4, D5 = D0 + c0, D1 + c1, D2 + c2, D3 + c3, D4 + c4, D5 + c5
    # task drift: d/dt(R_WE x) = R_WE (ω_E × x + ẋ), x = V_r,E (y), ẋ = D_E
    e = b0 + n + 1
    oRE = oRW + 9 * e
    w0, w1, w2 = fb[oV + 6 * e + 3], fb[oV + 6 * e + 4], fb[oV + 6 * e + 5]
    l0 = w1 * y2 - w2 * y1 + D0
    l1 = w2 * y0 - w0 * y2 + D1
    l2 = w0 * y1 - w1 * y0 + D2
    n0 = w1 * y5 - w2 * y4 + D3
    n1 = w2 * y3 - w0 * y5 + D4
    n2 = w0 * y4 - w1 * y3 + D5
    h0 = dg0 - (fb[oRE] * l0 + fb[oRE + 1] * l1 + fb[oRE + 2] * l2)
    h1 = dg1 - (fb[oRE + 3] * l0 + fb[oRE + 4] * l1 + fb[oRE + 5] * l2)
    h2 = dg2 - (fb[oRE + 6] * l0 + fb[oRE + 7] * l1 + fb[oRE + 8] * l2)
    h3 = dg3 - (fb[oRE + 6] * n0 + fb[oRE + 7] * n1 + fb[oRE + 8] * n2)
    for j in range(nd):
        x = oX + 4 * j
        fr[odzr + j] = fb[x] * h0 + fb[x + 1] * h1 + fb[x + 2] * h2 + fb[x + 3] * h3
    # dV_r: A_0 = J_0 dζ_r, A_k = U^T A_{k-1} + z_k dζ_r,k + c_k
    y0, y1, y2, y3, y4, y5 = fr[odzr], 0.0, 0.0, 0.0, 0.0, fr[odzr + 1]
    o = odVr + 6 * b0
    fb[o], fb[o + 1], fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = y0, y1, y2, y3, y4, y5
    for k in range(1, n + 2):
        c = b0 + k
        y0, y1, y2, y3, y4, y5 = _ut(fb, oRr + 9 * c, orr + 3 * c, y0, y1, y2, y3, y4, y5)
        o = occ + 6 * c
        y0, y1, y2 = y0 + fb[o], y1 + fb[o + 1], y2 + fb[o + 2]
        y3, y4, y5 = y3 + fb[o + 3], y4 + fb[o + 4], y5 + fb[o + 5]
        if k <= n:
            jj = j0 + k - 1
            qa = fr[odzr + 1 + k]
            a0, a1, a2 = fb[oax + 3 * jj] * qa, fb[oax + 3 * jj + 1] * qa, fb[oax + 3 * jj + 2] * qa
            if ib[opr + jj]:
                y0, y1, y2 = y0 + a0, y1 + a1, y2 + a2
            else:
                y3, y4, y5 = y3 + a0, y4 + a1, y5 + a2
        o = odVr + 6 * c
        fb[o], fb[o + 1], fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = y0, y1, y2, y3, y4, y5


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _backward(
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    i: int,
    row0: int,
    t0: float,
    t1: float,
    t2: float,
    t3: float,
) -> None:  # pragma: no cover
    """Backward recursion of robot i from the 4-D tip load ``(t0..t3)`` (recursion.tip_wrench,
    backward_recursion, eq. 20) into the frame's F_cut, and the generalized forces u
    (generalized_forces). The bodies' net forces are the frame's F_star rows ``row0..row0+n``
    (P, links)."""
    n = ib[lay[I_N_JOINTS, 0] + i]
    b0 = ib[lay[I_BODY_START, 0] + i]
    j0 = ib[lay[I_JOINT_START, 0] + i]
    ou = lay[R_U, 0] + ib[lay[I_DOF_START, 0] + i]
    opr, oax = lay[I_PRISMATIC, 0], lay[F_AXIS, 0]
    oRr, orr, oRW = lay[F_R_REL, 0], lay[F_R_REL_P, 0], lay[F_R_W, 0]
    oF, oFs = lay[R_F_CUT, 0], lay[R_F_STAR, 0] + 6 * row0
    if (
        i < 0
        or n < 0
        or b0 < 0
        or j0 < 0
        or ou < 0
        or opr < 0
        or oax < 0
        or oRr < 0
        or orr < 0
        or oRW < 0
        or oF < 0
        or oFs < 0
    ):
        return  # offsets are never negative: tells LLVM (module docstring)
    e = b0 + n + 1
    oR = oRW + 9 * e
    # tip wrench in E: [R^T f; m_z R[2, :]]
    F0 = fb[oR] * t0 + fb[oR + 3] * t1 + fb[oR + 6] * t2
    F1 = fb[oR + 1] * t0 + fb[oR + 4] * t1 + fb[oR + 7] * t2
    F2 = fb[oR + 2] * t0 + fb[oR + 5] * t1 + fb[oR + 8] * t2
    F3, F4, F5 = t3 * fb[oR + 6], t3 * fb[oR + 7], t3 * fb[oR + 8]
    o = oF + 6 * e
    fr[o], fr[o + 1], fr[o + 2], fr[o + 3], fr[o + 4], fr[o + 5] = F0, F1, F2, F3, F4, F5
    for k in range(n, -1, -1):
        c = b0 + k + 1
        F0, F1, F2, F3, F4, F5 = _u(fb, oRr + 9 * c, orr + 3 * c, F0, F1, F2, F3, F4, F5)
        s = oFs + 6 * k
        F0, F1, F2 = F0 + fr[s], F1 + fr[s + 1], F2 + fr[s + 2]
        F3, F4, F5 = F3 + fr[s + 3], F4 + fr[s + 4], F5 + fr[s + 5]
        o = oF + 6 * (b0 + k)
        fr[o], fr[o + 1], fr[o + 2], fr[o + 3], fr[o + 4], fr[o + 5] = F0, F1, F2, F3, F4, F5
    fr[ou] = F0
    fr[ou + 1] = F5
    for j in range(n):
        jj = j0 + j
        o = oF + 6 * (b0 + 1 + j) + (0 if ib[opr + jj] else 3)
        a = oax + 3 * jj
        fr[ou + 2 + j] = fb[a] * fr[o] + fb[a + 1] * fr[o + 1] + fb[a + 2] * fr[o + 2]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _actuate(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray, i: int
) -> None:  # pragma: no cover
    """Robot i's actuator torques from u: ``τ_R,L = (r/2)(F_v ± M_ω/b)``, joint torques
    unchanged (eq. 23)."""
    d0 = ib[lay[I_DOF_START, 0] + i]
    nd = ib[lay[I_DOF_START, 0] + i + 1] - d0
    ou, ot = lay[R_U, 0] + d0, lay[R_TAU, 0] + d0
    half_r = 0.5 * fb[lay[F_WHEEL_RADIUS, 0] + i]
    m = fr[ou + 1] / fb[lay[F_HALF_TRACK, 0] + i]
    fr[ot] = half_r * (fr[ou] + m)
    fr[ot + 1] = half_r * (fr[ou] - m)
    for j in range(2, nd):
        fr[ot + j] = fr[ou + j]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _gravity_star(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray, i: int, row0: int, grav: float
) -> None:  # pragma: no cover
    """Robot i's bodies' gravity wrenches ``G = [m g_B; (m r) × g_B]`` (rigid_body.gravity_wrench,
    ``g_B = grav R_WB^T e_z``) with fb's body_theta rows ``row0..`` into the frame's F_star
    rows ``row0..``."""
    n = ib[lay[I_N_JOINTS, 0] + i]
    b0 = ib[lay[I_BODY_START, 0] + i]
    oRW, oth, oFs = lay[F_R_W, 0], lay[F_BODY_THETA, 0], lay[R_F_STAR, 0]
    for kk in range(n + 1):
        oR = oRW + 9 * (b0 + kk)
        g0, g1, g2 = grav * fb[oR + 6], grav * fb[oR + 7], grav * fb[oR + 8]
        t = oth + N_PARAMETERS * (row0 + kk)
        o = oFs + 6 * (row0 + kk)
        fr[o] = fb[t] * g0
        fr[o + 1] = fb[t] * g1
        fr[o + 2] = fb[t] * g2
        fr[o + 3] = fb[t + 2] * g2 - fb[t + 3] * g1
        fr[o + 4] = fb[t + 3] * g0 - fb[t + 1] * g2
        fr[o + 5] = fb[t + 1] * g1 - fb[t + 2] * g0


# --------------------------------------------------------------------------------------------
# payload, 4-DoF task
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _share(
    r: FloatArray,
    o_r: int,
    al: FloatArray,
    o_al: int,
    mask: IntArray,
    o_mask: int,
    all_active: bool,
    N: int,
    F0: float,
    F1: float,
    F2: float,
    F3: float,
    W: FloatArray,
    o_ws: int,
    out: FloatArray,
    o_out: int,
) -> None:  # pragma: no cover
    """``f = W⁺ F_o`` over the active grasps (weighted right inverse ``Λ W^T (W Λ W^T)^{-1}``,
    eq. 8; reconfig.active_load_share), zero rows for the others (and all zero if none).

    Lever arms ``r_i`` (world-aligned) at r[o_r + 3i], weights α_i at al[o_al + i], grasp i
    active if ``all_active`` or mask[o_mask + i]; W[o_ws:o_ws + 64] scratch; f_i into
    out[o_out + 4i]. The blocks are
    ``W_i = [[I, 0], [(-r_y, r_x, 0), 1]]`` (payload.grasp_map_blocks), kept implicit."""
    # offsets are never negative: clamped, which tells LLVM (module docstring) without a
    # second exit (which would keep numba's reference counting of the arrays)
    o_r, o_al, o_mask = max(o_r, 0), max(o_al, 0), max(o_mask, 0)
    o_ws, o_out = max(o_ws, 0), max(o_out, 0)
    n_active = 0
    for i in range(N):
        if all_active or mask[o_mask + i]:
            n_active += 1
    for k in range(4 * N):
        out[o_out + k] = 0.0
    if n_active > 0:  # one exit (module docstring: reference counting)
        oG = o_ws + _SC_G
        for k in range(16):
            W[oG + k] = 0.0
        for i in range(N):
            if not (all_active or mask[o_mask + i]):
                continue
            a = al[o_al + i]
            rx, ry = r[o_r + 3 * i], r[o_r + 3 * i + 1]
            # α_i W_i W_i^T
            W[oG + 0] += a
            W[oG + 5] += a
            W[oG + 10] += a
            W[oG + 3] += a * -ry
            W[oG + 12] += a * -ry
            W[oG + 7] += a * rx
            W[oG + 13] += a * rx
            W[oG + 15] += a * (1.0 + rx * rx + ry * ry)
        oGi = o_ws + _SC_GINV
        if not _invert(W, oG, o_ws + _SC_M, W, oGi):
            for k in range(4 * N):
                out[o_out + k] = np.nan
        else:
            y0 = W[oGi] * F0 + W[oGi + 1] * F1 + W[oGi + 2] * F2 + W[oGi + 3] * F3
            y1 = W[oGi + 4] * F0 + W[oGi + 5] * F1 + W[oGi + 6] * F2 + W[oGi + 7] * F3
            y2 = W[oGi + 8] * F0 + W[oGi + 9] * F1 + W[oGi + 10] * F2 + W[oGi + 11] * F3
            y3 = W[oGi + 12] * F0 + W[oGi + 13] * F1 + W[oGi + 14] * F2 + W[oGi + 15] * F3
            for i in range(N):
                if all_active or mask[o_mask + i]:
                    a = al[o_al + i]
                    rx, ry = r[o_r + 3 * i], r[o_r + 3 * i + 1]
                    o = o_out + 4 * i
                    out[o] = a * (y0 - ry * y3)
                    out[o + 1] = a * (y1 + rx * y3)
                    out[o + 2] = a * y2
                    out[o + 3] = a * y3


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _internal(
    r: FloatArray,
    o_r: int,
    mask: IntArray,
    o_mask: int,
    all_active: bool,
    N: int,
    f: FloatArray,
    o_f: int,
    W: FloatArray,
    o_ws: int,
    out: FloatArray,
    o_out: int,
) -> None:  # pragma: no cover
    """``f_a - W_a⁺ W_a f_a`` over the active grasps with the equal-sharing W⁺ (the orthogonal
    projection on the internal wrenches; payload.internal_part, reconfig.active_internal_part),
    zero rows for the others; f at f[o_f + 4i], the rest as :func:`_share` (the equal weights
    in W[o_ws + 80:o_ws + 80 + N]). ``out`` may not alias ``f``."""
    n_active = 0
    for i in range(N):
        if all_active or mask[o_mask + i]:
            n_active += 1
    F0 = F1 = F2 = F3 = 0.0
    for i in range(N):
        W[o_ws + _SC_W + i] = 1.0 / max(n_active, 1)
        if all_active or mask[o_mask + i]:
            o = o_f + 4 * i
            F0 += f[o]
            F1 += f[o + 1]
            F2 += f[o + 2]
            F3 += -r[o_r + 3 * i + 1] * f[o] + r[o_r + 3 * i] * f[o + 1] + f[o + 3]
    _share(
        r, o_r, W, o_ws + _SC_W, mask, o_mask, all_active, N, F0, F1, F2, F3, W, o_ws, out, o_out
    )
    for i in range(N):
        if all_active or mask[o_mask + i]:
            for a in range(4):
                out[o_out + 4 * i + a] = f[o_f + 4 * i + a] - out[o_out + 4 * i + a]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _lever_arms(
    lay: IntArray, fb: FloatArray, fr: FloatArray, N: int, beta: float, o_out: int
) -> None:  # pragma: no cover
    """Lever arms ``r_i = R_WO p_i`` (world-aligned) of the grasps at object yaw β into
    fr[o_out + 3i] (payload.grasp_map_blocks)."""
    c, s = np.cos(beta), np.sin(beta)
    op = lay[F_P_GRASP, 0]
    for i in range(N):
        px, py, pz = fb[op + 3 * i], fb[op + 3 * i + 1], fb[op + 3 * i + 2]
        fr[o_out + 3 * i] = c * px - s * py
        fr[o_out + 3 * i + 1] = s * px + c * py
        fr[o_out + 3 * i + 2] = pz


def _as_mask(active: MaskArray) -> IntArray:
    return np.ascontiguousarray(active, dtype=np.int64).reshape(-1)


def load_share(
    r: FloatArray, alpha: FloatArray, active: MaskArray, F_o: FloatArray, f: FloatArray
) -> None:
    """``f = W⁺ F_o`` over the active grasps (:func:`_share`) for Python callers: lever arms
    ``r`` (N, 3), weights ``alpha`` (N,), ``active`` (N,) mask, ``F_o`` (4,); writes f (N, 4)."""
    N = int(np.shape(r)[0])
    rb = np.ascontiguousarray(r, dtype=np.float64).reshape(-1)
    ab = np.ascontiguousarray(alpha, dtype=np.float64).reshape(-1)
    F = np.asarray(F_o, dtype=np.float64).reshape(4)
    ws = np.zeros(SCRATCH_SIZE + 5 * N)
    _share(
        rb, 0, ab, 0, _as_mask(active), 0, False, N,
        float(F[0]), float(F[1]), float(F[2]), float(F[3]), ws, 0, ws, SCRATCH_SIZE + N,
    )  # fmt: skip
    f[...] = ws[SCRATCH_SIZE + N :].reshape(N, 4)


def internal_part(r: FloatArray, active: MaskArray, f: FloatArray, out: FloatArray) -> None:
    """``f_a - W_a⁺ W_a f_a`` over the active grasps (:func:`_internal`) for Python callers:
    lever arms ``r`` (N, 3), ``active`` (N,) mask, ``f`` (N, 4); writes out (N, 4)."""
    N = int(np.shape(r)[0])
    rb = np.ascontiguousarray(r, dtype=np.float64).reshape(-1)
    fb = np.ascontiguousarray(f, dtype=np.float64).reshape(-1)
    ws = np.zeros(SCRATCH_SIZE + 5 * N)
    _internal(rb, 0, _as_mask(active), 0, False, N, fb, 0, ws, 0, ws, SCRATCH_SIZE + N)
    out[...] = ws[SCRATCH_SIZE + N :].reshape(N, 4)


# --------------------------------------------------------------------------------------------
# regressor
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _regress(
    lay: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    theta: FloatArray,
    b: int,
    cb: int,
    grav: float,
    with_s: bool,
    use_K: bool,
) -> None:  # pragma: no cover
    """The required net force ``F*_b = Y θ̂_b [+ K_b e]`` (eqs. 17-18) and (with_s) the
    adaptation's ``s_b = Y^T e``, ``e = V_r - V``, of estimate body b without forming Y
    (DESIGN §2, :func:`comanip.rigid_body.regressor`): ``Y = Y(dV_r, V_r, ω, g)`` with dV_r,
    V_r, V (ω its angular part) the rows cb of fb's dV_r, V_r, V, ``g = grav R_W[cb]^T e_z``,
    θ̂_b = theta[b]; into the frame's F_star and s_theta rows b.

    With lin = a + ω × u + g, c = ω × w_r, β = α + c (dV_r = [a; α], V_r = [u; w_r]), h = θ[1:4]
    (m r) and the inertia about the origin I_A = [[θ5+θ6+θ10, -θ7, -θ8], [., θ4+θ6+θ11, -θ9],
    [., ., θ4+θ5+θ12]]:

        f = θ0 lin + α × h + ω × (w_r × h)
        n = h × lin + I_A β + ω × (I_A w_r) - (θ4 + θ5 + θ6) c

    (the columns of the readable regressor summed against θ), and Y^T e column by column."""
    # Every array's last use is unconditional (the layout and the float buffer read up front,
    # the frame written last): numba then prunes the reference-count pair of each array
    # argument, which a last use inside a branch keeps (an atomic call each, per body).
    o_dV, o_Vr, o_V = lay[F_DV_R, 0] + 6 * cb, lay[F_V_R, 0] + 6 * cb, lay[F_V, 0] + 6 * cb
    oR = lay[F_R_W, 0] + 9 * cb
    oK = lay[F_K_DIAG, 0] + 6 * b
    o_F, o_s = lay[R_F_STAR, 0] + 6 * b, lay[R_S_THETA, 0] + N_PARAMETERS * b
    # offsets are never negative: clamped (not an early return, which would be a second exit
    # and keep the reference counting) so that LLVM knows it (module docstring)
    b, o_dV, o_Vr, o_V, oR = max(b, 0), max(o_dV, 0), max(o_Vr, 0), max(o_V, 0), max(oR, 0)
    o_F, o_s, oK = max(o_F, 0), max(o_s, 0), max(oK, 0)
    g0, g1, g2 = grav * fb[oR + 6], grav * fb[oR + 7], grav * fb[oR + 8]
    a0, a1, a2 = fb[o_dV], fb[o_dV + 1], fb[o_dV + 2]
    al0, al1, al2 = fb[o_dV + 3], fb[o_dV + 4], fb[o_dV + 5]
    u0, u1, u2 = fb[o_Vr], fb[o_Vr + 1], fb[o_Vr + 2]
    v0, v1, v2 = fb[o_Vr + 3], fb[o_Vr + 4], fb[o_Vr + 5]
    x0, x1, x2 = fb[o_V], fb[o_V + 1], fb[o_V + 2]
    w0, w1, w2 = fb[o_V + 3], fb[o_V + 4], fb[o_V + 5]
    K0, K1, K2 = fb[oK], fb[oK + 1], fb[oK + 2]  # read always (the buffers have K_diag)
    K3, K4, K5 = fb[oK + 3], fb[oK + 4], fb[oK + 5]
    l0 = a0 + w1 * u2 - w2 * u1 + g0
    l1 = a1 + w2 * u0 - w0 * u2 + g1
    l2 = a2 + w0 * u1 - w1 * u0 + g2
    c0 = w1 * v2 - w2 * v1
    c1 = w2 * v0 - w0 * v2
    c2 = w0 * v1 - w1 * v0
    b0, b1, b2 = al0 + c0, al1 + c1, al2 + c2
    m, h0, h1, h2 = theta[b, 0], theta[b, 1], theta[b, 2], theta[b, 3]
    sxx, syy, szz = theta[b, 4], theta[b, 5], theta[b, 6]
    Ixx = syy + szz + theta[b, 10]
    Iyy = sxx + szz + theta[b, 11]
    Izz = sxx + syy + theta[b, 12]
    Ixy, Ixz, Iyz = -theta[b, 7], -theta[b, 8], -theta[b, 9]
    tr = sxx + syy + szz
    # w_r × h, then ω × (w_r × h)
    p0 = v1 * h2 - v2 * h1
    p1 = v2 * h0 - v0 * h2
    p2 = v0 * h1 - v1 * h0
    F0 = m * l0 + (al1 * h2 - al2 * h1) + (w1 * p2 - w2 * p1)
    F1 = m * l1 + (al2 * h0 - al0 * h2) + (w2 * p0 - w0 * p2)
    F2 = m * l2 + (al0 * h1 - al1 * h0) + (w0 * p1 - w1 * p0)
    # I_A β and I_A w_r
    k0 = Ixx * b0 + Ixy * b1 + Ixz * b2
    k1 = Ixy * b0 + Iyy * b1 + Iyz * b2
    k2 = Ixz * b0 + Iyz * b1 + Izz * b2
    j0 = Ixx * v0 + Ixy * v1 + Ixz * v2
    j1 = Ixy * v0 + Iyy * v1 + Iyz * v2
    j2 = Ixz * v0 + Iyz * v1 + Izz * v2
    F3 = (h1 * l2 - h2 * l1) + k0 + (w1 * j2 - w2 * j1) - tr * c0
    F4 = (h2 * l0 - h0 * l2) + k1 + (w2 * j0 - w0 * j2) - tr * c1
    F5 = (h0 * l1 - h1 * l0) + k2 + (w0 * j1 - w1 * j0) - tr * c2
    ef0, ef1, ef2 = u0 - x0, u1 - x1, u2 - x2
    en0, en1, en2 = v0 - w0, v1 - w1, v2 - w2
    if use_K:
        F0, F1, F2 = F0 + K0 * ef0, F1 + K1 * ef1, F2 + K2 * ef2
        F3, F4, F5 = F3 + K3 * en0, F4 + K4 * en1, F5 + K5 * en2
    if with_s:
        fr[o_s] = l0 * ef0 + l1 * ef1 + l2 * ef2
        # columns 1-3: -α × e_f + w_r × (ω × e_f) + lin × e_n
        q0 = w1 * ef2 - w2 * ef1
        q1 = w2 * ef0 - w0 * ef2
        q2 = w0 * ef1 - w1 * ef0
        fr[o_s + 1] = -(al1 * ef2 - al2 * ef1) + (v1 * q2 - v2 * q1) + (l1 * en2 - l2 * en1)
        fr[o_s + 2] = -(al2 * ef0 - al0 * ef2) + (v2 * q0 - v0 * q2) + (l2 * en0 - l0 * en2)
        fr[o_s + 3] = -(al0 * ef1 - al1 * ef0) + (v0 * q1 - v1 * q0) + (l0 * en1 - l1 * en0)
        # columns 4-12 from K_j . e_n = L(β)_j . e_n - L(w_r)_j . (ω × e_n), j = xx..yz
        z0 = w1 * en2 - w2 * en1
        z1 = w2 * en0 - w0 * en2
        z2 = w0 * en1 - w1 * en0
        kxx = b0 * en0 - v0 * z0
        kyy = b1 * en1 - v1 * z1
        kzz = b2 * en2 - v2 * z2
        kxy = b1 * en0 + b0 * en1 - (v1 * z0 + v0 * z1)
        kxz = b2 * en0 + b0 * en2 - (v2 * z0 + v0 * z2)
        kyz = b2 * en1 + b1 * en2 - (v2 * z1 + v1 * z2)
        ce = c0 * en0 + c1 * en1 + c2 * en2
        fr[o_s + 4] = kyy + kzz - ce
        fr[o_s + 5] = kxx + kzz - ce
        fr[o_s + 6] = kxx + kyy - ce
        fr[o_s + 7] = -kxy
        fr[o_s + 8] = -kxz
        fr[o_s + 9] = -kyz
        fr[o_s + 10] = kxx
        fr[o_s + 11] = kyy
        fr[o_s + 12] = kzz
    fr[o_F], fr[o_F + 1], fr[o_F + 2] = F0, F1, F2
    fr[o_F + 3], fr[o_F + 4], fr[o_F + 5] = F3, F4, F5


def regress(
    dV: FloatArray, V_r: FloatArray, V: FloatArray, g: FloatArray, theta: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``(Y θ, Y^T (V_r - V))`` of one body with ``Y = Y(dV, V_r, V[3:], g)`` through the
    kernel :func:`_regress` (for tests: the readable regressor is the oracle)."""
    R = np.zeros((1, 3, 3))
    R[0, 2] = g  # g = grav R^T e_z with grav = 1
    rows = {"dV_r": dV, "V_r": V_r, "V": V}
    floats: dict[str, NDArray[np.generic]] = {k: np.reshape(v, (1, 6)) for k, v in rows.items()}
    floats["R_W"] = R
    floats["K_diag"] = np.zeros((1, 6))  # read (not used) without K
    p = Packed({}, floats, {"F_star": np.zeros((1, 6)), "s_theta": np.zeros((1, N_PARAMETERS))})
    th = np.ascontiguousarray(theta, dtype=np.float64).reshape(1, N_PARAMETERS)
    fb, fr = np.asarray(p.fb, dtype=np.float64), np.asarray(p.frame_buffers[0], dtype=np.float64)
    _regress(p.layout, fb, fr, th, 0, 0, 1.0, True, False)
    return p.frames[0]["F_star"][0].copy(), p.frames[0]["s_theta"][0].copy()


# --------------------------------------------------------------------------------------------
# the VDC step (paper, zhu, fixed, oracle)
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _grasp_targets(
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    i: int,
    lam: float,
    free: bool,
) -> tuple[float, float, float, float, float, float, float, float]:  # pragma: no cover
    """Robot i's required grasp velocity ``V_g_r = W_i^T V_o_r`` and its derivative
    ``W_i^T dV_o_r - β̇_r β̇ (r_x, r_y, 0, 0)`` (eq. 13), the object-side error
    ``W_i^T (V_o_r - V_o)`` into the frame; for a ``free`` robot (driven, grasp open) the
    position feedback on its own grasp (vdc._VDCBase._grasp_feedback); then the grasp velocity
    error ``s_i = V_g_r - J_i ζ_i`` into the frame. Needs :func:`_kinematics` first."""
    ovr, odvr, oVo, oXo = lay[R_V_O_R, 0], lay[R_DV_O_R, 0], lay[F_V_O, 0], lay[F_X_O, 0]
    o_r = lay[R_R, 0] + 3 * i
    # every offset first, one guard: a second return after the stores below would keep
    # numba's reference counting of the array arguments (one exit otherwise)
    oe = lay[R_OSE, 0] + 4 * i
    d0 = ib[lay[I_DOF_START, 0] + i]
    nd = ib[lay[I_DOF_START, 0] + i + 1] - d0
    oz = lay[R_ZETA, 0] + d0
    ndm = lay[R_J_I, 3]
    oJ = lay[R_J_I, 0] + i * 4 * ndm
    e = ib[lay[I_BODY_START, 0] + i] + ib[lay[I_N_JOINTS, 0] + i] + 1
    oRE, opE = lay[F_R_W, 0] + 9 * e, lay[F_P_W, 0] + 3 * e
    ogy = lay[F_GRASP_YAW, 0] + i
    os_ = lay[R_S, 0] + 4 * i
    if (
        i < 0
        or ovr < 0
        or odvr < 0
        or oVo < 0
        or oXo < 0
        or o_r < 0
        or oe < 0
        or d0 < 0
        or oz < 0
        or ndm < 0
        or oJ < 0
        or oRE < 0
        or opE < 0
        or ogy < 0
        or os_ < 0
    ):
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0  # offsets >= 0 (module docstring)
    rx, ry = fr[o_r], fr[o_r + 1]
    bd = fb[oVo + 3]
    V3 = fr[ovr + 3]
    g0 = fr[ovr] - ry * V3
    g1 = fr[ovr + 1] + rx * V3
    g2 = fr[ovr + 2]
    g3 = V3
    dV3 = fr[odvr + 3]
    dg0 = fr[odvr] - ry * dV3 - (V3 * bd) * rx
    dg1 = fr[odvr + 1] + rx * dV3 - (V3 * bd) * ry
    dg2 = fr[odvr + 2]
    dg3 = dV3
    e3 = V3 - bd
    fr[oe] = (fr[ovr] - fb[oVo]) - ry * e3
    fr[oe + 1] = (fr[ovr + 1] - fb[oVo + 1]) + rx * e3
    fr[oe + 2] = fr[ovr + 2] - fb[oVo + 2]
    fr[oe + 3] = e3
    Jz0 = Jz1 = Jz2 = Jz3 = 0.0
    for j in range(nd):
        z = fr[oz + j]
        Jz0 += fr[oJ + j] * z
        Jz1 += fr[oJ + ndm + j] * z
        Jz2 += fr[oJ + 2 * ndm + j] * z
        Jz3 += fr[oJ + 3 * ndm + j] * z
    # what the open-grasp feedback reads, read unconditionally (the arrays' last uses outside
    # the branch: numba prunes their reference counting)
    R0, R1, R3, R4 = fb[oRE], fb[oRE + 1], fb[oRE + 3], fb[oRE + 4]
    pE0, pE1, pE2 = fb[opE], fb[opE + 1], fb[opE + 2]
    X0, X1, X2, X3 = fb[oXo], fb[oXo + 1], fb[oXo + 2], fb[oXo + 3]
    Vo0, Vo1, Vo2 = fb[oVo], fb[oVo + 1], fb[oVo + 2]
    gyaw = fb[ogy]
    rz = fr[o_r + 2]
    if free:
        yaw = np.arctan2(R3 - R1, R0 + R4)
        g0 += lam * (X0 + rx - pE0)
        g1 += lam * (X1 + ry - pE1)
        g2 += lam * (X2 + rz - pE2)
        g3 += lam * _wrap(X3 + gyaw - yaw)
        dg0 += lam * ((Vo0 - ry * bd) - Jz0)
        dg1 += lam * ((Vo1 + rx * bd) - Jz1)
        dg2 += lam * (Vo2 - Jz2)
        dg3 += lam * (bd - Jz3)
    fr[os_], fr[os_ + 1], fr[os_ + 2], fr[os_ + 3] = g0 - Jz0, g1 - Jz1, g2 - Jz2, g3 - Jz3
    return g0, g1, g2, g3, dg0, dg1, dg2, dg3


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def controller_advance(
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr: FloatArray,
    theta: FloatArray,
    f_internal: FloatArray,
) -> int:  # pragma: no cover
    """One VDC control step (vdc module docstring, steps 1-6; DESIGN §5) over packed buffers;
    callable from Python (:meth:`comanip.control.vdc._VDCBase.step`) and from another
    ``@njit`` function (fused with the compiled plant's ``plant_advance``: comanip.fused_loop).

    Contract -- arrays in, torques out, estimates updated in place:

    * the buffers come from :func:`pack_vdc` (``Packed.layout``, ``.ib``, ``.fb``, one of
      ``.frame_buffers``); field rows are the module's ``I_*``, ``F_*``, ``R_*`` constants;
    * in: the frame's ``q``, ``zeta`` (flat, robot i's ``(x, y, heading, q_1..n)`` at
      ``q_start[i]`` and ``(v, ω, q̇_1..n)`` at ``dof_start[i]``) and ``f_meas`` (N, 4);
      fb's ``X_o``, ``V_o`` and the desired ``X_d``, ``V_d``, ``A_d`` at this step's time (the
      caller evaluates its trajectory); ib's masks ``active``, ``commanded``, ``frozen`` and
      ``flags[FLAG_NOMINAL]``, ``flags[FLAG_F_MEAS]``; ``theta`` (B, 13) the estimates θ̂_k,
      ``f_internal`` (N, 4) the internal-wrench feedback's state;
    * out: the frame's ``tau`` (flat, dof layout) and every other frame field
      (``theta_used`` the estimates the command used, θ̂_k: a caller that must undo an OK
      step restores ``theta`` from it); ``theta`` holds θ̂_{k+1} =
      ``clip(θ̂_k + T ρ Y^T (V_r - V))`` (if adapting); ``f_internal`` updated;
    * returns OK, or SINGULAR (the robot in ib ``info``) / NOT_FINITE (the flat index of the
      first non-finite entry of ``s_theta`` in ``info``): ``theta`` and ``f_internal`` are then
      unchanged, the torques invalid, and the caller must stop.
    """
    N = lay[I_N_JOINTS, 1]
    ofl = lay[I_FLAGS, 0]
    nominal = ib[ofl + FLAG_NOMINAL] != 0
    adapt = ib[ofl + FLAG_ADAPT] != 0
    use_gamma = ib[ofl + FLAG_GAMMA] != 0
    use_K = ib[ofl + FLAG_K] != 0
    use_damping = ib[ofl + FLAG_DAMPING] != 0
    osc = lay[F_SCALARS, 0]
    lam, grav = fb[osc + S_LAM], fb[osc + S_GRAVITY]
    oXo, oVo, oXd, oVd, oAd = (
        lay[F_X_O, 0],
        lay[F_V_O, 0],
        lay[F_X_D, 0],
        lay[F_V_D, 0],
        lay[F_A_D, 0],
    )
    ovr, odvr = lay[R_V_O_R, 0], lay[R_DV_O_R, 0]
    oFs, oSt = lay[R_F_STAR, 0], lay[R_S_THETA, 0]
    oRW, oV, oVr, odVr = lay[F_R_W, 0], lay[F_V, 0], lay[F_V_R, 0], lay[F_DV_R, 0]
    oact, ocmd = lay[I_ACTIVE, 0], lay[I_COMMANDED, 0]
    oth_row = lay[I_THETA_ROW, 0]
    if (
        N < 0
        or ofl < 0
        or osc < 0
        or oXo < 0
        or oVo < 0
        or oXd < 0
        or oVd < 0
        or oAd < 0
        or ovr < 0
        or odvr < 0
        or oFs < 0
        or oSt < 0
        or oRW < 0
        or oV < 0
        or oVr < 0
        or odVr < 0
        or oact < 0
        or ocmd < 0
        or oth_row < 0
    ):
        return NOT_FINITE  # offsets are never negative: tells LLVM (module docstring)
    # 1. required object motion (eq. 9)
    for a in range(4):
        e = fb[oXd + a] - fb[oXo + a]
        if a == 3:
            e = _wrap(e)
        fr[ovr + a] = fb[oVd + a] + lam * e
        fr[odvr + a] = fb[oAd + a] + lam * (fb[oVd + a] - fb[oVo + a])
    # 2. the object as a 6-D body in O (estimate row 0): its R_WO, V_O, V_O_r, dV_O_r in the
    # chain arrays' extra last row
    c, s_ = np.cos(fb[oXo + 3]), np.sin(fb[oXo + 3])
    vx = c * fr[ovr] + s_ * fr[ovr + 1]
    vy = -s_ * fr[ovr] + c * fr[ovr + 1]
    ax = c * fr[odvr] + s_ * fr[odvr + 1]
    ay = -s_ * fr[odvr] + c * fr[odvr + 1]
    bd = fb[oVo + 3]
    C = lay[F_P_W, 1]
    o = oRW + 9 * C
    fb[o], fb[o + 1], fb[o + 2] = c, -s_, 0.0
    fb[o + 3], fb[o + 4], fb[o + 5] = s_, c, 0.0
    fb[o + 6], fb[o + 7], fb[o + 8] = 0.0, 0.0, 1.0
    o = odVr + 6 * C
    fb[o], fb[o + 1], fb[o + 2] = ax + bd * vy, ay - bd * vx, fr[odvr + 2]
    fb[o + 3], fb[o + 4], fb[o + 5] = 0.0, 0.0, fr[odvr + 3]
    o = oVr + 6 * C
    fb[o], fb[o + 1], fb[o + 2] = vx, vy, fr[ovr + 2]
    fb[o + 3], fb[o + 4], fb[o + 5] = 0.0, 0.0, fr[ovr + 3]
    o = oV + 6 * C
    fb[o] = c * fb[oVo] + s_ * fb[oVo + 1]
    fb[o + 1] = -s_ * fb[oVo] + c * fb[oVo + 1]
    fb[o + 2], fb[o + 3], fb[o + 4], fb[o + 5] = fb[oVo + 2], 0.0, 0.0, bd

    # 4. grasps and every robot's forward recursion
    o_r = lay[R_R, 0]
    _lever_arms(lay, fb, fr, N, fb[oXo + 3], o_r)
    ocond = lay[R_COND, 0]
    max_condition = fb[osc + S_MAX_CONDITION]
    worst = -1
    worst_cond = -1.0
    for i in range(N):
        n = ib[lay[I_N_JOINTS, 0] + i]
        free = (not nominal) and (ib[oact + i] == 0) and (ib[ocmd + i] != 0)
        _kinematics(lay, ib, fb, fr, i)
        cnd = _right_inverse(lay, fb, fr, i, n + 2)
        fr[ocond + i] = cnd
        checked = nominal or ib[ocmd + i] != 0
        if checked and not cnd <= max_condition:
            cw = np.inf if np.isnan(cnd) else cnd
            if cw > worst_cond:
                worst, worst_cond = i, cw
        g0, g1, g2, g3, dg0, dg1, dg2, dg3 = _grasp_targets(lay, ib, fb, fr, i, lam, free)
        _required(lay, ib, fb, fr, i, g0, g1, g2, g3, dg0, dg1, dg2, dg3)
    # every body's F* = Y θ̂ [+ K (V_r - V)] and s_θ = Y^T (V_r - V), and in the same pass
    # (step 6, the adaptation after the command: the command uses θ̂_k, kept in theta_used)
    # θ̂_{k+1} = clip(θ̂_k + T ρ s_θ) (adaptation.projected_step); a non-finite s_θ puts the
    # bodies already updated back
    B = theta.shape[0]
    obr, ofz = lay[I_BODY_ROW, 0], lay[I_FROZEN, 0]
    oused, orho, olo, oup = lay[R_THETA_USED, 0], lay[F_RHO, 0], lay[F_LOWER, 0], lay[F_UPPER, 0]
    if obr < 0 or ofz < 0 or oused < 0 or orho < 0 or olo < 0 or oup < 0:
        return NOT_FINITE  # offsets are never negative: tells LLVM (module docstring)
    dt = fb[osc + S_PERIOD]
    update = adapt and worst < 0  # a singular step changes no estimate
    for b in range(B):
        _regress(lay, fb, fr, theta, b, ib[obr + b], grav, adapt, use_K)
        # assignment, not a product: a robot not commanded may carry NaN
        frozen = adapt and not nominal and ib[ofz + b] != 0
        base = N_PARAMETERS * b
        if frozen:
            for a in range(N_PARAMETERS):
                fr[oSt + base + a] = 0.0
        for a in range(N_PARAMETERS):
            fr[oused + base + a] = theta[b, a]
        if update:
            # the body's 13 updates without a branch per element (one finiteness check per
            # body after them); a non-finite entry puts bodies 0..b back from theta_used
            finite = True
            for a in range(N_PARAMETERS):
                k = base + a
                sv = fr[oSt + k]
                finite &= np.isfinite(sv)
                v = fr[oused + k] + dt * fb[orho + k] * sv
                theta[b, a] = min(max(v, fb[olo + k]), fb[oup + k])
            if not finite:
                bad = base
                while np.isfinite(fr[oSt + bad]):
                    bad += 1
                for kk in range(base + N_PARAMETERS):
                    theta[kk // N_PARAMETERS, kk % N_PARAMETERS] = fr[oused + kk]
                ib[lay[I_INFO, 0]] = bad
                return NOT_FINITE
    if worst >= 0:
        ib[lay[I_INFO, 0]] = worst
        return SINGULAR

    # 2-3. object wrench world-aligned (roll/pitch rows dropped), f_d = W⁺ F_o_r + f_int
    F0 = c * fr[oFs] - s_ * fr[oFs + 1]
    F1 = s_ * fr[oFs] + c * fr[oFs + 1]
    ofd, otip, osc_ws = lay[R_F_D, 0], lay[R_TIP, 0], lay[F_SCRATCH, 0]
    _share(
        fr, o_r, fb, lay[F_ALPHA, 0], ib, oact, nominal, N,
        F0, F1, fr[oFs + 2], fr[oFs + 5], fb, osc_ws, fr, ofd,
    )  # fmt: skip
    otmp = lay[F_F_TMP, 0]
    if ofd < 0 or otip < 0 or osc_ws < 0 or otmp < 0:
        return NOT_FINITE  # offsets are never negative: tells LLVM (module docstring)
    if ib[ofl + FLAG_F_INT] != 0:
        _internal(fr, o_r, ib, oact, nominal, N, fb, lay[F_F_INT, 0], fb, osc_ws, fb, otmp)
        for k in range(4 * N):
            fr[ofd + k] += fb[otmp + k]
    for k in range(4 * N):
        fr[otip + k] = fr[ofd + k]
    # optional internal-wrench feedback on measured grasp wrenches (VDCSettings)
    gain = fb[osc + S_INTERNAL_GAIN]
    if gain > 0.0 and ib[ofl + FLAG_F_MEAS] != 0:
        ofm, oci = lay[R_F_MEAS, 0], otmp + 4 * N
        # c_int = f_internal + gain (f_d - f_meas) in f_tmp[0], its internal part in f_tmp[1]
        for i in range(N):
            for a in range(4):
                fb[otmp + 4 * i + a] = f_internal[i, a] + gain * (
                    fr[ofd + 4 * i + a] - fr[ofm + 4 * i + a]
                )
        _internal(fr, o_r, ib, oact, nominal, N, fb, otmp, fb, osc_ws, fb, oci)
        for i in range(N):
            for a in range(4):
                v = fb[oci + 4 * i + a]
                f_internal[i, a] = v
                fr[otip + 4 * i + a] += v

    # 5. backward recursion from the tip loads, torques
    ogam, os_, ou, ozr, oz = (
        lay[F_GAMMA, 0],
        lay[R_S, 0],
        lay[R_U, 0],
        lay[R_ZETA_R, 0],
        lay[R_ZETA, 0],
    )
    odmp, ods, otau = lay[F_DAMPING, 0], lay[I_DOF_START, 0], lay[R_TAU, 0]
    if ogam < 0 or os_ < 0 or ou < 0 or ozr < 0 or oz < 0 or odmp < 0 or ods < 0 or otau < 0:
        return NOT_FINITE  # offsets are never negative: tells LLVM (module docstring)
    for i in range(N):
        if use_gamma:
            for a in range(4):
                fr[otip + 4 * i + a] += fb[ogam + 4 * i + a] * fr[os_ + 4 * i + a]
        o = otip + 4 * i
        _backward(lay, ib, fb, fr, i, ib[oth_row + i], fr[o], fr[o + 1], fr[o + 2], fr[o + 3])
        if use_damping:
            for d in range(ib[ods + i], ib[ods + i + 1]):
                fr[ou + d] += fb[odmp + d] * (fr[ozr + d] - fr[oz + d])
        _actuate(lay, ib, fb, fr, i)
        if not (nominal or ib[ocmd + i] != 0):
            for d in range(ib[ods + i], ib[ods + i + 1]):
                fr[otau + d] = 0.0
    return OK


# --------------------------------------------------------------------------------------------
# the grasp PD (baselines.GraspPD) and the safe stop
# --------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def pd_step(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray
) -> None:  # pragma: no cover
    """The grasp PD with gravity compensation (baselines module docstring) of every robot over
    packed buffers (:func:`pack_pd`); results in the frame's tau, u, F_cut, tip, f_d (the weight
    shares) and s.

    ``f_share = W⁺ (0, 0, weight, 0)`` over the active grasps at the measured pose, the grasp
    poses and velocities of the desired motion, ``u_i = G_i(q_i) + J_i^T (f_share,i + K_p e_x +
    K_d s_i)`` by the backward recursion with every body's net force its gravity wrench."""
    N = lay[I_N_JOINTS, 1]
    nominal = ib[lay[I_FLAGS, 0] + FLAG_NOMINAL] != 0
    osc = lay[F_SCALARS, 0]
    grav = fb[osc + S_GRAVITY]
    oXo, oXd, oVd = lay[F_X_O, 0], lay[F_X_D, 0], lay[F_V_D, 0]
    o_r, ofd, os_, otip = lay[R_R, 0], lay[R_F_D, 0], lay[R_S, 0], lay[R_TIP, 0]
    oact, ocmd = lay[I_ACTIVE, 0], lay[I_COMMANDED, 0]
    oKp, oKd = lay[F_KP, 0], lay[F_KD, 0]
    _lever_arms(lay, fb, fr, N, fb[oXo + 3], o_r)
    _share(
        fr, o_r, fb, lay[F_ALPHA, 0], ib, oact, nominal, N,
        0.0, 0.0, fb[osc + S_WEIGHT], 0.0, fb, lay[F_SCRATCH, 0], fr, ofd,
    )  # fmt: skip
    cd, sd = np.cos(fb[oXd + 3]), np.sin(fb[oXd + 3])
    op, ods = lay[F_P_GRASP, 0], lay[I_DOF_START, 0]
    ndm = lay[R_J_I, 3]
    for i in range(N):
        n = ib[lay[I_N_JOINTS, 0] + i]
        e = ib[lay[I_BODY_START, 0] + i] + n + 1
        _kinematics(lay, ib, fb, fr, i)
        # the grasp at the desired pose: lever arm r_d, velocity W_i(r_d)^T V_d
        px, py = fb[op + 3 * i], fb[op + 3 * i + 1]
        rx, ry, rz = cd * px - sd * py, sd * px + cd * py, fb[op + 3 * i + 2]
        Vd3 = fb[oVd + 3]
        vg0, vg1, vg2, vg3 = fb[oVd] - ry * Vd3, fb[oVd + 1] + rx * Vd3, fb[oVd + 2], Vd3
        oz = lay[R_ZETA, 0] + ib[ods + i]
        oJ = lay[R_J_I, 0] + i * 4 * ndm
        Jz0 = Jz1 = Jz2 = Jz3 = 0.0
        for j in range(n + 2):
            z = fr[oz + j]
            Jz0 += fr[oJ + j] * z
            Jz1 += fr[oJ + ndm + j] * z
            Jz2 += fr[oJ + 2 * ndm + j] * z
            Jz3 += fr[oJ + 3 * ndm + j] * z
        o = os_ + 4 * i
        fr[o], fr[o + 1], fr[o + 2], fr[o + 3] = vg0 - Jz0, vg1 - Jz1, vg2 - Jz2, vg3 - Jz3
        opE, oRE = lay[F_P_W, 0] + 3 * e, lay[F_R_W, 0] + 9 * e
        ot = otip + 4 * i
        fr[ot] = fr[ofd + 4 * i] + fb[oKp] * (fb[oXd] + rx - fb[opE]) + fb[oKd] * fr[o]
        fr[ot + 1] = (
            fr[ofd + 4 * i + 1]
            + fb[oKp + 1] * (fb[oXd + 1] + ry - fb[opE + 1])
            + (fb[oKd + 1] * fr[o + 1])
        )
        fr[ot + 2] = (
            fr[ofd + 4 * i + 2]
            + fb[oKp + 2] * (fb[oXd + 2] + rz - fb[opE + 2])
            + (fb[oKd + 2] * fr[o + 2])
        )
        yaw_d = fb[oXd + 3] + fb[lay[F_GRASP_YAW, 0] + i]
        yaw_d = np.arctan2(np.sin(yaw_d), np.cos(yaw_d))
        e_yaw = _wrap(yaw_d - np.arctan2(fb[oRE + 3], fb[oRE]))
        fr[ot + 3] = fr[ofd + 4 * i + 3] + fb[oKp + 3] * e_yaw + fb[oKd + 3] * fr[o + 3]
        row0 = ib[lay[I_THETA_ROW, 0] + i]
        _gravity_star(lay, ib, fb, fr, i, row0, grav)
        _backward(lay, ib, fb, fr, i, row0, fr[ot], fr[ot + 1], fr[ot + 2], fr[ot + 3])
        _actuate(lay, ib, fb, fr, i)
        if ib[ocmd + i] == 0:
            for d in range(ib[ods + i], ib[ods + i + 1]):
                fr[lay[R_TAU, 0] + d] = 0.0


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def safe_stop_command(
    lay: IntArray, ib: IntArray, fb: FloatArray, fr: FloatArray
) -> None:  # pragma: no cover
    """The safe stop of the one robot of :func:`pack_safe_stop`'s buffers (safe_stop module
    docstring): gravity compensation with the estimates by the backward recursion, braking of
    (v, ω), a PD about ``q_hold`` on the arm; the frame's q, zeta in, u and tau out."""
    osc = lay[F_SCALARS, 0]
    ou, oq, oz, oh = lay[R_U, 0], lay[R_Q, 0], lay[R_ZETA, 0], lay[F_Q_HOLD, 0]
    Kp, Kd = fb[osc + S_KP], fb[osc + S_KD]
    # one robot; a loop, so that the helpers see the robot index as a variable, as from the
    # other steps (a constant argument would compile them once more)
    for i in range(lay[I_N_JOINTS, 1]):
        row0 = ib[lay[I_THETA_ROW, 0] + i]
        _kinematics(lay, ib, fb, fr, i)
        _gravity_star(lay, ib, fb, fr, i, row0, fb[osc + S_GRAVITY])
        # a zero tip load: _backward maps the 4-D load (all zero) to a zero wrench in E
        _backward(lay, ib, fb, fr, i, row0, 0.0, 0.0, 0.0, 0.0)
        fr[ou] -= fb[osc + S_K_V] * fr[oz]
        fr[ou + 1] -= fb[osc + S_K_OMEGA] * fr[oz + 1]
        for j in range(2, lay[R_U, 1]):
            fr[ou + j] += Kp * (fb[oh + j - 2] - fr[oq + j + 1]) - Kd * fr[oz + j]
        _actuate(lay, ib, fb, fr, i)
