"""Faults as scenario keys (docs/faults.md): each fault alone against an independent expectation.

* sensor delay: what a probe controller receives is the plant's recorded state k samples back;
* bias: the object settles at X_d − b, the equilibrium of the control law (s = 0 needs
  V_o,r = λ(X_d − X_meas) = 0);
* grasp force sensor: shifted by exactly k more samples; its noise has the set statistics, is
  reproducible and draws from a stream of its own;
* friction: the plant's energy balance ΔE = ∫P_command + ∫P_friction (RK4 on fine steps), the
  friction torques from the rolling kinematics written out here, viscous linear, Coulomb
  opposing the motion;
* torque delay: the torques reaching the plant are the commands k periods back;
* estimate factor range: θ̂_b(0) = f_b θ_b with f_b in [lo, hi], seeded;
* kinematic mismatch: the controller's descriptions are off by exactly the given amounts, the
  truth's untouched; payload_mass_factor scales the plant's payload only;
* every key's bad value exits 2 naming it; with the faults off (or at their neutral values)
  results are bit-identical.

Closed-loop runs are of the reference scenario, 20 to 60 ms (one of 0.2 s is marked slow).
"""

from __future__ import annotations

import copy
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from comanip.cli import main
from comanip.control import TruthEstimates
from comanip.faults import FAULT_STREAMS, fault_rng, fault_seed
from comanip.results import SimResult
from comanip.scenario import load_scenario
from comanip.scenario.build import BuiltScenario, build
from comanip.scenario.model import parse_scenario, scenario_to_dict
from comanip.scenario.run import run_actuators, run_scenario
from comanip.signals import Command, ControllerDiagnostics, Measurement
from comanip.stages import (
    COULOMB_SMOOTHING,
    ActuatorFaults,
    Actuators,
    MeasurementNoise,
    SensorFaults,
    Sensors,
)

FloatArray = NDArray[np.float64]

BASE = scenario_to_dict(load_scenario("brahmi2013"))


def _raw(duration: float, **sections: dict[str, Any]) -> dict[str, Any]:
    raw = copy.deepcopy(BASE)
    raw["scenario"]["duration"] = duration
    for key, table in sections.items():
        raw[key] = {**raw.get(key, {}), **table}
    return raw


def _built(duration: float, **sections: dict[str, Any]) -> BuiltScenario:
    return build(parse_scenario(_raw(duration, **sections)))


class Probe:
    """A controller that passes everything to the scenario's own and records what it gets and
    what it commands (a test of the stages around it)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.measured: list[Measurement] = []
        self.commands: list[Command] = []

    @property
    def period(self) -> float:
        return float(self.inner.period)

    def reset(self, measurement: Measurement) -> None:
        self.inner.reset(measurement)

    def step(self, t: float, measurement: Measurement) -> Command:
        self.measured.append(measurement)
        command: Command = self.inner.step(t, measurement)
        self.commands.append(command)
        return command

    def diagnostics(self, power_flows: bool = True) -> ControllerDiagnostics:
        diag: ControllerDiagnostics = self.inner.diagnostics(power_flows)
        return diag


def _probe_run(built: BuiltScenario) -> tuple[SimResult, Probe]:
    probe = Probe(built.make_controller())
    result = run_scenario(built, probe, progress=False)
    assert result.success, result.message
    return result, probe


def _arrays(r: SimResult) -> list[FloatArray]:
    return [
        r.X_o,
        r.V_o,
        *r.q,
        *r.zeta,
        *r.tau,
        r.grasp_wrenches,
        r.theta_hat_object,
        *r.theta_hat_bodies,
    ]


def _identical(a: SimResult, b: SimResult) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(_arrays(a), _arrays(b), strict=True))


# --------------------------------------------------------------------------- seeding
def test_fault_streams_are_the_spawned_children_of_the_scenario_seed() -> None:
    children = np.random.SeedSequence(7).spawn(len(FAULT_STREAMS))
    for index, name in enumerate(FAULT_STREAMS):
        a = np.random.default_rng(children[index]).random(4)
        assert np.array_equal(fault_rng(7, name).random(4), a)
    draws = {name: fault_rng(7, name).random(4).tobytes() for name in FAULT_STREAMS}
    assert len(set(draws.values())) == len(FAULT_STREAMS)  # no two faults share a stream
    # ... and none is the measurement noise's default_rng(seed)
    assert np.random.default_rng(7).random(4).tobytes() not in draws.values()
    assert fault_seed(7, "force_noise").spawn_key == (0,)


# --------------------------------------------------------------------------- sensors
def test_measurement_delay_shifts_every_measured_signal_by_exactly_k_samples() -> None:
    k = 3
    r, probe = _probe_run(_built(0.03, sensors={"delay": k}))
    assert len(probe.measured) == len(r.t) == 31  # the last sample is commanded too
    for j, m in enumerate(probe.measured):
        src = max(j - k, 0)  # before k samples exist: the first one
        assert m.t == r.t[j]
        assert np.array_equal(m.X_o, r.X_o[src]) and np.array_equal(m.V_o, r.V_o[src])
        for i in range(2):
            assert np.array_equal(m.q[i], r.q[i][src])
            assert np.array_equal(m.zeta[i], r.zeta[i][src])
    # The shift is visible: the recorded states move between samples.
    assert not np.array_equal(r.zeta[0][10], r.zeta[0][10 - k])


def test_biases_add_to_every_entry_of_their_signal() -> None:
    r, probe = _probe_run(
        _built(0.005, sensors={"bias_q": 1e-3, "bias_zeta": -2e-3, "bias_V_o": 3e-3})
    )
    for j, m in enumerate(probe.measured):
        assert np.array_equal(m.X_o, r.X_o[j])  # no bias given on the pose
        np.testing.assert_allclose(m.V_o - r.V_o[j], 3e-3, rtol=1e-9)
        for i in range(2):
            np.testing.assert_allclose(m.q[i] - r.q[i][j], 1e-3, rtol=1e-9)
            np.testing.assert_allclose(m.zeta[i] - r.zeta[i][j], -2e-3, rtol=1e-9)


def _hold_oracle(duration: float, **sections: dict[str, Any]) -> SimResult:
    # The oracle (exact model, no adaptation) holding the initial pose; Γ = 2000 so that the
    # slow lateral mode (the platforms cannot move sideways) settles within 0.2 s.
    raw = _raw(duration, **sections)
    raw["trajectory"] = {"kind": "hold"}
    raw["controller"] = {"name": "oracle", "Gamma": 2000.0}
    r = run_scenario(build(parse_scenario(raw)), progress=False)
    assert r.success, r.message
    return r


@pytest.mark.slow
def test_object_pose_bias_gives_the_steady_offset_of_the_static_balance() -> None:
    """With exact compensation the equilibrium of the law needs s = 0, hence V_o,r =
    λ (X_d − (X + b)) = 0: the object settles at X_d − b on every axis (yaw too)."""
    b = 1e-4
    r = _hold_oracle(0.2, sensors={"bias_X_o": b})
    expected = r.X_d[-1] - b
    assert float(np.max(np.abs(r.X_o[-1] - expected))) < 1e-3 * b  # measured: 1e-10 m
    assert float(np.max(np.abs(r.X_o[10] - expected))) > 0.05 * b  # it did have to move


def test_a_zero_bias_or_delay_leaves_the_results_bit_identical() -> None:
    plain = run_scenario(_built(0.02), progress=False)
    neutral = run_scenario(
        _built(
            0.02,
            sensors={"bias_X_o": 0.0, "bias_q": 0.0, "delay": 0, "force_noise": 0.0},
            actuators={"delay": 0, "joint_viscous": 0.0},
        ),
        progress=False,
    )
    assert _identical(plain, neutral)
    # A nonzero bias does change them (the comparison can fail).
    biased = run_scenario(_built(0.02, sensors={"bias_X_o": 1e-5}), progress=False)
    assert not _identical(plain, biased)


def test_grasp_force_sensor_delay_shifts_the_wrenches_by_k_more_samples() -> None:
    k = 2
    r, probe = _probe_run(_built(0.02, sensors={"force_delay": k}))
    for j, m in enumerate(probe.measured):
        # Without the fault the reading at step j is the wrench at the start of step j - 1
        # (one plant step late); with it, k control periods earlier still.
        src = j - 1 - k
        if src < 0:
            assert m.grasp_wrenches is None
        else:
            assert np.array_equal(m.grasp_wrenches, r.grasp_wrenches[src])
    assert not np.array_equal(r.grasp_wrenches[5], r.grasp_wrenches[5 - k])


def _feed(sensors: Sensors, n: int) -> list[Measurement]:
    """n control steps of a fixed exact measurement with a wrench reading after each."""
    wrench = np.arange(8.0).reshape(2, 4)
    exact = Measurement(
        0.0, (np.ones(5), np.ones(5)), (np.zeros(4), np.zeros(4)), np.ones(4), np.zeros(4)
    )
    sensors.reset()
    out = []
    for j in range(n):
        out.append(
            sensors.observe(Measurement(j * 1e-3, exact.q, exact.zeta, exact.X_o, exact.V_o))
        )
        sensors.record_wrenches(wrench)
    return out


def test_force_noise_statistics_seeding_and_its_own_stream() -> None:
    std = 0.5
    seed = fault_seed(3, "force_noise")
    wrench = np.arange(8.0).reshape(2, 4)
    a = _feed(Sensors(faults=SensorFaults(force_noise=std, force_seed=seed)), 2001)
    noise = np.array([m.grasp_wrenches - wrench for m in a[1:]])  # the first has no reading
    n = noise.size
    assert a[0].grasp_wrenches is None
    assert abs(float(noise.mean())) < 4.0 * std / np.sqrt(n)
    assert abs(float(noise.std()) / std - 1.0) < 4.0 / np.sqrt(2.0 * n)  # ~1.6 %
    # Reproducible from the seed, another seed gives other draws.
    b = _feed(Sensors(faults=SensorFaults(force_noise=std, force_seed=seed)), 2001)
    pairs = zip(a[1:], b[1:], strict=True)
    same = [np.array_equal(x.grasp_wrenches, y.grasp_wrenches) for x, y in pairs]
    assert len(same) == 2000 and all(same)
    other = _feed(
        Sensors(faults=SensorFaults(force_noise=std, force_seed=fault_seed(4, "force_noise"))), 3
    )
    assert not np.array_equal(other[1].grasp_wrenches, a[1].grasp_wrenches)
    # Its own stream: turning it on leaves the q/ζ noise draws exactly as they were.
    noise_qz = MeasurementNoise(q=1e-3, zeta=1e-2, seed=3)
    off = _feed(Sensors(noise_qz), 50)
    on = _feed(Sensors(noise_qz, SensorFaults(force_noise=std, force_seed=seed)), 50)
    for x, y in zip(off, on, strict=True):
        assert all(np.array_equal(u, v) for u, v in zip(x.q + x.zeta, y.q + y.zeta, strict=True))
    assert not np.array_equal(off[1].grasp_wrenches, on[1].grasp_wrenches)


def test_force_noise_in_a_run_is_seeded_from_the_scenario_seed() -> None:
    def readings(seed: int) -> FloatArray:
        r, probe = _probe_run(_built(0.005, scenario={"seed": seed}, sensors={"force_noise": 0.1}))
        return np.array(
            [m.grasp_wrenches - r.grasp_wrenches[j - 1] for j, m in enumerate(probe.measured) if j]
        )

    a, b, c = readings(5), readings(5), readings(6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.05 < float(a.std()) < 0.2


def test_faults_off_the_sensor_stage_returns_exactly_what_it_did() -> None:
    """No extra draw, no extra float operation: the fault-free stage (the one before faults
    existed, MeasurementNoise alone) and the one given zero faults agree bit for bit."""
    noise = MeasurementNoise(q=1e-3, zeta=1e-2, X_o=1e-3, V_o=1e-2, seed=9)
    a = _feed(Sensors(noise), 20)
    b = _feed(Sensors(noise, SensorFaults()), 20)
    for x, y in zip(a, b, strict=True):
        for u, v in zip((*x.q, *x.zeta, x.X_o, x.V_o), (*y.q, *y.zeta, y.X_o, y.V_o), strict=True):
            assert np.array_equal(u, v)
        assert (x.grasp_wrenches is None) == (y.grasp_wrenches is None)
    assert Sensors(noise, SensorFaults()).faults is None  # the fast path is taken


# --------------------------------------------------------------------------- actuators
def test_torque_delay_gives_the_plant_the_command_of_k_periods_before() -> None:
    k = 2
    r, probe = _probe_run(_built(0.02, actuators={"delay": k}))
    for j in range(len(probe.commands)):
        for i in range(2):
            commanded = r.extras[f"tau_command_{i}"]
            assert np.array_equal(commanded[j], probe.commands[j].tau[i])
            expected = np.zeros(4) if j < k else commanded[j - k]  # no saturation here
            assert np.array_equal(r.tau[i][j], expected)
    assert np.any(r.extras["tau_command_0"][0] != 0.0)


def _wheel_and_joint_rates(zeta: FloatArray, r: float, b: float) -> FloatArray:
    # Rolling without slip: right wheel (at −y of P) at (v + b ω) / r, left at (v − b ω) / r.
    v, w = zeta[0], zeta[1]
    return np.concatenate(([(v + b * w) / r, (v - b * w) / r], zeta[2:]))


def test_viscous_friction_is_linear_in_the_rates_and_coulomb_opposes_motion() -> None:
    wheels = [(0.5, 0.5)]
    visc = Actuators(
        [np.full(4, np.inf)], ActuatorFaults(wheel_viscous=2.0, joint_viscous=3.0), wheels
    )
    coul = Actuators(
        [np.full(4, np.inf)], ActuatorFaults(wheel_coulomb=4.0, joint_coulomb=5.0), wheels
    )
    rng = np.random.default_rng(0)
    for _ in range(20):
        z = rng.normal(size=4)
        rates = _wheel_and_joint_rates(z, 0.5, 0.5)
        (tv,) = visc.friction_torques([z])
        np.testing.assert_allclose(tv, -np.array([2.0, 2.0, 3.0, 3.0]) * rates, rtol=1e-13)
        (tv3,) = visc.friction_torques([3.0 * z])
        np.testing.assert_allclose(tv3, 3.0 * tv, rtol=1e-13)
        (tc,) = coul.friction_torques([z])
        assert np.all(tc * rates <= 0.0)  # it opposes every rate
        fast = np.abs(rates) > 5.0 * COULOMB_SMOOTHING
        np.testing.assert_allclose(
            np.abs(tc[fast]), np.array([4.0, 4.0, 5.0, 5.0])[fast], rtol=1e-3
        )
    (t0,) = coul.friction_torques([np.zeros(4)])
    assert np.array_equal(t0, np.zeros(4))  # smooth through zero: no torque at rest


def test_friction_in_a_run_acts_on_the_true_rates_of_the_recorded_states() -> None:
    c_w, c_j, mu = 0.5, 0.3, 0.2
    r = run_scenario(
        _built(
            0.02,
            actuators={"wheel_viscous": c_w, "joint_viscous": c_j, "joint_coulomb": mu},
            mismatch={"wheel_radius_factor": 1.2},  # friction must use the TRUE radius
        ),
        progress=False,
    )
    assert r.success, r.message
    for i in range(2):
        friction = r.tau[i] - r.extras[f"tau_command_{i}"]
        for j in range(len(r.t) - 1):
            rates = _wheel_and_joint_rates(r.zeta[i][j], 0.5, 0.5)
            expected = -np.array([c_w, c_w, c_j, c_j]) * rates
            expected[2:] -= mu * np.tanh(rates[2:] / COULOMB_SMOOTHING)
            np.testing.assert_allclose(friction[j], expected, rtol=1e-9, atol=1e-15)
            assert float(friction[j] @ rates) <= 0.0  # it only dissipates


def _simpson(values: list[float], h: float) -> float:
    w = np.ones(len(values))
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return h / 3.0 * float(w @ np.array(values))


def test_friction_dissipates_the_energy_the_balance_says() -> None:
    """ΔE = ∫P_command dt + ∫P_friction dt over 0.2 s of random torques held for 2 ms each,
    with friction from the actuator stage (held with them); each power integral by Simpson's
    rule over four RK4 steps of 0.5 ms."""
    built = _built(0.01)
    plant, s = built.plant, built.initial_state
    act = Actuators(
        [r.torque_limits() for r in built.robots],
        ActuatorFaults(wheel_viscous=2.0, wheel_coulomb=1.0, joint_viscous=3.0, joint_coulomb=2.0),
        [(0.5, 0.5), (0.5, 0.5)],
    )
    rng = np.random.default_rng(11)
    E0 = plant.energy(s).total
    work_cmd = loss = 0.0
    h, per = 5e-4, 4
    for _ in range(100):
        tau_cmd = tuple(rng.normal(size=4) * 20.0 for _ in range(2))
        tau = act.apply(Command(tau_cmd), s)
        friction = tuple(t - c for t, c in zip(tau, tau_cmd, strict=True))
        p_cmd, p_fric = [plant.actuator_power(s, tau_cmd)], [plant.actuator_power(s, friction)]
        for _ in range(per):
            s = plant.step(s, tau, h)
            p_cmd.append(plant.actuator_power(s, tau_cmd))
            p_fric.append(plant.actuator_power(s, friction))
        work_cmd += _simpson(p_cmd, h)
        loss += _simpson(p_fric, h)
    dE = plant.energy(s).total - E0
    assert loss < -0.1  # friction took out a tenth of a joule or more (measured: -0.67 J)
    # Measured: 4e-12 of the work (RK4 at 0.5 ms on piecewise-constant torques).
    assert abs(dE - work_cmd - loss) < 1e-9 * (abs(work_cmd) + abs(loss))
    # Without the friction term the balance is far off: the check can fail.
    assert abs(dE - work_cmd) > 0.05 * abs(loss)


def test_faults_off_the_actuator_stage_returns_exactly_what_it_did() -> None:
    limits = [[2.0, np.inf, 1.0, np.inf]]
    plain = Actuators(limits)
    zero = Actuators(limits, ActuatorFaults(), [(0.5, 0.5)])
    assert zero.faults is None
    cmd = Command((np.array([3.0, -4.0, -0.5, 7.0]),))
    a, b = plain.apply(cmd), zero.apply(cmd, None)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[0], [2.0, -4.0, -0.5, 7.0])


def test_run_actuators_uses_the_true_wheel_geometry() -> None:
    built = _built(0.01, actuators={"wheel_viscous": 1.0}, mismatch={"wheel_radius_factor": 2.0})
    assert run_actuators(built).wheels == ((0.5, 0.5), (0.5, 0.5))
    assert built.model_robots[0].platform.wheel_radius == 1.0


# --------------------------------------------------------------------------- estimates
def _factors(built: BuiltScenario) -> list[float]:
    """θ̂_b(0) / θ_b per body, checked to be one number over the body's nonzero entries."""
    truth = TruthEstimates.from_models(built.robots, built.payload)
    obj, bodies = built.estimates
    pairs = [(obj.theta0, truth.theta_object)]
    for robot_est, th in zip(bodies, truth.theta_bodies, strict=True):
        pairs += [(e.theta0, th[b]) for b, e in enumerate(robot_est)]
    out = []
    for est, true in pairs:
        nz = np.abs(true) > 0.0
        ratio = est[nz] / true[nz]
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-14)
        assert np.all(est[~nz] == 0.0)
        out.append(float(ratio[0]))
    return out


def test_estimate_factor_range_draws_one_seeded_factor_per_body() -> None:
    lo, hi = 0.3, 0.8
    a = _factors(_built(0.01, estimates={"initial_factor_range": [lo, hi]}))
    assert len(a) == 1 + 3 + 3  # the object and (platform, link 1, link 2) of each robot
    assert all(lo <= f <= hi for f in a) and len(set(a)) == len(a)
    assert a == _factors(_built(0.01, estimates={"initial_factor_range": [lo, hi]}))
    other = _factors(
        _built(0.01, scenario={"seed": 1}, estimates={"initial_factor_range": [lo, hi]})
    )
    assert other != a
    # The bounds do not move; without a range every factor is initial_factor.
    plain = _built(0.01)
    assert _factors(plain) == [0.5] * 7
    ranged = _built(0.01, estimates={"initial_factor_range": [lo, hi]})
    assert np.array_equal(ranged.estimates[0].bounds.lower, plain.estimates[0].bounds.lower)
    # The run starts from them.
    r = run_scenario(ranged, progress=False)
    np.testing.assert_array_equal(r.theta_hat_object[0], ranged.estimates[0].theta0)


def test_an_empty_factor_range_is_none() -> None:
    a = _built(0.01, estimates={"initial_factor_range": []})
    assert a.scenario.estimates.initial_factor_range is None
    assert _factors(a) == [0.5] * 7


# --------------------------------------------------------------------------- mismatch
def test_kinematic_mismatch_changes_the_controller_model_by_exactly_the_amounts() -> None:
    off, fl, fw = 3e-3, 1.02, 0.97
    built = _built(
        0.01,
        mismatch={"grasp_offset": off, "link_length_factor": fl, "wheel_radius_factor": fw},
    )
    plain = _built(0.01)
    # The truth is untouched.
    for a, b in zip(built.robots, plain.robots, strict=True):
        assert a.platform.wheel_radius == b.platform.wheel_radius
        assert np.array_equal(a.arm.tip.p, b.arm.tip.p)
        assert all(
            np.array_equal(ja.origin.p, jb.origin.p)
            for ja, jb in zip(a.arm.joints, b.arm.joints, strict=True)
        )
    for ga, gb in zip(built.payload.grasps, plain.payload.grasps, strict=True):
        assert np.array_equal(ga.position, gb.position)
    for true, model in zip(built.payload.grasps, built.model_payload.grasps, strict=True):
        assert abs(float(np.linalg.norm(model.position - true.position)) - off) < 1e-15
        assert np.array_equal(model.rotation, true.rotation)
    directions = [
        g.position - t.position
        for g, t in zip(built.model_payload.grasps, built.payload.grasps, strict=True)
    ]
    assert not np.allclose(directions[0], directions[1])  # one direction per grasp
    for true, model in zip(built.robots, built.model_robots, strict=True):
        assert model.platform.wheel_radius == fw * true.platform.wheel_radius
        assert model.platform.half_track == true.platform.half_track
        assert np.array_equal(model.arm.tip.p, fl * true.arm.tip.p)
        for jm, jt in zip(model.arm.joints, true.arm.joints, strict=True):
            assert np.array_equal(jm.origin.p, fl * jt.origin.p)
            assert np.array_equal(jm.origin.R, jt.origin.R)
        assert np.array_equal(model.mount.p, true.mount.p)
    ctrl = built.make_controller()
    assert ctrl.robots == built.model_robots and ctrl.payload == built.model_payload
    # The controller runs on it (its start check allows the mismatch's own gap).
    r = run_scenario(built, progress=False)
    assert r.success, r.message
    seeded = _built(0.01, mismatch={"grasp_offset": off, "seed": 99})
    assert not np.array_equal(
        seeded.model_payload.grasps[0].position, built.model_payload.grasps[0].position
    )


def test_neutral_mismatch_is_bit_identical_to_none() -> None:
    plain = _built(0.02)
    neutral = _built(
        0.02,
        mismatch={
            "grasp_offset": 0.0,
            "link_length_factor": 1.0,
            "wheel_radius_factor": 1.0,
            "payload_mass_factor": 1.0,
        },
    )
    assert neutral.controller_robots is None and neutral.controller_payload is None
    assert _identical(run_scenario(plain, progress=False), run_scenario(neutral, progress=False))
    # A real mismatch changes the run.
    moved = _built(0.02, mismatch={"link_length_factor": 1.001})
    assert not _identical(run_scenario(plain, progress=False), run_scenario(moved, progress=False))


def test_payload_mass_factor_scales_the_true_payload_only() -> None:
    f = 1.5
    built = _built(0.01, mismatch={"payload_mass_factor": f})
    plain = _built(0.01)
    nominal = plain.payload.inertia
    plant = built.plant.payload_inertia
    assert plant.mass == f * nominal.mass
    np.testing.assert_array_equal(plant.inertia, f * nominal.inertia)
    assert built.model_payload.inertia.mass == nominal.mass
    # The object's estimate and bounds are those of the nominal payload, not of the truth.
    a, b = built.estimates[0], plain.estimates[0]
    assert np.array_equal(a.theta0, b.theta0)
    assert np.array_equal(a.bounds.lower, b.bounds.lower)
    assert np.array_equal(a.bounds.upper, b.bounds.upper)
    assert built.make_controller().payload.inertia.mass == nominal.mass
    r = run_scenario(built, progress=False)
    np.testing.assert_allclose(r.extras["theta_true_object"], f * nominal.theta(), rtol=1e-15)


# --------------------------------------------------------------------------- input
BAD_VALUES: list[tuple[str, str, Any]] = [
    ("sensors", "delay", -1),
    ("sensors", "delay", 1.5),
    ("sensors", "bias_q", "0.1"),
    ("sensors", "bias_zeta", 1e9),
    ("sensors", "bias_X_o", float("nan")),
    ("sensors", "bias_V_o", 1e3),
    ("sensors", "force_delay", True),
    ("sensors", "force_noise", -0.1),
    ("actuators", "delay", -2),
    ("actuators", "wheel_viscous", -1.0),
    ("actuators", "wheel_coulomb", float("inf")),
    ("actuators", "joint_viscous", "a"),
    ("actuators", "joint_coulomb", -3.0),
    ("estimates", "initial_factor_range", [0.05, 0.5]),
    ("estimates", "initial_factor_range", [0.6, 0.4]),
    ("estimates", "initial_factor_range", [0.5]),
    ("estimates", "initial_factor_range", [0.2, 0.5, 0.7]),
    ("mismatch", "grasp_offset", -1e-3),
    ("mismatch", "link_length_factor", 0.0),
    ("mismatch", "wheel_radius_factor", -1.0),
    ("mismatch", "payload_mass_factor", 0.0),
    ("mismatch", "seed", -1),
]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float) and np.isnan(value):
        return "nan"
    if isinstance(value, float) and np.isinf(value):
        return "inf"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


GOOD = Path(__file__).parent / "data" / "good_minimal.toml"


@pytest.mark.parametrize(("section", "key", "value"), BAD_VALUES)
def test_a_bad_fault_value_exits_2_naming_the_key(
    tmp_path: Path, section: str, key: str, value: Any
) -> None:
    text = GOOD.read_text(encoding="utf-8")
    path = tmp_path / "bad.toml"
    path.write_text(f"{text}\n[{section}]\n{key} = {_toml_value(value)}\n", encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    code = main(["validate", str(path)], stdout=out, stderr=err)
    lines = err.getvalue().strip().splitlines()
    assert code == 2 and len(lines) == 1, err.getvalue()
    assert lines[0].startswith("comanip: error:") and f"{section}.{key}" in lines[0], lines[0]


def test_an_unknown_fault_key_is_refused_naming_it(tmp_path: Path) -> None:
    text = GOOD.read_text(encoding="utf-8")
    path = tmp_path / "bad.toml"
    path.write_text(f"{text}\n[actuators]\nbacklash = 0.1\n", encoding="utf-8")
    err = io.StringIO()
    assert main(["validate", str(path)], stdout=io.StringIO(), stderr=err) == 2
    assert "actuators.backlash" in err.getvalue()


def test_fault_sections_at_their_defaults_leave_the_resolved_scenario_as_it_was() -> None:
    raw = _raw(0.01, sensors={"delay": 0}, actuators={}, mismatch={"grasp_offset": 0.0})
    d = scenario_to_dict(parse_scenario(raw))
    assert not {"sensors", "actuators", "mismatch"} & set(d)
    assert "initial_factor_range" not in d["estimates"]
    faulty = scenario_to_dict(parse_scenario(_raw(0.01, sensors={"delay": 2})))
    assert faulty["sensors"]["delay"] == 2
    assert parse_scenario(faulty) == parse_scenario(_raw(0.01, sensors={"delay": 2}))


def test_actuator_faults_and_the_true_payload_reach_the_mujoco_plant() -> None:
    """The stages sit outside the plant, so the second engine gets them unchanged: the torque
    delay and friction from the recorded rates; the MuJoCo plant is built on the true
    (scaled) payload of the built scenario."""
    pytest.importorskip("mujoco")
    from comanip.mujoco_plant import MujocoPlant

    c_w, c_j, f = 0.5, 0.3, 1.2
    built = _built(
        0.02,
        plant={"engine": "mujoco"},
        actuators={"delay": 1, "wheel_viscous": c_w, "joint_viscous": c_j},
        mismatch={"payload_mass_factor": f},
    )
    r = run_scenario(built, progress=False)
    assert r.success, r.message
    assert MujocoPlant(built.robots, built.payload).payload_inertia.mass == f * 1.0
    for i in range(2):
        commanded = r.extras[f"tau_command_{i}"]
        delayed = np.vstack([np.zeros(4), commanded[:-1]])
        rates = np.array([_wheel_and_joint_rates(z, 0.5, 0.5) for z in r.zeta[i]])
        expected = delayed - np.array([c_w, c_w, c_j, c_j]) * rates
        np.testing.assert_allclose(r.tau[i], expected, rtol=1e-12, atol=1e-15)
