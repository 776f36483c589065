r"""The compiled closed loop (issue 12): many control steps of :func:`comanip.sim.simulate` in
one numba call, with no Python per step.

When the plant is a :class:`~comanip.compiled.CompiledPlant`, the controller exposes its
compiled step (``compiled_step()``: the VDC controllers), and the stages need nothing a kernel
cannot do -- exact sensors (grasp wrenches one plant step late), saturation-only actuators, no
active supervisor, no events, no open grasps, no power flows recorded --, :func:`fused_segment`
runs control steps ``k0 .. k0 + n - 1`` exactly as the Python loop's body does (the order of
:mod:`comanip.sim`'s module docstring)::

    guard(x_k)        finite, |y| <= max_abs, grasp residual <= max_grasp_residual
    y_k               the exact measurement, the previous step's last plant wrenches
    c_k               comanip.control._kernels.controller_advance (θ̂, internal feedback in place)
    guard(c_k)        finite, |τ| <= max_abs
    τ_k               saturation
    record row k      when k % record_every == 0 (every column the Python loop records)
    x_{k+1}           n_sub plant steps (comanip.compiled._kernels.step), τ_k held

Anything unusual at step k -- a guard that would trip, a controller status other than OK, a
plant step that fails or leaves a non-finite object state -- is not handled here: the kernel
puts everything back as it was at the start of step k (plant state, θ̂, internal feedback) and
returns k, and the Python loop runs step k itself, so that failures carry exactly the Python
path's status, message and stopping sample. The Python loop also runs the last step (its grasp
wrenches are solved, not stepped), polls the stop request and updates the progress bar between
segments.

The desired motion at every control instant is evaluated before the call (:func:`desired_grid`,
vectorised for :class:`~comanip.trajectories.QuinticSinusoid`, the same operations in the same
order as its ``evaluate``; other trajectories are evaluated per instant in Python).

This module is the loop's: it imports both the plant's and the controller's kernels, which
share nothing with each other.
"""

from __future__ import annotations

import contextlib
import math
import time
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from comanip.compiled import _kernels as pk
from comanip.control import _kernels as ck
from comanip.trajectories import QuinticSinusoid, Trajectory, quintic_blend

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

    ``y`` (the plant's flat state at t_grid[0]), ``theta``, ``f_internal``, ``f_meas`` are
    updated in place; ``frame`` is the frame buffer the first step writes (they alternate).
    Row ``k // record_every - row0`` of the ``out_*`` arrays receives step k's record.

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
    theta_save = np.empty_like(theta)
    fint_save = np.empty_like(f_internal)
    fmeas_save = np.empty_like(f_meas)
    res = np.empty((N, pk.K))
    F0 = np.zeros((N, pk.K))
    U = np.zeros((N, nd.max()))
    nz = limits.shape[0]
    tau = np.empty(nz)
    flags = ib[lay[ck.I_FLAGS, 0] : lay[ck.I_FLAGS, 0] + lay[ck.I_FLAGS, 1]]
    q_start = ib[lay[ck.I_Q_START, 0] : lay[ck.I_Q_START, 0] + N + 1]
    dof_start = ib[lay[ck.I_DOF_START, 0] : lay[ck.I_DOF_START, 0] + N + 1]
    fX_o = _fb_view(fb, lay, ck.F_X_O)
    fV_o = _fb_view(fb, lay, ck.F_V_O)
    fX_d = _fb_view(fb, lay, ck.F_X_D)
    fV_d = _fb_view(fb, lay, ck.F_V_D)
    fA_d = _fb_view(fb, lay, ck.F_A_D)
    B = theta.shape[0]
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
        # y_k: the exact measurement into the controller's frame
        for a in range(size):
            y_save[a] = y[a]
        theta_save[:, :] = theta
        fint_save[:, :] = f_internal
        fmeas_save[:, :] = f_meas
        q_o = lay[ck.R_Q, 0]
        z_o = lay[ck.R_ZETA, 0]
        for i in range(N):
            o = plant_off[i]
            for a in range(nq[i]):
                fr[q_o + q_start[i] + a] = y[o + a]
            for a in range(nd[i]):
                fr[z_o + dof_start[i] + a] = y[o + nq[i] + a]
        for a in range(pk.K):
            fX_o[a] = y[pz + a]
            fV_o[a] = y[pz + pk.K + a]
            fX_d[a] = X_d[j, a]
            fV_d[a] = V_d[j, a]
            fA_d[a] = A_d[j, a]
        fm_o = lay[ck.R_F_MEAS, 0]
        if has_f_meas:
            for i in range(N):
                for a in range(pk.K):
                    fr[fm_o + i * pk.K + a] = f_meas[i, a]
        flags[ck.FLAG_NOMINAL] = 1
        flags[ck.FLAG_F_MEAS] = has_f_meas
        # c_k
        status = ck.controller_advance(lay, ib, fb, fr, theta, f_internal)
        if status != ck.OK:
            return HANDOVER, j, last, has_f_meas, t
        # guard(c_k), then the saturation
        tau_o = lay[ck.R_TAU, 0]
        for a in range(nz):
            v = fr[tau_o + a]
            if not (math.isfinite(v) and abs(v) <= max_abs):
                theta[:, :] = theta_save
                f_internal[:, :] = fint_save
                return HANDOVER, j, last, has_f_meas, t
            tau[a] = min(max(v, -limits[a]), limits[a])
        # record row k (the grasp wrenches after the first plant step)
        rec = k % record_every == 0
        row = k // record_every - row0
        if rec:
            out_t[row] = t
            out_y[row, :] = y
            out_res[row, :, :] = res
            for a in range(nz):
                out_tau[row, a] = tau[a]
                out_cmd[row, a] = fr[tau_o + a]
            used_o = lay[ck.R_THETA_USED, 0]
            for b in range(B):
                for a in range(theta.shape[1]):
                    out_theta[row, b, a] = fr[used_o + b * theta.shape[1] + a]
            vor_o = lay[ck.R_V_O_R, 0]
            fd_o = lay[ck.R_F_D, 0]
            s_o = lay[ck.R_S, 0]
            for a in range(pk.K):
                out_vor[row, a] = fr[vor_o + a]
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
            st, _, _ = pk.step(P, W, y, U, att, h, method, y_new, F0)
            if st != pk.OK:
                bad = True
                break
            y[:] = y_new
            t_step = t_step + h
            if sub == 0 and rec:
                out_F[row, :, :] = F0
            ok = True
            for a in range(pz, size):
                if not math.isfinite(y[a]):
                    ok = False
            if not ok:
                bad = True
                break
        if bad:  # the Python loop redoes this step and reports it
            y[:] = y_save
            theta[:, :] = theta_save
            f_internal[:, :] = fint_save
            f_meas[:, :] = fmeas_save
            return HANDOVER, j, last, has_f_meas, t
        f_meas[:, :] = F0
        has_f_meas = 1
        last = frame
        frame = 1 - frame
        t = t_step
    return DONE, n, last, has_f_meas, t


def desired_grid(trajectory: Trajectory, t: FloatArray) -> tuple[FloatArray, ...]:
    """``trajectory.evaluate`` at every instant of ``t``: (X_d, V_d, A_d), each (len(t), k).

    A :class:`QuinticSinusoid` is evaluated vectorised with the operations of its ``evaluate``
    in the same order (tests/test_fused_loop.py compares the two bit for bit); any other
    trajectory is evaluated instant by instant.
    """
    if type(trajectory) is QuinticSinusoid:
        T = trajectory.duration
        # The blend per instant, in Python: its powers are libm's pow, which numpy's vectorised
        # power (SIMD on this kind of machine) does not reproduce to the last bit.
        blend = np.array([quintic_blend(float(ti) / T) for ti in t], dtype=float).reshape(-1, 3)
        s, ds, dds = blend[:, 0], blend[:, 1], blend[:, 2]
        ds, dds = ds / T, dds / T**2
        delta = trajectory.end - trajectory.start
        X = trajectory.start + delta * s[:, None]
        V = delta * ds[:, None]
        A = delta * dds[:, None]
        if trajectory.amplitude != 0.0:
            amp, ax = trajectory.amplitude, trajectory.axis
            k = 2.0 * np.pi * trajectory.cycles
            X[:, ax] += amp * np.sin(k * s)
            V[:, ax] += amp * k * np.cos(k * s) * ds
            A[:, ax] += amp * (k * np.cos(k * s) * dds - k * k * np.sin(k * s) * ds * ds)
        return X, V, A
    values = [trajectory.evaluate(float(ti)) for ti in t]
    return tuple(np.array([v[c] for v in values], dtype=float) for c in range(3))


class FusedLoop:
    """The fused loop of one run: the constant arrays of both kernels and the segment runner.

    Built by :meth:`build` when the run qualifies (module docstring); :attr:`reason` says why
    not otherwise.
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
    ) -> None:
        self.plant = plant
        self.controller = controller
        self.trajectory = trajectory
        self.settings = settings
        self.limits = limits
        self.ctl = arrays
        N = plant.n_robots
        self.N = N
        self.P = plant.kernel_params
        self.W = plant.kernel_workspace
        self.size = int(plant._size)
        self.att = np.ones(N, dtype=np.int64)
        self.wheel = np.ascontiguousarray(plant._wheel, dtype=float)
        self.plant_off = np.array(plant._offsets, dtype=np.int64)
        self.nq = np.array(plant._nq, dtype=np.int64)
        self.nd = np.array(plant._nd, dtype=np.int64)
        self.dof_start = np.zeros(N + 1, dtype=np.int64)
        self.dof_start[1:] = np.cumsum(self.nd)
        self.frame = 1 - int(arrays["current"])
        self.f_meas = np.zeros((N, pk.K))
        self.has_f_meas = 0
        self.t_before: float | None = None  # the time of the step before the last one
        self.t_last: float | None = None
        self.steps_per_segment = 64
        self.target_wall = 0.1  # s per segment: the Python-visible instants that often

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
        if type(sensors) is not Sensors or sensors.noise is not None or sensors.faults is not None:
            return "sensor noise, faults or custom sensors"
        if actuators is not None and (type(actuators) is not Actuators or actuators.faults):
            return "actuator faults or custom actuators"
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
        return cls(plant, controller, trajectory, settings, limits, arrays)

    def run(self, k0: int, k_stop: int, state: Any, rec: Any) -> tuple[int, bool, Any]:
        """Run control steps k0 .. k_stop - 1 (fewer if one must run in Python, or after
        :attr:`target_wall` s of wall time); record their rows in ``rec``. Returns the first
        step not run, whether it must run in Python, and the plant state there."""
        st = self.settings
        n = max(1, min(self.steps_per_segment, k_stop - k0))
        h = st.control_period / st.substeps
        # The plant's clock: t + h per plant step, in order (np.add.accumulate is sequential).
        inc = np.full(n * st.substeps + 1, h)
        inc[0] = state.t
        t_all = np.add.accumulate(inc)
        t_grid = t_all[: n * st.substeps : st.substeps].copy()
        X_d, V_d, A_d = desired_grid(self.trajectory, t_grid)
        every = st.record_every
        row0 = -(-k0 // every)
        rows = max(0, (k0 + n - 1) // every - row0 + 1)
        N, nz, B = self.N, len(self.limits), self.ctl["theta"].shape[0]
        out_t = np.full(rows, np.nan)
        out_y = np.empty((rows, self.size))
        out_res = np.empty((rows, N, pk.K))
        out_tau = np.empty((rows, nz))
        out_cmd = np.empty((rows, nz))
        out_theta = np.empty((rows, B, self.ctl["theta"].shape[1]))
        out_vor = np.empty((rows, pk.K))
        out_fd = np.empty((rows, N, pk.K))
        out_s = np.empty((rows, N, pk.K))
        out_F = np.full((rows, N, pk.K), np.nan)
        y = self.plant._pack(state)
        frames = self.ctl["frames"]
        wall0 = time.perf_counter()
        status, done, last, has_f, t_end = fused_segment(
            self.P, self.W, y, self.att, self.wheel, self.plant_off, self.nq, self.nd,
            self.ctl["layout"], self.ctl["ib"], self.ctl["fb"], frames[0], frames[1],
            self.frame, self.ctl["theta"], self.ctl["f_internal"], self.f_meas,
            self.has_f_meas, t_grid, X_d, V_d, A_d, self.limits, float(st.max_abs),
            float(st.max_grasp_residual), h, int(st.substeps),
            0 if st.integrator == "rk4" else 1, k0, every, row0,
            out_t, out_y, out_res, out_tau, out_cmd, out_theta, out_vor, out_fd, out_s, out_F,
        )  # fmt: skip
        wall = time.perf_counter() - wall0
        if done:
            # the next segment: about target_wall of wall time
            per_step = wall / done
            self.steps_per_segment = int(min(100_000, max(16, self.target_wall / per_step)))
            self.t_before = float(t_grid[done - 2]) if done >= 2 else self.t_last
            self.t_last = float(t_grid[done - 1])
            self.frame = 1 - last
            self.has_f_meas = has_f
            self.controller.compiled_steps_done(self.t_last, self.t_before, last)
        self._record(rec, row0, k0, k0 + done, X_d, V_d, out_t, out_y, out_res, out_tau,
                     out_cmd, out_theta, out_vor, out_fd, out_s, out_F)  # fmt: skip
        new_state = self.plant._unpack(t_end, y, state.attached) if done else state
        return k0 + done, status == HANDOVER, new_state

    def after_python_step(self, t: float, wrenches: FloatArray | None) -> None:
        """A Python step ran at t (its last plant wrenches ``wrenches``): the next fused step
        carries on from the controller's and the sensors' state it left."""
        self.t_before, self.t_last = self.t_last, t
        self.frame = 1 - int(self.controller.compiled_frame())
        if wrenches is not None:
            self.f_meas[:, :] = wrenches
            self.has_f_meas = 1

    def sync_sensors(self, sensors: Any) -> None:
        """Hand the last plant wrenches to the Python loop's sensors (before a Python step)."""
        if self.has_f_meas:
            sensors.record_wrenches(self.f_meas.copy())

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
        """Rows of steps k0 .. k_end - 1 into the recorder, the Python loop's columns."""
        out_t, out_y, out_res, out_tau, out_cmd, out_theta, out_vor, out_fd, out_s, out_F = cols
        every = self.settings.record_every
        if k_end <= row0 * every:
            return
        n = (k_end - 1) // every - row0 + 1
        j = np.arange(row0, row0 + n) * every - k0  # the rows' steps within the segment
        pz = self.size - 2 * pk.K
        put = rec.put_rows
        put(row0, "t", out_t[:n])
        put(row0, "X_d", X_d[j])
        put(row0, "V_d", V_d[j])
        put(row0, "X_o", out_y[:n, pz : pz + pk.K])
        put(row0, "V_o", out_y[:n, pz + pk.K :])
        for i in range(self.N):
            o, q_n, d_n = int(self.plant_off[i]), int(self.nq[i]), int(self.nd[i])
            put(row0, f"q_{i}", out_y[:n, o : o + q_n])
            put(row0, f"zeta_{i}", out_y[:n, o + q_n : o + q_n + d_n])
        put(row0, "grasp_residual", out_res[:n])
        ds = self.dof_start
        for i in range(self.N):
            put(row0, f"tau_{i}", out_tau[:n, ds[i] : ds[i + 1]])
            put(row0, f"tau_command_{i}", out_cmd[:n, ds[i] : ds[i + 1]])
        rows = self.ctl["theta_rows"]
        put(row0, "theta_hat_object", out_theta[:n, 0])
        for i in range(self.N):
            put(row0, f"theta_hat_bodies_{i}", out_theta[:n, rows[i] : rows[i + 1]])
        put(row0, "V_o_r", out_vor[:n])
        put(row0, "f_d", out_fd[:n])
        put(row0, "s", out_s[:n])
        put(row0, "grasp_wrenches", out_F[:n])
        rec.close_row(row0 + n - 1)


def flush_stale_cache(kernel: Any = fused_segment) -> bool:
    """Flush ``kernel``'s numba cache if the kernel files it calls changed since it was
    cached; True if it flushed.

    numba keys a cached function on its own file only: a cached :func:`fused_segment` keeps the
    plant and controller kernels it was compiled with, whatever later edits to
    ``comanip/compiled/_kernels.py`` and ``comanip/control/_kernels.py``. A hash of those two
    files beside the cache (``fused_loop.fused_segment.deps``) tells; run at import.
    """
    import hashlib
    from pathlib import Path

    cache = getattr(kernel, "_cache", None)
    where = getattr(cache, "_cache_path", None)
    if cache is None or where is None:  # caching off: nothing stale
        return False
    digest = hashlib.sha256()
    for module in (pk, ck):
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
