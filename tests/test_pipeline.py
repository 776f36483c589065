"""The run loop with a fake plant and a fake controller: it knows them only by their Protocols.

The fake plant is a unit point mass on a line per "robot" (q = (x, 0, 0), ζ = (v, 0)) and an
object that follows robot 0; its exact solution under a constant force is known, so the loop's
zero-order hold, sub-stepping, recording and stopping can be checked against arithmetic.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from comanip.errors import ConfigError, SingularityError
from comanip.interfaces import Controller, ReconfigurableController
from comanip.rigid_body import RigidBodyInertia
from comanip.signals import Command, ControllerDiagnostics, Measurement
from comanip.sim import Release, RunSettings, StopRequest, simulate
from comanip.stages import Actuators, MeasurementNoise, Sensors
from comanip.status import RunStatus

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class _State:
    t: float
    q: tuple[FloatArray, ...]
    zeta: tuple[FloatArray, ...]
    X_o: FloatArray
    V_o: FloatArray
    attached: tuple[bool, ...]


class _LinePlant:
    """N unit masses on a line, u = τ[0] + τ[1] (the two "wheels"); the object rides on robot 0.

    ``fail`` = ("singular" | "nan", at_time) makes it misbehave from that time on.
    """

    def __init__(self, n: int = 2, fail: tuple[str, float] | None = None) -> None:
        self.n_robots = n
        self.fail = fail
        self.steps = 0
        self._inertia = RigidBodyInertia(1.0, np.zeros(3), np.eye(3))

    def initial(self) -> _State:
        z = np.zeros(3)
        return _State(
            0.0,
            tuple(z.copy() for _ in range(self.n_robots)),
            tuple(np.zeros(2) for _ in range(self.n_robots)),
            np.zeros(4),
            np.zeros(4),
            (True,) * self.n_robots,
        )

    def measure(self, state: _State) -> Measurement:
        return Measurement(state.t, state.q, state.zeta, state.X_o, state.V_o)

    def grasp_wrenches(self, state: _State, tau: Sequence[FloatArray]) -> FloatArray:
        return np.array([[float(t[0] + t[1]), 0.0, 0.0, 0.0] for t in tau])

    def step_with_wrenches(
        self, state: _State, tau: Sequence[FloatArray], dt: float, method: str
    ) -> tuple[_State, FloatArray]:
        self.steps += 1
        failing = self.fail is not None and state.t >= self.fail[1] - 1e-12
        if failing and self.fail is not None and self.fail[0] == "singular":
            raise SingularityError("fake KKT singular", time=state.t)
        q, z = [], []
        for qi, zi, ti in zip(state.q, state.zeta, tau, strict=True):
            u = float(ti[0] + ti[1])
            x, v = float(qi[0]), float(zi[0])
            q.append(np.array([x + v * dt + 0.5 * u * dt * dt, 0.0, 0.0]))
            z.append(np.array([v + u * dt, 0.0]))
        X = np.array([q[0][0], 0.0, 0.0, 0.0])
        V = np.array([z[0][0], 0.0, 0.0, 0.0])
        if self.fail is not None and self.fail[0] == "nan" and state.t >= self.fail[1] - 1e-12:
            V = V * np.nan
        new = _State(state.t + dt, tuple(q), tuple(z), X, V, state.attached)
        return new, self.grasp_wrenches(state, tau)

    def grasp_residual(self, state: _State) -> FloatArray:
        return np.zeros((self.n_robots, 4))

    def release(self, state: _State, i: int) -> _State:
        att = list(state.attached)
        att[i] = False
        return dataclasses.replace(state, attached=tuple(att))

    def attach(self, state: _State, i: int, tolerance: float) -> _State:
        raise ConfigError("the fake plant cannot attach")

    @property
    def payload_inertia(self) -> RigidBodyInertia:
        return self._inertia

    def with_payload_inertia(self, inertia: RigidBodyInertia) -> _LinePlant:
        other = _LinePlant(self.n_robots, self.fail)
        other._inertia = inertia
        return other


class _ConstantForce:
    """Commands u = 2·force on every robot (τ = (force, force)); remembers what it measured."""

    def __init__(self, force: float = 1.0, fail_at: float | None = None) -> None:
        self.force = force
        self.fail_at = fail_at
        self.measured: list[Measurement] = []
        self.resets = 0

    @property
    def period(self) -> float:
        return 0.01

    def reset(self, measurement: Measurement) -> None:
        self.resets += 1
        self.measured.append(measurement)

    def step(self, t: float, measurement: Measurement) -> Command:
        if self.fail_at is not None and t >= self.fail_at - 1e-12:
            raise SingularityError("fake task Jacobian singular", time=t)
        self.measured.append(measurement)
        n = len(measurement.q)
        return Command(tuple(np.array([self.force, self.force]) for _ in range(n)))

    def diagnostics(self, power_flows: bool = True) -> ControllerDiagnostics:
        n = len(self.measured[-1].q)
        return ControllerDiagnostics(
            theta_hat_object=np.arange(13.0),
            theta_hat_bodies=tuple(np.ones((1, 13)) for _ in range(n)),
            V_o_r=np.zeros(4),
            f_d=np.zeros((n, 4)),
            s=np.zeros((n, 4)),
            power_flows=tuple(np.zeros(0) for _ in range(n)),
        )


class _Hold:
    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        return np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(4), np.zeros(4)


def _settings(**kw: Any) -> RunSettings:
    base: dict[str, Any] = {"n_steps": 10, "control_period": 0.01, "substeps": 2}
    return RunSettings(**(base | kw))


def test_ten_steps_with_a_fake_plant_and_a_fake_controller() -> None:
    plant, ctrl = _LinePlant(), _ConstantForce(force=1.5)
    assert isinstance(ctrl, Controller) and not isinstance(ctrl, ReconfigurableController)
    r = simulate(plant, ctrl, _Hold(), _settings(), plant.initial(), controller_name="fake")
    assert r.success and r.meta["outcome"]["status"] == "completed"
    assert r.meta["failure"] is None
    np.testing.assert_allclose(r.t, 0.01 * np.arange(11), atol=1e-15)
    assert plant.steps == 20  # 10 control steps of 2 plant steps each
    # Constant u = 3 from rest: x = u t² / 2 exactly (the fake integrator is exact for it).
    np.testing.assert_allclose(r.q[0][:, 0], 1.5 * r.t**2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r.X_o[:, 0], 1.5 * r.t**2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r.error[:, 0], 1.0 - 1.5 * r.t**2, rtol=1e-12)
    assert r.tau[1].shape == (11, 2) and np.all(r.tau[1] == 1.5)
    assert r.theta_hat_bodies[0].shape == (11, 1, 13)
    np.testing.assert_array_equal(r.theta_hat_object[-1], np.arange(13.0))
    assert r.controller == "fake" and r.robot_names == ("robot1", "robot2")
    # The grasp sensor is one plant step late: none at reset and at step 0, then u per robot.
    assert ctrl.measured[0].grasp_wrenches is None and ctrl.measured[1].grasp_wrenches is None
    np.testing.assert_array_equal(ctrl.measured[2].grasp_wrenches[:, 0], [3.0, 3.0])
    assert np.all(np.isnan(r.internal_wrenches))  # no payload description given


def test_actuators_saturate_once_and_the_unsaturated_command_is_kept() -> None:
    plant, ctrl = _LinePlant(), _ConstantForce(force=5.0)
    act = Actuators([[2.0, np.inf], [np.inf, np.inf]])
    r = simulate(plant, ctrl, _Hold(), _settings(), plant.initial(), actuators=act)
    np.testing.assert_array_equal(r.tau[0][0], [2.0, 5.0])
    np.testing.assert_array_equal(r.extras["tau_command_0"][0], [5.0, 5.0])
    np.testing.assert_allclose(r.q[0][:, 0], 3.5 * r.t**2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r.q[1][:, 0], 5.0 * r.t**2, rtol=1e-12, atol=1e-15)


def test_sensor_noise_is_seeded_and_reproducible() -> None:
    def run(seed: int) -> list[Measurement]:
        plant, ctrl = _LinePlant(), _ConstantForce()
        sensors = Sensors(MeasurementNoise(q=1e-3, seed=seed))
        simulate(plant, ctrl, _Hold(), _settings(n_steps=3), plant.initial(), sensors=sensors)
        return ctrl.measured

    a, b, c = run(1), run(1), run(2)
    qa = np.array([m.q[0] for m in a])
    assert np.array_equal(qa, np.array([m.q[0] for m in b]))
    assert not np.array_equal(qa, np.array([m.q[0] for m in c]))
    assert 1e-5 < float(np.std(qa[:, 1])) < 1e-2  # noise on an exactly-zero coordinate


@pytest.mark.parametrize(
    ("plant_fail", "ctrl_fail", "status", "quantity", "t_end"),
    [
        (("singular", 0.05), None, RunStatus.PLANT_SINGULAR, "kkt", 0.05),
        (None, 0.05, RunStatus.CONTROLLER_SINGULAR, "controller", 0.05),
        # NaN after the first plant step of step 5: the sub-steps stop, the guard reports it.
        (("nan", 0.05), None, RunStatus.DIVERGED, "V_o", 0.055),
    ],
)
def test_every_failure_has_its_status_and_keeps_the_prefix(
    plant_fail: tuple[str, float] | None,
    ctrl_fail: float | None,
    status: RunStatus,
    quantity: str,
    t_end: float,
) -> None:
    plant, ctrl = _LinePlant(fail=plant_fail), _ConstantForce(fail_at=ctrl_fail)
    r = simulate(plant, ctrl, _Hold(), _settings(), plant.initial())
    assert not r.success
    out = r.meta["outcome"]
    assert out["status"] == status.value and out["quantity"] == quantity, out
    assert out["time"] == pytest.approx(t_end) and r.t[-1] == pytest.approx(t_end)
    assert f"t = {t_end:g} s" in r.message
    assert np.all(np.isfinite(r.q[0][:-1]))


def test_a_stop_request_ends_the_run_at_a_control_step_and_keeps_the_state() -> None:
    class StopAt(_ConstantForce):
        def __init__(self, stop: StopRequest) -> None:
            super().__init__()
            self.stop = stop

        def step(self, t: float, measurement: Measurement) -> Command:
            if t >= 0.04 - 1e-12:
                self.stop.request(signal.SIGTERM)  # as the CLI's handler would
            return super().step(t, measurement)

    stop = StopRequest()
    plant = _LinePlant()
    r = simulate(plant, StopAt(stop), _Hold(), _settings(), plant.initial(), stop=stop)
    assert r.meta["outcome"]["status"] == "interrupted"
    assert r.meta["outcome"]["signal"] == "SIGTERM"
    assert r.t[-1] == pytest.approx(0.05) and r.meta["outcome"]["time"] == pytest.approx(0.05)
    assert "interrupted by SIGTERM at t = 0.05 s (step 5)" in r.message
    assert np.all(np.isnan(r.tau[0][-1])) and np.all(np.isfinite(r.tau[0][:-1]))
    json.dumps(r.meta["outcome"])  # plain values


def test_a_release_needs_a_supervisor_and_reaches_a_reconfigurable_controller() -> None:
    plant = _LinePlant()
    with pytest.raises(ConfigError, match="supervisor"):
        simulate(
            plant,
            _ConstantForce(),
            _Hold(),
            _settings(),
            plant.initial(),
            events=[Release(time=0.02, robot=1)],
        )

    class Told(_ConstantForce):
        def __init__(self) -> None:
            super().__init__()
            self.told: list[tuple[str, int, float]] = []

        def set_grasp_active(self, i: int, active: bool) -> None: ...

        def set_robot_commanded(self, i: int, commanded: bool) -> None: ...

        def on_event(self, kind: str, robot: int, t: float) -> None:
            self.told.append((kind, robot, t))

    class Brake:
        def __init__(self) -> None:
            self.released: list[int] = []

        def reset(self) -> None:
            self.released.clear()

        def on_release(self, robot: int, t: float) -> None:
            self.released.append(robot)

        def on_detected(self, kind: str, robot: int, t: float) -> None: ...

        def command(self, controller: Any, measurement: Measurement, command: Command) -> Command:
            tau = list(command.tau)
            for i in self.released:
                tau[i] = np.zeros(2)
            return Command(tuple(tau))

    ctrl = Told()
    assert isinstance(ctrl, ReconfigurableController)
    r = simulate(
        plant,
        ctrl,
        _Hold(),
        _settings(),
        plant.initial(),
        supervisor=Brake(),
        events=[Release(time=0.02, robot=1, detection_delay=0.03)],
    )
    assert r.success, r.message
    assert ctrl.told == [("release", 1, pytest.approx(0.05))]
    assert np.all(r.tau[1][r.t >= 0.02 - 1e-12] == 0.0) and np.all(r.tau[1][:2] == 1.0)
    np.testing.assert_array_equal(r.extras["attached"][:, 1], (r.t < 0.02 - 1e-12).astype(float))
    assert [e["kind"] for e in r.meta["events"]] == ["release"]


def test_the_runner_knows_no_plant_or_controller_class() -> None:
    code = (
        "import sys, comanip.sim; "
        "bad = [m for m in sys.modules if m.startswith(('comanip.plant', 'comanip.control', "
        "'comanip.scenario', 'pinocchio', 'matplotlib', 'tqdm'))]; print(bad)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]", out


def test_run_settings_refuse_impossible_values() -> None:
    with pytest.raises(ConfigError, match=r"RunSettings\.n_steps"):
        RunSettings(n_steps=10**9, control_period=1e-3)
    with pytest.raises(ConfigError, match=r"RunSettings\.control_period"):
        RunSettings(n_steps=1, control_period=0.0)


def test_recorder_grows_in_chunks_and_leaves_nan_in_unfilled_entries() -> None:
    from comanip.recorder import Recorder

    rec = Recorder(chunk_rows=4)
    for row in range(10):
        rec.put(row, "x", [row, -row])
        if row >= 6:
            rec.put(row, "late", row)  # a series first seen at row 6
        rec.close_row(row)
    assert rec.nbytes == 3 * 4 * 2 * 8 + 3 * 4 * 8  # three chunks of x and of late (NaN-led)
    x = rec.get("x", (2,))
    np.testing.assert_array_equal(x[:, 0], np.arange(10.0))
    late = rec.pop("late", ())
    assert np.all(np.isnan(late[:6])) and np.array_equal(late[6:], [6.0, 7.0, 8.0, 9.0])
    assert "late" not in rec and rec.get("late", ()).shape == (10,)
    rec.put(10, "x", [1.0, 1.0])  # written but its row not closed: not part of the record
    assert rec.get("x", (2,)).shape == (10, 2)


def test_every_built_in_controller_satisfies_the_reconfigurable_protocol() -> None:
    from comanip.scenario import build, controller_names, load_scenario, with_controller

    built = build(load_scenario("brahmi2013", ["scenario.duration=0.01"]))
    for name in controller_names():
        sc, _ = with_controller(built.scenario, name)
        ctrl = build(sc).make_controller()
        assert isinstance(ctrl, ReconfigurableController), name


def test_metrics_carry_the_status_and_it_survives_save_and_load(tmp_path: Any) -> None:
    from comanip.results import load_result, save_result

    plant, ctrl = _LinePlant(fail=("singular", 0.05)), _ConstantForce()
    r = simulate(plant, ctrl, _Hold(), _settings(), plant.initial())
    assert r.status == "plant_singular" and r.metrics()["status"] == "plant_singular"
    save_result(r, tmp_path / "r")
    back = load_result(tmp_path / "r")
    assert back.status == "plant_singular"
    assert json.loads((tmp_path / "r" / "metrics.json").read_text())["status"] == "plant_singular"
