"""The run loop: a pipe of stages, a controller at its period, the plant integrated in between.

:func:`simulate` knows its stages only through their contracts (:mod:`comanip.interfaces`): any
plant that satisfies :class:`~comanip.interfaces.Plant` and any controller that satisfies
:class:`~comanip.interfaces.Controller` run in it. One control step ``k`` (``t_k = k T``)::

    guard(x(t_k))                      finite, |x| <= max_abs, grasp residual small
    stop requested?                    SIGINT / SIGTERM (a StopRequest): record x(t_k), stop
    events due at t_k                  release / attach / payload_change (plant side)
    notifications due at t_k           the controller (and the supervisor) told of a release or
                                       attach detection_delay after it
    y_k = sensors(plant.measure(x))    delay, bias, one-step-late grasp wrenches, noise
    c_k = controller.step(t_k, y_k)
    c_k = supervisor(c_k)              safe stop of released robots (controller side)
    guard(c_k)                         finite, |τ| <= max_abs
    τ_k = actuators(c_k, x(t_k))       saturation (the only place), torque delay, friction
    record sample k                    state, desired motion, τ_k, c_k, diagnostics, wrenches
    x(t_{k+1}) = n_sub plant steps of T / n_sub with τ_k held (zero-order hold)

Recording grows with the run (:class:`~comanip.recorder.Recorder`), so a run that stops early
keeps the prefix it recorded; the stopping sample itself is recorded (its state as it was, the
command columns NaN where no command was made) so that the last recorded time is the stopping
time. How the run ended is a :class:`~comanip.status.RunStatus` in a
:class:`~comanip.status.RunOutcome` (``meta["outcome"]``, ``meta["failure"]``).

Events (:class:`Release`, :class:`Attach`, :class:`PayloadChange`) apply at the first control
instant ``t_k >= time``; a :class:`~comanip.interfaces.ReconfigurableController` is told of a
release or attach ``detection_delay`` later (``meta["detections"]``). Runs with events or open
grasps also record the attachment mask per sample (``extras["attached"]``).

The compiled loop: on a :class:`~comanip.compiled.CompiledPlant` with a controller that exposes
its compiled step (the VDC controllers' ``compiled_step``), comanip's own sensor and actuator
stages (with any of their faults: delays, biases, noise, friction), no events, no open grasps
and no power flows recorded, the steps above run many at a time in one numba call
(:mod:`comanip.fused_loop`), with the same results to the last bit (tests/test_fused_loop.py);
Python keeps the stop request, the progress bar, the last step unless it is a recording step
(:attr:`comanip.fused_loop.FusedLoop.runs_last_step`) and any step where a guard, the
controller or the plant would fail (the compiled loop hands it back untouched, the stages' delay
buffers and noise generators as they were). ``meta["loop"]`` is ``"compiled"`` or ``"python"``
(``meta["loop_reason"]``: why).

Building a run from a scenario file is :func:`comanip.scenario.run_scenario`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol, TextIO

import numpy as np
from numpy.typing import NDArray

from comanip.errors import ComanipError, ConfigError, SimulationDivergedError, SingularityError
from comanip.interfaces import Controller, Plant, PlantStateLike, ReconfigurableController
from comanip.recorder import Recorder
from comanip.results import SimResult, tracking_error, versions
from comanip.rigid_body import RigidBodyInertia
from comanip.signals import Command, Measurement
from comanip.stages import Actuators, Sensors
from comanip.status import RunOutcome, RunStatus

if TYPE_CHECKING:
    from comanip.fused_loop import FusedLoop
    from comanip.payload import Payload
    from comanip.trajectories import Trajectory

__all__ = [
    "EVENT_HANDLERS",
    "Attach",
    "Event",
    "PayloadChange",
    "Release",
    "RunContext",
    "RunSettings",
    "StopRequest",
    "Supervisor",
    "guard_state",
    "simulate",
]

FloatArray = NDArray[np.float64]

MAX_CONTROL_STEPS = 100_000_000
"""Largest number of control steps :class:`RunSettings` accepts."""


# --------------------------------------------------------------------------- settings
@dataclasses.dataclass(frozen=True, kw_only=True)
class RunSettings:
    """Timing, integration, recording and guards of a run.

    Attributes
    ----------
    n_steps : int
        Control steps; the run covers ``[0, n_steps · control_period]``.
    control_period : float
        Controller period T, s (zero-order hold).
    substeps : int
        Plant steps per control step (plant step ``T / substeps``).
    integrator : str
        Passed to the plant's ``step_with_wrenches`` (``"rk4"``, ``"semi_implicit_euler"``).
    record_every : int
        Record every n-th control step (the last one always).
    record_power_flows : bool
        Record the controller's virtual power flows.
    max_abs : float
        Largest allowed |value| of any state entry or commanded torque.
    max_grasp_residual : float
        Largest allowed grasp constraint residual (m, rad).
    label : str
        Shown on the progress bar.
    """

    n_steps: int
    control_period: float
    substeps: int = 1
    integrator: str = "rk4"
    record_every: int = 1
    record_power_flows: bool = False
    max_abs: float = 1e6
    max_grasp_residual: float = 1e-3
    label: str = "run"

    def __post_init__(self) -> None:
        checks = (
            ("n_steps", 0 <= self.n_steps <= MAX_CONTROL_STEPS, f"0..{MAX_CONTROL_STEPS}"),
            ("control_period", 0.0 < self.control_period < np.inf, "a finite number > 0"),
            ("substeps", self.substeps >= 1, "an integer >= 1"),
            ("record_every", self.record_every >= 1, "an integer >= 1"),
            ("max_abs", 0.0 < self.max_abs <= np.inf, "a number > 0"),
            ("max_grasp_residual", self.max_grasp_residual > 0.0, "a number > 0"),
        )
        for name, ok, allowed in checks:
            if not ok:
                raise ConfigError(
                    f"RunSettings.{name}: expected {allowed}, got {getattr(self, name)!r}"
                )


# --------------------------------------------------------------------------- events
@dataclasses.dataclass(frozen=True, kw_only=True)
class Release:
    """Robot ``robot`` lets go of its grasp at ``time``; the controller is told
    ``detection_delay`` later."""

    kind: str = dataclasses.field(default="release", init=False)
    time: float
    robot: int
    detection_delay: float = 0.0


@dataclasses.dataclass(frozen=True, kw_only=True)
class Attach:
    """Robot ``robot`` grasps again at ``time`` (plastic impact, within ``tolerance``)."""

    kind: str = dataclasses.field(default="attach", init=False)
    time: float
    robot: int
    tolerance: float = 5e-3
    detection_delay: float = 0.0


@dataclasses.dataclass(frozen=True, kw_only=True)
class PayloadChange:
    """The object's true inertia changes at ``time``: a new ``mass`` (and ``inertia``), or
    ``mass_factor`` times the truth just before (mass and inertia tensor together, unless
    ``inertia`` is given)."""

    kind: str = dataclasses.field(default="payload_change", init=False)
    time: float
    mass: float | None = None
    mass_factor: float | None = None
    inertia: tuple[tuple[float, ...], ...] | None = None


Event = Release | Attach | PayloadChange


class Supervisor(Protocol):
    """The robots' own reaction to their events, between the controller and the actuators."""

    def reset(self) -> None:
        """Forget every stop."""
        ...

    def on_release(self, robot: int, t: float) -> None:
        """The plant released ``robot``'s grasp at ``t`` (the robot knows at once)."""
        ...

    def on_detected(self, kind: str, robot: int, t: float) -> None:
        """The controller was told of ``kind`` for ``robot`` at ``t``."""
        ...

    def command(
        self, controller: Controller, measurement: Measurement, command: Command
    ) -> Command:
        """The command that goes on to the actuators."""
        ...


@dataclasses.dataclass
class RunContext:
    """The mutable state of a run that event handlers may change."""

    plant: Plant[Any]
    state: Any
    supervisor: Supervisor | None = None
    log: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    notifications: list[tuple[float, str, int]] = dataclasses.field(default_factory=list)
    # Per grasp, extra residual the guard tolerates after an attach (the grip closes on a grasp
    # up to the attach tolerance away; the plant's Baumgarte terms then pull it in).
    residual_allowance: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(0))
    # When the controller was told of each release/attach: (t, kind, robot).
    detections: list[tuple[float, str, int]] = dataclasses.field(default_factory=list)
    # What a handler reports about the event it applied (merged into its log entry).
    event_info: dict[str, Any] = dataclasses.field(default_factory=dict)


def _release(event: Any, ctx: RunContext) -> None:
    ctx.state = ctx.plant.release(ctx.state, event.robot)
    if ctx.supervisor is not None:
        ctx.supervisor.on_release(event.robot, event.time)
    ctx.notifications.append((event.time + event.detection_delay, "release", event.robot))


def _attach(event: Any, ctx: RunContext) -> None:
    ctx.state = ctx.plant.attach(ctx.state, event.robot, event.tolerance)
    gap = float(np.max(np.abs(ctx.plant.grasp_residual(ctx.state)[event.robot])))
    ctx.residual_allowance[event.robot] = 2.0 * gap
    ctx.event_info["gap"] = gap  # how far the grip closed from its grasp point (m or rad)
    ctx.notifications.append((event.time + event.detection_delay, "attach", event.robot))


def _payload_change(event: Any, ctx: RunContext) -> None:
    old = ctx.plant.payload_inertia
    factor = event.mass_factor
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
"""Event kind → handler ``(event, run context) -> None`` (changes ``ctx.state``/``ctx.plant``)."""


class StopRequest:
    """A polite stop: a signal handler calls :meth:`request`; the loop stops at the start of
    the next control step, records that state and returns (``RunStatus.INTERRUPTED``)."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def request(self, signum: int = signal.SIGINT) -> None:
        """Ask the run to stop (the first request's signal is kept)."""
        if self.signal is None:
            self.signal = int(signum)

    @property
    def requested(self) -> bool:
        """True once a stop was requested."""
        return self.signal is not None


# --------------------------------------------------------------------------- guards
def guard_state(
    state: PlantStateLike,
    plant: Plant[Any],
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


# --------------------------------------------------------------------------- the loop
class _RunStoppedError(Exception):
    """Internal: ends the loop with an outcome (the stopping sample is already recorded)."""

    def __init__(self, outcome: RunOutcome) -> None:
        super().__init__(outcome.message)
        self.outcome = outcome


RECORD_CHUNK_CAP = 16384
"""Most rows per recorder chunk (about 25 MB of the reference scenario's series per chunk)."""


class _RecordRows:
    """Control step → row of the recorded steps (every n-th, and the last), by arithmetic: no
    table proportional to the run's length."""

    def __init__(self, n_steps: int, every: int) -> None:
        self.n_steps, self.every = n_steps, every
        self.last_row = (n_steps + every - 1) // every  # the row of step n_steps

    def get(self, k: int) -> int | None:
        """The row of control step k, or None if it is not recorded."""
        if k % self.every == 0:
            return k // self.every
        return self.last_row if k == self.n_steps else None


def _progress_bar(
    settings: RunSettings, progress: bool | None, progress_file: TextIO | None
) -> Any:
    if progress is None:
        stream = progress_file if progress_file is not None else sys.stderr
        progress = bool(getattr(stream, "isatty", lambda: False)())
    if not progress:
        return None
    from tqdm import tqdm  # only when shown: a refusal or a quiet run does not pay for it

    return tqdm(
        total=settings.n_steps,
        delay=2.0,
        unit="step",
        file=progress_file,
        desc=settings.label,
        leave=False,
    )


def simulate(
    plant: Plant[Any],
    controller: Controller,
    trajectory: Trajectory,
    settings: RunSettings,
    initial_state: PlantStateLike,
    *,
    sensors: Sensors | None = None,
    supervisor: Supervisor | None = None,
    actuators: Actuators | None = None,
    events: Sequence[Event] = (),
    payload: Payload | None = None,
    stop: StopRequest | None = None,
    progress: bool | None = None,
    progress_file: TextIO | None = None,
    controller_name: str = "",
    robot_names: Sequence[str] = (),
    meta: Mapping[str, Any] | None = None,
    extras: Mapping[str, FloatArray] | None = None,
    fused: bool = True,
) -> SimResult:
    """Run ``controller`` on ``plant`` from ``initial_state`` (module docstring).

    Parameters
    ----------
    plant : Plant
        Anything that satisfies :class:`comanip.interfaces.Plant`.
    controller : Controller
        Anything that satisfies :class:`comanip.interfaces.Controller`; a
        :class:`~comanip.interfaces.ReconfigurableController` is told of events and of grasps
        open at the start.
    trajectory : Trajectory
        The desired object motion (recorded beside the actual one).
    settings : RunSettings
    initial_state : PlantStateLike
        The plant's state at t = 0.
    sensors : Sensors, optional
        What the controller measures (default: exact measurements, grasp wrenches one plant
        step late).
    supervisor : Supervisor, optional
        The released robots' own law (e.g. :class:`comanip.control.SafeStopSupervisor`);
        required for a run with release events.
    actuators : Actuators, optional
        Torque saturation, torque delay and friction (default: none); it gets the true state
        with the command.
    events : sequence of Release, Attach, PayloadChange
        Applied in time order.
    payload : Payload, optional
        The object's description, for the internal part of the grasp wrenches (NaN without).
    stop : StopRequest, optional
        Polled at every control step (a signal handler's way to stop the run).
    progress : bool, optional
        Show a tqdm progress bar (after 2 s of running). Default: when stderr is a terminal.
    progress_file : file, optional
        Where the bar goes (default stderr).
    controller_name, robot_names, meta, extras
        Labels, metadata and extra arrays stored with the result.
    fused : bool
        Take the compiled loop (:mod:`comanip.fused_loop`: many control steps per numba call)
        when the run qualifies; False forces the Python loop. ``meta["loop"]`` says which ran
        (``"compiled"`` or ``"python"``) and ``meta["loop_reason"]`` why not the compiled one.

    Returns
    -------
    SimResult
        ``success`` False, with ``meta["outcome"]`` naming the status, time, step and quantity,
        when a guard fired, the plant or the controller met a singularity, an event could not be
        applied, or the run was interrupted; the series then hold everything recorded up to it.
    """
    N = len(initial_state.q)
    T = settings.control_period
    h = T / settings.substeps
    method = settings.integrator
    n_steps = settings.n_steps
    row_of = _RecordRows(n_steps, settings.record_every)
    # chunks as long as the record (+ a stopping sample's spare row), up to a cap: the series
    # of a run up to that length are then one chunk each, handed to the result without a copy
    # (chunks are allocated uninitialised: memory is committed as the rows are written)
    rec = Recorder(chunk_rows=min(row_of.last_row + 2, RECORD_CHUNK_CAP))
    sensors = sensors if sensors is not None else Sensors()
    sensors.reset()
    if actuators is not None:
        actuators.reset()
    if supervisor is not None:
        supervisor.reset()
    pending = sorted(events, key=lambda e: e.time)
    ctx = RunContext(plant, initial_state, supervisor)
    ctx.residual_allowance = np.zeros(N)
    open_at_start = [i for i, a in enumerate(initial_state.attached) if not a]
    # Asked only when used (a grasp open at the start, an event's notification): checking a
    # runtime Protocol costs ~40 us, a sizeable part of a run that diverges at once.
    reconfigurable = bool(open_at_start or pending) and isinstance(
        controller, ReconfigurableController
    )
    # The attachment mask is recorded only where it can change (no cost for the others).
    track_attached = bool(pending) or bool(open_at_start)
    if any(isinstance(e, Release) for e in pending) and supervisor is None:
        raise ConfigError("events: a release event needs a supervisor (the robot's safe stop)")
    bar = _progress_bar(settings, progress, progress_file)
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    wall0 = time.perf_counter()
    k = 0
    outcome = RunOutcome(RunStatus.COMPLETED, "completed")
    fast: FusedLoop | None = None
    loop_reason = "not started"

    def record_state(row: int, state: PlantStateLike, residual: FloatArray) -> None:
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
        rec.close_row(row)

    def stopping_sample(state: PlantStateLike, residual: FloatArray | None = None) -> int:
        """Record the state where the run stops (a spare row between recording instants)."""
        row = row_of.get(k)
        row = rec.rows if row is None else row
        record_state(row, state, ctx.plant.grasp_residual(state) if residual is None else residual)
        return row

    try:
        controller.reset(sensors.observe(ctx.plant.measure(ctx.state)))
        if open_at_start:
            if not reconfigurable:
                raise ConfigError(
                    f"robots[{open_at_start[0]}].attached = false, but controller "
                    f"{type(controller).__name__} has no set_grasp_active(i, active) to leave an "
                    "open grasp out of its load distribution"
                )
            for i in open_at_start:
                controller.set_grasp_active(i, False)  # type: ignore[attr-defined]
        if not fused:
            loop_reason = "fused = False"
        elif getattr(plant, "kernel_params", None) is None:  # no numba import for the others
            loop_reason = f"plant {type(plant).__name__} is not compiled"
        else:
            from comanip.fused_loop import FusedLoop

            built = FusedLoop.build(
                plant,
                controller,
                trajectory,
                settings,
                sensors=sensors,
                actuators=actuators,
                supervisor=supervisor,
                events=pending,
                initial_state=initial_state,
            )
            if isinstance(built, str):
                loop_reason = built
            else:
                fast, loop_reason = built, ""
                if rec.chunk_rows >= row_of.last_row + 2:
                    # the whole record fits one chunk: the kernel writes it in place
                    fast.lend_storage(rec)
        python_next = False  # the fused loop handed a step over: Python runs it
        k = 0
        while k <= n_steps:
            # The compiled loop runs the steps it can; a stop request, a step it hands over
            # and the last step unless it is a recording step run below, in Python.
            stop_asked = stop is not None and stop.signal is not None
            k_end = n_steps + 1 if fast is not None and fast.runs_last_step else n_steps
            if fast is not None and not python_next and k < k_end and not stop_asked:
                k_new, python_next, ctx.state = fast.run(k, k_end, ctx.state, rec)
                if bar is not None and k_new // 100 > k // 100:
                    bar.update(100 * (k_new // 100 - k // 100))
                k = k_new
                continue
            python_next = False
            state = ctx.state
            t = state.t
            try:
                residual = guard_state(
                    state,
                    ctx.plant,
                    k,
                    settings.max_abs,
                    np.maximum(settings.max_grasp_residual, ctx.residual_allowance),
                )
                if ctx.residual_allowance.any():
                    closed = np.max(np.abs(residual), axis=1) <= settings.max_grasp_residual
                    ctx.residual_allowance[closed] = 0.0
            except SimulationDivergedError:
                stopping_sample(state)  # its state as it was, command columns left NaN
                raise
            if stop is not None and stop.signal is not None:
                stopping_sample(state, residual)
                name = signal.Signals(stop.signal).name
                raise _RunStoppedError(
                    RunOutcome(
                        RunStatus.INTERRUPTED,
                        f"interrupted by {name} at t = {t:.6g} s (step {k})",
                        t,
                        k,
                        name,
                        stop.signal,
                    )
                )
            while pending and pending[0].time <= t + 1e-9 * T:
                ev = pending.pop(0)
                try:
                    EVENT_HANDLERS[ev.kind](ev, ctx)
                except ConfigError as exc:
                    stopping_sample(ctx.state)
                    raise _RunStoppedError(
                        RunOutcome(
                            RunStatus.EVENT_FAILED,
                            f"event {ev.kind} failed at t = {t:.6g} s (step {k}): {exc}",
                            t,
                            k,
                            ev.kind,
                        )
                    ) from exc
                ctx.log.append({"time": t, **dataclasses.asdict(ev), **ctx.event_info})
                ctx.event_info.clear()
            state = ctx.state
            while ctx.notifications and min(n[0] for n in ctx.notifications) <= t + 1e-9 * T:
                ctx.notifications.sort()
                _, kind, robot = ctx.notifications.pop(0)
                ctx.detections.append((t, kind, robot))
                if supervisor is not None:
                    supervisor.on_detected(kind, robot, t)
                if reconfigurable:
                    controller.on_event(kind, robot, t)  # type: ignore[attr-defined]
            meas = sensors.observe(ctx.plant.measure(state))
            try:
                command = controller.step(t, meas)
            except SingularityError as exc:
                stopping_sample(state, residual)
                raise _RunStoppedError(
                    RunOutcome(
                        RunStatus.CONTROLLER_SINGULAR,
                        f"controller singular at t = {t:.6g} s (step {k}): {exc}",
                        t,
                        k,
                        "controller",
                    )
                ) from exc
            if supervisor is not None:
                command = supervisor.command(controller, meas, command)
            try:
                _guard_torques(command.tau, t, k, settings.max_abs)
            except SimulationDivergedError:
                # The failing sample: the state and the command that tripped the guard.
                row = stopping_sample(state, residual)
                for i in range(N):
                    rec.put(row, f"tau_command_{i}", command.tau[i])
                raise
            # The true state goes along: actuator friction acts on the true rates.
            tau = actuators.apply(command, state) if actuators is not None else command.tau
            rec_row = row_of.get(k)
            if rec_row is not None:
                row = rec_row
                record_state(row, state, residual)
                for i in range(N):
                    rec.put(row, f"tau_{i}", tau[i])
                    rec.put(row, f"tau_command_{i}", command.tau[i])
                # The power flows are the costly part of the diagnostics: only when recorded.
                diag = controller.diagnostics(power_flows=settings.record_power_flows)
                rec.put(row, "theta_hat_object", diag.theta_hat_object)
                for i, th in enumerate(diag.theta_hat_bodies):
                    rec.put(row, f"theta_hat_bodies_{i}", th)
                rec.put(row, "V_o_r", diag.V_o_r)
                rec.put(row, "f_d", diag.f_d)
                rec.put(row, "s", diag.s)
                if settings.record_power_flows:
                    for i, pf in enumerate(diag.power_flows):
                        if np.size(pf):
                            rec.put(row, f"power_flows_{i}", pf)
            if k == n_steps:
                if rec_row is not None:  # no step follows the last sample: solve for them
                    rec.put(rec_row, "grasp_wrenches", ctx.plant.grasp_wrenches(state, tau))
                break
            for sub in range(settings.substeps):
                state, f = ctx.plant.step_with_wrenches(state, tau, h, method)
                if sub == 0 and rec_row is not None:
                    # The wrenches at the start of the control step, i.e. at the recorded state.
                    rec.put(rec_row, "grasp_wrenches", f)
                if not (np.all(np.isfinite(state.X_o)) and np.all(np.isfinite(state.V_o))):
                    break  # the guard at the top of the next control step reports it
            sensors.record_wrenches(f)
            ctx.state = state
            if bar is not None and k % 100 == 99:
                bar.update(100)
            if fast is not None:
                fast.after_python_step(t)
            k += 1
    except _RunStoppedError as exc:
        outcome = exc.outcome
    except SimulationDivergedError as exc:
        outcome = RunOutcome(RunStatus.DIVERGED, str(exc), exc.time, exc.step, exc.quantity)
    except SingularityError as exc:
        when = exc.time if exc.time is not None else ctx.state.t
        outcome = RunOutcome(
            RunStatus.PLANT_SINGULAR,
            f"singular at t = {when:.6g} s (step {k}): {exc}",
            when,
            k,
            "kkt",
        )
    except KeyboardInterrupt:
        # An interrupt outside a StopRequest (a library caller's Ctrl-C): the last complete
        # state is recorded as the stopping sample unless it already is.
        state = ctx.state
        last_t = rec.get("t", ())[-1] if rec.rows else np.nan
        if last_t != state.t:
            # A failing record (a state the plant cannot evaluate) must not hide the interrupt.
            with contextlib.suppress(ComanipError, FloatingPointError):
                stopping_sample(state)
        outcome = RunOutcome(
            RunStatus.INTERRUPTED,
            f"interrupted by SIGINT at t = {state.t:.6g} s (step {k})",
            state.t,
            k,
            "SIGINT",
            int(signal.SIGINT),
        )
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    info: dict[str, Any] = {
        "started": started,
        "versions": versions(),
        "n_steps": n_steps,
        "substeps": settings.substeps,
        "events": ctx.log,
        "detections": [{"time": t, "kind": kd, "robot": i} for t, kd, i in ctx.detections],
        "failure": outcome.failure(),
        "outcome": outcome.to_dict(),
        "loop": "python" if fast is None else "compiled",
        "loop_reason": loop_reason,
        **(dict(meta) if meta else {}),
    }
    return _assemble(
        rec, initial_state, outcome, wall, payload, controller_name, robot_names, info, extras
    )


def _assemble(
    rec: Recorder,
    initial_state: PlantStateLike,
    outcome: RunOutcome,
    wall: float,
    payload: Payload | None,
    controller_name: str,
    robot_names: Sequence[str],
    info: dict[str, Any],
    more_extras: Mapping[str, FloatArray] | None,
) -> SimResult:
    N = len(initial_state.q)
    k = len(initial_state.V_o)
    p = len(initial_state.X_o)
    nq = [len(q) for q in initial_state.q]
    n_dof = [len(z) for z in initial_state.zeta]
    X_d = rec.pop("X_d", (p,))
    X_o = rec.pop("X_o", (p,))
    grasp_wrenches = rec.pop("grasp_wrenches", (N, k))
    extras: dict[str, FloatArray] = {}
    attached = rec.pop("attached", (N,)) if "attached" in rec else None
    if attached is not None:
        extras["attached"] = attached
    for name in ("V_o_r", "f_d", "s"):
        if name in rec:
            extras[name] = rec.pop(name, ())
    for i in range(N):
        for name in (f"tau_command_{i}", f"power_flows_{i}"):
            if name in rec:
                extras[name] = rec.pop(name, ())
    if more_extras:
        extras.update(more_extras)
    if payload is not None:
        from comanip.payload import internal_wrenches

        internal = internal_wrenches(payload, X_o, grasp_wrenches, attached)
    else:
        internal = np.full_like(grasp_wrenches, np.nan)
    return SimResult(
        t=rec.pop("t", ()),
        X_d=X_d,
        V_d=rec.pop("V_d", (k,)),
        X_o=X_o,
        V_o=rec.pop("V_o", (k,)),
        error=tracking_error(X_d, X_o, k),
        q=tuple(rec.pop(f"q_{i}", (nq[i],)) for i in range(N)),
        zeta=tuple(rec.pop(f"zeta_{i}", (n_dof[i],)) for i in range(N)),
        tau=tuple(rec.pop(f"tau_{i}", (n_dof[i],)) for i in range(N)),
        grasp_wrenches=grasp_wrenches,
        internal_wrenches=internal,
        grasp_residual=rec.pop("grasp_residual", (N, k)),
        theta_hat_object=rec.pop("theta_hat_object", (13,)),
        # Bodies: the platform and one per arm joint (ζ = (v, ω, q̇_1..n)).
        theta_hat_bodies=tuple(
            rec.pop(f"theta_hat_bodies_{i}", (n_dof[i] - 1, 13)) for i in range(N)
        ),
        success=outcome.success,
        message=outcome.message,
        wall_time_s=wall,
        controller=controller_name,
        robot_names=tuple(robot_names) if robot_names else tuple(f"robot{i + 1}" for i in range(N)),
        extras=extras,
        meta=info,
    )
