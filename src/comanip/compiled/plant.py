"""The compiled plant: :class:`CompiledPlant`, the public interface of :class:`comanip.plant.Plant`
over the numba kernels of :mod:`comanip.compiled._kernels` (formulation: :mod:`comanip.compiled`).

The Python layer is thin: the torques are mapped to generalized forces, the state is packed into
one preallocated flat vector, and one kernel call does a whole step (or one evaluation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from comanip.compiled import _kernels as kern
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
from comanip.robots.description import MobileManipulator
from comanip.signals import Measurement

__all__ = ["CompiledPlant", "build_params"]

FloatArray = NDArray[np.float64]

_K = kern.K


def _kern6() -> Any:
    """:mod:`comanip.compiled._sixdof`, imported on first use: a 4-DoF run does not pay for
    the 6-DoF kernels' import (numba dispatchers, the SO(3) maps, the stale-cache check)."""
    from comanip.compiled import _sixdof

    return _sixdof


_METHODS = {"rk4": kern.RK4, "semi_implicit_euler": kern.SEMI_IMPLICIT_EULER}


def build_params(
    robots: Sequence[MobileManipulator],
    payload: Payload,
    gravity: float,
    baumgarte: tuple[float, float],
    singularity_tolerance: float,
) -> tuple[kern.Params, int]:
    """The flat parameter arrays of the kernels (layout: :class:`_kernels.Params`; for a 6-DoF
    payload :mod:`comanip.compiled._sixdof`'s) from the frozen descriptions, and the size of
    the flat state ``y = [q_1, ζ_1, ..., q_N, ζ_N, X_o, V_o]``."""
    six = payload.task_dim == 6
    kern6 = _kern6() if six else None
    N = len(robots)
    nmax = max(r.n_joints for r in robots)
    ints = np.zeros((N, 2 + nmax), dtype=np.int64)
    rows = np.zeros((N, 10 * nmax + (16 if six else 13), 3))
    base_b = 5 * nmax
    base_t = 10 * nmax + 5
    o = 0
    for i, r in enumerate(robots):
        ints[i, 0] = r.n_joints
        ints[i, 1] = o
        o += r.nq + r.n_dof
        for k, joint in enumerate(r.arm.joints):
            ints[i, 2 + k] = 1 if joint.prismatic else 0
            rows[i, 5 * k] = joint.axis
            if k == 0:  # joint 1 sits at mount ∘ origin in the platform frame
                rows[i, 1:4] = r.mount.R @ joint.origin.R
                rows[i, 4] = r.mount.p + r.mount.R @ joint.origin.p
            else:
                rows[i, 5 * k + 1 : 5 * k + 4] = joint.origin.R
                rows[i, 5 * k + 4] = joint.origin.p
        for b, body in enumerate(r.body_inertias()):
            rows[i, base_b + 5 * b, 0] = body.mass
            rows[i, base_b + 5 * b + 1] = body.com
            rows[i, base_b + 5 * b + 2 : base_b + 5 * b + 5] = body.inertia
        rows[i, base_t : base_t + 3] = r.arm.tip.R
        rows[i, base_t + 3] = r.arm.tip.p
        rows[i, base_t + 4 : base_t + 6, :2] = r.platform.wheel_map()
        rows[i, base_t + 6] = payload.grasps[i].position
        rows[i, base_t + 7, 0] = payload.grasps[i].yaw
        if six:
            rows[i, base_t + 8 : base_t + 11] = payload.grasps[i].rotation
    m = payload.inertia.mass
    alpha, beta = baumgarte
    if kern6 is not None:
        I_c = np.array(payload.inertia.inertia, dtype=float)
        glob = np.zeros(kern6.G_I + 18)
        glob[0] = m
        glob[8:12] = (gravity, alpha, beta, singularity_tolerance)
        glob[kern6.G_I : kern6.G_I + 9] = I_c.ravel()
        glob[kern6.G_I + 9 :] = np.linalg.inv(I_c).ravel()
        return kern.Params(ints, rows, glob), o + kern6.POSE + kern6.K6
    i_zz = payload.inertia.inertia[2, 2]
    glob = np.array(
        [m, m, m, i_zz, 0.0, 0.0, m * gravity, 0.0, gravity, alpha, beta, singularity_tolerance]
    )
    return kern.Params(ints, rows, glob), o + 2 * _K


def _workspace(N: int, nmax: int, size: int, task_dim: int = _K) -> kern.Workspace:
    """Scratch arrays (layout: :class:`_kernels.Workspace`, for k = 6
    :mod:`comanip.compiled._sixdof`'s)."""
    nd = nmax + 2
    if task_dim == 6:
        k = 6
        return kern.Workspace(
            body=np.zeros((nd, kern.NBF)),
            rob=np.zeros((N, nd, nd + k + 2)),
            jac=np.zeros((N, 7, nd)),
            vec=np.zeros((N, 7, k)),
            mat=np.zeros((N + 1, 3 * k + 1, k)),
            glob=np.zeros((2, k)),
            S=np.zeros(N, dtype=np.int64),
            stages=np.zeros((6, size)),
            aux=np.zeros((2, N, k)),
        )
    return kern.Workspace(
        body=np.zeros((nd, kern.NBF)),
        rob=np.zeros((N, nd, nd + 6)),
        jac=np.zeros((N, 5, nd)),
        vec=np.zeros((N, 5, _K)),
        mat=np.zeros((N + 1, 3 * _K + 1, _K)),
        glob=np.zeros((2, _K)),
        S=np.zeros(N, dtype=np.int64),
        stages=np.zeros((6, size)),
        aux=np.zeros((2, N, _K)),
    )


def _as_array(a: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise DimensionError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} must be finite, got {arr.tolist()}")
    return arr


class CompiledPlant:
    """N mobile manipulators rigidly constrained to one object, compiled (DESIGN §7).

    The same model, options, state (:class:`comanip.plant.PlantState`) and public interface as
    :class:`comanip.plant.Plant` (whose docstring defines the equations), evaluated by the numba
    kernels of :mod:`comanip.compiled` instead of Pinocchio.

    Parameters
    ----------
    robots, payload, gravity, baumgarte, singularity_tolerance
        As :class:`comanip.plant.Plant`. ``singularity_tolerance`` bounds the reciprocal
        condition number of the Jacobi-scaled system this plant factorises (module docstring of
        :mod:`comanip.compiled`).

    A payload with ``task_dim = 6`` builds a :class:`CompiledSixDofPlant` (as
    :class:`comanip.plant.Plant` builds a :class:`comanip.plant.SixDofPlant`).

    Raises
    ------
    ConfigError
        If the number of robots differs from the number of grasps or an option is out of range.
    """

    def __new__(cls, *args: Any, **options: Any) -> CompiledPlant:
        """``CompiledPlant(robots, payload)`` with ``payload.task_dim == 6`` builds a
        :class:`CompiledSixDofPlant`."""
        payload = args[1] if len(args) > 1 else options.get("payload")
        if cls is CompiledPlant and getattr(payload, "task_dim", 4) == 6:
            cls = CompiledSixDofPlant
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
        robots = tuple(robots)
        if payload.task_dim not in (4, 6):
            raise ModelError(f"payload.task_dim must be 4 or 6, got {payload.task_dim}")
        if len(robots) != payload.n_grasps:
            raise ConfigError(
                f"robots: {len(robots)} given but the payload has {payload.n_grasps} grasps; "
                "one robot per grasp is required"
            )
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
        self._params, self._size = build_params(
            robots, payload, self.gravity, self.baumgarte, self.singularity_tolerance
        )
        self._nmax = max(r.n_dof for r in robots)
        self._k = payload.task_dim  # task rows per grasp (the wrench size)
        self._px = payload.pose_size  # numbers of X_o
        self._work = _workspace(self.n_robots, self._nmax - 2, self._size, self._k)
        k6 = _kern6() if self._k == 6 else None
        self._evaluate_kernel: Any = kern.evaluate if k6 is None else k6.evaluate6
        self._step_kernel: Any = kern.step if k6 is None else k6.step6
        self._robot_terms_kernel: Any = kern.robot_terms if k6 is None else k6.robot_terms6
        self._all_terms_kernel: Any = kern.all_robot_terms if k6 is None else k6.all_robot_terms6
        self._nq = tuple(r.nq for r in robots)
        self._nd = tuple(r.n_dof for r in robots)
        self._offsets = tuple(int(o) for o in self._params.ints[:, 1])
        self._wheel = np.array([r.platform.wheel_map() for r in robots])
        self._grasp = np.array([[*g.position, g.yaw] for g in payload.grasps])
        self._o_payload = self._size - self._px - self._k
        m = payload.inertia.mass
        self._M_o = np.array([m, m, m, payload.inertia.inertia[2, 2]])
        self._U = np.zeros((self.n_robots, self._nmax))
        self._att_cache: dict[tuple[bool, ...], NDArray[np.int64]] = {}
        self._F = np.zeros((self.n_robots, self._k))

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
        """A validated state (as :meth:`comanip.plant.Plant.initial_state`)."""
        N = self.n_robots
        if len(q) != N:
            raise DimensionError(f"q must hold one configuration per robot ({N}), got {len(q)}")
        qs = tuple(
            _as_array(qi, (nq,), f"q[{i}]")
            for i, (qi, nq) in enumerate(zip(q, self._nq, strict=True))
        )
        if zeta is None:
            zs = tuple(np.zeros(n) for n in self._nd)
        else:
            if len(zeta) != N:
                raise DimensionError(f"zeta must hold one vector per robot ({N}), got {len(zeta)}")
            zs = tuple(
                _as_array(zi, (n,), f"zeta[{i}]")
                for i, (zi, n) in enumerate(zip(zeta, self._nd, strict=True))
            )
        X = self._checked_pose(_as_array(X_o, (self._px,), "X_o"))
        V = np.zeros(self._k) if V_o is None else _as_array(V_o, (self._k,), "V_o")
        if attached is None:
            att = (True,) * N
        else:
            att = tuple(bool(a) for a in attached)
            if len(att) != N:
                raise DimensionError(f"attached must hold one flag per robot ({N}), got {len(att)}")
        if not np.isfinite(t):
            raise ConfigError(f"t must be finite, got {t}")
        y = np.empty(self._size)
        for o, nq, qi, zi in zip(self._offsets, self._nq, qs, zs, strict=True):
            y[o : o + nq] = qi
            y[o + nq : o + nq + len(zi)] = zi
        p = self._o_payload
        y[p : p + self._px] = X
        y[p + self._px :] = V
        state = self._unpack(float(t), y, att)
        if tolerance is not None:
            res = self.grasp_residual(state)
            for i in range(N):
                err = self._residual_size(res[i])
                if att[i] and err > tolerance:
                    raise ConfigError(
                        f"initial_state: grasp {i} is attached but robot {self.robots[i].name!r}"
                        f"'s grasp frame is {err:.3g} (m or rad) from it; allowed tolerance "
                        f"{tolerance:g} (assemble the robots on the object first)"
                    )
        return state

    def _checked_pose(self, X: FloatArray) -> FloatArray:
        """The object pose X_o as given (4-DoF: any finite (x, y, z, yaw))."""
        return X

    @staticmethod
    def _residual_size(res: FloatArray) -> float:
        """The size of one grasp residual row: position error (m) or yaw error (rad)."""
        return max(float(np.linalg.norm(res[:3])), abs(float(res[3])))

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> CompiledPlant:
        """A new plant with the same robots and options and the object's inertia replaced."""
        payload = Payload(inertia, self.payload.grasps, self.payload.task_dim)
        return CompiledPlant(
            self.robots,
            payload,
            gravity=self.gravity,
            baumgarte=self.baumgarte,
            singularity_tolerance=self.singularity_tolerance,
        )

    @property
    def kernel_params(self) -> kern.Params:
        """The flat parameter arrays of the kernels (for a fused njit loop)."""
        return self._params

    @property
    def kernel_workspace(self) -> kern.Workspace:
        """The kernels' scratch arrays of this plant (one per thread)."""
        return self._work

    @property
    def payload_inertia(self) -> RigidBodyInertia:
        """The object's true inertia."""
        return self.payload.inertia

    # ------------------------------------------------------------------ packing
    def _unpack(self, t: float, y: FloatArray, attached: tuple[bool, ...]) -> PlantState:
        """A state whose arrays are read-only views of the fresh flat vector y."""
        y.setflags(write=False)
        qs = []
        zs = []
        for o, nq, n in zip(self._offsets, self._nq, self._nd, strict=True):
            qs.append(y[o : o + nq])
            zs.append(y[o + nq : o + nq + n])
        p = self._o_payload
        px = self._px
        return PlantState(t, tuple(qs), tuple(zs), y[p : p + px], y[p + px :], attached)

    def _pack(self, state: PlantState) -> FloatArray:
        N = self.n_robots
        if len(state.q) != N or len(state.zeta) != N or len(state.attached) != N:
            raise DimensionError(
                f"state must hold {N} robots (q, zeta, attached), got "
                f"{len(state.q)}, {len(state.zeta)}, {len(state.attached)}"
            )
        y = np.empty(self._size)
        for i, (o, nq, n) in enumerate(zip(self._offsets, self._nq, self._nd, strict=True)):
            qi, zi = state.q[i], state.zeta[i]
            if np.shape(qi) != (nq,) or np.shape(zi) != (n,):
                raise DimensionError(
                    f"state.q[{i}] / state.zeta[{i}] must have shapes ({nq},) / ({n},), "
                    f"got {np.shape(qi)} / {np.shape(zi)}"
                )
            y[o : o + nq] = qi
            y[o + nq : o + nq + n] = zi
        p = self._o_payload
        px, k = self._px, self._k
        if np.shape(state.X_o) != (px,) or np.shape(state.V_o) != (k,):
            raise DimensionError(
                f"state.X_o and state.V_o must have shapes ({px},) and ({k},), got "
                f"{np.shape(state.X_o)}, {np.shape(state.V_o)}"
            )
        y[p : p + px] = state.X_o
        y[p + px :] = state.V_o
        return y

    def _inputs(self, tau: Sequence[ArrayLike]) -> FloatArray:
        """Generalized forces u_i = Bᵀ τ_i into the preallocated (N, n_max) buffer."""
        if len(tau) != self.n_robots:
            raise DimensionError(
                f"tau must hold one torque vector per robot ({self.n_robots}), got {len(tau)}"
            )
        U = self._U
        for i, (ti, n) in enumerate(zip(tau, self._nd, strict=True)):
            t = np.asarray(ti, dtype=float)
            if t.shape != (n,):
                raise DimensionError(f"tau[{i}] must have shape ({n},), got {t.shape}")
            U[i, :2] = self._wheel[i] @ t[:2]
            U[i, 2:n] = t[2:]
        if not np.isfinite(U).all():  # one check for all robots; the message names the first
            i = int(np.flatnonzero(~np.isfinite(U).all(axis=1))[0])
            raise ConfigError(f"tau[{i}] must be finite, got {np.asarray(tau[i]).tolist()}")
        return U

    def _att(self, attached: tuple[bool, ...]) -> NDArray[np.int64]:
        """The attached flags as the kernels' int64 array, cached per pattern."""
        hit = self._att_cache.get(attached)
        if hit is None:
            hit = np.array(attached, dtype=np.int64)
            hit.setflags(write=False)
            self._att_cache[attached] = hit
        return hit

    def _raise(self, status: int, info: float, t: float) -> None:
        if status == kern.MASS_NOT_PD:
            raise SingularityError(
                f"robot {int(info)}'s reduced mass matrix is not positive definite at "
                f"t = {t:.6g} s",
                time=t,
            )
        if status == kern.CHAIN_SINGULAR:
            raise SingularityError(
                f"closed-chain singularity at t = {t:.6g} s: reciprocal condition number of the "
                f"scaled constraint matrix {info:.3g} < singularity_tolerance "
                f"{self.singularity_tolerance:g} (grasp constraints not independent, e.g. arms "
                "at q2 = ±π/2 together)",
                time=t,
            )
        raise SingularityError(
            f"the constrained dynamics gave non-finite accelerations at t = {t:.6g} s", time=t
        )

    # ------------------------------------------------------------------ dynamics
    def _evaluate(
        self, t: float, y: FloatArray, U: FloatArray, att: tuple[bool, ...]
    ) -> tuple[FloatArray, FloatArray]:
        dy = np.empty(self._size)
        F = np.zeros((self.n_robots, self._k))
        status, info = self._evaluate_kernel(
            self._params, self._work, y, U, self._att(att), dy, F, self._work.aux[1]
        )
        if status != kern.OK:
            self._raise(int(status), float(info), t)
        return dy, F

    def forward_dynamics(self, state: PlantState, tau: Sequence[ArrayLike]) -> PlantAccelerations:
        """Solve the constrained dynamics at ``state`` under ``tau`` (applied as given).

        Raises
        ------
        SingularityError
            At a closed-chain singularity (``.time`` is ``state.t``).
        """
        y = self._pack(state)
        dy, F = self._evaluate(state.t, y, self._inputs(tau), state.attached)
        dz = tuple(
            dy[o + nq : o + nq + n].copy()
            for o, nq, n in zip(self._offsets, self._nq, self._nd, strict=True)
        )
        p = self._o_payload
        return PlantAccelerations(dz, dy[p + self._px :].copy(), F)

    def grasp_wrenches(self, state: PlantState, tau: Sequence[ArrayLike]) -> FloatArray:
        """The grasp wrenches (N, k) at ``state`` under ``tau`` (k = payload.task_dim)."""
        return self.forward_dynamics(state, tau).grasp_wrenches

    def step(
        self, state: PlantState, tau: Sequence[ArrayLike], dt: float, method: str = "rk4"
    ) -> PlantState:
        """Advance by ``dt`` with the torques held ("rk4" or "semi_implicit_euler")."""
        return self.step_with_wrenches(state, tau, dt, method)[0]

    def step_with_wrenches(
        self, state: PlantState, tau: Sequence[ArrayLike], dt: float, method: str = "rk4"
    ) -> tuple[PlantState, FloatArray]:
        """:meth:`step`, also returning the grasp wrenches at the START of the step (N, k)."""
        if not (np.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"dt must be > 0 and finite, got {dt}")
        code = _METHODS.get(method)
        if code is None:
            raise ConfigError(f"method must be one of {tuple(_METHODS)}, got {method!r}")
        y = self._pack(state)
        U = self._inputs(tau)
        y_new = np.empty(self._size)
        F0 = np.zeros((self.n_robots, self._k))
        status, stage, info = self._step_kernel(
            self._params, self._work, y, U, self._att(state.attached), float(dt), code, y_new, F0
        )
        if status != kern.OK:
            t_stage = state.t + (0.0, 0.5 * dt, 0.5 * dt, dt)[int(stage)]
            self._raise(int(status), float(info), t_stage)
        return self._unpack(state.t + dt, y_new, state.attached), F0

    # ------------------------------------------------------------------ per-robot terms
    def _robot(self, i: int) -> int:
        if not (isinstance(i, int | np.integer) and 0 <= i < self.n_robots):
            raise ConfigError(f"robot index i must be an int in [0, {self.n_robots}), got {i!r}")
        return int(i)

    def _terms_of(self, i: int, q_i: ArrayLike, zeta_i: ArrayLike | None) -> kern.Workspace:
        """Robot i's kernel terms at (q_i, ζ_i), written into the workspace."""
        k = self._robot(i)
        q = _as_array(q_i, (self._nq[k],), "q_i")
        z = np.zeros(self._nd[k]) if zeta_i is None else _as_array(zeta_i, (self._nd[k],), "zeta_i")
        y = np.zeros(self._size)
        o = self._offsets[k]
        y[o : o + len(q)] = q
        y[o + len(q) : o + len(q) + len(z)] = z
        self._robot_terms_kernel(self._params, self._work, k, y)
        return self._work

    def reduced_dynamics(
        self, i: int, q_i: ArrayLike, zeta_i: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """``(M_r, b_r)`` of robot i (eq. 1), gravity included."""
        w = self._terms_of(i, q_i, zeta_i)
        n = self._nd[int(i)]
        return w.rob[i, :n, :n].copy(), w.jac[i, 4, :n].copy()

    def grasp_jacobian(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Task Jacobian J_i (4, n_dof) of robot i's grasp frame (eq. 2)."""
        w = self._terms_of(i, q_i, None)
        return w.jac[i, 0:4, : self._nd[int(i)]].copy()

    def grasp_drift(self, i: int, q_i: ArrayLike, zeta_i: ArrayLike) -> FloatArray:
        """``J̇_i ζ_i`` (4,) of robot i (eq. 2)."""
        return np.array(self._terms_of(i, q_i, zeta_i).vec[i, 0], dtype=np.float64)

    def grasp_pose(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Task pose ``(x, y, z, yaw)`` of robot i's grasp frame (world)."""
        return np.array(self._terms_of(i, q_i, None).vec[i, 1], dtype=np.float64)

    def inverse_dynamics(
        self, i: int, q_i: ArrayLike, zeta_i: ArrayLike, dzeta_i: ArrayLike, f_i: ArrayLike
    ) -> FloatArray:
        """Generalized forces ``u = M_r ζ̇ + b_r + J_iᵀ f_i`` dual to ζ."""
        k = self._robot(i)
        dz = _as_array(dzeta_i, (self._nd[k],), "dzeta_i")
        f = _as_array(f_i, (_K,), "f_i")
        w = self._terms_of(k, q_i, zeta_i)
        n = self._nd[k]
        return np.asarray(w.rob[k, :n, :n] @ dz + w.jac[k, 4, :n] + w.jac[k, 0:4, :n].T @ f)

    def actuator_torques(self, i: int, u: ArrayLike) -> FloatArray:
        """Actuator torques τ with ``Bᵀ τ = u`` (DESIGN §3)."""
        k = self._robot(i)
        uu = _as_array(u, (self._nd[k],), "u")
        tau = uu.copy()
        tau[0], tau[1] = self.robots[k].platform.wheel_torques(float(uu[0]), float(uu[1]))
        return tau

    # ------------------------------------------------------------------ energy and power
    def energy(self, state: PlantState) -> Energy:
        """Kinetic ``½Σζᵀ M_r ζ + ½V_oᵀ M_o V_o`` and potential energy of the whole system."""
        y = self._pack(state)
        self._all_terms_kernel(self._params, self._work, y)
        w = self._work
        kin = 0.0
        for i, (z, n) in enumerate(zip(state.zeta, self._nd, strict=True)):
            zz = np.asarray(z, dtype=float)
            kin += 0.5 * float(zz @ w.rob[i, :n, :n] @ zz)
        V = np.asarray(state.V_o, dtype=float)
        kin += 0.5 * float(np.sum(self._M_o * V * V))
        pot = float(
            np.sum(w.vec[:, kern.V_POT, 0])
        ) + self.payload.inertia.mass * self.gravity * float(state.X_o[2])
        return Energy(kin, pot)

    def actuator_power(self, state: PlantState, tau: Sequence[ArrayLike]) -> float:
        """Power ``Σ_i ζ_iᵀ Bᵀ τ_i`` of the actuators at torques ``tau``, W."""
        U = self._inputs(tau)
        return float(sum(float(np.dot(z, U[i, : len(z)])) for i, z in enumerate(state.zeta)))

    # ------------------------------------------------------------------ constraint reports
    def _object_geometry(
        self, X: FloatArray, V: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Lever arms r_i, object grasp poses and W_iᵀ V_o (4-DoF), as the Pinocchio plant."""
        c, s = np.cos(X[3]), np.sin(X[3])
        P = self._grasp[:, :3]
        r = np.empty_like(P)
        r[:, 0] = c * P[:, 0] - s * P[:, 1]
        r[:, 1] = s * P[:, 0] + c * P[:, 1]
        r[:, 2] = P[:, 2]
        poses = np.empty((self.n_robots, _K))
        poses[:, :3] = X[:3] + r
        poses[:, 3] = X[3] + self._grasp[:, 3]
        vel = np.empty((self.n_robots, _K))
        vel[:, :3] = V[:3]
        vel[:, 0] -= V[3] * r[:, 1]
        vel[:, 1] += V[3] * r[:, 0]
        vel[:, 3] = V[3]
        return r, poses, vel

    def grasp_residual(self, state: PlantState) -> FloatArray:
        """(N, 4): robot grasp-frame pose minus the object's grasp pose (yaw wrapped to
        [−π, π)); zero rows for released grasps (:meth:`comanip.plant.Plant.grasp_residual`)."""
        y = self._pack(state)
        out = np.empty((self.n_robots, _K))
        kern.grasp_residuals(self._params, self._work, y, self._att(state.attached), out)
        return out

    def grasp_velocity_error(self, state: PlantState) -> FloatArray:
        """(N, 4): ``J_i ζ_i − W_iᵀ V_o`` per attached grasp (zero rows for released ones)."""
        y = self._pack(state)
        self._all_terms_kernel(self._params, self._work, y)
        _, _, vel = self._object_geometry(
            np.asarray(state.X_o, float), np.asarray(state.V_o, float)
        )
        err = np.zeros((self.n_robots, _K))
        for i, n in enumerate(self._nd):
            if state.attached[i]:
                err[i] = self._work.jac[i, 0:4, :n] @ np.asarray(state.zeta[i], float) - vel[i]
        return err

    def lateral_velocities(self, state: PlantState) -> FloatArray:
        """(N,) lateral velocity of each platform frame's origin: exactly zero, because the
        kernels' platform twist is ``v e_x(θ)`` by construction (no side slip is built into the
        reduced velocity, as in the Pinocchio plant)."""
        self._pack(state)
        return np.zeros(self.n_robots)

    # ------------------------------------------------------------------ grasp events
    def release(self, state: PlantState, i: int) -> PlantState:
        """The same state with grasp i released (a released robot moves freely)."""
        k = self._robot(i)
        att = list(state.attached)
        att[k] = False
        return replace(state, attached=tuple(att))

    def attach(self, state: PlantState, i: int, tolerance: float = 5e-3) -> PlantState:
        """Attach grasp i as a plastic impact (:meth:`comanip.plant.Plant.attach`).

        Raises
        ------
        ConfigError
            If robot i's grasp frame is farther than ``tolerance`` from the object's grasp i.
        """
        k = self._robot(i)
        att = list(state.attached)
        att[k] = True
        new = replace(state, attached=tuple(att))
        res = self.grasp_residual(new)[k]
        err = self._residual_size(res)
        if not err <= tolerance:
            raise ConfigError(
                f"attach: robot {self.robots[k].name!r}'s grasp frame is {err:.3g} "
                f"(m or rad) from grasp {i}; allowed tolerance {tolerance:g}"
            )
        return self.project_velocities(new)

    def project_velocities(self, state: PlantState) -> PlantState:
        """Velocities projected onto the attached grasps' velocity constraints in the
        kinetic-energy metric H: ``vel⁺ = vel − H⁻¹Aᵀ (A H⁻¹ Aᵀ)⁻¹ A vel`` (a plastic impact).

        It is the kernel's constrained solve with the mass-matrix terms only: at zero
        velocity, without gravity and Baumgarte terms (h = 0, γ = 0) and with ``γ_i = −(J_i ζ_i
        − W_iᵀ V_o)`` the multipliers are ``(A H⁻¹ Aᵀ)⁻¹ A vel`` and the accelerations
        ``−H⁻¹Aᵀ (A H⁻¹ Aᵀ)⁻¹ A vel``, the velocity change.
        """
        y = self._pack(state)
        if not any(state.attached):
            return self._unpack(state.t, y, state.attached)
        err = self.grasp_velocity_error(state)
        impulse = self._impulse_plant()
        y0 = y.copy()
        for o, nq, n in zip(self._offsets, self._nq, self._nd, strict=True):
            y0[o + nq : o + nq + n] = 0.0
        p = self._o_payload
        y0[p + self._px :] = 0.0
        dy = np.empty(self._size)
        F = np.zeros((self.n_robots, self._k))
        U = np.zeros((self.n_robots, self._nmax))
        status, info = self._evaluate_kernel(
            impulse._params, impulse._work, y0, U, self._att(state.attached), dy, F, -err
        )
        if status != kern.OK:
            self._raise(int(status), float(info), state.t)
        out = y.copy()
        for o, nq, n in zip(self._offsets, self._nq, self._nd, strict=True):
            out[o + nq : o + nq + n] += dy[o + nq : o + nq + n]
        out[p + self._px :] += dy[p + self._px :]
        return self._unpack(state.t, out, state.attached)

    def _impulse_plant(self) -> CompiledPlant:
        cached: CompiledPlant | None = getattr(self, "_impulse", None)
        if cached is None:
            cached = CompiledPlant(
                self.robots,
                self.payload,
                gravity=0.0,
                baumgarte=(0.0, 0.0),
                singularity_tolerance=self.singularity_tolerance,
            )
            self._impulse = cached
        return cached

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


class CompiledSixDofPlant(CompiledPlant):
    r"""The compiled plant with a free 6-DoF object held by rigid grasps (``payload.task_dim ==
    6``): the model, state, integration (RKMK RK4 on SO(3)) and interface of
    :class:`comanip.plant.SixDofPlant` (whose docstring defines eqs. (5), (6)), evaluated by
    the kernels of :mod:`comanip.compiled._sixdof`; ``CompiledPlant(robots, payload)`` builds it
    for such a payload.

    Object state ``X_o = (p, R row by row)`` (12,), twist ``V_o = (v, ω)`` world-aligned (6,);
    task rows, Jacobians and wrenches (N, 6) are linear first, world-aligned, at the grasp point.
    It runs in the Python loop (:mod:`comanip.sim`; the fused loop takes the 4-DoF plant only).
    """

    # task rows (x, y, z, ω_x, ω_y, ω_z) in the kernels' rows (compiled._sixdof.TASK_ROW and
    # DRIFT_COL)
    _TASK_ROWS = np.array((0, 1, 2, 5, 6, 3))
    _DRIFT_COLS = np.array((0, 1, 2, 4, 5, 3))

    def _checked_pose(self, X: FloatArray) -> FloatArray:
        R = X[3:].reshape(3, 3)
        orth = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if not (orth <= 1e-9 and np.linalg.det(R) > 0.0):
            raise ConfigError(
                "X_o[3:] must be a rotation matrix row by row (RᵀR = I to 1e-9, det R = +1), "
                f"got max|RᵀR − I| = {orth:.3g}, det = {float(np.linalg.det(R)):.6g}"
            )
        return X

    @staticmethod
    def _residual_size(res: FloatArray) -> float:
        """Position error (m) or rotation angle (rad) of one weld residual row."""
        return max(float(np.linalg.norm(res[:3])), float(np.linalg.norm(res[3:])))

    # ------------------------------------------------------------------ per-robot terms
    def grasp_jacobian(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Grasp-frame Jacobian J_i (6, n_dof): world-aligned (v; ω) of the grasp frame per ζ."""
        w = self._terms_of(i, q_i, None)
        return np.array(w.jac[int(i)][self._TASK_ROWS, : self._nd[int(i)]], dtype=np.float64)

    def grasp_drift(self, i: int, q_i: ArrayLike, zeta_i: ArrayLike) -> FloatArray:
        """``J̇_i ζ_i`` (6,): the grasp frame's classical acceleration and ω̇ at ζ̇ = 0."""
        return np.array(self._terms_of(i, q_i, zeta_i).vec[int(i), 0][self._DRIFT_COLS])

    def grasp_pose(self, i: int, q_i: ArrayLike) -> FloatArray:
        """Pose ``(x, y, z, R_WE row by row)`` (12,) of robot i's grasp frame (world)."""
        v = self._terms_of(i, q_i, None).vec[int(i)]
        return np.concatenate((v[1, :3], v[5], v[6, :3]))

    def inverse_dynamics(
        self, i: int, q_i: ArrayLike, zeta_i: ArrayLike, dzeta_i: ArrayLike, f_i: ArrayLike
    ) -> FloatArray:
        """Generalized forces ``u = M_r ζ̇ + b_r + J_iᵀ f_i`` with the 6-D grasp wrench f_i."""
        k = self._robot(i)
        dz = _as_array(dzeta_i, (self._nd[k],), "dzeta_i")
        f = _as_array(f_i, (6,), "f_i")
        w = self._terms_of(k, q_i, zeta_i)
        n = self._nd[k]
        J = w.jac[k][self._TASK_ROWS, :n]
        return np.asarray(w.rob[k, :n, :n] @ dz + w.jac[k, 4, :n] + J.T @ f)

    # ------------------------------------------------------------------ energy
    def energy(self, state: PlantState) -> Energy:
        """Kinetic ``½Σζᵀ M_r ζ + ½ m |v|² + ½ ωᵀ R I_c Rᵀ ω`` and potential energy."""
        y = self._pack(state)
        self._all_terms_kernel(self._params, self._work, y)
        w = self._work
        kin = 0.0
        for i, (z, n) in enumerate(zip(state.zeta, self._nd, strict=True)):
            zz = np.asarray(z, dtype=float)
            kin += 0.5 * float(zz @ w.rob[i, :n, :n] @ zz)
        X = np.asarray(state.X_o, dtype=float)
        V = np.asarray(state.V_o, dtype=float)
        R = X[3:].reshape(3, 3)
        om = V[3:]
        I_c = np.asarray(self.payload.inertia.inertia, dtype=float)
        m = self.payload.inertia.mass
        kin += 0.5 * m * float(V[:3] @ V[:3]) + 0.5 * float(om @ (R @ I_c @ R.T @ om))
        pot = float(np.sum(w.vec[:, kern.V_POT, 0])) + m * self.gravity * float(X[2])
        return Energy(kin, pot)

    # ------------------------------------------------------------------ constraint reports
    def grasp_residual(self, state: PlantState) -> FloatArray:
        """(N, 6): ``(p_E − p_G, log(R_E R_Gᵀ))`` per attached grasp (world-aligned rotation
        vector of the robot's grasp frame relative to the object's); zero rows when open."""
        y = self._pack(state)
        out = np.empty((self.n_robots, 6))
        _kern6().grasp_residuals6(self._params, self._work, y, self._att(state.attached), out)
        return out

    def grasp_velocity_error(self, state: PlantState) -> FloatArray:
        """(N, 6): ``J_i ζ_i − W_iᵀ V_o`` per attached grasp, ``W_iᵀ V_o = (v + ω × r_i, ω)``."""
        y = self._pack(state)
        self._all_terms_kernel(self._params, self._work, y)
        X = np.asarray(state.X_o, dtype=float)
        V = np.asarray(state.V_o, dtype=float)
        R = X[3:].reshape(3, 3)
        err = np.zeros((self.n_robots, 6))
        for i, n in enumerate(self._nd):
            if state.attached[i]:
                r = R @ np.asarray(self.payload.grasps[i].position, dtype=float)
                vel = np.concatenate((V[:3] + np.cross(V[3:], r), V[3:]))
                J = self._work.jac[i][self._TASK_ROWS, :n]
                err[i] = J @ np.asarray(state.zeta[i], float) - vel
        return err
