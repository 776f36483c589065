r"""The compiled closed loop (issue 12): many control steps of :func:`comanip.sim.simulate` in
one numba call, with no Python per step.

When the plant is a :class:`~comanip.compiled.CompiledPlant`, the controller exposes its
compiled step (``compiled_step()``: the VDC controllers), and the stages are comanip's own
(:class:`~comanip.stages.Sensors`, :class:`~comanip.stages.Actuators`, with any of their
faults), with no active supervisor, no events, no open grasps and no power flows recorded,
:func:`fused_segment` runs control steps ``k0 .. k0 + n - 1`` exactly as the Python loop's body
does (the order of :mod:`comanip.sim`'s module docstring)::

    guard(x_k)        finite, |y| <= max_abs, grasp residual <= max_grasp_residual
    y_k               Sensors.observe: the delayed exact measurement (a ring of the last
                      1 + delay), the biases, the force sensor's reading (one plant step late,
                      a ring of 1 + force_delay, plus its noise), the measurement noise
    c_k               comanip.control._kernels.controller_advance (θ̂, internal feedback in place)
    guard(c_k)        finite, |τ| <= max_abs
    τ_k               Actuators.apply: saturation, the torque delay (a ring of the last
                      delay commands), the friction at the true wheel and joint rates
    record row k      when k % record_every == 0 (every column the Python loop records)
    x_{k+1}           n_sub plant steps (comanip.compiled._kernels.step's _advance), τ_k held

The noise of a segment is drawn before the call from the stages' own generators, in the
order the stages draw it (one ``Generator.normal`` over the segment's steps gives, element by
element, what the steps' own calls give); the draws of steps the kernel did not run are given
back (the generator's state restored and only the used draws made again). The Coulomb
friction's ``np.tanh`` is NumPy's own loop called from the kernel (:class:`NumpyTanh`): libm's
tanh differs from it in the last bit.

Anything unusual at step k -- a guard that would trip, a controller status other than OK, a
plant step that fails or leaves a non-finite object state -- is not handled here: the kernel
puts everything back as it was at the start of step k (plant state, θ̂, internal feedback) and
returns k, and the Python loop runs step k itself, so that failures carry exactly the Python
path's status, message and stopping sample. The Python loop polls the stop request and updates
the progress bar between segments. The run's last step (no step follows it: the Python loop
records its grasp wrenches solved at its state, not stepped) runs in the kernel too when it is a
recording step (:attr:`FusedLoop.runs_last_step`): its row records the wrenches of its plant
step's first stage, the same solve at the same state and torques, and the state that step
reaches is dropped.

The desired motion at every control instant is evaluated before the call (:func:`desired_grid`,
vectorised for :class:`~comanip.trajectories.QuinticSinusoid`, the same operations in the same
order as its ``evaluate``, the blend compiled; other trajectories are evaluated per instant in
Python).

This module is the loop's: it imports both the plant's and the controller's kernels, which
share nothing with each other.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Any

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.extending import intrinsic
from numpy.typing import NDArray

from comanip import stages
from comanip.compiled import _kernels as pk
from comanip.control import _kernels as ck
from comanip.stages import COULOMB_SMOOTHING
from comanip.trajectories import QuinticSinusoid, Trajectory

__all__ = ["FusedLoop", "desired_grid", "fused_segment"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

DONE = 0
"""Segment status: every requested step ran."""
HANDOVER = 1
"""Segment status: step ``steps_done`` must run in Python (a guard, a controller or a plant
anomaly there); everything is as it was at its start."""


@njit(cache=True)
def _fb_view(fb: FloatArray, lay: IntArray, field: int) -> FloatArray:  # pragma: no cover
    o = lay[field, 0]
    return fb[o : o + lay[field, 1] * lay[field, 2] * lay[field, 3]]


# ---------------------------------------------------------------- numpy's own tanh, compiled in
@intrinsic
def _call_strided_loop(
    typingctx: Any, fn: Any, context: Any, data: Any, dims: Any, strides: Any, aux: Any
) -> Any:  # pragma: no cover - compiled
    """Call a NumPy strided loop ``int loop(context, data, dimensions, strides, auxdata)``
    given as addresses (numpy.ufunc._get_strided_loop)."""
    sig = types.int32(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context_: Any, builder: Any, signature: Any, args: Any) -> Any:
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [i8p] * 5)
        f = builder.inttoptr(args[0], fnty.as_pointer())
        return builder.call(f, [builder.inttoptr(a, i8p) for a in args[1:]])

    return sig, codegen


class NumpyTanh:
    """NumPy's float64 ``tanh`` loop, callable from a kernel on two fixed arrays.

    The actuator stage's Coulomb friction is ``np.tanh`` of an array (:func:`comanip.stages.
    smoothed_sign`); NumPy computes it with its own SIMD code, which differs from libm's
    ``tanh`` (numba's ``math.tanh``) in the last bit for about a quarter of the arguments on
    this kind of machine. The kernel therefore calls NumPy's own loop
    (``numpy.ufunc._get_strided_loop``, the low-level access NumPy provides for Numba), on
    ``arg`` (in) and ``out``: ``call`` holds (loop, context, data, dimensions, strides, auxdata)
    addresses. The capsule that owns the loop's data lives as long as this object.
    """

    def __init__(self, n: int) -> None:
        import ctypes

        ufunc: Any = np.tanh  # the low-level API is not in numpy's stubs
        _, capsule = ufunc._resolve_dtypes_and_context((np.dtype(np.float64), None))
        ufunc._get_strided_loop(capsule, fixed_strides=(8, 8))
        get = ctypes.pythonapi.PyCapsule_GetPointer
        get.restype = ctypes.c_void_p
        get.argtypes = [ctypes.py_object, ctypes.c_char_p]
        info = get(capsule, b"numpy_1.24_ufunc_call_info")
        loop, context, aux = ctypes.cast(info, ctypes.POINTER(ctypes.c_void_p * 3)).contents
        needs_python = ctypes.cast(info + 24, ctypes.POINTER(ctypes.c_bool)).contents.value
        if not loop or needs_python:
            raise RuntimeError("numpy's float64 tanh loop needs the Python API")
        self._capsule = capsule
        self.arg = np.zeros(n)
        self.out = np.zeros(n)
        self._data = np.array([self.arg.ctypes.data, self.out.ctypes.data], dtype=np.int64)
        self._dims = np.array([n], dtype=np.int64)
        self._strides = np.array([8, 8], dtype=np.int64)
        self.call = np.array(
            [
                loop,
                context or 0,
                self._data.ctypes.data,
                self._dims.ctypes.data,
                self._strides.ctypes.data,
                aux or 0,
            ],
            dtype=np.int64,
        )

    def check(self) -> bool:
        """Whether the compiled call gives ``np.tanh``'s bits (a sample across its range)."""
        n = self.arg.shape[0]
        x = np.random.default_rng(0).normal(0.0, 1.0, 4096 * n) * np.repeat(
            np.logspace(-8, 3, 4096), n
        )
        got = np.empty_like(x)
        for s in range(0, x.size, n):
            self.arg[:] = x[s : s + n]
            if _tanh_into(self.call) != 0:
                return False
            got[s : s + n] = self.out
        return bool(np.array_equal(got, np.tanh(x)))


@njit(cache=True)
def _tanh_into(call: IntArray) -> int:  # pragma: no cover - compiled
    return _call_strided_loop(call[0], call[1], call[2], call[3], call[4], call[5])  # type: ignore[call-arg]


# ---------------------------------------------------------------- the segment kernel
# fault_ints: the stages' constants
FI_HISTORY = 0  # capacity of the measurement history: 1 + delay, 0 without a delay
FI_WRENCH_HISTORY = 1  # capacity of the grasp wrench history: 1 + force_delay, 0 without
FI_TORQUE_DELAY = 2  # the torque delay, control periods (0: none)
FI_FRICTION = 3  # 1 with friction
FI_FORCE_NOISE = 4  # 1 with force sensor noise
N_FI = 5
# buffer_state: the rings' heads and counts, and the force noise draws used (in and out)
BS_HEAD, BS_COUNT, BS_W_HEAD, BS_W_COUNT, BS_P_HEAD, BS_P_COUNT, BS_FORCE_DRAWS = range(7)
N_BS = 7
# the controller's kernel
KIND_VDC = 0  # comanip.control._kernels.controller_advance (the VDC controllers)
KIND_PD = 1  # comanip.control._kernels.pd_step (comanip.control.baselines.GraspPD)


@njit(cache=True, error_model="numpy")
def fused_segment(
    P: pk.Params,
    W: pk.Workspace,
    y: FloatArray,
    att: IntArray,
    wheel: FloatArray,
    plant_off: IntArray,
    nq: IntArray,
    nd: IntArray,
    lay: IntArray,
    ib: IntArray,
    fb: FloatArray,
    fr0: FloatArray,
    fr1: FloatArray,
    frame: int,
    theta: FloatArray,
    f_internal: FloatArray,
    f_meas: FloatArray,
    has_f_meas: int,
    t_grid: FloatArray,
    X_d: FloatArray,
    V_d: FloatArray,
    A_d: FloatArray,
    limits: FloatArray,
    max_abs: float,
    max_residual: float,
    h: float,
    n_sub: int,
    method: int,
    k0: int,
    record_every: int,
    row0: int,
    kind: int,
    fault_ints: IntArray,
    buffer_state: IntArray,
    history: FloatArray,
    history_t: FloatArray,
    wrench_history: FloatArray,
    pending: FloatArray,
    bias: FloatArray,
    bias_on: IntArray,
    noise: FloatArray,
    noise_on: IntArray,
    force_noise: FloatArray,
    viscous: FloatArray,
    coulomb: FloatArray,
    wheel_rb: FloatArray,
    tanh_call: IntArray,
    tanh_arg: FloatArray,
    tanh_out: FloatArray,
    last_friction: FloatArray,
    out_t: FloatArray,
    out_y: FloatArray,
    out_res: FloatArray,
    out_tau: FloatArray,
    out_cmd: FloatArray,
    out_theta: FloatArray,
    out_vor: FloatArray,
    out_fd: FloatArray,
    out_s: FloatArray,
    out_F: FloatArray,
) -> tuple[int, int, int, int, float]:  # pragma: no cover - compiled
    """Control steps ``k0 .. k0 + len(t_grid) - 1`` (module docstring).

    ``y`` (the plant's flat state at t_grid[0]), ``theta``, ``f_internal``, ``f_meas`` (the
    force sensor's reading, :meth:`comanip.stages.Sensors.observe`'s wrenches) are updated in
    place; ``frame`` is the frame buffer the first step writes (they alternate). Row
    ``k // record_every - row0`` of the ``out_*`` arrays receives step k's record.

    The stages' faults, as :mod:`comanip.stages` applies them: ``history``/``history_t`` (the
    measurement delay's ring of exact measurements in ``y``'s layout), ``wrench_history`` (the
    force delay's ring), ``pending`` (the torque delay's ring of saturated torques), heads and
    counts in ``buffer_state``; ``bias`` where ``bias_on``; ``noise[j]`` (step j's measurement
    noise, already drawn, in ``y``'s layout) where ``noise_on``; ``force_noise[i]`` (the i-th
    force noise draw of the segment); friction ``-viscous·rate - coulomb·tanh(rate / s)`` at
    the true rates (numpy's tanh through ``tanh_call`` on ``tanh_arg`` -> ``tanh_out``), the last
    step's in ``last_friction``. A step handed over leaves all of them as at its start.

    Returns
    -------
    (status, steps_done, last_frame, has_f_meas, t)
        DONE or HANDOVER; the steps completed; the frame of the last completed step (or the one
        before ``frame`` if none); whether ``f_meas`` holds wrenches; the plant time reached.
    """
    N = att.shape[0]
    size = y.shape[0]
    pz = size - 2 * pk.K
    n = t_grid.shape[0]
    y_save = np.empty(size)
    y_new = np.empty(size)
    meas = np.empty(size)
    fint_save = np.empty_like(f_internal)
    res = np.empty((N, pk.K))
    F0 = np.zeros((N, pk.K))
    nd_max = 0
    for i in range(N):
        nd_max = max(nd_max, nd[i])
    U = np.zeros((N, nd_max))
    nz = limits.shape[0]
    tau = np.empty(nz)
    friction = np.zeros(nz)
    M = fault_ints[FI_HISTORY]
    Mw = fault_ints[FI_WRENCH_HISTORY]
    D = fault_ints[FI_TORQUE_DELAY]
    has_friction = fault_ints[FI_FRICTION]
    has_force_noise = fault_ints[FI_FORCE_NOISE]
    bs_save = np.empty_like(buffer_state)
    hist_row = np.empty(size)
    pend_row = np.empty(nz)
    flags = ib[lay[ck.I_FLAGS, 0] : lay[ck.I_FLAGS, 0] + lay[ck.I_FLAGS, 1]]
    q_start = ib[lay[ck.I_Q_START, 0] : lay[ck.I_Q_START, 0] + N + 1]
    dof_start = ib[lay[ck.I_DOF_START, 0] : lay[ck.I_DOF_START, 0] + N + 1]
    fX_o = _fb_view(fb, lay, ck.F_X_O)
    fV_o = _fb_view(fb, lay, ck.F_V_O)
    fX_d = _fb_view(fb, lay, ck.F_X_D)
    fV_d = _fb_view(fb, lay, ck.F_V_D)
    fA_d = _fb_view(fb, lay, ck.F_A_D)
    B = theta.shape[0]
    # the members of Params and Workspace once per segment: the plant step below is
    # pk.step's body (pk._advance, one step, not in place) called on them, because pk.step's
    # own call of pk._advance keeps the reference counts of its 17 arrays (an atomic
    # incref/decref pair each, at every call: a call's error path keeps numba from pruning
    # them), whereas variables defined before the loop are counted once per segment
    p_ints, p_rows, p_glob = P.ints, P.rows, P.glob
    w_body, w_rob, w_jac, w_vec, w_mat = W.body, W.rob, W.jac, W.vec, W.mat
    w_glob, w_S, w_stages, w_aux = W.glob, W.S, W.stages, W.aux
    last = 1 - frame
    t = t_grid[0]
    for j in range(n):
        k = k0 + j
        t = t_grid[j]
        fr = fr0 if frame == 0 else fr1
        # guard(x_k): exactly guard_state's checks (the Python loop names the culprit)
        peak = 0.0
        finite = True
        for a in range(size):
            v = y[a]
            if not math.isfinite(v):
                finite = False
                break
            if abs(v) > peak:
                peak = abs(v)
        if not finite or peak > max_abs:
            return HANDOVER, j, last, has_f_meas, t
        pk.grasp_residuals(P, W, y, att, res)
        for i in range(N):
            worst = 0.0
            for a in range(pk.K):
                r = abs(res[i, a])
                if not r <= worst:  # NaN propagates as in numpy's max
                    worst = r
            if not worst <= max_residual:
                return HANDOVER, j, last, has_f_meas, t
        # what an undo needs (element loops: a slice is an array struct with a reference
        # count to update); θ̂_k needs no copy: the controller leaves it in the frame's
        # theta_used when it returns OK, and does not touch it otherwise
        for a in range(size):
            y_save[a] = y[a]
        for i in range(N):
            for a in range(pk.K):
                fint_save[i, a] = f_internal[i, a]
        for a in range(N_BS):
            bs_save[a] = buffer_state[a]
        # y_k = Sensors.observe: the delay (one sample per instant: a second reading at the
        # same time replaces the first), the biases, the force sensor, the noise
        hist_slot = -1
        if M > 0:
            head = buffer_state[BS_HEAD]
            count = buffer_state[BS_COUNT]
            if count > 0 and history_t[(head + count - 1) % M] == t:
                count -= 1
            if count == M:
                hist_slot = head
                head = (head + 1) % M
            else:
                hist_slot = (head + count) % M
                count += 1
            for a in range(size):
                hist_row[a] = history[hist_slot, a]
                history[hist_slot, a] = y[a]
            hist_t_saved = history_t[hist_slot]
            history_t[hist_slot] = t
            buffer_state[BS_HEAD] = head
            buffer_state[BS_COUNT] = count
            for a in range(size):
                meas[a] = history[head, a]
        else:
            hist_t_saved = 0.0
            for a in range(size):
                meas[a] = y[a]
        for a in range(size):
            if bias_on[a]:
                meas[a] = meas[a] + bias[a]
        for a in range(size):
            if noise_on[a]:
                meas[a] = meas[a] + noise[j, a]
        q_o = lay[ck.R_Q, 0]
        z_o = lay[ck.R_ZETA, 0]
        for i in range(N):
            o = plant_off[i]
            for a in range(nq[i]):
                fr[q_o + q_start[i] + a] = meas[o + a]
            for a in range(nd[i]):
                fr[z_o + dof_start[i] + a] = meas[o + nq[i] + a]
        for a in range(pk.K):
            fX_o[a] = meas[pz + a]
            fX_d[a] = X_d[j, a]
            fV_d[a] = V_d[j, a]
        if kind == KIND_VDC:  # the PD's buffers have no V_o, A_d (it reads no wrenches)
            for a in range(pk.K):
                fV_o[a] = meas[pz + pk.K + a]
                fA_d[a] = A_d[j, a]
        fm_o = lay[ck.R_F_MEAS, 0]
        if has_f_meas:
            # the stage draws the force noise whenever it has a reading (the PD reads none)
            d = buffer_state[BS_FORCE_DRAWS]
            if has_force_noise:
                buffer_state[BS_FORCE_DRAWS] = d + 1
            if kind == KIND_VDC:
                for i in range(N):
                    for a in range(pk.K):
                        v = f_meas[i, a]
                        fr[fm_o + i * pk.K + a] = v + force_noise[d, i, a] if has_force_noise else v
        flags[ck.FLAG_NOMINAL] = 1
        # c_k
        if kind == KIND_VDC:
            flags[ck.FLAG_F_MEAS] = has_f_meas
            status = ck.controller_advance(lay, ib, fb, fr, theta, f_internal)
        else:  # GraspPD.step: no state of its own, no status
            ck.pd_step(lay, ib, fb, fr)
            status = ck.OK
        undo = status != ck.OK
        restore_theta = kind == KIND_VDC and not undo  # θ̂ was updated: θ̂_k is theta_used
        # guard(c_k), then Actuators.apply: the saturation, the torque delay, the friction
        tau_o = lay[ck.R_TAU, 0]
        if not undo:
            for a in range(nz):
                v = fr[tau_o + a]
                if not (math.isfinite(v) and abs(v) <= max_abs):
                    undo = True
                    break
                tau[a] = min(max(v, -limits[a]), limits[a])
        pend_slot = -1
        if not undo and D > 0:
            head = buffer_state[BS_P_HEAD]
            count = buffer_state[BS_P_COUNT]
            if count == D:
                pend_slot = head
                buffer_state[BS_P_HEAD] = (head + 1) % D
            else:
                pend_slot = (head + count) % D
                buffer_state[BS_P_COUNT] = count + 1
            for a in range(nz):
                pend_row[a] = pending[pend_slot, a]
            for a in range(nz):
                v = tau[a]
                tau[a] = pending[head, a] if count == D else 0.0
                pending[pend_slot, a] = v
        if not undo and has_friction:
            # the true rates: wheels (v ± b ω) / r, then the joints (Actuators.friction_torques)
            for i in range(N):
                o = plant_off[i] + nq[i]
                d = dof_start[i]
                r_w = wheel_rb[i, 0]
                b_w = wheel_rb[i, 1]
                tanh_arg[d] = (y[o] + b_w * y[o + 1]) / r_w
                tanh_arg[d + 1] = (y[o] - b_w * y[o + 1]) / r_w
                for a in range(2, nd[i]):
                    tanh_arg[d + a] = y[o + a]
            for a in range(nz):
                friction[a] = tanh_arg[a]  # the rates, until the tanh has their ratio
                tanh_arg[a] = tanh_arg[a] / COULOMB_SMOOTHING
            if _tanh_into(tanh_call) != 0:
                undo = True
            else:
                for a in range(nz):
                    friction[a] = -viscous[a] * friction[a] - coulomb[a] * tanh_out[a]
                    tau[a] = tau[a] + friction[a]
        if undo:
            _restore(theta, f_internal, fint_save, fr, lay[ck.R_THETA_USED, 0], restore_theta)
            _undo_buffers(buffer_state, bs_save, history, history_t, hist_slot, hist_row,
                          hist_t_saved, pending, pend_slot, pend_row)  # fmt: skip
            return HANDOVER, j, last, has_f_meas, t
        # record row k (the grasp wrenches after the first plant step)
        rec = k % record_every == 0
        row = k // record_every - row0
        if rec:
            out_t[row] = t
            for a in range(size):
                out_y[row, a] = y[a]
            for i in range(N):
                for a in range(pk.K):
                    out_res[row, i, a] = res[i, a]
            for a in range(nz):
                out_tau[row, a] = tau[a]
                out_cmd[row, a] = fr[tau_o + a]
            fd_o = lay[ck.R_F_D, 0]
            s_o = lay[ck.R_S, 0]
            if kind == KIND_VDC:
                used_o = lay[ck.R_THETA_USED, 0]
                for b in range(B):
                    for a in range(theta.shape[1]):
                        out_theta[row, b, a] = fr[used_o + b * theta.shape[1] + a]
                vor_o = lay[ck.R_V_O_R, 0]
                for a in range(pk.K):
                    out_vor[row, a] = fr[vor_o + a]
            else:  # the PD's estimates are its constants (filled in by the caller)
                for a in range(pk.K):
                    out_vor[row, a] = V_d[j, a]
            for i in range(N):
                for a in range(pk.K):
                    out_fd[row, i, a] = fr[fd_o + i * pk.K + a]
                    out_s[row, i, a] = fr[s_o + i * pk.K + a]
        # x_{k+1}: U = Bᵀτ (the plant's _inputs), n_sub steps with τ held
        for i in range(N):
            d = dof_start[i]
            U[i, 0] = wheel[i, 0, 0] * tau[d] + wheel[i, 0, 1] * tau[d + 1]
            U[i, 1] = wheel[i, 1, 0] * tau[d] + wheel[i, 1, 1] * tau[d + 1]
            for a in range(2, nd[i]):
                U[i, a] = tau[d + a]
        t_step = t
        bad = False
        for sub in range(n_sub):
            st, _, _, _ = pk._advance(
                p_ints, p_rows, p_glob, w_body, w_rob, w_jac, w_vec, w_mat, w_glob, w_S,
                w_stages, w_aux, y, U, att, h, 1, method, y_new, F0, False,
            )  # fmt: skip
            if st != pk.OK:
                bad = True
                break
            for a in range(size):
                y[a] = y_new[a]
            t_step = t_step + h
            if sub == 0 and rec:
                for i in range(N):
                    for a in range(pk.K):
                        out_F[row, i, a] = F0[i, a]
            ok = True
            for a in range(pz, size):
                if not math.isfinite(y[a]):
                    ok = False
            if not ok:
                bad = True
                break
        if bad:  # the Python loop redoes this step and reports it
            for a in range(size):
                y[a] = y_save[a]
            _restore(theta, f_internal, fint_save, fr, lay[ck.R_THETA_USED, 0], restore_theta)
            _undo_buffers(buffer_state, bs_save, history, history_t, hist_slot, hist_row,
                          hist_t_saved, pending, pend_slot, pend_row)  # fmt: skip
            return HANDOVER, j, last, has_f_meas, t
        # Sensors.record_wrenches: the force sensor reads this step's wrenches (force_delay
        # control periods later with that fault)
        if Mw > 0:
            head = buffer_state[BS_W_HEAD]
            count = buffer_state[BS_W_COUNT]
            slot = head if count == Mw else (head + count) % Mw
            for i in range(N):
                for a in range(pk.K):
                    wrench_history[slot, i, a] = F0[i, a]
            if count == Mw:
                head = (head + 1) % Mw
            else:
                count += 1
            buffer_state[BS_W_HEAD] = head
            buffer_state[BS_W_COUNT] = count
            if count == Mw:
                for i in range(N):
                    for a in range(pk.K):
                        f_meas[i, a] = wrench_history[head, i, a]
                has_f_meas = 1
            else:
                has_f_meas = 0
        else:
            for i in range(N):
                for a in range(pk.K):
                    f_meas[i, a] = F0[i, a]
            has_f_meas = 1
        if has_friction:
            for a in range(nz):
                last_friction[a] = friction[a]
        last = frame
        frame = 1 - frame
        t = t_step
    return DONE, n, last, has_f_meas, t


@njit(cache=True)
def _restore(
    theta: FloatArray,
    f_internal: FloatArray,
    fint_save: FloatArray,
    fr: FloatArray,
    used_o: int,
    from_frame: bool,
) -> None:  # pragma: no cover
    """The controller's state back as at the start of the step (a handover): f_internal from
    its copy, θ̂ from the frame's theta_used if the controller had updated it."""
    for i in range(f_internal.shape[0]):
        for a in range(f_internal.shape[1]):
            f_internal[i, a] = fint_save[i, a]
    if from_frame:
        B, P = theta.shape
        for b in range(B):
            for a in range(P):
                theta[b, a] = fr[used_o + b * P + a]


@njit(cache=True)
def _undo_buffers(
    buffer_state: IntArray,
    saved_state: IntArray,
    history: FloatArray,
    history_t: FloatArray,
    hist_slot: int,
    hist_row: FloatArray,
    hist_t: float,
    pending: FloatArray,
    pend_slot: int,
    pend_row: FloatArray,
) -> None:  # pragma: no cover - compiled
    """The stages' buffers back as they were at the start of the step (a handover)."""
    for a in range(buffer_state.shape[0]):
        buffer_state[a] = saved_state[a]
    if hist_slot >= 0:
        for a in range(history.shape[1]):
            history[hist_slot, a] = hist_row[a]
        history_t[hist_slot] = hist_t
    if pend_slot >= 0:
        for a in range(pending.shape[1]):
            pending[pend_slot, a] = pend_row[a]


@njit(cache=True)
def quintic_blend_grid(
    t: FloatArray, T: float, three: float, two: float, out: FloatArray
) -> None:  # pragma: no cover - compiled
    """:func:`comanip.trajectories.quintic_blend` ``(t[j] / T)`` into ``out[j]``, with its
    operations in its order. The exponents come in as arguments (3.0, 2.0): a constant
    exponent lets LLVM turn ``pow`` into multiplications, which are not libm's ``pow`` (what
    CPython's ``float ** int`` calls) to the last bit."""
    for j in range(t.shape[0]):
        tau = t[j] / T
        if tau <= 0.0:
            out[j, 0] = 0.0
            out[j, 1] = 0.0
            out[j, 2] = 0.0
        elif tau >= 1.0:
            out[j, 0] = 1.0
            out[j, 1] = 0.0
            out[j, 2] = 0.0
        else:
            out[j, 0] = math.pow(tau, three) * (10.0 + tau * (-15.0 + 6.0 * tau))
            out[j, 1] = 30.0 * math.pow(tau, two) * math.pow(1.0 - tau, two)
            out[j, 2] = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)


def desired_grid(trajectory: Trajectory, t: FloatArray) -> tuple[FloatArray, ...]:
    """``trajectory.evaluate`` at every instant of ``t``: (X_d, V_d, A_d), each (len(t), k).

    A :class:`QuinticSinusoid` is evaluated vectorised with the operations of its ``evaluate``
    in the same order (tests/test_fused_loop.py compares the two bit for bit); any other
    trajectory is evaluated instant by instant.
    """
    if type(trajectory) is QuinticSinusoid:
        T = trajectory.duration
        # The blend per instant, compiled: its powers must be libm's pow (quintic_blend's
        # float ** int), which numpy's vectorised power does not reproduce to the last bit.
        blend = np.empty((len(t), 3))
        quintic_blend_grid(np.ascontiguousarray(t, dtype=float), float(T), 3.0, 2.0, blend)
        s, ds, dds = blend[:, 0], blend[:, 1], blend[:, 2]
        ds, dds = ds / T, dds / T**2
        delta = trajectory.end - trajectory.start
        X = trajectory.start + delta * s[:, None]
        V = delta * ds[:, None]
        A = delta * dds[:, None]
        if trajectory.amplitude != 0.0:
            amp, ax = trajectory.amplitude, trajectory.axis
            k = 2.0 * np.pi * trajectory.cycles
            ks = k * s
            sin_ks, cos_ks = np.sin(ks), np.cos(ks)  # each once: the same values as evaluate's
            X[:, ax] += amp * sin_ks
            V[:, ax] += amp * k * cos_ks * ds
            A[:, ax] += amp * (k * cos_ks * dds - k * k * sin_ks * ds * ds)
        return X, V, A
    values = [trajectory.evaluate(float(ti)) for ti in t]
    return tuple(np.array([v[c] for v in values], dtype=float) for c in range(3))


_RUN_GRIDS: dict[tuple[Any, ...], tuple[FloatArray, ...]] = {}
"""Desired-motion grids of whole runs by (trajectory value, start time, plant step, substeps):
every run of a study on the same trajectory shares one (:func:`run_grid`)."""

RUN_GRID_MAX_STEPS = 200_000
"""Longest run whose desired-motion grid is computed for the whole run at once and kept
(13 numbers a step: 21 MB at this length); longer runs evaluate it segment by segment."""

_RUN_GRIDS_KEPT = 4


def run_grid(
    trajectory: Trajectory, t0: float, h: float, substeps: int, n_steps: int
) -> tuple[FloatArray, ...] | None:
    """The control instants of a run from ``t0`` and the desired motion there: (t, X_d, V_d,
    A_d) for control steps ``0 .. n_steps - 1`` (at least), or None when not kept (a
    trajectory other than :class:`QuinticSinusoid`, or a run longer than
    :data:`RUN_GRID_MAX_STEPS`).

    The instants are the plant's clock, ``t0`` plus ``h`` per plant step in order (what a
    segment's ``np.add.accumulate`` from its start time gives, to the last bit, when that start
    time is this clock's), and the desired motion is :func:`desired_grid`'s, element by
    element the same. Kept per value of the trajectory (it is frozen, its arrays read-only) and
    of the clock, for the process (the last :data:`_RUN_GRIDS_KEPT`): a longer run extends a
    shorter one's grid. The arrays are shared: read them, never write them.
    """
    if type(trajectory) is not QuinticSinusoid or n_steps > RUN_GRID_MAX_STEPS:
        return None
    tr = trajectory
    key = (
        tr.start.tobytes(),
        tr.end.tobytes(),
        float(tr.duration),
        float(tr.amplitude),
        int(tr.axis),
        float(tr.cycles),
        float(t0),
        float(h),
        int(substeps),
    )
    grid = _RUN_GRIDS.get(key)
    if grid is None or grid[0].shape[0] < n_steps:
        inc = np.full(n_steps * substeps + 1, h)
        inc[0] = t0
        t = np.add.accumulate(inc)[: n_steps * substeps : substeps].copy()
        grid = (t, *desired_grid(trajectory, t))
        _RUN_GRIDS.pop(key, None)
        while len(_RUN_GRIDS) >= _RUN_GRIDS_KEPT:
            _RUN_GRIDS.pop(next(iter(_RUN_GRIDS)))
    else:
        _RUN_GRIDS.pop(key)  # most recently used last
    _RUN_GRIDS[key] = grid
    return grid


class FusedLoop:
    """The fused loop of one run: the constant arrays of both kernels and the segment runner.

    Built by :meth:`build` when the run qualifies (module docstring); :attr:`reason` says why
    not otherwise. Between segments the Python stages hold the state of the run's faults (the
    delay buffers, the noise generators): every segment takes it from them and puts it back, so
    Python steps and fused steps can follow each other in any order.
    """

    reason: str = ""

    def __init__(
        self,
        plant: Any,
        controller: Any,
        trajectory: Trajectory,
        settings: Any,
        limits: FloatArray,
        arrays: dict[str, Any],
        sensors: Any,
        actuators: Any,
    ) -> None:
        self.plant = plant
        self.controller = controller
        self.trajectory = trajectory
        self.settings = settings
        self.limits = limits
        self.ctl = arrays
        self.kind = int(arrays.get("kind", KIND_VDC))
        self.sensors = sensors
        self.actuators = actuators
        N = plant.n_robots
        self.N = N
        self.P = plant.kernel_params
        self.W = plant.kernel_workspace
        self.size = int(plant._size)
        self.att = plant._att((True,) * N)  # read-only, as the plant's own calls pass it
        self.wheel = np.ascontiguousarray(plant._wheel, dtype=float)
        self.plant_off = np.array(plant._offsets, dtype=np.int64)
        self.nq = np.array(plant._nq, dtype=np.int64)
        self.nd = np.array(plant._nd, dtype=np.int64)
        self.dof_start = np.zeros(N + 1, dtype=np.int64)
        self.dof_start[1:] = np.cumsum(self.nd)
        self.frame = 1 - int(arrays["current"])
        self.f_meas = np.zeros((N, pk.K))
        self.t_before: float | None = None  # the time of the step before the last one
        self.t_last: float | None = None
        # the first segment: a few ms of wall time (later ones: target_wall); each segment
        # costs Python per recorded series (5 per robot), which a short run pays in full
        self.steps_per_segment = 256
        self.target_wall = 0.1  # s per segment: the Python-visible instants that often
        self._out: tuple[FloatArray, ...] | None = None
        # the record's own storage, lent to the recorder (lend_storage): the kernel writes its
        # rows in place, nothing is copied
        self._lent: tuple[FloatArray, ...] | None = None
        self._lent_names: list[str] = []
        # the run's desired-motion grid (run_grid) and the step of its first instant
        self._grid: tuple[FloatArray, ...] | None = None
        self._grid_k = 0
        self._grid_tried = False
        self._faults(sensors, actuators)

    def _faults(self, sensors: Any, actuators: Any) -> None:
        """The stages' faults as kernel arrays (fused_segment's docstring)."""
        N, size, nz = self.N, self.size, len(self.limits)
        pz = size - 2 * pk.K
        # every entry of y: which measured quantity it is (q, zeta, X_o, V_o)
        kind = np.empty(size, dtype=np.int64)
        cols: dict[str, list[NDArray[np.int64]]] = {"q": [], "zeta": []}
        for i in range(N):
            o, q_n, d_n = int(self.plant_off[i]), int(self.nq[i]), int(self.nd[i])
            kind[o : o + q_n] = 0
            kind[o + q_n : o + q_n + d_n] = 1
            cols["q"].append(np.arange(o, o + q_n))
            cols["zeta"].append(np.arange(o + q_n, o + q_n + d_n))
        kind[pz : pz + pk.K] = 2
        kind[pz + pk.K :] = 3
        f = sensors.faults
        fi = np.zeros(N_FI, dtype=np.int64)
        self.bias = np.zeros(size)
        if f is not None:
            fi[FI_HISTORY] = 1 + f.delay if f.delay else 0
            fi[FI_WRENCH_HISTORY] = 1 + f.force_delay if f.force_delay else 0
            self.bias[:] = np.array([f.bias_q, f.bias_zeta, f.bias_X_o, f.bias_V_o])[kind]
        self.bias_on = (self.bias != 0.0).astype(np.int64)
        self.force_std = 0.0
        if sensors.force_noise_generator is not None:
            fi[FI_FORCE_NOISE] = 1
            self.force_std = float(f.force_noise)
        # the measurement noise: the draws in the stage's order (q, ζ per robot, X_o, V_o)
        noise = sensors.noise
        order: list[tuple[NDArray[np.int64], float]] = []
        if noise is not None:
            order += [(c, noise.q) for c in cols["q"]]
            order += [(c, noise.zeta) for c in cols["zeta"]]
            order += [(np.arange(pz, pz + pk.K), noise.X_o)]
            order += [(np.arange(pz + pk.K, size), noise.V_o)]
        order = [(c, std) for c, std in order if std > 0.0]
        self.noise_cols = np.concatenate([c for c, _ in order]) if order else np.zeros(0, int)
        self.noise_scale = (
            np.concatenate([np.full(len(c), std) for c, std in order]) if order else np.zeros(0)
        )
        self.noise_on = np.zeros(size, dtype=np.int64)
        self.noise_on[self.noise_cols] = 1
        a = actuators.faults if actuators is not None else None
        self.viscous = np.zeros(nz)
        self.coulomb = np.zeros(nz)
        self.wheel_rb = np.ones((N, 2))
        self.tanh: NumpyTanh | None = None
        if a is not None:
            fi[FI_TORQUE_DELAY] = a.delay
            if a.friction:
                fi[FI_FRICTION] = 1
                self.viscous[:] = a.joint_viscous
                self.coulomb[:] = a.joint_coulomb
                for i in range(N):
                    d = int(self.dof_start[i])
                    self.viscous[d : d + 2] = a.wheel_viscous
                    self.coulomb[d : d + 2] = a.wheel_coulomb
                self.wheel_rb[:] = np.array(actuators.wheels, dtype=float)
                self.tanh = NumpyTanh(nz)
        self.fault_ints = fi
        self.buffer_state = np.zeros(N_BS, dtype=np.int64)
        self.history = np.zeros((max(int(fi[FI_HISTORY]), 1), size))
        self.history_t = np.zeros(self.history.shape[0])
        self.wrench_history = np.zeros((max(int(fi[FI_WRENCH_HISTORY]), 1), N, pk.K))
        self.pending = np.zeros((max(int(fi[FI_TORQUE_DELAY]), 1), nz))
        self.last_friction = np.zeros(nz)
        if self.tanh is None:  # unused, but typed arrays all the same
            self.tanh_call = np.zeros(6, dtype=np.int64)
            self.tanh_arg, self.tanh_out = np.zeros(nz), np.zeros(nz)
        else:
            self.tanh_call, self.tanh_arg, self.tanh_out = (
                self.tanh.call,
                self.tanh.arg,
                self.tanh.out,
            )
        self._no_noise = np.zeros((0, size))
        self._no_force_noise = np.zeros((0, N, pk.K))

    @classmethod
    def build(
        cls,
        plant: Any,
        controller: Any,
        trajectory: Trajectory,
        settings: Any,
        *,
        sensors: Any,
        actuators: Any,
        supervisor: Any,
        events: Any,
        initial_state: Any,
    ) -> FusedLoop | str:
        """The fused loop of a run, or the reason it takes the Python loop."""
        from comanip.compiled import CompiledPlant
        from comanip.stages import Actuators, Sensors

        if type(plant) is not CompiledPlant:
            return f"plant {type(plant).__name__} is not a CompiledPlant"
        from comanip.control.baselines import GraspPD

        if type(controller) is GraspPD:
            controller = PDSteps(controller)
        hook = getattr(controller, "compiled_step", None)
        if hook is None:
            return f"controller {type(controller).__name__} has no compiled step"
        if getattr(controller, "trajectory", None) is not trajectory:
            return "the controller follows another trajectory than the one recorded"
        if events:
            return "events"
        if not all(initial_state.attached):
            return "open grasps"
        if settings.record_power_flows:
            return "power flows recorded"
        if type(sensors) is not Sensors:
            return f"custom sensors {type(sensors).__name__}"
        if actuators is not None and type(actuators) is not Actuators:
            return f"custom actuators {type(actuators).__name__}"
        friction = (
            actuators is not None and actuators.faults is not None and actuators.faults.friction
        )
        if friction and not numpy_tanh_works():
            return "friction: numpy's tanh loop cannot be called from the kernel here"
        if supervisor is not None:
            from comanip.control.supervisor import SafeStopSupervisor

            if type(supervisor) is not SafeStopSupervisor:
                return f"supervisor {type(supervisor).__name__}"
        if settings.integrator not in ("rk4", "semi_implicit_euler"):
            return f"integrator {settings.integrator!r}"
        arrays = hook()
        if arrays is None:
            return "the controller is not in its nominal state"
        nz = int(sum(plant._nd))
        if actuators is None:
            limits = np.full(nz, np.inf)
        else:
            limits = np.concatenate(
                [
                    np.asarray(li, dtype=float) if s else np.full(len(li), np.inf)
                    for li, s in zip(actuators.limits, actuators._saturating, strict=True)
                ]
            )
        return cls(plant, controller, trajectory, settings, limits, arrays, sensors, actuators)

    def _take_stages(self) -> int:
        """The stages' buffers into the kernel's rings (heads at 0); whether the force sensor
        has a reading."""
        history, wrench_history, wrenches = self.sensors.buffers()
        bs = self.buffer_state
        bs[:] = 0
        if self.fault_ints[FI_HISTORY]:
            pz = self.size - 2 * pk.K
            for r, m in enumerate(history):
                row = self.history[r]
                for i in range(self.N):
                    o, q_n = int(self.plant_off[i]), int(self.nq[i])
                    row[o : o + q_n] = m.q[i]
                    row[o + q_n : o + q_n + int(self.nd[i])] = m.zeta[i]
                row[pz : pz + pk.K] = m.X_o
                row[pz + pk.K :] = m.V_o
                self.history_t[r] = m.t
            bs[BS_COUNT] = len(history)
        if self.fault_ints[FI_WRENCH_HISTORY]:
            for r, w in enumerate(wrench_history):
                self.wrench_history[r] = w
            bs[BS_W_COUNT] = len(wrench_history)
        if self.fault_ints[FI_TORQUE_DELAY]:
            for r, taus in enumerate(self.actuators.pending()):
                self.pending[r] = np.concatenate(taus)
            bs[BS_P_COUNT] = len(self.actuators.pending())
        if wrenches is None:
            return 0
        self.f_meas[:, :] = wrenches
        return 1

    def _put_stages(self, has_f_meas: int, steps_done: int) -> None:
        """The kernel's rings back into the stages (their oldest entry first)."""
        from comanip.signals import Measurement

        bs = self.buffer_state
        M = int(self.fault_ints[FI_HISTORY])
        history = []
        if M:
            pz = self.size - 2 * pk.K
            for c in range(int(bs[BS_COUNT])):
                r = (int(bs[BS_HEAD]) + c) % M
                row = self.history[r]
                q, zeta = [], []
                for i in range(self.N):
                    o, q_n = int(self.plant_off[i]), int(self.nq[i])
                    q.append(row[o : o + q_n].copy())
                    zeta.append(row[o + q_n : o + q_n + int(self.nd[i])].copy())
                history.append(
                    Measurement(
                        t=float(self.history_t[r]),
                        q=tuple(q),
                        zeta=tuple(zeta),
                        X_o=row[pz : pz + pk.K].copy(),
                        V_o=row[pz + pk.K :].copy(),
                    )
                )
        Mw = int(self.fault_ints[FI_WRENCH_HISTORY])
        wrench_history = [
            self.wrench_history[(int(bs[BS_W_HEAD]) + c) % Mw].copy()
            for c in range(int(bs[BS_W_COUNT]) if Mw else 0)
        ]
        wrenches = self.f_meas.copy() if has_f_meas else None
        self.sensors.restore_buffers(history, wrench_history, wrenches)
        D = int(self.fault_ints[FI_TORQUE_DELAY])
        if self.actuators is None or self.actuators.faults is None:
            return
        ds = self.dof_start
        pending = []
        for c in range(int(bs[BS_P_COUNT]) if D else 0):
            row = self.pending[(int(bs[BS_P_HEAD]) + c) % D]
            pending.append(tuple(row[ds[i] : ds[i + 1]].copy() for i in range(self.N)))
        last = self.actuators.last_friction
        if self.fault_ints[FI_FRICTION] and steps_done:
            lf = self.last_friction
            last = tuple(lf[ds[i] : ds[i + 1]].copy() for i in range(self.N))
        self.actuators.restore_pending(pending, last)

    @property
    def runs_last_step(self) -> bool:
        """Whether the kernel may run the run's last step (``settings.n_steps``): when it is a
        recording step (the kernel records steps at multiples of ``record_every``; the Python
        loop records the last one whatever it is). Its row is the Python loop's to the last
        bit: the grasp wrenches the Python loop solves for at the last state are those the
        plant step's first stage solves for (the same state, the same torques); the state that
        step reaches is dropped (:meth:`run` returns the last step's own state), and so is
        the force sensor's reading of that step (the last step runs alone, and the sensor's
        wrench buffers are put back as they were before it)."""
        return bool(self.settings.n_steps % self.settings.record_every == 0)

    def run(self, k0: int, k_stop: int, state: Any, rec: Any) -> tuple[int, bool, Any]:
        """Run control steps k0 .. k_stop - 1 (fewer if one must run in Python, or after
        :attr:`target_wall` s of wall time); record their rows in ``rec``. Returns the first
        step not run, whether it must run in Python, and the plant state there (with the
        run's last step among those run, ``k_stop = settings.n_steps + 1``: that step's state,
        as recorded; no step follows it)."""
        st = self.settings
        last_step = k0 == st.n_steps  # the run's last step, alone (runs_last_step)
        # a segment stops before the last step: that one runs alone (below)
        n = max(1, min(self.steps_per_segment, k_stop - k0, max(1, st.n_steps - k0)))
        h = st.control_period / st.substeps
        if not self._grid_tried:
            self._grid_tried = True
            self._grid = run_grid(self.trajectory, state.t, h, st.substeps, st.n_steps + 1 - k0)
            self._grid_k = k0
        grid, j0 = self._grid, k0 - self._grid_k
        if grid is not None and j0 + n <= grid[0].shape[0] and grid[0][j0] == state.t:
            # the run's grid from this step on: this segment's clock to the last bit
            t_grid, X_d, V_d, A_d = (a[j0 : j0 + n] for a in grid)
        else:
            # The plant's clock: t + h per plant step, in order (np.add.accumulate is
            # sequential).
            inc = np.full(n * st.substeps + 1, h)
            inc[0] = state.t
            t_all = np.add.accumulate(inc)
            t_grid = t_all[: n * st.substeps : st.substeps].copy()
            X_d, V_d, A_d = desired_grid(self.trajectory, t_grid)
        every = st.record_every
        row0 = -(-k0 // every)
        rows = max(0, (k0 + n - 1) // every - row0 + 1)
        N = self.N
        # with lent storage the record itself from row0 on, else the segment's buffers
        lent = self._lent
        out = self._outputs(rows) if lent is None else tuple(a[row0:] for a in lent)
        out_t, out_y, out_res, out_tau, out_cmd, out_theta, out_vor, out_fd, out_s, out_F = out
        y = self.plant._pack(state)
        frames = self.ctl["frames"]
        has_f_meas = self._take_stages()
        if last_step:
            _, wrench_history_before, wrenches_before = self.sensors.buffers()
        # this segment's noise, drawn now in the stages' order (step by step, each step's
        # draws in the order Sensors.observe makes them); what the steps not run did not use
        # is given back below
        rng = self.sensors.noise_generator
        noise = self._no_noise
        if rng is not None:
            rng_state = rng.bit_generator.state
            noise = np.zeros((n, self.size))
            noise[:, self.noise_cols] = rng.normal(
                0.0, self.noise_scale, (n, len(self.noise_scale))
            )
        frng = self.sensors.force_noise_generator
        force_noise = self._no_force_noise
        if frng is not None:
            frng_state = frng.bit_generator.state
            force_noise = frng.normal(0.0, self.force_std, (n, N, pk.K))
        wall0 = time.perf_counter()
        status, done, last, has_f, t_end = fused_segment(
            self.P, self.W, y, self.att, self.wheel, self.plant_off, self.nq, self.nd,
            self.ctl["layout"], self.ctl["ib"], self.ctl["fb"], frames[0], frames[1],
            self.frame, self.ctl["theta"], self.ctl["f_internal"], self.f_meas,
            has_f_meas, t_grid, X_d, V_d, A_d, self.limits, float(st.max_abs),
            float(st.max_grasp_residual), h, int(st.substeps),
            0 if st.integrator == "rk4" else 1, k0, every, row0, self.kind,
            self.fault_ints, self.buffer_state, self.history, self.history_t,
            self.wrench_history, self.pending, self.bias, self.bias_on, noise, self.noise_on,
            force_noise, self.viscous, self.coulomb, self.wheel_rb, self.tanh_call,
            self.tanh_arg, self.tanh_out, self.last_friction,
            out_t, out_y, out_res, out_tau, out_cmd, out_theta, out_vor, out_fd, out_s, out_F,
        )  # fmt: skip
        wall = time.perf_counter() - wall0
        if rng is not None and done < n:
            rng.bit_generator.state = rng_state
            rng.normal(0.0, self.noise_scale, (done, len(self.noise_scale)))
        used = int(self.buffer_state[BS_FORCE_DRAWS])
        if frng is not None and used < n:
            frng.bit_generator.state = frng_state
            frng.normal(0.0, self.force_std, (used, N, pk.K))
        self._put_stages(has_f, done)
        if last_step and done:
            # The force sensor as the Python loop leaves it: no plant step follows the last
            # control step there, so no wrench reading is taken after it (the measurement
            # history, the noise draws and the actuators' buffers are the step's own).
            history, _, _ = self.sensors.buffers()
            self.sensors.restore_buffers(history, wrench_history_before, wrenches_before)
        if done:
            # the next segment: about target_wall of wall time
            per_step = wall / done
            cap = 20_000 if rng is not None or frng is not None else 100_000
            self.steps_per_segment = int(min(cap, max(16, self.target_wall / per_step)))
            self.t_before = float(t_grid[done - 2]) if done >= 2 else self.t_last
            self.t_last = float(t_grid[done - 1])
            self.frame = 1 - last
            if self.kind == KIND_VDC:
                self.controller.compiled_steps_done(self.t_last, self.t_before, last)
            else:
                self.controller.compiled_steps_done(self.t_last, V_d[done - 1])
        self._record(rec, row0, k0, k0 + done, X_d, V_d, out_t, out_y, out_res, out_tau,
                     out_cmd, out_theta, out_vor, out_fd, out_s, out_F)  # fmt: skip
        if done and k0 + done > st.n_steps:
            # the run's last step ran: its state is the run's last (its row's), not the one
            # its plant step reached
            r = st.n_steps // every - row0
            t_last = float(out_t[r])
            return k0 + done, False, self.plant._unpack(t_last, out_y[r].copy(), state.attached)
        new_state = self.plant._unpack(t_end, y, state.attached) if done else state
        return k0 + done, status == HANDOVER, new_state

    def _outputs(self, rows: int) -> tuple[FloatArray, ...]:
        """The record buffers of a segment of ``rows`` rows: kept from segment to segment (the
        recorder copies the rows out), grown when a segment needs more."""
        if self._out is None or self._out[0].shape[0] < rows:
            N, nz = self.N, len(self.limits)
            theta = self.ctl["theta"]
            n = max(rows, 16)
            self._out = (
                np.empty(n),
                np.empty((n, self.size)),
                np.empty((n, N, pk.K)),
                np.empty((n, nz)),
                np.empty((n, nz)),
                np.empty((n, *theta.shape)),
                np.empty((n, pk.K)),
                np.empty((n, N, pk.K)),
                np.empty((n, N, pk.K)),
                np.empty((n, N, pk.K)),
            )
        return self._out

    def _columns(self, out: tuple[FloatArray, ...]) -> list[tuple[str, FloatArray]]:
        """The recorded series as views of the kernel's packed output arrays ``out``."""
        out_t, out_y, out_res, out_tau, out_cmd, out_theta, out_vor, out_fd, out_s, out_F = out
        pz = self.size - 2 * pk.K
        cols = [
            ("t", out_t),
            ("X_o", out_y[:, pz : pz + pk.K]),
            ("V_o", out_y[:, pz + pk.K :]),
        ]
        for i in range(self.N):
            o, q_n, d_n = int(self.plant_off[i]), int(self.nq[i]), int(self.nd[i])
            cols.append((f"q_{i}", out_y[:, o : o + q_n]))
            cols.append((f"zeta_{i}", out_y[:, o + q_n : o + q_n + d_n]))
        cols.append(("grasp_residual", out_res))
        ds = self.dof_start
        for i in range(self.N):
            cols.append((f"tau_{i}", out_tau[:, ds[i] : ds[i + 1]]))
            cols.append((f"tau_command_{i}", out_cmd[:, ds[i] : ds[i + 1]]))
        rows = self.ctl["theta_rows"]
        cols.append(("theta_hat_object", out_theta[:, 0]))
        for i in range(self.N):
            cols.append((f"theta_hat_bodies_{i}", out_theta[:, rows[i] : rows[i + 1]]))
        cols += [("V_o_r", out_vor), ("f_d", out_fd), ("s", out_s), ("grasp_wrenches", out_F)]
        return cols

    def lend_storage(self, rec: Any) -> None:
        """Make the kernel's output arrays the record: arrays of ``rec.chunk_rows`` rows (the
        whole record, which must fit one chunk of the recorder) whose column blocks the
        recorder keeps as its series (:meth:`comanip.recorder.Recorder.provide`). Every
        segment then writes its rows in place and the result's series are views of them: no
        copy of the recorded rows (allocated uninitialised, committed as written)."""
        rows = int(rec.chunk_rows)
        N, nz = self.N, len(self.limits)
        theta = self.ctl["theta"]
        self._lent = (
            np.empty(rows),
            np.empty((rows, self.size)),
            np.empty((rows, N, pk.K)),
            np.empty((rows, nz)),
            np.empty((rows, nz)),
            np.empty((rows, *theta.shape)),
            np.empty((rows, pk.K)),
            np.empty((rows, N, pk.K)),
            np.empty((rows, N, pk.K)),
            np.empty((rows, N, pk.K)),
        )
        columns = self._columns(self._lent)
        self._lent_names = [name for name, _ in columns]
        for name, storage in columns:
            rec.provide(name, storage)

    def after_python_step(self, t: float) -> None:
        """A Python step ran at t: the next fused step carries on from the controller's state
        it left (the stages keep their own)."""
        self.t_before, self.t_last = self.t_last, t
        self.frame = 1 - int(self.controller.compiled_frame())

    def _record(
        self,
        rec: Any,
        row0: int,
        k0: int,
        k_end: int,
        X_d: FloatArray,
        V_d: FloatArray,
        *cols: FloatArray,
    ) -> None:
        """Rows of steps k0 .. k_end - 1 into the recorder, the Python loop's columns (with
        lent storage the kernel wrote them in place: the recorder is only told which)."""
        every = self.settings.record_every
        if k_end <= row0 * every:
            return
        n = (k_end - 1) // every - row0 + 1
        first = row0 * every - k0  # the first row's step within the segment
        rec.put_rows(row0, "X_d", X_d[first : first + (n - 1) * every + 1 : every])
        rec.put_rows(row0, "V_d", V_d[first : first + (n - 1) * every + 1 : every])
        out_theta = cols[5]
        if self.kind == KIND_PD:
            out_theta[:n] = self.ctl["theta_used"]
        if self._lent is not None:
            for name in self._lent_names:
                rec.wrote_rows(row0, name, n)
        else:
            for name, col in self._columns(cols):
                rec.put_rows(row0, name, col[:n])
        rec.close_row(row0 + n - 1)


class PDSteps:
    """The fused loop's side of a :class:`~comanip.control.baselines.GraspPD`, whose step is
    one call of :func:`comanip.control._kernels.pd_step` on its packed buffers between filling
    in the measurement and reading the command: what :meth:`GraspPD.step` does around that call
    (the measurement into frame 0, X_o, X_d, V_d; the time check's clock; the last step kept
    for the diagnostics) is done here, as the VDC controllers' ``compiled_step`` does for them.
    """

    def __init__(self, controller: Any) -> None:
        self.pd = controller
        self.trajectory = controller.trajectory

    def compiled_step(self) -> dict[str, Any] | None:
        """The PD's buffers (the keys of the VDC controllers' ``compiled_step``, plus ``kind``
        and ``theta_used``, its constant estimates), or None unless every grasp is active and
        every robot commanded."""
        pd = self.pd
        if not (pd._nominal and np.all(pd._active) and np.all(pd._commanded)):
            return None
        _, p = pd._fast_state()
        st = pd.settings
        used = np.vstack([st.object_theta[None, :], *st.body_thetas])
        rows = np.zeros(len(st.body_thetas) + 1, dtype=np.int64)
        rows[0] = 1
        rows[1:] = 1 + np.cumsum([len(th) for th in st.body_thetas])
        frame = p.frame_buffers[0]  # GraspPD.step always fills frame 0
        return {
            "layout": p.layout,
            "ib": p.ib,
            "fb": p.fb,
            "frames": (frame, frame),
            "current": 0,
            "theta": np.zeros_like(used),
            "f_internal": np.zeros((pd._N, pk.K)),
            "theta_rows": rows,
            "kind": KIND_PD,
            "theta_used": used,
        }

    def compiled_frame(self) -> int:
        """Frame 0, always."""
        return 0

    def compiled_steps_done(self, t_last: float, V_d: FloatArray) -> None:
        """The state GraspPD.step leaves after its step at ``t_last`` (desired velocity
        ``V_d``): its clock and the step its diagnostics are made from."""
        pd = self.pd
        _, p = pd._fast_state()
        fr = p.frames[0]
        pd._last_step_t = float(t_last)
        pd._last = None
        pd._last_step = (float(t_last), fr["f_d"].copy(), fr["s"].copy(), V_d.copy())


_TANH_WORKS: bool | None = None


def numpy_tanh_works() -> bool:
    """Whether the kernel can call numpy's tanh loop and gets its bits (checked once per
    process: :meth:`NumpyTanh.check`)."""
    global _TANH_WORKS
    if _TANH_WORKS is None:
        try:
            _TANH_WORKS = NumpyTanh(4).check()
        except (AttributeError, RuntimeError, TypeError, ValueError):  # another numpy's API
            _TANH_WORKS = False
    return _TANH_WORKS


def flush_stale_cache(kernel: Any = fused_segment) -> bool:
    """Flush ``kernel``'s numba cache if the kernel files it calls changed since it was
    cached; True if it flushed.

    numba keys a cached function on its own file only: a cached :func:`fused_segment` keeps the
    plant and controller kernels it was compiled with, whatever later edits to
    ``comanip/compiled/_kernels.py`` and ``comanip/control/_kernels.py`` (and the constants it
    took from ``comanip/stages.py``, ``COULOMB_SMOOTHING``). A hash of those files beside the
    cache (``fused_loop.fused_segment.deps``) tells; run at import.
    """
    import hashlib
    from pathlib import Path

    cache = getattr(kernel, "_cache", None)
    where = getattr(cache, "_cache_path", None)
    if cache is None or where is None:  # caching off: nothing stale
        return False
    digest = hashlib.sha256()
    for module in (pk, ck, stages):
        digest.update(Path(str(module.__file__)).read_bytes())
    stamp = Path(where) / "fused_loop.fused_segment.deps"
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    cache.flush()
    # a read-only cache directory: numba does not write there either
    with contextlib.suppress(OSError):
        stamp.write_text(digest.hexdigest())
    return True


flush_stale_cache()
