"""The simulation loop: a controller at its period, the plant integrated in between.

One run of a built scenario (:func:`simulate`)::

    controller.reset(measure(x(0)))
    for k = 0 .. n:                                   t_k = k T (T: control period)
        guard(x(t_k))                                 finite, |x| < max_abs, |grasp residual| small
        apply the events due at t_k                   release / attach / payload_change
        y_k = measure(x(t_k)) (+ noise)
        τ_k = saturate(controller.step(t_k, y_k))     zero-order hold over [t_k, t_k + T)
        record sample k                               state, desired motion, τ_k, grasp wrenches
                                                      under τ_k, θ̂, grasp residual, ...
        x(t_{k+1}) = n_sub plant steps of T / n_sub with τ_k held

The record arrays are allocated for the whole run before it starts, so a run that stops early
(divergence, singularity, Ctrl-C) keeps the prefix it recorded. A guard that fires stops the run
with :class:`~comanip.errors.SimulationDivergedError` (time, step, quantity); :func:`simulate`
catches it -- and the plant's :class:`~comanip.errors.SingularityError` and KeyboardInterrupt --
and returns a :class:`~comanip.results.SimResult` with ``success = False``, a message naming the
time, step and quantity, and the data up to the failure: the failing sample itself is recorded
(its state as it was, the command columns NaN) so the last recorded time is the failure time.

Events are dispatched by kind through :data:`EVENT_HANDLERS`. An event applies at the first
control instant ``t_k >= time``. A controller that has a method ``on_event(kind, robot, t)`` is
told ``detection_delay`` after a release or attach (``meta["detections"]`` lists when).

Reconfiguration (docs/reconfiguration.md):

* ``release`` -- the plant drops the grasp (:meth:`~comanip.plant.Plant.release`) and, from that
  control step on, the robot's command is replaced by its safe stop
  (:class:`comanip.control.SafeStop`: platform braking, arm held with damping and gravity
  compensation from the CONTROLLER's estimates of that robot at that step, not the plant's
  truth). The controller still assigns the robot its share until it is told.
* ``attach`` -- a plastic impact within ``tolerance`` (:meth:`~comanip.plant.Plant.attach`); the
  guard tolerates the closing gap until the Baumgarte terms have pulled it in. A safe stop of that
  robot ends when the controller is told (it drives the robot again from then on).
* ``payload_change`` -- the plant's object inertia is replaced (``mass`` / ``inertia``, or
  ``mass_factor`` times the truth just before); the controller is not told.
* A robot with ``attached = false`` at the start: after ``controller.reset`` the runner calls
  ``controller.set_grasp_active(i, False)`` (a controller without it cannot run the scenario).

Runs with events or open grasps also record the plant's attachment mask per sample
(``extras["attached"]``, 1.0 / 0.0); the internal wrenches are then the internal part over the
attached grasps of each sample.
"""

from __future__ import annotations

import dataclasses
import datetime
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from comanip.control.safe_stop import SafeStop
from comanip.errors import ComanipError, ConfigError, SimulationDivergedError, SingularityError
from comanip.payload import Payload, internal_part
from comanip.plant import Plant, PlantState
from comanip.results import SimResult, tracking_error, versions
from comanip.rigid_body import RigidBodyInertia
from comanip.scenario.build import BuiltScenario
from comanip.scenario.model import scenario_to_dict
from comanip.signals import Command, Measurement
from comanip.spatial import GRAVITY

__all__ = ["EVENT_HANDLERS", "RunContext", "guard_state", "internal_wrenches", "simulate"]

FloatArray = NDArray[np.float64]


@dataclasses.dataclass
class RunContext:
    """The mutable state of a run that event handlers may change."""

    plant: Plant
    state: PlantState
    controller: Any
    log: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    notifications: list[tuple[float, str, int]] = dataclasses.field(default_factory=list)
    # Per grasp, extra residual the guard tolerates after an attach (the grip closes on a grasp
    # up to the attach tolerance away; the plant's Baumgarte terms then pull it in).
    residual_allowance: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(0))
    # Released robots whose command the runner replaces by their safe stop (None: to be built
    # at this control step, after the controller's step, from its estimates of that step).
    stopped: dict[int, SafeStop | None] = dataclasses.field(default_factory=dict)
    # When the controller was told of each release/attach: (t, kind, robot).
    detections: list[tuple[float, str, int]] = dataclasses.field(default_factory=list)
    # What a handler reports about the event it applied (merged into its log entry).
    event_info: dict[str, Any] = dataclasses.field(default_factory=dict)


def _release(event: Any, ctx: RunContext) -> None:
    ctx.state = ctx.plant.release(ctx.state, event.robot)
    ctx.stopped[event.robot] = None
    ctx.notifications.append((event.time + event.detection_delay, "release", event.robot))


def _attach(event: Any, ctx: RunContext) -> None:
    ctx.state = ctx.plant.attach(ctx.state, event.robot, event.tolerance)
    gap = float(np.max(np.abs(ctx.plant.grasp_residual(ctx.state)[event.robot])))
    ctx.residual_allowance[event.robot] = 2.0 * gap
    ctx.event_info["gap"] = gap  # how far the grip closed from its grasp point (m or rad)
    ctx.notifications.append((event.time + event.detection_delay, "attach", event.robot))


def _payload_change(event: Any, ctx: RunContext) -> None:
    old = ctx.plant.payload.inertia
    factor = getattr(event, "mass_factor", None)
    if factor is not None:  # the same body, denser: mass and inertia tensor scale together
        mass = factor * old.mass
        inertia = factor * old.inertia if event.inertia is None else np.array(event.inertia)
    else:
        mass = event.mass
        inertia = old.inertia if event.inertia is None else np.array(event.inertia, dtype=float)
    ctx.plant = ctx.plant.with_payload_inertia(RigidBodyInertia(mass, old.com, inertia))


EVENT_HANDLERS: dict[str, Callable[[Any, RunContext], None]] = {
    "release": _release,
    "attach": _attach,
    "payload_change": _payload_change,
}
"""Event kind → handler ``(event spec, run context) -> None`` (changes ``ctx.state``/``plant``)."""


class _EventFailedError(ComanipError):
    """An event that could not be applied (e.g. an attach too far from its grasp)."""


def guard_state(
    state: PlantState,
    plant: Plant,
    step: int,
    max_abs: float,
    max_grasp_residual: float | FloatArray,
) -> FloatArray:
    """Check a state and return its grasp residual (N, k).

    ``max_grasp_residual`` is one bound or one per grasp.

    Raises
    ------
    SimulationDivergedError
        If an entry of q, ζ, X_o or V_o is not finite or exceeds ``max_abs`` in magnitude, or a
        grasp residual exceeds ``max_grasp_residual``; ``quantity`` names it (e.g. ``zeta[1]``).
    """
    t = state.t
    flat = np.concatenate((*state.q, *state.zeta, state.X_o, state.V_o))
    # Fast path (one pass over the whole state); the loop below only names the culprit.
    ok = bool(np.all(np.isfinite(flat))) and float(np.max(np.abs(flat))) <= max_abs
    checks: list[tuple[str, FloatArray]] = []
    if not ok:
        checks += [(f"q[{i}]", q) for i, q in enumerate(state.q)]
        checks += [(f"zeta[{i}]", z) for i, z in enumerate(state.zeta)]
        checks += [("X_o", state.X_o), ("V_o", state.V_o)]
    for name, arr in checks:
        a = np.asarray(arr)
        if not np.all(np.isfinite(a)):
            raise SimulationDivergedError(
                f"diverged at t = {t:.6g} s (step {step}): {name} is not finite",
                t,
                step,
                name,
            )
        peak = float(np.max(np.abs(a)))
        if peak > max_abs:
            raise SimulationDivergedError(
                f"diverged at t = {t:.6g} s (step {step}): |{name}| = {peak:.3g} exceeds "
                f"guards.max_abs = {max_abs:g}",
                t,
                step,
                name,
            )
    res = plant.grasp_residual(state)
    per_grasp = np.max(np.abs(res), axis=1) if res.size else np.zeros(0)
    bound = np.broadcast_to(np.asarray(max_grasp_residual, dtype=float), per_grasp.shape)
    over = np.flatnonzero(~(per_grasp <= bound))
    if over.size:
        i = int(over[np.argmax(per_grasp[over] - bound[over])])
        raise SimulationDivergedError(
            f"diverged at t = {t:.6g} s (step {step}): grasp residual of robot {i} is "
            f"{per_grasp[i]:.3g} > {bound[i]:.3g} (guards.max_grasp_residual)",
            t,
            step,
            f"grasp_residual[{i}]",
        )
    return res


def _guard_torques(tau: Sequence[FloatArray], t: float, step: int, max_abs: float) -> None:
    for i, ti in enumerate(tau):
        a = np.asarray(ti, dtype=float)
        if not np.all(np.isfinite(a)):
            raise SimulationDivergedError(
                f"diverged at t = {t:.6g} s (step {step}): the commanded tau[{i}] is not finite",
                t,
                step,
                f"tau[{i}]",
            )
        peak = float(np.max(np.abs(a))) if a.size else 0.0
        if peak > max_abs:
            raise SimulationDivergedError(
                f"diverged at t = {t:.6g} s (step {step}): |tau[{i}]| = {peak:.3g} N·m exceeds "
                f"guards.max_abs = {max_abs:g}",
                t,
                step,
                f"tau[{i}]",
            )


class _Recorder:
    """Named arrays of ``n_rows`` samples, allocated (NaN-filled) at the first value of each
    name, so that a stopped run leaves NaN, never stale numbers, in unfilled columns."""

    def __init__(self, n_rows: int) -> None:
        self.n_rows = n_rows
        self.arrays: dict[str, FloatArray] = {}
        self.rows = 0

    def put(self, row: int, name: str, value: Any) -> None:
        arr = self.arrays.get(name)
        v = np.asarray(value, dtype=float)
        if arr is None:
            arr = np.full((self.n_rows, *v.shape), np.nan)
            self.arrays[name] = arr
        arr[row] = v

    def get(self, name: str, shape: tuple[int, ...]) -> FloatArray:
        arr = self.arrays.get(name)
        if arr is None:
            return np.full((self.rows, *shape), np.nan)
        return arr[: self.rows].copy()


def _add_noise(meas: Measurement, noise: Any, rng: np.random.Generator) -> Measurement:
    """Zero-mean Gaussian noise, drawn in a fixed order (q, ζ per robot, then X_o, V_o)."""

    def noisy(x: FloatArray, std: float) -> FloatArray:
        return x + rng.normal(0.0, std, x.shape) if std > 0.0 else x

    return dataclasses.replace(
        meas,
        q=tuple(noisy(q, noise.q) for q in meas.q),
        zeta=tuple(noisy(z, noise.zeta) for z in meas.zeta),
        X_o=noisy(meas.X_o, noise.X_o),
        V_o=noisy(meas.V_o, noise.V_o),
    )


def internal_wrenches(
    payload: Payload, X_o: FloatArray, f: FloatArray, attached: FloatArray | None = None
) -> FloatArray:
    """The internal part ``f - W⁺ W f`` (equal-sharing W⁺, :func:`comanip.payload.internal_part`)
    of every sample's grasp wrenches at once.

    Parameters
    ----------
    X_o : ndarray, shape (n, p)
        Object poses.
    f : ndarray, shape (n, N, k)
        Grasp wrenches.
    attached : ndarray, shape (n, N), optional
        Which grasps were attached at each sample (nonzero: attached; default all). The internal
        part of a sample is taken over its attached grasps (W and W⁺ of those only): an open
        grasp transmits nothing, and the equal share the full W⁺ would give it is not an
        internal wrench. Open grasps get zero rows.

    Returns
    -------
    ndarray, shape (n, N, k)
        NaN where the pose or the wrenches are not finite.
    """
    n, N, k = f.shape
    out = np.full_like(f, np.nan)
    ok = np.all(np.isfinite(X_o), axis=1) & np.all(np.isfinite(f.reshape(n, -1)), axis=1)
    if not ok.any():
        return out
    if payload.task_dim != 4:  # pragma: no cover - the plant implements only the 4-DoF task
        for j in np.flatnonzero(ok):
            out[j] = internal_part(payload, X_o[j], f[j].ravel()).reshape(N, k)
        return out
    # W_i = [[I3, 0], [(-r_y, r_x, 0), 1]] with r_i = Rz(β) p_i (comanip.payload.grasp_map),
    # stacked for every sample; W⁺ = Wᵀ (W Wᵀ)⁻¹ is the Moore-Penrose (equal-sharing) inverse.
    X = X_o[ok]
    P = np.array([g.position for g in payload.grasps])
    c, s = np.cos(X[:, 3]), np.sin(X[:, 3])
    rx = c[:, None] * P[None, :, 0] - s[:, None] * P[None, :, 1]
    ry = s[:, None] * P[None, :, 0] + c[:, None] * P[None, :, 1]
    m = X.shape[0]
    W = np.zeros((m, 4, N, 4))
    W[:, 0, :, 0] = W[:, 1, :, 1] = W[:, 2, :, 2] = W[:, 3, :, 3] = 1.0
    W[:, 3, :, 0] = -ry
    W[:, 3, :, 1] = rx
    fv = f[ok]
    if attached is not None:
        # Open grasps: zero blocks of W (and of f), so W Wᵀ sums over the attached ones only.
        mask = (np.asarray(attached, dtype=float)[ok] != 0.0).astype(float)
        W = W * mask[:, None, :, None]
        fv = fv * mask[:, :, None]
    W = W.reshape(m, 4, 4 * N)
    fv = fv.reshape(m, 4 * N)
    F_o = np.einsum("mij,mj->mi", W, fv)
    G = W @ np.swapaxes(W, 1, 2)
    none = ~np.any(G != 0.0, axis=(1, 2))  # no grasp attached: nothing is internal
    G[none] = np.eye(4)
    lam = np.linalg.solve(G, F_o[..., None])[..., 0]
    out[ok] = (fv - np.einsum("mji,mj->mi", W, lam)).reshape(m, N, 4)
    return out


def _record_rows(n_steps: int, every: int) -> list[int]:
    rows = list(range(0, n_steps + 1, every))
    if rows[-1] != n_steps:
        rows.append(n_steps)
    return rows


def _failure(exc: BaseException, t: float, step: int) -> dict[str, Any]:
    if isinstance(exc, SimulationDivergedError):
        return {"kind": "diverged", "time": exc.time, "step": exc.step, "quantity": exc.quantity}
    if isinstance(exc, SingularityError):
        when = exc.time if exc.time is not None else t
        return {"kind": "singular", "time": when, "step": step, "quantity": "kkt"}
    if isinstance(exc, KeyboardInterrupt):
        return {"kind": "interrupted", "time": t, "step": step, "quantity": ""}
    return {"kind": "event", "time": t, "step": step, "quantity": type(exc).__name__}


def simulate(
    built: BuiltScenario,
    controller: Any = None,
    *,
    progress: bool | None = None,
    progress_file: TextIO | None = None,
    meta: Mapping[str, Any] | None = None,
) -> SimResult:
    """Run a built scenario.

    Parameters
    ----------
    built : BuiltScenario
    controller : optional
        A controller (default: ``built.make_controller()``, the scenario's).
    progress : bool, optional
        Show a tqdm progress bar (after 2 s of running). Default: when stderr is a terminal.
    progress_file : file, optional
        Where the bar goes (default stderr).
    meta : mapping, optional
        Extra entries for ``SimResult.meta`` (e.g. the command line).

    Returns
    -------
    SimResult
        ``success`` False, with a message naming time, step and quantity, when a guard fired,
        the plant met a singularity, an event could not be applied, or the run was interrupted
        (Ctrl-C); the series then hold everything recorded up to the failure.
    """
    sc = built.scenario
    run = sc.scenario
    guards = sc.guards
    n_steps = run.n_steps
    n_sub = run.substeps
    T = run.control_period
    h = T / n_sub
    method = run.integrator
    rows = _record_rows(n_steps, run.record_every)
    row_of = {k: j for j, k in enumerate(rows)}
    # One spare row for a failure sample that falls between recording instants.
    rec = _Recorder(len(rows) + 1)
    ctrl = controller if controller is not None else built.make_controller()
    ctx = RunContext(built.plant, built.initial_state, ctrl)
    ctx.residual_allowance = np.zeros(built.plant.n_robots)
    trajectory = built.trajectory
    noise = sc.noise
    rng = np.random.default_rng(noise.seed) if noise.enabled else None
    events = list(sc.events)
    N = built.plant.n_robots
    open_at_start = [i for i, a in enumerate(built.initial_state.attached) if not a]
    # The attachment mask is recorded only where it can change (no cost for the others).
    track_attached = bool(events) or bool(open_at_start)
    ctrl_gravity = float(built.controller_options.get("gravity", GRAVITY))

    if progress is None:
        stream = progress_file if progress_file is not None else sys.stderr
        progress = bool(getattr(stream, "isatty", lambda: False)())
    bar = tqdm(
        total=n_steps,
        disable=not progress,
        delay=2.0,
        unit="step",
        file=progress_file,
        desc=f"{run.name} [{sc.controller.name}]",
        leave=False,
    )
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    wall0 = time.perf_counter()
    k = 0
    success, message = True, "completed"
    failure: dict[str, Any] | None = None

    def record_state(row: int, state: PlantState, residual: FloatArray) -> None:
        X_d, V_d, _ = trajectory.evaluate(state.t)
        rec.put(row, "t", state.t)
        rec.put(row, "X_d", X_d)
        rec.put(row, "V_d", V_d)
        rec.put(row, "X_o", state.X_o)
        rec.put(row, "V_o", state.V_o)
        for i in range(N):
            rec.put(row, f"q_{i}", state.q[i])
            rec.put(row, f"zeta_{i}", state.zeta[i])
        rec.put(row, "grasp_residual", residual)
        if track_attached:
            rec.put(row, "attached", state.attached)
        rec.rows = max(rec.rows, row + 1)

    try:
        meas = ctx.plant.measure(ctx.state)
        if rng is not None:
            meas = _add_noise(meas, noise, rng)
        ctrl.reset(meas)
        if open_at_start:
            set_active = getattr(ctrl, "set_grasp_active", None)
            if set_active is None:
                raise ConfigError(
                    f"robots[{open_at_start[0]}].attached = false, but controller "
                    f"{type(ctrl).__name__} has no set_grasp_active(i, active) to leave an open "
                    "grasp out of its load distribution"
                )
            for i in open_at_start:
                set_active(i, False)
        measured_wrenches: FloatArray | None = None  # none before the first plant step
        for k in range(n_steps + 1):
            state = ctx.state
            t = state.t
            try:
                residual = guard_state(
                    state,
                    ctx.plant,
                    k,
                    guards.max_abs,
                    np.maximum(guards.max_grasp_residual, ctx.residual_allowance),
                )
                if ctx.residual_allowance.any():
                    closed = np.max(np.abs(residual), axis=1) <= guards.max_grasp_residual
                    ctx.residual_allowance[closed] = 0.0
            except SimulationDivergedError:
                # The failing sample: its state as it was, command columns left NaN.
                row = row_of.get(k, rec.rows)
                record_state(row, state, ctx.plant.grasp_residual(state))
                raise
            while events and events[0].time <= t + 1e-9 * T:
                ev = events.pop(0)
                try:
                    EVENT_HANDLERS[ev.kind](ev, ctx)
                except ConfigError as exc:
                    raise _EventFailedError(
                        f"event {ev.kind} failed at t = {t:.6g} s (step {k}): {exc}"
                    ) from exc
                ctx.log.append({"time": t, **dataclasses.asdict(ev), **ctx.event_info})
                ctx.event_info.clear()
            state = ctx.state
            on_event = getattr(ctrl, "on_event", None)
            while ctx.notifications and min(n[0] for n in ctx.notifications) <= t + 1e-9 * T:
                ctx.notifications.sort()
                _, kind, robot = ctx.notifications.pop(0)
                ctx.detections.append((t, kind, robot))
                if kind == "attach":
                    ctx.stopped.pop(robot, None)  # the controller drives it again from now on
                if on_event is not None:
                    on_event(kind, robot, t)
            meas = ctx.plant.measure(state)
            if measured_wrenches is not None:
                # A grasp force sensor one plant step late: the wrenches at the start of the
                # last plant step, under the previous command.
                meas = dataclasses.replace(meas, grasp_wrenches=measured_wrenches)
            if rng is not None:
                meas = _add_noise(meas, noise, rng)
            command = ctrl.step(t, meas)
            if ctx.stopped:
                command = _safe_stop_commands(ctx, built, command, meas, ctrl_gravity)
            try:
                _guard_torques(command.tau, t, k, guards.max_abs)
            except SimulationDivergedError:
                # The failing sample: the state and the command that tripped the guard.
                row = row_of.get(k, rec.rows)
                record_state(row, state, residual)
                for i in range(N):
                    rec.put(row, f"tau_command_{i}", command.tau[i])
                raise
            tau = ctx.plant.saturate(command.tau)
            rec_row = row_of.get(k)
            if rec_row is not None:
                row = rec_row
                record_state(row, state, residual)
                for i in range(N):
                    rec.put(row, f"tau_{i}", tau[i])
                    rec.put(row, f"tau_command_{i}", command.tau[i])
                # The power flows are the costly part of the diagnostics: only when recorded.
                diag = ctrl.diagnostics(power_flows=run.record_power_flows)
                rec.put(row, "theta_hat_object", diag.theta_hat_object)
                for i, th in enumerate(diag.theta_hat_bodies):
                    rec.put(row, f"theta_hat_bodies_{i}", th)
                rec.put(row, "V_o_r", diag.V_o_r)
                rec.put(row, "f_d", diag.f_d)
                rec.put(row, "s", diag.s)
                if run.record_power_flows:
                    for i, pf in enumerate(diag.power_flows):
                        if np.size(pf):
                            rec.put(row, f"power_flows_{i}", pf)
            if k == n_steps:
                if rec_row is not None:  # no step follows the last sample: solve for them
                    f = ctx.plant.forward_dynamics(state, tau).grasp_wrenches
                    rec.put(rec_row, "grasp_wrenches", f)
                break
            for sub in range(n_sub):
                state, f = ctx.plant.step_with_wrenches(state, tau, h, method)
                if sub == 0 and rec_row is not None:
                    # The wrenches at the start of the control step, i.e. at the recorded state.
                    rec.put(rec_row, "grasp_wrenches", f)
                if not (np.all(np.isfinite(state.X_o)) and np.all(np.isfinite(state.V_o))):
                    break  # the guard at the top of the next control step reports it
            measured_wrenches = f
            ctx.state = state
            if k % 100 == 99:
                bar.update(100)
    except (SimulationDivergedError, SingularityError) as exc:
        success, message = False, str(exc)
        failure = _failure(exc, ctx.state.t, k)
        if isinstance(exc, SingularityError):
            message = f"singular at t = {failure['time']:.6g} s (step {k}): {exc}"
    except _EventFailedError as exc:
        success, message = False, str(exc)
        failure = _failure(exc, ctx.state.t, k)
    except KeyboardInterrupt as exc:
        success, message = False, f"interrupted at t = {ctx.state.t:.6g} s (step {k})"
        failure = _failure(exc, ctx.state.t, k)
    finally:
        bar.close()
    wall = time.perf_counter() - wall0
    return _assemble(built, ctrl, rec, success, message, wall, failure, ctx, started, meta)


def _safe_stop_commands(
    ctx: RunContext, built: BuiltScenario, command: Command, meas: Measurement, gravity: float
) -> Command:
    """The command with every released robot's torques replaced by its safe stop.

    A stop is built at the control step of its release (the event is applied before the
    measurement and the controller's step), holding the arm configuration measured then, with
    the gravity model of the controller's estimates of that robot's bodies used for that step
    (``diagnostics().theta_hat_bodies[i]``; θ̂(0) of the scenario for a controller that reports
    none).
    """
    tau = list(command.tau)
    for i, law in ctx.stopped.items():
        if law is None:
            theta = np.asarray(ctx.controller.diagnostics(power_flows=False).theta_hat_bodies[i])
            if theta.size == 0 and built.estimates is not None:
                theta = np.array([e.theta0 for e in built.estimates[1][i]])
            law = SafeStop(built.robots[i], theta, meas.q[i], gravity=gravity)
            ctx.stopped[i] = law
        tau[i] = law.command(meas.q[i], meas.zeta[i])
    return Command(tuple(tau))


def _assemble(
    built: BuiltScenario,
    ctrl: Any,
    rec: _Recorder,
    success: bool,
    message: str,
    wall: float,
    failure: dict[str, Any] | None,
    ctx: RunContext,
    started: str,
    meta: Mapping[str, Any] | None,
) -> SimResult:
    sc = built.scenario
    robots = built.robots
    N = len(robots)
    k = built.payload.task_dim
    p = built.payload.pose_size
    X_d = rec.get("X_d", (p,))
    X_o = rec.get("X_o", (p,))
    grasp_wrenches = rec.get("grasp_wrenches", (N, k))
    extras: dict[str, FloatArray] = {}
    attached = rec.get("attached", (N,)) if "attached" in rec.arrays else None
    if attached is not None:
        extras["attached"] = attached
    for name in ("V_o_r", "f_d", "s"):
        if name in rec.arrays:
            extras[name] = rec.get(name, ())
    for i in range(N):
        for name in (f"tau_command_{i}", f"power_flows_{i}"):
            if name in rec.arrays:
                extras[name] = rec.get(name, ())
    est = built.estimates
    truth = built.truth
    if est is not None:
        obj, bodies = est
        extras["theta_lower_object"] = np.asarray(obj.bounds.lower)
        extras["theta_upper_object"] = np.asarray(obj.bounds.upper)
        for i, robot_est in enumerate(bodies):
            extras[f"theta_lower_bodies_{i}"] = np.array([b.bounds.lower for b in robot_est])
            extras[f"theta_upper_bodies_{i}"] = np.array([b.bounds.upper for b in robot_est])
    if truth is not None:
        extras["theta_true_object"] = np.asarray(truth.theta_object)
        for i, th in enumerate(truth.theta_bodies):
            extras[f"theta_true_bodies_{i}"] = np.asarray(th)
    info: dict[str, Any] = {
        "seed": sc.scenario.seed,
        "noise_seed": sc.noise.seed,
        "started": started,
        "versions": versions(),
        "n_steps": sc.scenario.n_steps,
        "substeps": sc.scenario.substeps,
        "events": ctx.log,
        "detections": [{"time": t, "kind": kd, "robot": i} for t, kd, i in ctx.detections],
        "failure": failure,
        **(dict(meta) if meta else {}),
    }
    return SimResult(
        t=rec.get("t", ()),
        X_d=X_d,
        V_d=rec.get("V_d", (k,)),
        X_o=X_o,
        V_o=rec.get("V_o", (k,)),
        error=tracking_error(X_d, X_o, k),
        q=tuple(rec.get(f"q_{i}", (r.nq,)) for i, r in enumerate(robots)),
        zeta=tuple(rec.get(f"zeta_{i}", (r.n_dof,)) for i, r in enumerate(robots)),
        tau=tuple(rec.get(f"tau_{i}", (r.n_dof,)) for i, r in enumerate(robots)),
        grasp_wrenches=grasp_wrenches,
        internal_wrenches=internal_wrenches(built.payload, X_o, grasp_wrenches, attached),
        grasp_residual=rec.get("grasp_residual", (N, k)),
        theta_hat_object=rec.get("theta_hat_object", (13,)),
        theta_hat_bodies=tuple(
            rec.get(f"theta_hat_bodies_{i}", (r.n_bodies, 13)) for i, r in enumerate(robots)
        ),
        success=success,
        message=message,
        wall_time_s=wall,
        controller=sc.controller.name,
        robot_names=tuple(r.name for r in robots),
        scenario=scenario_to_dict(sc),
        extras=extras,
        meta=info,
    )
