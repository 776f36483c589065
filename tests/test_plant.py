"""Tests of the plant (the Pinocchio truth model): construction, the KKT solve, integration,
energy, grasp events, singularities (acceptance items 1, 2, 3 and 5 of the plant issue)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from comanip.errors import ConfigError, DimensionError, ModelError, SingularityError
from comanip.payload import (
    Grasp,
    Payload,
    brahmi2013_payload,
    grasp_map_blocks,
    grasp_poses,
    grasp_velocities,
    grasp_velocity_drift,
    load_distribution,
)
from comanip.plant import Plant, PlantState
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import (
    Arm,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    assemble,
    li_ge_wang_2008,
)
from comanip.signals import Command, Measurement
from comanip.stages import Actuators
from comanip.trajectories import brahmi2013_trajectory

PI = np.pi
Q_REF = ([-0.5, 0.1, PI / 2, -PI / 2, 0.0], [2.5, 0.1, PI / 2, PI / 2, 0.0])
X_REF = [1.0, 1.1, 1.0, 0.0]


def reference_robots():
    return (li_ge_wang_2008("robot1"), li_ge_wang_2008("robot2"))


def reference_plant(**kw):
    return Plant(reference_robots(), brahmi2013_payload(), **kw)


def zero_tau(plant):
    return [np.zeros(r.n_dof) for r in plant.robots]


def consistent_velocities(plant, state, V_o):
    """ζ_i = J_i⁻¹ W_iᵀ V_o with J_i from the plant and W_iᵀ V_o from comanip.payload."""
    target = grasp_velocities(plant.payload, state.X_o, V_o)
    zeta = [np.linalg.solve(plant.grasp_jacobian(i, q), target[i]) for i, q in enumerate(state.q)]
    return plant.initial_state(state.q, state.X_o, zeta, V_o, state.t, state.attached)


def run(plant, state, T, dt, tau=None, method="rk4", callback=None):
    tau = zero_tau(plant) if tau is None else tau
    n = round(T / dt)
    for _ in range(n):
        state = plant.step(state, tau, dt, method)
        if callback is not None:
            callback(state)
    return state


def energy_drift(plant, state, T, dt):
    """Max over the run of |E(t) - E(0)| / |E(0)| with zero torques, and the final state."""
    E0 = plant.energy(state).total
    worst = [0.0]

    def cb(s):
        worst[0] = max(worst[0], abs(plant.energy(s).total - E0) / abs(E0))

    final = run(plant, state, T, dt, callback=cb)
    return worst[0], final


# ---------------------------------------------------------------------------- construction


def test_reference_initial_state_is_an_exact_assembly():
    plant = reference_plant()
    s = plant.initial_state(Q_REF, X_REF)
    assert s.attached == (True, True)
    assert np.max(np.abs(plant.grasp_residual(s))) < 1e-15
    np.testing.assert_array_equal(np.concatenate(s.zeta), np.zeros(8))
    # The closed-form assembly of the other engineer's module gives the same configuration.
    q = assemble(plant.robots, plant.payload, X_REF, [PI / 2, PI / 2])
    for qa, qr in zip(q, Q_REF, strict=True):
        np.testing.assert_allclose(qa, qr, atol=1e-14)


def test_initial_state_rejects_a_misplaced_grasp_and_bad_shapes():
    plant = reference_plant()
    q_bad = ([-0.49, 0.1, PI / 2, -PI / 2, 0.0], Q_REF[1])
    with pytest.raises(ConfigError, match="grasp 0"):
        plant.initial_state(q_bad, X_REF)
    s = plant.initial_state(q_bad, X_REF, tolerance=None)
    assert plant.grasp_residual(s)[0, 0] == pytest.approx(0.01, abs=1e-12)
    # A released grasp is not checked.
    plant.initial_state(q_bad, X_REF, attached=(False, True))
    with pytest.raises(DimensionError, match="q"):
        plant.initial_state(Q_REF[:1], X_REF)
    with pytest.raises(DimensionError, match="X_o"):
        plant.initial_state(Q_REF, [1.0, 1.1, 1.0])
    with pytest.raises(ConfigError, match="finite"):
        plant.initial_state(Q_REF, [1.0, np.nan, 1.0, 0.0])


def test_6dof_payload_dispatch_and_wrong_robot_count():
    from comanip.plant import SixDofPlant

    p6 = Payload(RigidBodyInertia(1.0), brahmi2013_payload().grasps, task_dim=6)
    # Plant(...) builds the 6-DoF plant for a 6-D payload (tests/test_plant_sixdof.py) ...
    assert type(Plant(reference_robots(), p6)) is SixDofPlant
    assert type(reference_plant()) is Plant
    # ... and each class refuses the other's task.
    with pytest.raises(ModelError, match="task_dim"):
        SixDofPlant(reference_robots(), brahmi2013_payload())
    with pytest.raises(ConfigError, match="grasps"):
        Plant(reference_robots()[:1], brahmi2013_payload())
    with pytest.raises(ConfigError, match="baumgarte"):
        reference_plant(baumgarte=(-1.0, 2.0))
    with pytest.raises(ConfigError, match="singularity_tolerance"):
        reference_plant(singularity_tolerance=0.0)
    plant = reference_plant()
    with pytest.raises(ConfigError, match="robot index"):
        plant.grasp_jacobian(2, Q_REF[0])
    with pytest.raises(ConfigError, match="method"):
        plant.step(plant.initial_state(Q_REF, X_REF), zero_tau(plant), 1e-3, method="euler")


def test_platform_velocity_is_in_the_platform_frame_and_never_lateral():
    # Heading π/2 and v > 0 must move +y (Pinocchio's planar joint velocity is local).
    plant = reference_plant(gravity=0.0)
    s = plant.initial_state(
        Q_REF, X_REF, zeta=[[1.0, 0, 0, 0], [0.5, 0, 0, 0]], attached=(False, False)
    )
    s1 = plant.step(s, zero_tau(plant), 0.01)
    # Free robots coasting straight on: exact to rounding.
    np.testing.assert_allclose(s1.q[0] - s.q[0], [0.0, 0.01, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(s1.q[1] - s.q[1], [0.0, 0.005, 0.0, 0.0, 0.0], atol=1e-15)
    # A turning, attached motion: the lateral velocity is exactly zero, not just small.
    rng = np.random.default_rng(11)
    s = consistent_velocities(plant, plant.initial_state(Q_REF, X_REF), rng.normal(size=4) * 0.3)
    for _ in range(20):
        s = plant.step(s, zero_tau(plant), 1e-3)
        assert np.all(plant.lateral_velocities(s) == 0.0)
    assert abs(s.zeta[0][1]) > 0.0  # it does turn


# ---------------------------------------------------------------------------- the KKT solve


def assembled_state(plant, rng, V_scale=0.3):
    X_o = np.array([1.0, 1.1, 1.0, 0.0]) + rng.normal(size=4) * [0.3, 0.3, 0.2, 0.4]
    headings = rng.uniform(-PI, PI, size=plant.n_robots)
    q = assemble(plant.robots, plant.payload, X_o, list(headings))
    s = plant.initial_state(q, X_o)
    return consistent_velocities(plant, s, rng.normal(size=4) * V_scale)


def check_kkt(plant, s, tau):
    """The solution satisfies eqs. (1), (3) and (4) of the module, each side computed through
    other paths (plant.reduced_dynamics / grasp_jacobian / grasp_drift and comanip.payload)."""
    acc = plant.forward_dynamics(s, tau)
    W = grasp_map_blocks(plant.payload, s.X_o)
    drift_o = grasp_velocity_drift(plant.payload, s.X_o, s.V_o)
    e = plant.grasp_residual(s)
    e_dot = plant.grasp_velocity_error(s)
    F_o = np.zeros(4)
    for i, r in enumerate(plant.robots):
        M_r, b_r = plant.reduced_dynamics(i, s.q[i], s.zeta[i])
        J = plant.grasp_jacobian(i, s.q[i])
        f = acc.grasp_wrenches[i]
        lhs = M_r @ acc.dzeta[i] + b_r + J.T @ f
        u = r.input_matrix() @ tau[i]
        np.testing.assert_allclose(lhs, u, atol=1e-10 * (1.0 + np.max(np.abs(u))))
        u_id = plant.inverse_dynamics(i, s.q[i], s.zeta[i], acc.dzeta[i], f)
        np.testing.assert_allclose(u_id, u, atol=1e-10 * (1.0 + np.max(np.abs(u))))
        if s.attached[i]:
            a_robot = J @ acc.dzeta[i] + plant.grasp_drift(i, s.q[i], s.zeta[i])
            a_object = W[i].T @ acc.dV_o + drift_o[i]
            # ë = -2α ė - β² e (zero on the constraint manifold).
            alpha, beta = plant.baumgarte
            stab = -2.0 * alpha * e_dot[i] - beta**2 * e[i]
            np.testing.assert_allclose(a_robot - a_object, stab, atol=1e-9)
            F_o += W[i] @ f
        else:
            np.testing.assert_array_equal(f, np.zeros(4))
    m = plant.payload.inertia.mass
    Izz = plant.payload.inertia.inertia[2, 2]
    M_o = np.array([m, m, m, Izz])
    b_o = np.array([0.0, 0.0, m * plant.gravity, 0.0])
    np.testing.assert_allclose(M_o * acc.dV_o + b_o, F_o, atol=1e-10 * (1 + np.max(np.abs(F_o))))
    return acc


def test_kkt_solution_satisfies_every_equation_at_random_states():
    rng = np.random.default_rng(21)
    plant = reference_plant()
    for _ in range(20):
        s = assembled_state(plant, rng)
        tau = [rng.normal(size=4) * 20.0 for _ in range(2)]
        check_kkt(plant, s, tau)


def test_kkt_with_three_robots_and_a_released_grasp():
    rng = np.random.default_rng(22)
    robots = tuple(li_ge_wang_2008(f"r{i}") for i in range(3))
    ang = 2 * PI * np.arange(3) / 3
    grasps = tuple(Grasp.at([0.5 * np.cos(a), 0.5 * np.sin(a), 0.0], a + PI) for a in ang)
    payload = Payload(RigidBodyInertia(2.0, np.zeros(3), np.diag([1.0, 2.0, 3.0])), grasps)
    plant = Plant(robots, payload)
    for _ in range(5):
        s = assembled_state(plant, rng)
        tau = [rng.normal(size=4) * 20.0 for _ in range(3)]
        check_kkt(plant, s, tau)
        acc = check_kkt(plant, plant.release(s, 1), tau)
        np.testing.assert_array_equal(acc.grasp_wrenches[1], np.zeros(4))


def test_reference_state_at_rest_shares_the_weight_symmetrically():
    plant = reference_plant()
    s = plant.initial_state(Q_REF, X_REF)
    acc = check_kkt(plant, s, zero_tau(plant))
    f = acc.grasp_wrenches
    # Mirror symmetry of the reference scenario: equal vertical forces, opposite yaw moments.
    assert f[0, 2] == pytest.approx(f[1, 2], rel=1e-12)
    assert f[0, 2] > 0.0  # the robots push the object up while everything falls
    assert acc.dV_o[2] < 0.0


def test_object_geometry_agrees_with_the_payload_module():
    rng = np.random.default_rng(23)
    plant = reference_plant()
    for _ in range(10):
        q = [rng.normal(size=5) for _ in range(2)]
        zeta = [rng.normal(size=4) for _ in range(2)]
        X_o, V_o = rng.normal(size=4), rng.normal(size=4)
        s = plant.initial_state(q, X_o, zeta, V_o, tolerance=None)
        target = grasp_poses(plant.payload, X_o)
        vel = grasp_velocities(plant.payload, X_o, V_o)
        res = plant.grasp_residual(s)
        err = plant.grasp_velocity_error(s)
        for i in range(2):
            pose = plant.grasp_pose(i, q[i])
            np.testing.assert_allclose(res[i, :3], pose[:3] - target[i, :3], atol=1e-14)
            d_yaw = np.angle(np.exp(1j * (pose[3] - target[i, 3])))
            assert res[i, 3] == pytest.approx(d_yaw, abs=1e-13)
            np.testing.assert_allclose(
                err[i], plant.grasp_jacobian(i, q[i]) @ zeta[i] - vel[i], atol=1e-13
            )


# ---------------------------------------------------------------------------- acceptance 1


@functools.cache
def gravity_fall(T):
    """The passive fall from the reference start (zero torques, RK4 at 1 ms) up to ``T``: the
    final state, the worst relative energy drift over the run, robot 1's q2 at every instant
    and whether every ζ stayed finite. A longer fall continues the cached 1 s one: the steps
    are deterministic functions of the state, so it is the same run as one from t = 0, and the
    1 s test and the 5 s test below share their first second."""
    plant = reference_plant()
    s = plant.initial_state(Q_REF, X_REF)
    E0 = plant.energy(s).total
    q2, worst, finite, steps = [s.q[0][4]], 0.0, True, round(T / 1e-3)
    if T > 1.0:
        s, worst, q2_prefix, finite = gravity_fall(1.0)
        q2, steps = list(q2_prefix), steps - 1000
    for _ in range(steps):
        s = plant.step(s, zero_tau(plant), 1e-3)
        q2.append(s.q[0][4])
        worst = max(worst, abs(plant.energy(s).total - E0) / abs(E0))
        finite = finite and bool(np.all(np.isfinite(np.concatenate(s.zeta))))
    return s, worst, tuple(q2), finite


def test_passive_fall_with_gravity_conserves_energy_for_1s():
    plant = reference_plant()
    s, drift, _, _ = gravity_fall(1.0)
    assert drift < 1e-8  # measured 1.3e-11
    assert s.X_o[2] < 0.3  # it really fell
    assert np.max(np.abs(plant.grasp_residual(s))) < 1e-9


def no_gravity_start(plant):
    rng = np.random.default_rng(31)
    s = plant.initial_state(Q_REF, X_REF)
    return consistent_velocities(plant, s, rng.normal(size=4) * [0.3, 0.3, 0.1, 0.3])


@functools.cache
def no_gravity_drift(dt):
    """:func:`energy_drift` of the gravity-free 5 s run at step ``dt`` and its final grasp
    residual, computed once per process: the 4th-order test and the convergence test below use
    the same 2 ms and 1 ms runs (a deterministic computation, so sharing it changes nothing)."""
    plant = reference_plant(gravity=0.0)
    drift, s = energy_drift(plant, no_gravity_start(plant), 5.0, dt)
    return drift, float(np.max(np.abs(plant.grasp_residual(s))))


@pytest.mark.slow  # about a minute (7500 Pinocchio RK4 steps); the quick subset keeps RK4's
# 4th order in test_energy_change_equals_actuator_work_with_random_torques
def test_passive_run_without_gravity_conserves_energy_at_4th_order():
    plant = reference_plant(gravity=0.0)
    s0 = no_gravity_start(plant)
    assert plant.energy(s0).kinetic > 0.1
    d2, _ = no_gravity_drift(2e-3)
    d1, residual = no_gravity_drift(1e-3)
    assert d1 < 1e-8
    # RK4: halving dt divides the drift by about 16.
    assert 8.0 < d2 / d1 < 32.0
    assert residual < 1e-9


@pytest.mark.slow
def test_passive_run_without_gravity_convergence_down_to_half_a_millisecond():
    drifts = [no_gravity_drift(dt)[0] for dt in (2e-3, 1e-3, 5e-4)]
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert np.all((orders > 3.0) & (orders < 5.0)), (drifts, orders)


@pytest.mark.slow  # 5000 Pinocchio RK4 steps; the quick subset keeps the singular-chain tests
def test_passive_fall_through_the_double_singularity_twice_for_5s():
    # Both arms fall through q2 = -π/2 together (the closed chain is singular there). The plant
    # either passes through with bounded drift or raises SingularityError with the time; with
    # the default tolerance it passes, and the drift stays at the integrator's level.
    plant = reference_plant()
    s, drift, q2, finite = gravity_fall(5.0)
    assert finite
    crossings = np.count_nonzero(np.diff(np.sign(np.array(q2) + PI / 2)) != 0)
    assert crossings >= 2
    assert drift < 1e-8  # measured 1.6e-11
    assert float(np.max(np.abs(plant.grasp_residual(s)))) < 1e-9


def singular_state(plant, t=3.25):
    """Both arms straight down (q2 = -π/2) under an object at z = 0: a consistent, singular
    closed chain (closed form of the reference robot, DESIGN §3)."""
    X_o = np.array([1.0, 1.1, 0.0, 0.0])
    q = []
    for g, th in zip(grasp_poses(plant.payload, X_o), (PI / 2, PI / 2), strict=True):
        base = g[:2]  # the tip is under the arm base
        axle = base - 1.0 * np.array([np.cos(th), np.sin(th)])
        q.append([axle[0], axle[1], th, g[3] - th, -PI / 2])
    return plant.initial_state(q, X_o, t=t)


def test_exactly_singular_chain_raises_singularity_error_naming_the_time():
    plant = reference_plant()
    s = singular_state(plant)
    assert np.max(np.abs(plant.grasp_residual(s))) < 1e-15
    with pytest.raises(SingularityError, match=r"t = 3\.25") as info:
        plant.forward_dynamics(s, zero_tau(plant))
    assert info.value.time == 3.25
    with pytest.raises(SingularityError) as info:
        plant.step(s, zero_tau(plant), 1e-3)
    assert info.value.time == 3.25
    # One arm singular alone is fine: the other grasp still fixes the object.
    acc = plant.forward_dynamics(plant.release(s, 1), zero_tau(plant))
    assert np.all(np.isfinite(acc.dV_o))


def test_near_singular_chain_raises_with_a_strict_tolerance():
    plant = reference_plant(singularity_tolerance=1e-3)
    s = plant.initial_state(Q_REF, X_REF)
    with pytest.raises(SingularityError) as info:
        run(plant, s, 2.0, 1e-3)
    # The first fall reaches q2 = -π/2 at t ≈ 1.554 s.
    assert 1.3 < info.value.time < 1.554


# ---------------------------------------------------------------------------- acceptance 2


def energy_power_gap(plant, s, T, dt, seed):
    """|ΔE - ∫ P dt| with torques piecewise constant over 20 ms (random, seeded); the power
    integral by Simpson's rule on each constant-torque interval (an even number of steps)."""
    rng = np.random.default_rng(seed)
    n_int = round(T / 0.02)
    per = round(0.02 / dt)
    assert per % 2 == 0
    E0 = plant.energy(s).total
    work = 0.0
    for _ in range(n_int):
        tau = [rng.normal(size=4) * [10.0, 10.0, 10.0, 10.0] for _ in range(2)]
        P = [plant.actuator_power(s, tau)]
        for _ in range(per):
            s = plant.step(s, tau, dt)
            P.append(plant.actuator_power(s, tau))
        w = np.ones(per + 1)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        work += dt / 3.0 * float(w @ np.array(P))
    return abs(plant.energy(s).total - E0 - work), work


def test_energy_change_equals_actuator_work_with_random_torques():
    plant = reference_plant()
    s0 = plant.initial_state(Q_REF, X_REF)
    gap2, _ = energy_power_gap(plant, s0, 1.0, 2e-3, seed=41)
    gap1, work1 = energy_power_gap(plant, s0, 1.0, 1e-3, seed=41)
    assert abs(work1) > 1.0  # the torques do work of order joules (2.34 J)
    # Measured 4.0e-8 J at 2 ms, 2.5e-9 J at 1 ms (1.5e-10 J at 0.5 ms): RK4's 4th order.
    assert gap1 < 1e-8 * max(1.0, abs(work1))
    assert 8.0 < gap2 / gap1 < 32.0


# ---------------------------------------------------------------------------- acceptance 3


class HoldTrajectoryController:
    """A stabilising computed-torque law from the plant's own truth (a test of the plant, not a
    controller deliverable): object PD along the reference trajectory, robots' accelerations
    from the grasp constraints, equal load sharing of the object's required wrench."""

    def __init__(self, plant, kp=100.0, kd=20.0):
        self.plant, self.kp, self.kd = plant, kp, kd
        self.traj = brahmi2013_trajectory()

    def __call__(self, s):
        pl = self.plant
        X_d, V_d, A_d = self.traj.evaluate(s.t)
        e = X_d - s.X_o
        e[3] = np.angle(np.exp(1j * e[3]))
        dV = A_d + self.kd * (V_d - s.V_o) + self.kp * e
        m = pl.payload.inertia.mass
        M_o = np.array([m, m, m, pl.payload.inertia.inertia[2, 2]])
        F_o = M_o * dV + np.array([0.0, 0.0, m * pl.gravity, 0.0])
        f = (load_distribution(pl.payload, s.X_o) @ F_o).reshape(-1, 4)
        W = grasp_map_blocks(pl.payload, s.X_o)
        drift = grasp_velocity_drift(pl.payload, s.X_o, s.V_o)
        tau = []
        for i in range(pl.n_robots):
            J = pl.grasp_jacobian(i, s.q[i])
            dz = np.linalg.solve(J, W[i].T @ dV + drift[i] - pl.grasp_drift(i, s.q[i], s.zeta[i]))
            M_r, b_r = pl.reduced_dynamics(i, s.q[i], s.zeta[i])
            tau.append(pl.actuator_torques(i, M_r @ dz + b_r + J.T @ f[i]))
        return tau


@functools.cache
def tracked_run(T):
    """The stabilised run up to ``T``: final state, worst grasp residual, worst tracking error.
    The controller is a function of the state alone, so the 12 s run continues the cached 1 s
    run (the same steps as one from t = 0) and the two tests share their first second."""
    plant = reference_plant()
    s = plant.initial_state(Q_REF, X_REF)
    ctrl = HoldTrajectoryController(plant)
    worst_res = 0.0
    worst_err = 0.0
    steps = round(T / 1e-3)
    if T > 1.0:
        s, worst_res, worst_err = tracked_run(1.0)
        steps -= 1000
    for _ in range(steps):
        tau = ctrl(s)
        s = plant.step(s, tau, 1e-3)
        worst_res = max(worst_res, float(np.max(np.abs(plant.grasp_residual(s)))))
        assert np.all(plant.lateral_velocities(s) == 0.0)
        worst_err = max(worst_err, float(np.max(np.abs(ctrl.traj.evaluate(s.t)[0] - s.X_o))))
    return s, worst_res, worst_err


def test_grasp_residual_stays_tiny_under_a_stabilising_controller_1s():
    _, res, err = tracked_run(1.0)
    assert res < 1e-8
    assert err < 1e-3  # the loop does track


@pytest.mark.slow
def test_grasp_residual_stays_tiny_under_a_stabilising_controller_12s():
    s, res, err = tracked_run(12.0)
    assert res < 1e-8
    assert err < 1e-3
    np.testing.assert_allclose(s.X_o, [1.0, 5.0, 1.2, 0.0], atol=1e-3)


# ---------------------------------------------------------------------------- acceptance 5


def test_release_mid_run_continues_and_the_released_wrench_is_zero():
    plant = reference_plant(gravity=0.0)
    s = no_gravity_start(plant)
    E0 = plant.energy(s).total
    s = run(plant, s, 0.5, 1e-3)
    s = plant.release(s, 1)
    assert s.attached == (True, False)
    M_r, _ = plant.reduced_dynamics(1, s.q[1], s.zeta[1])
    ke1 = 0.5 * s.zeta[1] @ M_r @ s.zeta[1]
    for _ in range(500):
        acc = plant.forward_dynamics(s, zero_tau(plant))
        np.testing.assert_array_equal(acc.grasp_wrenches[1], np.zeros(4))
        assert np.max(np.abs(acc.grasp_wrenches[0])) > 0.0
        s = plant.step(s, zero_tau(plant), 1e-3)
    # Energy is conserved overall, and by the released robot on its own (free, no torques).
    assert abs(plant.energy(s).total - E0) / E0 < 1e-8
    M_r, _ = plant.reduced_dynamics(1, s.q[1], s.zeta[1])
    assert 0.5 * s.zeta[1] @ M_r @ s.zeta[1] == pytest.approx(ke1, rel=1e-9)
    res = plant.grasp_residual(s)
    np.testing.assert_array_equal(res[1], np.zeros(4))
    assert np.max(np.abs(res[0])) < 1e-9
    # The released robot has drifted away from its grasp.
    assert (
        np.linalg.norm(plant.grasp_pose(1, s.q[1])[:3] - grasp_poses(plant.payload, s.X_o)[1, :3])
        > 0.01
    )


def test_attach_is_a_plastic_impact_and_checks_the_distance():
    rng = np.random.default_rng(51)
    plant = reference_plant()
    s = plant.release(plant.initial_state(Q_REF, X_REF), 1)
    zeta = [np.zeros(4), rng.normal(size=4)]
    s = plant.initial_state(s.q, s.X_o, zeta, np.zeros(4), attached=s.attached)
    s_att = plant.attach(s, 1)
    assert s_att.attached == (True, True)
    assert np.max(np.abs(plant.grasp_velocity_error(s_att))) < 1e-13

    # Kinetic-energy metric projection: KE(before) = KE(after) + KE(jump) (Pythagoras).
    def ke(zs, V):
        tot = 0.5 * float(np.sum(V[:3] ** 2) + V[3] ** 2)
        for i, z in enumerate(zs):
            M_r, _ = plant.reduced_dynamics(i, s.q[i], z)
            tot += 0.5 * z @ M_r @ z
        return tot

    k0 = ke(s.zeta, s.V_o)
    k1 = ke(s_att.zeta, s_att.V_o)
    kj = ke([a - b for a, b in zip(s.zeta, s_att.zeta, strict=True)], s.V_o - s_att.V_o)
    assert k1 < k0
    assert k0 == pytest.approx(k1 + kj, rel=1e-12)
    # Too far away.
    s_far = plant.initial_state(
        [Q_REF[0], [2.51, 0.1, PI / 2, PI / 2, 0.0]], X_REF, attached=(True, False)
    )
    with pytest.raises(ConfigError, match="grasp 1"):
        plant.attach(s_far, 1)
    s_near = plant.attach(s_far, 1, tolerance=0.02)
    # Baumgarte pulls the 1 cm error back: with ė(0) = 0 after the projection and α = β = 20,
    # ë + 2αė + β²e = 0 gives e(t) = e0 (1 + βt) exp(-βt).
    s_near = run(Plant(plant.robots, plant.payload, gravity=0.0), s_near, 0.5, 1e-3)
    expected = 0.01 * (1.0 + 20.0 * 0.5) * np.exp(-20.0 * 0.5)
    res = plant.grasp_residual(s_near)
    assert abs(res[1, 0]) == pytest.approx(expected, rel=0.05)


# ---------------------------------------------------------------------------- other API


def test_semi_implicit_euler_is_first_order():
    plant = reference_plant()
    s0 = plant.initial_state(Q_REF, X_REF)
    ref = run(plant, s0, 0.2, 5e-4)  # RK4: its error is negligible against Euler's
    errs = []
    for dt in (2e-3, 1e-3):
        s = run(plant, s0, 0.2, dt, method="semi_implicit_euler")
        errs.append(np.max(np.abs(np.concatenate(s.q) - np.concatenate(ref.q))))
    assert 1.6 < errs[0] / errs[1] < 2.5
    assert errs[1] < 1e-3


def test_actuators_saturate_and_the_plant_applies_torques_as_given():
    robots = tuple(
        li_ge_wang_2008(f"r{i}", wheel_torque_limit=2.0, joint_torque_limits=(1.0, None))
        for i in range(2)
    )
    plant = Plant(robots, brahmi2013_payload())
    actuators = Actuators([r.torque_limits() for r in robots])
    s = consistent_velocities(
        plant, plant.initial_state(Q_REF, X_REF), np.array([0.1, 0.2, 0, 0.1])
    )
    tau = [np.array([5.0, -5.0, -3.0, 40.0]), np.array([1.0, 0.5, 0.2, -40.0])]
    sat = actuators.apply(Command(tuple(tau)))
    np.testing.assert_array_equal(sat[0], [2.0, -2.0, -1.0, 40.0])
    np.testing.assert_array_equal(sat[1], tau[1])
    # Saturation is the actuator stage's only: the plant applies what it is given.
    a = plant.forward_dynamics(s, tau)
    b = plant.forward_dynamics(s, sat)
    assert not np.allclose(a.dV_o, b.dV_o)
    expected = sum(z @ (r.input_matrix() @ t) for z, r, t in zip(s.zeta, robots, sat, strict=True))
    assert plant.actuator_power(s, sat) == pytest.approx(expected, rel=1e-14)
    with pytest.raises(DimensionError, match=r"tau\[1\]"):
        actuators.apply(Command((tau[0], np.zeros(3))))
    with pytest.raises(DimensionError, match=r"tau\[1\]"):
        plant.forward_dynamics(s, [tau[0], np.zeros(3)])


def test_with_payload_inertia_is_a_new_plant():
    plant = reference_plant()
    heavy = plant.with_payload_inertia(RigidBodyInertia(3.0, np.zeros(3), 2.0 * np.eye(3)))
    assert heavy.robots == plant.robots
    assert heavy.payload.inertia.mass == 3.0 and plant.payload.inertia.mass == 1.0
    s = plant.initial_state(Q_REF, X_REF)
    check_kkt(heavy, s, zero_tau(heavy))
    f_light = plant.forward_dynamics(s, zero_tau(plant)).grasp_wrenches
    f_heavy = heavy.forward_dynamics(s, zero_tau(heavy)).grasp_wrenches
    assert f_heavy[0, 2] > f_light[0, 2]


def test_measure_exposes_the_state_and_the_grasp_wrenches():
    plant = reference_plant()
    s = plant.initial_state(Q_REF, X_REF)
    tau = [np.ones(4), -np.ones(4)]
    m = plant.measure(s)
    assert isinstance(m, Measurement) and m.grasp_wrenches is None
    assert m.t == s.t
    for a, b in zip(m.q, s.q, strict=True):
        np.testing.assert_array_equal(a, b)
    m = plant.measure(s, tau)
    np.testing.assert_array_equal(m.grasp_wrenches, plant.forward_dynamics(s, tau).grasp_wrenches)
    # States are immutable snapshots.
    s1 = plant.step(s, tau, 1e-3)
    assert isinstance(s1, PlantState) and s1.t == pytest.approx(1e-3)
    with pytest.raises(ValueError):
        s1.q[0][0] = 1.0


def five_dof_robot(name):
    """The reference robot with a third, prismatic joint along link 2 (aligned PX model)."""
    ref = li_ge_wang_2008(name)
    j3 = Joint(
        "j3",
        JointType.PRISMATIC,
        np.array([1.0, 0.0, 0.0]),
        Transform.from_translation([0.5, 0, 0]),
    )
    l3 = Link("l3", RigidBodyInertia(0.5, np.array([0.1, 0.0, 0.0]), 0.1 * np.eye(3)))
    arm = Arm((*ref.arm.joints, j3), (*ref.arm.links, l3), Transform.from_translation([0.5, 0, 0]))
    return MobileManipulator(name, ref.platform, arm, ref.mount)


def test_robots_of_different_sizes_share_one_plant():
    # Padding of the stacked buffers: a 4-DoF and a 5-DoF (redundant) robot on one object.
    rng = np.random.default_rng(62)
    robots = (li_ge_wang_2008("r1"), five_dof_robot("r2"))
    plant = Plant(robots, brahmi2013_payload())
    q = assemble(robots, plant.payload, X_REF, [PI / 2, PI / 2])
    zeta = [rng.normal(size=r.n_dof) for r in robots]
    s = plant.project_velocities(plant.initial_state(q, X_REF, zeta, rng.normal(size=4)))
    assert np.max(np.abs(plant.grasp_velocity_error(s))) < 1e-12
    drift, s1 = energy_drift(plant, s, 0.3, 1e-3)
    assert drift < 1e-10  # measured 8.9e-12
    assert np.max(np.abs(plant.grasp_residual(s1))) < 1e-9
    for _ in range(5):
        check_kkt(plant, s, [rng.normal(size=r.n_dof) * 10.0 for r in robots])
        s = plant.step(s, zero_tau(plant), 1e-2)


def test_other_joint_kinds_conserve_energy():
    # A third, prismatic joint along the tip (aligned PX model) and an unaligned revolute
    # platform-mounted first joint: a free robot (released) must conserve energy.
    ref = li_ge_wang_2008("base")
    a = np.array([0.0, 0.6, 0.8])
    joints = (
        Joint("j1", JointType.REVOLUTE, a, Transform()),
        ref.arm.joints[1],
        Joint(
            "j3",
            JointType.PRISMATIC,
            np.array([1.0, 0.0, 0.0]),
            Transform.from_translation([1.0, 0, 0]),
        ),
    )
    links = (
        *ref.arm.links,
        Link("l3", RigidBodyInertia(0.5, np.array([0.1, 0.0, 0.0]), 0.1 * np.eye(3))),
    )
    robot = MobileManipulator("odd", ref.platform, Arm(joints, links, Transform()), ref.mount)
    payload = Payload(RigidBodyInertia(1.0), (Grasp.at([0.0, 0.0, 0.0]),))
    plant = Plant([robot], payload)
    rng = np.random.default_rng(61)
    s = plant.initial_state(
        [rng.normal(size=6)], [0, 0, 5.0, 0], [rng.normal(size=5)], attached=[False]
    )
    drift, s = energy_drift(plant, s, 0.5, 1e-3)
    assert drift < 1e-9
    assert plant.lateral_velocities(s)[0] == 0.0


def test_step_with_wrenches_returns_the_first_stage_multipliers() -> None:
    """The wrenches step_with_wrenches returns are forward_dynamics' at the step's start, and
    the new state is step()'s, bit for bit."""
    plant = reference_plant()
    state = plant.initial_state(Q_REF, X_REF)
    rng = np.random.default_rng(5)
    tau = tuple(rng.normal(scale=5.0, size=4) for _ in range(plant.n_robots))
    for method in ("rk4", "semi_implicit_euler"):
        new, f = plant.step_with_wrenches(state, tau, 1e-3, method)
        np.testing.assert_array_equal(f, plant.forward_dynamics(state, tau).grasp_wrenches)
        ref = plant.step(state, tau, 1e-3, method)
        np.testing.assert_array_equal(new.X_o, ref.X_o)
        for a, b in zip(new.zeta, ref.zeta, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("copy_kind", ["pickle", "deepcopy"])
def test_a_pickled_or_copied_plant_steps_like_the_original(copy_kind: str) -> None:
    """The robot models write into views of the plant's stacked buffers; pickle (a Dask worker,
    a process pool) and deepcopy must give a plant whose dynamics are the original's: the same
    accelerations and grasp wrenches, bit for bit, and the original unaffected by the copy."""
    import copy
    import pickle

    plant = reference_plant()
    state = consistent_velocities(
        plant, plant.initial_state(Q_REF, X_REF), np.array([0.1, 0.2, 0.05, 0.3])
    )
    tau = [np.array([1.0, -0.5, 2.0, 0.7]), np.array([-0.3, 0.4, 1.5, -0.2])]
    clone = pickle.loads(pickle.dumps(plant)) if copy_kind == "pickle" else copy.deepcopy(plant)
    a, a_clone = plant.forward_dynamics(state, tau), clone.forward_dynamics(state, tau)
    np.testing.assert_array_equal(np.concatenate(a.dzeta), np.concatenate(a_clone.dzeta))
    np.testing.assert_array_equal(a.dV_o, a_clone.dV_o)
    np.testing.assert_array_equal(
        plant.grasp_wrenches(state, tau), clone.grasp_wrenches(state, tau)
    )
    # the two do not share buffers: the clone's evaluation at another state leaves the original's
    other = plant.step(state, tau, 1e-2)
    clone.forward_dynamics(other, tau)
    np.testing.assert_array_equal(
        np.concatenate(plant.forward_dynamics(state, tau).dzeta), np.concatenate(a.dzeta)
    )
