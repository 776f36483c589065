"""The simulation loop with the real plant and controllers on short runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comanip.errors import SimulationDivergedError, SingularityError
from comanip.payload import grasp_map
from comanip.plant import Plant
from comanip.results import load_result, save_result
from comanip.rigid_body import RigidBodyInertia
from comanip.scenario import EVENT_SPECS, build, load_scenario
from comanip.scenario.run import run_scenario
from comanip.signals import Command, Measurement
from comanip.sim import EVENT_HANDLERS, guard_state
from comanip.status import RunStatus

DATA = Path(__file__).parent / "data"
GOOD = DATA / "good_minimal.toml"


def _built(*overrides: str) -> Any:
    return build(load_scenario(GOOD, list(overrides)))


class _Wrapped:
    """A real controller that misbehaves at one step (raises, or records what it saw)."""

    def __init__(self, inner: Any, fail_at: int | None = None, exc: BaseException | None = None):
        self.inner = inner
        self.fail_at = fail_at
        self.exc = exc
        self.steps = 0
        self.seen: list[Measurement] = []
        self.events: list[tuple[str, int, float]] = []

    @property
    def period(self) -> float:
        return float(self.inner.period)

    def reset(self, measurement: Measurement) -> None:
        self.inner.reset(measurement)

    def step(self, t: float, measurement: Measurement) -> Command:
        if self.fail_at is not None and self.steps == self.fail_at:
            assert self.exc is not None
            raise self.exc
        self.steps += 1
        self.seen.append(measurement)
        cmd: Command = self.inner.step(t, measurement)
        return cmd

    def diagnostics(self, power_flows: bool = True) -> Any:
        return self.inner.diagnostics()

    def set_grasp_active(self, i: int, active: bool) -> None:
        self.inner.set_grasp_active(i, active)

    def set_robot_commanded(self, i: int, commanded: bool) -> None:
        self.inner.set_robot_commanded(i, commanded)

    def on_event(self, kind: str, robot: int, t: float) -> None:
        self.events.append((kind, robot, t))
        # Forwarded: a released robot's safe stop ends when the controller learns of the attach,
        # and from then on the controller must know it drives that robot again.
        self.inner.on_event(kind, robot, t)


def test_short_run_records_every_control_step() -> None:
    built = _built("scenario.duration=0.05")
    r = run_scenario(built, progress=False)
    assert r.success, r.message
    n = 51  # t = 0, 1 ms, ..., 50 ms
    assert r.n_samples == n
    np.testing.assert_allclose(r.t, np.arange(n) * 1e-3, atol=1e-15)
    for k in (0, 17, 50):
        X_d, V_d, _ = built.trajectory.evaluate(r.t[k])
        np.testing.assert_array_equal(r.X_d[k], X_d)
        np.testing.assert_array_equal(r.V_d[k], V_d)
    np.testing.assert_array_equal(r.X_o[0], built.initial_state.X_o)
    assert r.q[0].shape == (n, 5) and r.tau[1].shape == (n, 4)
    assert r.theta_hat_bodies[0].shape == (n, 3, 13)
    assert r.grasp_wrenches.shape == (n, 2, 4)
    # Sample k is aligned: its wrenches are the plant's at the recorded state under τ_k, and
    # their internal part is f - W⁺ W f (the Moore-Penrose inverse: equal sharing).
    k = 23
    state = built.plant.initial_state(
        tuple(q[k] for q in r.q), r.X_o[k], tuple(z[k] for z in r.zeta), r.V_o[k], t=r.t[k]
    )
    acc = built.plant.forward_dynamics(state, tuple(tau[k] for tau in r.tau))
    np.testing.assert_allclose(r.grasp_wrenches[k], acc.grasp_wrenches, rtol=1e-12, atol=1e-12)
    W = grasp_map(built.payload, r.X_o[k])
    f = r.grasp_wrenches[k].ravel()
    np.testing.assert_allclose(
        r.internal_wrenches[k].ravel(), f - np.linalg.pinv(W) @ (W @ f), atol=1e-12
    )
    assert np.all(np.isfinite(r.extras["V_o_r"]))
    assert np.max(np.abs(r.grasp_residual)) < 1e-9
    assert r.meta["failure"] is None and r.meta["n_steps"] == 50


def test_record_every_keeps_the_last_step() -> None:
    r = run_scenario(_built("scenario.duration=0.05", "scenario.record_every=7"), progress=False)
    np.testing.assert_allclose(r.t, [0, 0.007, 0.014, 0.021, 0.028, 0.035, 0.042, 0.049, 0.05])


def test_zero_order_hold_and_substeps(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each control step makes plant_step-sized steps with the SAME torques."""
    calls: list[tuple[float, float, tuple[float, ...], str]] = []
    original = Plant.step_with_wrenches

    def spy(self: Plant, state: Any, tau: Any, dt: float, method: str = "rk4") -> Any:
        calls.append((state.t, dt, tuple(np.concatenate(tau)), method))
        return original(self, state, tau, dt, method)

    monkeypatch.setattr(Plant, "step_with_wrenches", spy)
    r = run_scenario(
        _built(
            "scenario.duration=0.01",
            "scenario.plant_step=0.00025",
            'scenario.integrator="semi_implicit_euler"',
            'plant.engine="pinocchio"',  # the spied plant (the compiled one is the default)
        ),
        progress=False,
    )
    assert r.success
    assert len(calls) == 10 * 4
    assert {c[1] for c in calls} == {0.00025} and {c[3] for c in calls} == {"semi_implicit_euler"}
    for k in range(10):
        block = calls[4 * k : 4 * k + 4]
        assert len({c[2] for c in block}) == 1  # held over the control period
        np.testing.assert_allclose(np.concatenate([tau[k] for tau in r.tau]), block[0][2])
        np.testing.assert_allclose(block[0][0], k * 1e-3, atol=1e-15)


def test_same_scenario_and_seed_are_bit_identical() -> None:
    a = run_scenario(_built("scenario.duration=0.2"), progress=False)
    b = run_scenario(_built("scenario.duration=0.2"), progress=False)
    for name in ("t", "X_o", "V_o", "error", "grasp_wrenches", "theta_hat_object"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for x, y in zip(
        a.tau + a.q + a.theta_hat_bodies, b.tau + b.q + b.theta_hat_bodies, strict=True
    ):
        assert np.array_equal(x, y)


def test_noise_is_seeded_and_reaches_only_the_controller() -> None:
    noisy = ["scenario.duration=0.02", "noise.q=1e-4", "noise.zeta=1e-3", "noise.X_o=1e-4"]
    runs = {}
    for seed in (1, 1, 2):
        built = _built(*noisy, f"noise.seed={seed}")
        ctrl = _Wrapped(built.make_controller())
        runs.setdefault(seed, []).append((run_scenario(built, ctrl, progress=False), ctrl))
    (a, ca), (b, _) = runs[1]
    ((c, cc),) = runs[2]
    assert np.array_equal(a.X_o, b.X_o) and np.array_equal(a.tau[0], b.tau[0])
    assert not np.array_equal(a.tau[0], c.tau[0])
    # What the controller measured differs from the recorded truth by the noise, at its scale.
    dq = np.array([m.q[0] for m in ca.seen]) - a.q[0]  # one step per sample
    assert 3e-5 < float(np.std(dq)) < 3e-4
    dq2 = np.array([m.q[0] for m in cc.seen]) - c.q[0]
    assert not np.allclose(dq, dq2)
    # Noise off: the measurement is the truth.
    built = _built("scenario.duration=0.005")
    ctrl = _Wrapped(built.make_controller())
    r = run_scenario(built, ctrl, progress=False)
    np.testing.assert_array_equal(np.array([m.q[1] for m in ctrl.seen]), r.q[1])


def test_diverging_run_stops_with_the_failure_sample_recorded(tmp_path: Path) -> None:
    """A Γ far beyond what a 1 ms zero-order hold can take: the torques blow up."""
    r = run_scenario(_built("scenario.duration=0.1", "controller.Gamma=1e5"), progress=False)
    assert not r.success
    fail = r.meta["failure"]
    assert fail["kind"] == "diverged" and fail["quantity"] == "tau[0]"
    assert r.message.startswith(f"diverged at t = {fail['time']:.6g} s (step {fail['step']})")
    assert r.t[-1] == fail["time"] and r.n_samples == fail["step"] + 1
    # The failing command is kept (unsaturated) and was never applied.
    assert np.max(np.abs(r.extras["tau_command_0"][-1])) > 1e6
    assert np.all(np.isnan(r.tau[0][-1]))
    out = save_result(r, tmp_path / "div")
    back = load_result(out)
    assert back.t[-1] == fail["time"] and not back.success


def test_guard_names_the_quantity() -> None:
    built = _built()
    plant, st = built.plant, built.initial_state
    res = guard_state(st, plant, 0, 1e6, 1e-3)
    assert res.shape == (2, 4)
    bad_zeta = tuple(z.copy() for z in st.zeta)
    bad_zeta[1][2] = np.nan
    with pytest.raises(SimulationDivergedError) as info:
        guard_state(_with(st, zeta=bad_zeta), plant, 3, 1e6, 1e-3)
    assert info.value.quantity == "zeta[1]" and info.value.step == 3
    with pytest.raises(SimulationDivergedError, match=r"\|V_o\| = 2e\+06 exceeds") as info:
        guard_state(_with(st, V_o=np.array([0.0, 2e6, 0.0, 0.0])), plant, 1, 1e6, 1e-3)
    assert info.value.quantity == "V_o"
    moved = st.X_o + np.array([0.0, 0.0, 0.002, 0.0])  # the object 2 mm above the grips
    with pytest.raises(SimulationDivergedError, match="grasp residual of robot 0") as info:
        guard_state(_with(st, X_o=moved), plant, 1, 1e6, 1e-3)
    assert info.value.quantity == "grasp_residual[0]"
    # A per-grasp bound (the allowance after an attach) lets a known gap through.
    guard_state(_with(st, X_o=moved), plant, 1, 1e6, np.array([5e-3, 5e-3]))


def _with(state: Any, **changes: Any) -> Any:
    import dataclasses

    return dataclasses.replace(state, **changes)


@pytest.mark.parametrize(
    ("exc", "status", "kind", "start"),
    [
        (
            SingularityError("J singular", time=0.004),
            RunStatus.CONTROLLER_SINGULAR,
            "singular",
            "controller singular at t = 0.004 s (step 4)",
        ),
        (
            KeyboardInterrupt(),
            RunStatus.INTERRUPTED,
            "interrupted",
            "interrupted by SIGINT at t = 0.004 s (step 4)",
        ),
    ],
)
def test_controller_singularity_and_ctrl_c_keep_the_data(
    exc: BaseException, status: RunStatus, kind: str, start: str
) -> None:
    built = _built("scenario.duration=0.05")
    ctrl = _Wrapped(built.make_controller(), fail_at=4, exc=exc)
    r = run_scenario(built, ctrl, progress=False)
    assert not r.success and r.meta["failure"]["kind"] == kind
    assert r.meta["outcome"]["status"] == status.value
    assert r.message.startswith(start), r.message
    # The stopping sample is recorded: its state as it was, no command (the step never returned).
    np.testing.assert_allclose(r.t, [0.0, 0.001, 0.002, 0.003, 0.004], atol=1e-15)
    assert np.all(np.isfinite(r.X_o))
    assert np.all(np.isfinite(r.tau[0][:4])) and np.all(np.isnan(r.tau[0][4]))


def test_every_event_kind_has_a_handler() -> None:
    assert set(EVENT_HANDLERS) == set(EVENT_SPECS)


def test_release_and_attach_events() -> None:
    built = _built(
        "scenario.duration=0.03",
        "events=[{kind = 'release', time = 0.01, robot = 1, detection_delay = 0.005},"
        " {kind = 'attach', time = 0.02, robot = 1}]",
    )
    ctrl = _Wrapped(built.make_controller())
    r = run_scenario(built, ctrl, progress=False)
    assert r.success, r.message
    released = (r.t >= 0.01 - 1e-12) & (r.t < 0.02 - 1e-12)
    # A released grasp transmits nothing and its residual is not reported.
    assert np.all(r.grasp_wrenches[released, 1] == 0.0)
    # Held, and held again after the attach: it transmits (its vertical force is not a fair test
    # here: after a 10 ms safe stop on this fast 0.1 s trajectory the squeeze redistributes it).
    assert np.all(np.linalg.norm(r.grasp_wrenches[~released, 1], axis=1) > 1.0)
    # The residual of row k is the guard's, of x_k before the events at t_k are applied: at the
    # release instant the grasp is still held (a rounding-level residual), after it 0 exactly.
    at_release = np.isclose(r.t, 0.01, rtol=0.0, atol=1e-12)
    assert np.all(np.abs(r.grasp_residual[at_release, 1]) < 1e-12)
    assert np.all(r.grasp_residual[released & ~at_release, 1] == 0.0)
    assert [e["kind"] for e in r.meta["events"]] == ["release", "attach"]
    assert [(k, i) for k, i, _ in ctrl.events] == [("release", 1), ("attach", 1)]
    np.testing.assert_allclose([t for _, _, t in ctrl.events], [0.015, 0.02], atol=1e-12)


def test_payload_change_event_changes_the_true_mass() -> None:
    built = _built(
        "scenario.duration=0.02", "events=[{kind = 'payload_change', time = 0.01, mass = 3.0}]"
    )
    r = run_scenario(built, progress=False)
    assert r.success, r.message
    assert r.meta["events"][0]["kind"] == "payload_change"
    heavy = built.plant.with_payload_inertia(
        RigidBodyInertia(3.0, np.zeros(3), built.payload.inertia.inertia)
    )

    def wrenches(plant: Plant, k: int) -> Any:
        state = plant.initial_state(
            tuple(q[k] for q in r.q), r.X_o[k], tuple(z[k] for z in r.zeta), r.V_o[k], t=r.t[k]
        )
        return plant.forward_dynamics(state, tuple(tau[k] for tau in r.tau)).grasp_wrenches

    # Before the event the 1 kg object's plant produced the records, after it the 3 kg one's.
    np.testing.assert_allclose(r.grasp_wrenches[9], wrenches(built.plant, 9), atol=1e-12)
    np.testing.assert_allclose(r.grasp_wrenches[12], wrenches(heavy, 12), atol=1e-12)
    assert not np.allclose(r.grasp_wrenches[12], wrenches(built.plant, 12), atol=1e-3)


def test_failed_attach_is_a_failed_run() -> None:
    built = _built(
        "scenario.duration=0.2",
        "events=[{kind = 'release', time = 0.0, robot = 0},"
        " {kind = 'attach', time = 0.15, robot = 0, tolerance = 1e-9}]",
    )
    r = run_scenario(built, progress=False)
    assert not r.success and r.meta["failure"]["kind"] == "event"
    assert r.message.startswith("event attach failed at t = 0.15 s"), r.message


def test_batched_internal_wrenches_match_payload_internal_part() -> None:
    from comanip.payload import circular_grasps, internal_part, internal_wrenches

    built = _built()
    payload = built.payload.with_grasps(circular_grasps(3, 0.7, 0.1, 0.3))
    rng = np.random.default_rng(5)
    X = rng.normal(size=(6, 4)) * [1.0, 1.0, 0.2, 2.0]
    f = rng.normal(size=(6, 3, 4))
    f[2, 1, 0] = np.nan  # a failure sample
    got = internal_wrenches(payload, X, f)
    assert np.all(np.isnan(got[2]))
    for j in (0, 1, 3, 4, 5):
        np.testing.assert_allclose(
            got[j].ravel(), internal_part(payload, X[j], f[j].ravel()), atol=1e-13
        )


@pytest.mark.slow
def test_brahmi2013_adaptation_beats_fixed_estimates_and_oracle_is_best() -> None:
    """Acceptance: on the full 12 s reference scenario the adaptive VDC's RMS position error over
    the final 2 s is at least 10x below the fixed-estimate VDC's, and the oracle is best."""
    from comanip.scenario import with_controller

    base = load_scenario("brahmi2013")
    metrics = {}
    for name in ("paper", "fixed", "oracle"):
        sc, dropped = with_controller(base, name)
        assert dropped == []
        r = run_scenario(build(sc), progress=False)
        assert r.success, r.message
        metrics[name] = r.metrics()["error"]["position"]
    assert 10.0 * metrics["paper"]["rms_last_2s"] <= metrics["fixed"]["rms_last_2s"]
    for key in ("rms", "rms_last_2s", "max_abs"):
        assert metrics["oracle"][key] < min(metrics["paper"][key], metrics["fixed"][key]), key


def test_power_flows_are_recorded_on_request() -> None:
    r = run_scenario(
        _built("scenario.duration=0.005", "scenario.record_power_flows=true"), progress=False
    )
    flows = r.extras["power_flows_0"]
    assert flows.shape == (6, 4, 2) and np.all(np.isfinite(flows))  # wheels, 2 joints, grasp
    assert (
        "power_flows_0"
        not in run_scenario(_built("scenario.duration=0.005"), progress=False).extras
    )


def test_run_grid_is_the_plant_clock_and_the_trajectorys_own_evaluation() -> None:
    """The whole run's desired-motion grid (comanip.fused_loop.run_grid, kept per trajectory
    value for every run of a study): its instants are the plant's clock (t0 plus h per plant
    step, added one at a time as the plant does), its values the trajectory's own
    per-instant evaluate bit for bit, a second run on an equal trajectory gets the same arrays,
    and a shorter run a prefix of them."""
    import dataclasses

    from comanip.fused_loop import run_grid

    traj = _built().trajectory
    h, sub, n = 0.5e-3, 2, 400
    grid = run_grid(traj, 0.25, h, sub, n)
    assert grid is not None
    t = 0.25
    clock = []
    for _ in range(n):
        clock.append(t)
        for _ in range(sub):
            t = t + h
    np.testing.assert_array_equal(grid[0][:n], clock)
    for j in range(0, n, 37):
        X, V, A = traj.evaluate(float(grid[0][j]))
        np.testing.assert_array_equal(grid[1][j], X)
        np.testing.assert_array_equal(grid[2][j], V)
        np.testing.assert_array_equal(grid[3][j], A)
    equal = dataclasses.replace(traj)  # another object, the same value
    assert equal is not traj
    again = run_grid(equal, 0.25, h, sub, n // 2)
    assert again is not None and all(a is b for a, b in zip(again, grid, strict=True))
    other = run_grid(traj, 0.0, h, sub, 10)  # another clock: another grid
    assert other is not None and other[0][0] == 0.0 and other[0] is not grid[0]
