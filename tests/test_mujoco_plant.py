"""Tests of the MuJoCo plant against the Pinocchio plant (the reference) and against physics:
measurement conventions, the closed chain under gravity, grasp wrenches, events, immutability,
and the closed loop on brahmi2013 (issue 14, acceptance item 1)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("mujoco")

from comanip.errors import ConfigError, DimensionError
from comanip.mujoco_plant import (
    _LIGHT_MASS,
    ACCURATE,
    MujocoPlant,
    MujocoSettings,
    mjcf,
)
from comanip.mujoco_run import run_on_mujoco
from comanip.payload import internal_wrenches
from comanip.results import compute_metrics
from comanip.rigid_body import RigidBodyInertia
from comanip.scenario import build, load_scenario
from comanip.scenario.run import run_scenario


def built_reference(*overrides: str):
    return build(load_scenario("brahmi2013", list(overrides)))


@pytest.fixture(scope="module")
def reference():
    built = built_reference()
    return built, MujocoPlant(built.robots, built.payload)


def zero_tau(built):
    return [np.zeros(r.n_dof) for r in built.robots]


def max_measurement_difference(a, b):
    parts_a = (*a.q, *a.zeta, a.X_o, a.V_o)
    parts_b = (*b.q, *b.zeta, b.X_o, b.V_o)
    return max(float(np.max(np.abs(x - y))) for x, y in zip(parts_a, parts_b, strict=True))


def test_measure_equals_pinocchio_at_rest(reference):
    built, plant = reference
    state = plant.from_state(built.initial_state)
    assert (
        max_measurement_difference(built.plant.measure(built.initial_state), plant.measure(state))
        <= 1e-9
    )


def test_measure_equals_pinocchio_in_motion():
    """A moving start (object velocity with yaw rate, robots on consistent ζ): positions,
    forward speed, yaw rate and joint rates read back the same; the wheels roll without slip."""
    built = built_reference("payload.initial_velocity=[0.1, -0.2, 0.05, 0.3]")
    plant = MujocoPlant(built.robots, built.payload)
    state = plant.from_state(built.initial_state)
    pin = built.plant.measure(built.initial_state)
    assert np.abs(pin.zeta[0][:2]).min() > 1e-2  # the platforms do move and turn
    assert max_measurement_difference(pin, plant.measure(state)) <= 1e-9
    assert np.max(np.abs(plant.wheel_slip(state))) <= 1e-12
    assert np.max(np.abs(plant.lateral_velocities(state))) <= 1e-12


def test_wheel_order_and_sign(reference):
    """A positive right-wheel torque alone drives the platform forward and turns it left
    (ω > 0), as τ = (τ_R, τ_L, ...) of the Pinocchio plant: both plants agree on the sign."""
    built, plant = reference
    state = plant.from_state(built.initial_state)
    tau = zero_tau(built)
    tau[0] = np.array([1.0, 0.0, 0.0, 0.0])
    a = built.plant.forward_dynamics(built.initial_state, tau).dzeta[0]
    after = plant.step(state, tau, 1e-3)
    before = plant.step(state, zero_tau(built), 1e-3)
    dz = (after.zeta[0] - before.zeta[0]) / 1e-3
    assert a[0] > 0 and a[1] > 0
    assert dz[0] > 0 and dz[1] > 0
    np.testing.assert_allclose(dz[:2], a[:2], rtol=2e-2)


def hold_torques(built, extra_mass=0.0):
    """Torques that hold the assembled start at rest with each robot carrying half the object's
    weight (plus ``extra_mass``): ``u_i = b_r,i + J_iᵀ f_i`` from the Pinocchio plant's inverse
    dynamics."""
    plant, state = built.plant, built.initial_state
    weight = (built.payload.inertia.mass + extra_mass) * plant.gravity
    f = np.array([0.0, 0.0, weight / plant.n_robots, 0.0])
    return [
        plant.actuator_torques(
            i, plant.inverse_dynamics(i, state.q[i], state.zeta[i], np.zeros(len(state.zeta[i])), f)
        )
        for i in range(plant.n_robots)
    ]


def test_hold_torques_hold_both_plants_with_equal_wrenches(reference):
    """Under the static hold torques both plants carry the object with equal shares and stay
    at rest; the welds' soft forces differ from the KKT multipliers by about (1 − d) = 1e-4 of
    the load."""
    built, plant = reference
    tau = hold_torques(built)
    acc = built.plant.forward_dynamics(built.initial_state, tau)
    weight = built.payload.inertia.mass * built.plant.gravity
    expected = np.array([[0.0, 0.0, weight / 2, 0.0]] * 2)
    np.testing.assert_allclose(acc.grasp_wrenches, expected, atol=1e-9)
    state = plant.from_state(built.initial_state)
    f = plant.grasp_wrenches(state, tau)
    # The net wrench on the object is the KKT one; the squeeze between the grips (internal
    # force, the null space of W) is set in MuJoCo by the compliance of the wheel contacts
    # and welds, and comes out well under 1 % of the weight.
    net = f.sum(axis=0)
    np.testing.assert_allclose(net, expected.sum(axis=0), atol=1e-3 * weight)
    internal = internal_wrenches(built.payload, state.X_o[None], f[None])[0]
    assert np.max(np.abs(internal)) <= 5e-3 * weight
    # The MuJoCo object also carries its wrist bodies (2 per grasp): hold those too, or they
    # pull it down at about 1e-5 m/s².
    tau = hold_torques(built, extra_mass=2 * built.payload.n_grasps * _LIGHT_MASS)
    moved = state
    for _ in range(100):
        moved = plant.step(moved, tau, 1e-3)
    assert np.max(np.abs(moved.X_o - state.X_o)) <= 1e-8
    assert max(np.max(np.abs(a - b)) for a, b in zip(moved.q, state.q, strict=True)) <= 1e-8


def test_zero_torque_holds_closed_chain_like_pinocchio(reference):
    """Zero torque under gravity for 50 ms: the arms start to fall, both plants keep their grasps
    closed and the object moves the same (before any wheel unloads: the MuJoCo platform can
    tip, the Pinocchio one cannot); the soft constraints only take energy out."""
    built, plant = reference
    tau = zero_tau(built)
    s_pin = built.initial_state
    s_mj = plant.from_state(s_pin)
    energy0 = plant.energy(s_mj)
    for _ in range(50):
        s_pin = built.plant.step(s_pin, tau, 1e-3)
        s_mj = plant.step(s_mj, tau, 1e-3)
    fall = abs(float(s_pin.X_o[2] - built.initial_state.X_o[2]))
    assert fall > 1e-3  # it does fall
    assert np.max(np.abs(s_mj.X_o - s_pin.X_o)) <= 1e-6
    assert np.max(np.abs(built.plant.grasp_residual(s_pin))) <= 1e-10
    res = plant.grasp_residual(s_mj)
    assert np.max(np.abs(res[:, :3])) <= 1e-8
    assert np.max(np.abs(res[:, 3])) <= 1e-7
    energy1 = plant.energy(s_mj)
    assert energy1 <= energy0 + 1e-9
    assert energy0 - energy1 <= 1e-5


def test_step_is_a_function_of_the_state(reference):
    built, plant = reference
    state = plant.from_state(built.initial_state)
    tau = [np.array([0.3, -0.2, 1.0, 4.0])] * 2
    a = plant.step(state, tau, 1e-3)
    plant.step(a, tau, 1e-3)  # disturb the scratch data
    b = plant.step(state, tau, 1e-3)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.qvel, b.qvel)
    with pytest.raises(ValueError):
        a.qpos[0] = 1.0
    assert a.t == pytest.approx(1e-3)


def test_release_and_attach(reference):
    built, plant = reference
    state = plant.from_state(built.initial_state)
    released = plant.release(state, 1)
    assert released.attached == (True, False)
    assert np.all(plant.grasp_residual(released)[1] == 0.0)
    assert np.all(plant.grasp_wrenches(released, zero_tau(built))[1] == 0.0)
    again = plant.attach(released, 1, tolerance=1e-3)
    assert again.attached == (True, True)
    moved = plant.step(released, zero_tau(built), 1e-3)
    for _ in range(30):
        moved = plant.step(moved, zero_tau(built), 1e-3)
    with pytest.raises(ConfigError, match="robot2"):
        plant.attach(moved, 1, tolerance=1e-6)


def test_with_payload_inertia_agrees_with_pinocchio(reference):
    """A three times heavier object in both plants, under the hold torques of the light one:
    the robots' grasps carry the same net load in both (the object starts to fall)."""
    built, plant = reference
    old = plant.payload_inertia
    new = RigidBodyInertia(3.0 * old.mass, old.com, old.inertia)
    heavier = plant.with_payload_inertia(new)
    assert heavier.payload_inertia.mass == pytest.approx(3.0 * old.mass)
    tau = hold_torques(built)
    f_pin = built.plant.with_payload_inertia(new).grasp_wrenches(built.initial_state, tau)
    f_mj = heavier.grasp_wrenches(heavier.from_state(built.initial_state), tau)
    weight = new.mass * built.plant.gravity
    assert float(np.sum(f_pin[:, 2])) > built.payload.inertia.mass * built.plant.gravity * 1.01
    np.testing.assert_allclose(f_mj.sum(axis=0), f_pin.sum(axis=0), atol=1e-3 * weight)


def test_settings_and_inputs_are_checked(reference):
    built, plant = reference
    with pytest.raises(ConfigError, match=r"MujocoSettings\.friction"):
        MujocoSettings(friction=0.0)
    with pytest.raises(ConfigError, match="method"):
        plant.step(plant.from_state(built.initial_state), zero_tau(built), 1e-3, "leapfrog")
    with pytest.raises(DimensionError, match="tau"):
        plant.step(plant.from_state(built.initial_state), zero_tau(built)[:1], 1e-3)
    assert 'weld name="grasp1"' in mjcf(built.robots, built.payload, 9.81, ACCURATE)


def per_axis_rms(result):
    return np.sqrt(np.mean(result.error[:, :3] ** 2, axis=0))


def test_short_closed_loop_agrees_with_pinocchio():
    """0.3 s of the paper's controller: per-axis RMS errors within 10 % of the Pinocchio
    plant's, lateral wheel slip and weld residuals at the 1e-7 level."""
    built = built_reference("scenario.duration=0.3")
    pin = run_scenario(built, progress=False)
    mj = run_on_mujoco(built, progress=False)
    assert mj.success and pin.success
    np.testing.assert_allclose(per_axis_rms(mj), per_axis_rms(pin), rtol=0.1)
    slip = mj.extras["wheel_slip"]
    assert slip.shape == (len(mj.t), 2, 2, 2)
    assert np.nanmax(np.abs(slip[..., 1])) <= 1e-6
    assert np.nanmax(mj.extras["weld_residual"][..., 0]) <= 1e-7
    metrics = compute_metrics(mj)
    assert metrics["wheel_slip"]["lateral_max"] == pytest.approx(np.nanmax(np.abs(slip[..., 1])))
    assert 0.0 < metrics["weld_residual"]["distance_max"] <= 1e-7
    assert "wheel_slip" not in compute_metrics(pin)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["paper", "fixed", "oracle"])
def test_brahmi2013_on_mujoco_within_twice_pinocchio(controller):
    """Acceptance item 1: per-axis RMS errors (x, y, z and yaw) no more than 2× the Pinocchio
    plant's; the lateral wheel slip stays at the creep level of docs/mujoco.md (v ω / b)."""
    built = built_reference(f"controller.name={controller}")
    pin = run_scenario(built, progress=False)
    mj = run_on_mujoco(built, progress=False)
    assert mj.success and pin.success
    rms_mj = np.sqrt(np.mean(mj.error**2, axis=0))
    rms_pin = np.sqrt(np.mean(pin.error**2, axis=0))
    assert np.all(rms_mj <= 2.0 * rms_pin), rms_mj / rms_pin
    slip = np.abs(mj.extras["wheel_slip"][..., 1])
    assert 1e-7 < np.nanmax(slip) <= 1e-4  # friction does not hold exactly, but nearly


def test_defaults_are_softer_than_accurate():
    """MuJoCo's default softness leaves grasp errors orders of magnitude above ours."""
    built = built_reference("scenario.duration=0.2")
    from comanip.mujoco_plant import MUJOCO_DEFAULTS

    soft = run_on_mujoco(built, progress=False, settings=MUJOCO_DEFAULTS)
    stiff = run_on_mujoco(built, progress=False, settings=dataclasses.replace(ACCURATE))
    assert np.nanmax(np.abs(soft.grasp_residual)) > 100 * np.nanmax(np.abs(stiff.grasp_residual))


def test_command_line_runs_on_mujoco(tmp_path):
    """``comanip run --plant mujoco`` (the scenario key ``plant.engine``): the same outputs, the
    MuJoCo plant's metrics added."""
    import io
    import json

    from comanip.cli import main

    out = io.StringIO()
    args = ["run", "brahmi2013", "--plant", "mujoco", "--set", "scenario.duration=0.05"]
    code = main(
        [*args, "--out", str(tmp_path), "--no-plots"],
        stdout=out,
        stderr=io.StringIO(),
    )
    assert code == 0, out.getvalue()
    meta = json.loads((tmp_path / "meta.json").read_text(encoding="utf-8"))
    metrics = json.loads((tmp_path / "metrics.json").read_text(encoding="utf-8"))
    assert meta["plant"] == "mujoco"
    assert metrics["weld_residual"]["distance_max"] <= 1e-7
    built = build(load_scenario("brahmi2013", ['plant.engine="mujoco"']))
    assert built.scenario.plant.engine == "mujoco"
    with pytest.raises(ConfigError, match=r"plant\.engine"):
        load_scenario("brahmi2013", ['plant.engine="bullet"'])


def test_grasp_jacobian_and_consistent_velocities_equal_pinocchio():
    """MuJoCo's own task Jacobian and consistent start velocities: those of the Pinocchio plant
    (so that a MuJoCo run needs no Pinocchio to start in motion)."""
    built = built_reference("payload.initial_velocity=[0.1, -0.2, 0.05, 0.3]")
    plant = MujocoPlant(built.robots, built.payload)
    s0 = built.initial_state
    for i in range(2):
        np.testing.assert_allclose(
            plant.grasp_jacobian(i, s0.q[i]), built.plant.grasp_jacobian(i, s0.q[i]), atol=1e-12
        )
    zetas = plant.consistent_velocities(s0.q, s0.X_o, s0.V_o)
    for z_mj, z_pin in zip(zetas, s0.zeta, strict=True):
        np.testing.assert_allclose(z_mj, z_pin, atol=1e-12)


@pytest.mark.parametrize(
    ("scenario", "robot", "attached_after"),
    [("three_robots_one_fails", 1, False), ("join_midway", 2, True)],
)
def test_release_and_attach_events_run_on_mujoco(scenario, robot, attached_after):
    """A release (the weld switched off, the robot's safe stop) and an attach (the weld on again
    within its tolerance) in the pipe, 0.1 s into a 0.3 s run: the run completes and the grasp
    carries load exactly when it is welded."""
    built = build(load_scenario(scenario, ["scenario.duration=0.3", "events[0].time=0.1"]))
    result = run_on_mujoco(built, progress=False)
    assert result.success, result.message
    after = result.t > 0.15
    assert np.all(result.extras["attached"][after, robot] == attached_after)
    f_z = result.grasp_wrenches[after, robot, 2]
    if attached_after:
        assert np.all(f_z > 0.5)  # takes a share of the 1 kg object's weight
    else:
        assert np.all(f_z == 0.0)
