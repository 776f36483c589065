"""Tests of the controllers' recursions and building blocks (comanip.control), open loop.

The key independent check (acceptance 1): with θ̂ = θ_true and the required motion equal to the
actual one, the VDC recursion gives the plant's reduced inverse dynamics (Pinocchio RNEA plus
``J_i^T f``) at random states -- for the reference robot, a variant with other geometry and
inertias, and a redundant robot with a prismatic joint. The batched kernels of the controllers'
step are checked against the reference functions they re-implement (chain_motion, the
regressor, the payload's grasp map), the required velocities' derivatives against finite
differences along a plant trajectory, and the virtual power flows (acceptance 2) cancel at every
cut. Systems of two and three robots are used throughout (acceptance 4).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from comanip.adaptation import parameter_bounds
from comanip.control import (
    CONTROLLER_OPTIONS,
    CONTROLLERS,
    ESTIMATE_OPTIONS,
    BodyEstimate,
    PaperVDC,
    TruthEstimates,
    VDCSettings,
    ZhuVDC,
    cut_power_flows,
    default_estimates,
    estimates_from_truth,
    make_controller,
    vdc_recursion,
)
from comanip.control.recursion import (
    object_body_motion,
    object_required_velocity,
    object_task_wrench,
    required_reduced_motion,
)
from comanip.errors import ConfigError, DimensionError, SingularityError
from comanip.payload import (
    Payload,
    brahmi2013_payload,
    circular_grasps,
    grasp_map_blocks,
    grasp_velocities,
)
from comanip.plant import Plant
from comanip.rigid_body import RigidBodyInertia, regressor
from comanip.robots import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    assemble,
    chain_motion,
    li_ge_wang_2008,
    task_jacobian,
)
from comanip.signals import Measurement
from comanip.spatial import rot_x, rot_z
from comanip.trajectories import brahmi2013_trajectory

X0 = np.array([1.0, 1.1, 1.0, 0.0])


# --------------------------------------------------------------------------------------------
# systems
# --------------------------------------------------------------------------------------------


def lifter(name: str = "lifter") -> MobileManipulator:
    """A redundant robot (n = 3, 5 velocity coordinates for the 4-D task) with a prismatic lift,
    a tilted mount, off-axis mass centres and full inertia tensors."""
    I1 = np.array([[0.3, 0.01, -0.02], [0.01, 0.25, 0.03], [-0.02, 0.03, 0.2]])
    joints = (
        Joint("yaw", JointType.REVOLUTE, np.array([0.0, 0.0, 1.0])),
        Joint(
            "lift",
            JointType.PRISMATIC,
            np.array([0.0, 0.0, 1.0]),
            Transform.from_translation([0.05, 0.0, 0.4]),
        ),
        Joint(
            "pitch",
            JointType.REVOLUTE,
            np.array([0.0, -1.0, 0.0]),
            Transform(rot_x(0.1), np.array([0.0, 0.02, 0.3])),
        ),
    )
    links = (
        Link("l1", RigidBodyInertia(2.0, np.array([0.01, -0.02, 0.2]), I1)),
        Link("l2", RigidBodyInertia(0.7, np.array([0.0, 0.03, 0.1]), 0.5 * I1)),
        Link("l3", RigidBodyInertia(1.2, np.array([0.4, 0.0, -0.01]), 0.8 * I1)),
    )
    arm = Arm(joints, links, tip=Transform(rot_z(0.2), np.array([0.8, 0.0, 0.05])))
    platform = DifferentialDrivePlatform(
        0.3, 0.4, RigidBodyInertia(8.0, np.array([0.4, 0.05, 0.1]), np.diag([3.0, 4.0, 5.0]))
    )
    return MobileManipulator(name, platform, arm, Transform(rot_z(0.3), np.array([0.5, 0.1, 0.2])))


def variant(name: str) -> MobileManipulator:
    """The reference robot with other geometry and inertias (h ≠ 0, d ≠ 1)."""
    return li_ge_wang_2008(
        name,
        wheel_radius=0.3,
        half_track=0.35,
        platform_mass=9.0,
        platform_yaw_inertia=7.0,
        d=0.7,
        h=0.25,
        link_lengths=(0.8, 1.1),
        link_masses=(1.5, 0.8),
        link_inertias=(0.4, 0.3),
    )


def reference_system(n_robots: int) -> tuple[tuple[MobileManipulator, ...], Payload]:
    """2 robots: DESIGN §6; 3 robots: grasps at 0, 2π/3, 4π/3 (radius 0.5) of the same object."""
    if n_robots == 2:
        robots = tuple(li_ge_wang_2008(name=f"robot{i}") for i in range(2))
        return robots, brahmi2013_payload()
    payload = Payload(
        RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(n_robots, 0.5), 4
    )
    robots = tuple(li_ge_wang_2008(name=f"robot{i}") for i in range(n_robots))
    return robots, payload


def assembled(
    n_robots: int,
) -> tuple[tuple[MobileManipulator, ...], Payload, tuple[np.ndarray, ...]]:
    robots, payload = reference_system(n_robots)
    q = assemble(robots, payload, X0, [np.pi / 2] * n_robots)
    return robots, payload, q


def true_theta(robot: MobileManipulator) -> np.ndarray:
    return np.array([b.theta() for b in robot.body_inertias()])


def random_q(robot: MobileManipulator, rng: np.random.Generator) -> np.ndarray:
    q = rng.uniform(-1.2, 1.2, robot.nq)
    q[:2] = rng.uniform(-3.0, 3.0, 2)
    return q


# --------------------------------------------------------------------------------------------
# acceptance 1: the recursion equals the plant's reduced inverse dynamics
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["reference", "variant", "lifter"])
def test_recursion_equals_plant_inverse_dynamics(kind: str) -> None:
    rng = np.random.default_rng({"reference": 1, "variant": 2, "lifter": 3}[kind])
    if kind == "reference":
        robots, payload = reference_system(3)
    else:
        make = variant if kind == "variant" else lifter
        robots = tuple(make(f"{kind}{i}") for i in range(3))
        payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(3, 0.5), 4)
    plant = Plant(robots, payload)
    worst_u = worst_tau = 0.0
    for trial in range(60):
        i = trial % 3
        robot = robots[i]
        q = random_q(robot, rng)
        zeta = rng.normal(size=robot.n_dof)
        dzeta = rng.normal(size=robot.n_dof)
        f = rng.normal(scale=10.0, size=4)
        rec = vdc_recursion(robot, q, zeta, zeta, dzeta, true_theta(robot), f)
        u = plant.inverse_dynamics(i, q, zeta, dzeta, f)
        tau = plant.actuator_torques(i, u)
        scale = max(1.0, float(np.max(np.abs(u))))
        worst_u = max(worst_u, float(np.max(np.abs(rec.u - u))) / scale)
        worst_tau = max(worst_tau, float(np.max(np.abs(rec.tau - tau))) / scale)
        # u = Σ J_k^T F*_k + J_i^T f: the equivalent generalized force of the recursion.
        J = rec.motion.J[: robot.n_bodies]
        u_sum = np.einsum("kij,ki->j", J, rec.F_star_r) + plant.grasp_jacobian(i, q).T @ f
        np.testing.assert_allclose(rec.u, u_sum, rtol=0, atol=1e-10 * scale)
    assert worst_u < 1e-12
    assert worst_tau < 1e-12


def test_recursion_gravity_only_at_rest() -> None:
    """At rest with no load the reference robot needs only the joint-2 gravity torque
    m2 g (L2/2) cos q2 (link 2's mass centre at its middle), no wheel torque and no joint-1
    torque (vertical axis)."""
    robot = li_ge_wang_2008()
    for q2 in (-0.7, 0.0, 0.4):
        q = np.array([0.3, -0.2, 0.8, 0.5, q2])
        rec = vdc_recursion(
            robot, q, np.zeros(4), np.zeros(4), np.zeros(4), true_theta(robot), np.zeros(4)
        )
        np.testing.assert_allclose(rec.tau, [0.0, 0.0, 0.0, 9.81 * 0.5 * np.cos(q2)], atol=1e-12)


def test_recursion_checks_shapes() -> None:
    robot = li_ge_wang_2008()
    z = np.zeros(4)
    with pytest.raises(DimensionError, match="theta_hat"):
        vdc_recursion(robot, np.zeros(5), z, z, z, np.zeros((2, 13)), np.zeros(4))
    with pytest.raises(DimensionError, match="tip load"):
        vdc_recursion(robot, np.zeros(5), z, z, z, true_theta(robot), np.zeros(3))
    with pytest.raises(DimensionError, match="K_bodies"):
        vdc_recursion(robot, np.zeros(5), z, z, z, true_theta(robot), z, K_bodies=np.zeros(3))


# (the compiled kernels against the reference functions: tests/test_control_kernels.py)


# --------------------------------------------------------------------------------------------
# required velocities and their analytic derivatives
# --------------------------------------------------------------------------------------------


def test_object_required_velocity_wraps_yaw_and_body_frame() -> None:
    X_d = np.array([1.0, 2.0, 3.0, np.pi - 0.1])
    X_o = np.array([1.1, 2.0, 2.9, -np.pi + 0.1])
    V_r, dV_r = object_required_velocity(X_d, np.zeros(4), np.zeros(4), X_o, np.ones(4), 10.0)
    np.testing.assert_allclose(V_r, [-1.0, 0.0, 1.0, -2.0], atol=1e-12)  # yaw error -0.2, wrapped
    np.testing.assert_allclose(dV_r, -10.0 * np.ones(4))
    obj = object_body_motion([0, 0, 0, np.pi / 2], [1.0, 0, 0, 0.5], [0, 1.0, 0, 0.5], np.zeros(4))
    np.testing.assert_allclose(obj.V_O[:3], [0.0, -1.0, 0.0], atol=1e-15)  # world x is O's -y
    np.testing.assert_allclose(obj.V_O_r[:3], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(obj.g_O, [0.0, 0.0, 9.81])


def _controller(robots, payload, adapt=True, rho=10.0):  # type: ignore[no-untyped-def]
    obj, bodies = default_estimates(robots, payload, rho=rho)
    settings = VDCSettings(
        Gamma=tuple(np.full(4, 200.0) for _ in robots),
        object_estimate=obj,
        body_estimates=bodies,
        adapt=adapt,
    )
    return PaperVDC(robots, payload, brahmi2013_trajectory(), settings)


@pytest.mark.parametrize("n_robots", [2, 3])
def test_required_velocity_derivatives_match_finite_differences(n_robots: int) -> None:
    """dζ_r, dV_r of every body and the object's dV_O_r are the exact time derivatives of ζ_r,
    V_r, V_O_r along a motion of the closed chain (central differences of a plant trajectory)."""
    rng = np.random.default_rng(20 + n_robots)
    robots, payload, q = assembled(n_robots)
    plant = Plant(robots, payload)
    zeta = [rng.normal(scale=0.3, size=4) for _ in robots]
    V_o = rng.normal(scale=0.3, size=4)
    state = plant.project_velocities(plant.initial_state(q, X0 + 1e-3, zeta, V_o, t=0.7))
    tau = [rng.normal(scale=3.0, size=4) for _ in robots]
    h = 1e-4
    # trajectory samples at t0 - 2h .. t0 + 2h: integrate from t0 - 2h with fine RK4 steps
    samples = [state]
    for _ in range(4):
        s = samples[-1]
        for _ in range(10):
            s = plant.step(s, tau, h / 10)
        samples.append(s)

    def required(s):  # type: ignore[no-untyped-def]
        c = _controller(robots, payload, adapt=False)
        m = plant.measure(s)
        c.step(s.t, m)
        out = []
        for i, robot in enumerate(robots):
            d = c.step_details(i)
            mo = chain_motion(robot, d["q"], d["zeta"], d["zeta_r"], d["dzeta_r"])
            out.append((d["zeta_r"], d["dzeta_r"], mo.V_r, mo.dV_r))
        V_o_r = c.diagnostics().V_o_r
        obj = object_body_motion(m.X_o, m.V_o, V_o_r, np.zeros(4))
        return out, obj.V_O_r

    vals = [required(s) for s in samples]
    _, t0 = vals[2], samples[2].t
    assert abs(t0 - 0.7 - 2 * h) < 1e-12
    for i in range(n_robots):
        f = [v[0][i] for v in vals]
        fd = (f[0][0] - 8 * f[1][0] + 8 * f[3][0] - f[4][0]) / (12 * h)
        np.testing.assert_allclose(f[2][1], fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))
        fdV = (f[0][2] - 8 * f[1][2] + 8 * f[3][2] - f[4][2]) / (12 * h)
        np.testing.assert_allclose(f[2][3], fdV, rtol=0, atol=1e-7 * max(1.0, np.abs(fdV).max()))
    # object: dV_O_r from the step's V_o_r, dV_o_r (recomputed) against differences of V_O_r
    m = plant.measure(samples[2])
    X_d, V_d, A_d = brahmi2013_trajectory().evaluate(t0)
    V_o_r, dV_o_r = object_required_velocity(X_d, V_d, A_d, m.X_o, m.V_o, 180.0)
    obj = object_body_motion(m.X_o, m.V_o, V_o_r, dV_o_r)
    fo = [v[1] for v in vals]
    fdo = (fo[0] - 8 * fo[1] + 8 * fo[3] - fo[4]) / (12 * h)
    np.testing.assert_allclose(obj.dV_O_r, fdo, rtol=0, atol=1e-7 * max(1.0, np.abs(fdo).max()))


def test_required_reduced_motion_singular_and_redundant() -> None:
    robot = li_ge_wang_2008()
    q = np.array([0.0, 0.0, 0.3, 0.2, np.pi / 2])  # cos q2 = 0: det J = -d L2 cos q2 = 0
    with pytest.raises(SingularityError, match="condition number") as info:
        required_reduced_motion(
            task_jacobian(robot, q), np.zeros((4, 4)), np.ones(4), np.ones(4), time=2.5
        )
    assert info.value.time == 2.5
    rng = np.random.default_rng(8)
    r = lifter()
    q = random_q(r, rng)
    J = task_jacobian(r, q)
    V = rng.normal(size=4)
    dJ = rng.normal(size=(4, 5))
    zeta_r, dzeta_r = required_reduced_motion(J, dJ, V, 2 * V)
    np.testing.assert_allclose(J @ zeta_r, V, atol=1e-12)
    np.testing.assert_allclose(zeta_r, np.linalg.pinv(J) @ V, atol=1e-12)
    # The exact derivative (docs/deviations.md (p)): J dζ_r + dJ ζ_r = dV_g_r; it is checked
    # against finite differences along a trajectory in tests/test_control_sixdof.py.
    np.testing.assert_allclose(J @ dzeta_r + dJ @ zeta_r, 2 * V, atol=1e-12)
    with pytest.raises(SingularityError, match="columns"):
        required_reduced_motion(np.ones((4, 3)), np.ones((4, 3)), V, V)


# --------------------------------------------------------------------------------------------
# the controller's step against the pure function
# --------------------------------------------------------------------------------------------


def random_measurement(
    robots: tuple[MobileManipulator, ...],
    q: tuple[np.ndarray, ...],
    rng: np.random.Generator,
    t: float,
) -> Measurement:
    return Measurement(
        t=t,
        q=tuple(qi + rng.normal(scale=1e-3, size=qi.shape) for qi in q),
        zeta=tuple(rng.normal(scale=0.2, size=r.n_dof) for r in robots),
        X_o=X0 + rng.normal(scale=1e-3, size=4),
        V_o=rng.normal(scale=0.2, size=4),
    )


@pytest.mark.parametrize("n_robots", [2, 3, "mixed"])
@pytest.mark.parametrize("name", ["paper", "zhu"])
def test_controller_step_equals_pure_recursion(n_robots: int | str, name: str) -> None:
    """The batched step gives the same torques as vdc_recursion from the step's own ζ_r, dζ_r,
    θ̂ and tip load, and its ζ_r solves J_i ζ_r = W_i^T V_o_r (checked with the payload's and the
    kinematics' reference functions). "mixed": a redundant robot with a prismatic joint between
    two reference robots (two stacks, non-consecutive members, a pseudo-inverse)."""
    if n_robots == "mixed":
        rng = np.random.default_rng(33)
        robots = (li_ge_wang_2008("a"), lifter("b"), li_ge_wang_2008("c"))
        payload = reference_system(3)[1]
        q = tuple(random_q(r, rng) for r in robots)
    else:
        assert isinstance(n_robots, int)
        rng = np.random.default_rng(30 + n_robots)
        robots, payload, q = assembled(n_robots)
    c = make_controller(name, robots, payload, brahmi2013_trajectory())
    assert isinstance(c, PaperVDC | ZhuVDC)
    c.start_tolerance = np.inf  # random measurements: the algebra, not a start
    m = random_measurement(robots, q, rng, 0.0)
    c.reset(m)
    for k in range(3):  # a few steps, so that θ̂ has moved away from θ̂(0)
        m = random_measurement(robots, q, rng, 1.3 + k * 1e-3)
        cmd = c.step(m.t, m)
    diag = c.diagnostics()
    V_g_r = grasp_velocities(payload, m.X_o, diag.V_o_r)
    for i, robot in enumerate(robots):
        d = c.step_details(i)
        np.testing.assert_allclose(task_jacobian(robot, m.q[i]) @ d["zeta_r"], V_g_r[i], atol=1e-12)
        np.testing.assert_allclose(d["theta_hat"], diag.theta_hat_bodies[i])
        if name == "paper":
            np.testing.assert_allclose(d["tip"], diag.f_d[i] + 200.0 * diag.s[i], atol=1e-12)
            extra = {}
        else:
            np.testing.assert_allclose(d["tip"], diag.f_d[i], atol=1e-12)
            extra = {
                "K_bodies": np.tile(np.eye(6) * 200.0, (robot.n_bodies, 1, 1)),
                "joint_damping": np.full(robot.n_dof, 50.0),
            }
        ref = vdc_recursion(
            robot, m.q[i], m.zeta[i], d["zeta_r"], d["dzeta_r"], d["theta_hat"], d["tip"], **extra
        )
        # A redundant robot's 4-DoF step has no self-motion damping (docs/deviations.md (e)).
        np.testing.assert_allclose(cmd.tau[i], ref.tau, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(d["F_cut"], ref.F_cut, rtol=1e-12, atol=1e-10)
    # the grasp wrenches reproduce the object's required wrench: W f_d = F_o_r (eqs. 8, 17)
    X_d, V_d, A_d = brahmi2013_trajectory().evaluate(m.t)
    V_o_r, dV_o_r = object_required_velocity(X_d, V_d, A_d, m.X_o, m.V_o, 180.0)
    np.testing.assert_allclose(diag.V_o_r, V_o_r, atol=1e-13)
    obj = object_body_motion(m.X_o, m.V_o, V_o_r, dV_o_r)
    F_O = regressor(obj.dV_O_r, obj.V_O_r, obj.omega, obj.g_O) @ diag.theta_hat_object
    if name == "zhu":
        F_O = F_O + 200.0 * (obj.V_O_r - obj.V_O)
    F_o_r = object_task_wrench(obj.R_WO, F_O)
    W = grasp_map_blocks(payload, m.X_o)
    np.testing.assert_allclose(np.einsum("nij,nj->i", W, diag.f_d), F_o_r, rtol=1e-12, atol=1e-10)


def test_controller_ignores_true_inertias() -> None:
    """Two controllers with the same estimates on robots whose TRUE inertias differ command the
    same torques: the controller reads the geometry only."""
    rng = np.random.default_rng(40)
    robots, payload, q = assembled(2)
    heavy = tuple(
        li_ge_wang_2008(name=f"robot{i}", platform_mass=60.0, link_masses=(9.0, 7.0))
        for i in range(2)
    )
    heavy_payload = Payload(RigidBodyInertia(5.0, np.zeros(3), 3 * np.eye(3)), payload.grasps, 4)
    obj, bodies = default_estimates(robots, payload)

    def build(rs, pl):  # type: ignore[no-untyped-def]
        s = VDCSettings(Gamma=(np.full(4, 200.0),) * 2, object_estimate=obj, body_estimates=bodies)
        return PaperVDC(rs, pl, brahmi2013_trajectory(), s)

    a, b = build(robots, payload), build(heavy, heavy_payload)
    for k in range(3):
        m = random_measurement(robots, q, rng, k * 1e-3)
        ta, tb = a.step(m.t, m).tau, b.step(m.t, m).tau
        for x, y in zip(ta, tb, strict=True):
            np.testing.assert_array_equal(x, y)


def test_feedback_sign_flips_only_the_grasp_feedback() -> None:
    """feedback_sign = -1 (the paper's printed - Γ s) changes the tip load from f_d + Γ s to
    f_d - Γ s and nothing else; other values are refused."""
    robots = tuple(li_ge_wang_2008(name=f"robot{i}") for i in range(2))
    payload = brahmi2013_payload()
    q = (
        np.array([-0.5, 0.1, np.pi / 2, -np.pi / 2, 0.0]),
        np.array([2.5, 0.1, np.pi / 2, np.pi / 2, 0.0]),
    )
    obj, bodies = default_estimates(robots, payload)
    rng = np.random.default_rng(21)
    m = random_measurement(robots, q, rng, 0.0)
    tips = {}
    for sign in (1.0, -1.0):
        s = VDCSettings(
            Gamma=(np.full(4, 200.0),) * 2,
            object_estimate=obj,
            body_estimates=bodies,
            feedback_sign=sign,
        )
        ctrl = PaperVDC(robots, payload, brahmi2013_trajectory(), s)
        ctrl.step(m.t, m)
        d = ctrl.diagnostics(power_flows=False)
        tips[sign] = (ctrl.step_details(0)["tip"], d.f_d[0], d.s[0])
    (tip_p, fd, s_p), (tip_m, fd_m, s_m) = tips[1.0], tips[-1.0]
    np.testing.assert_array_equal(fd, fd_m)
    np.testing.assert_array_equal(s_p, s_m)
    assert np.max(np.abs(s_p)) > 0.0
    np.testing.assert_allclose(tip_p, fd + 200.0 * s_p, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(tip_m, fd - 200.0 * s_p, rtol=1e-13, atol=1e-12)
    with pytest.raises(ConfigError, match="feedback_sign"):
        VDCSettings(
            Gamma=(np.full(4, 200.0),) * 2,
            object_estimate=obj,
            body_estimates=bodies,
            feedback_sign=0.5,
        )


def test_control_package_does_not_import_the_plant() -> None:
    code = (
        "import sys, comanip.control\n"
        "bad = [m for m in ('comanip.plant', 'comanip.compiled', 'pinocchio')\n"
        "       if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------------------------
# acceptance 2: virtual power flows cancel at every cut
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["reference", "lifter"])
def test_power_flows_cancel_at_every_cut(kind: str) -> None:
    """Random state, random estimates (inside their bounds), random required motion and tip
    load: the commanded torques τ follow from the recursion. The ACTUAL motion is a random
    acceleration ζ̇ with the grasp wrench f that the true dynamics (the plant) needs to produce
    it under τ; the actual cut forces are the recursion's with θ_true, ζ_r = ζ, dζ_r = ζ̇ and f
    (exact by acceptance 1). Then at every cut the virtual power computed from the parent and
    from the child side agree, and each body's virtual power telescopes between its cuts."""
    rng = np.random.default_rng(50)
    make = li_ge_wang_2008 if kind == "reference" else lifter
    robots = tuple(make(f"r{i}") for i in range(3))
    payload = Payload(RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(3, 0.5), 4)
    plant = Plant(robots, payload)
    worst = 0.0
    for trial in range(30):
        i = trial % 3
        robot = robots[i]
        q = random_q(robot, rng)
        zeta, zeta_r, dzeta_r = (rng.normal(size=robot.n_dof) for _ in range(3))
        th = true_theta(robot)
        bounds = [parameter_bounds(t) for t in th]
        theta_hat = np.array([rng.uniform(b.lower, b.upper) for b in bounds])
        tip = rng.normal(scale=5.0, size=4)
        cmd = vdc_recursion(robot, q, zeta, zeta_r, dzeta_r, theta_hat, tip)
        dzeta = rng.normal(size=robot.n_dof)
        J_i = plant.grasp_jacobian(i, q)
        u_free = plant.inverse_dynamics(i, q, zeta, dzeta, np.zeros(4))
        f = np.linalg.lstsq(J_i.T, cmd.u - u_free, rcond=None)[0]
        if robot.n_dof > 4:  # a redundant robot cannot realise every ζ̇: project it
            dzeta = dzeta + np.linalg.solve(
                plant.reduced_dynamics(i, q, zeta)[0], cmd.u - u_free - J_i.T @ f
            )
            u_free = plant.inverse_dynamics(i, q, zeta, dzeta, np.zeros(4))
            f = np.linalg.lstsq(J_i.T, cmd.u - u_free, rcond=None)[0]
        np.testing.assert_allclose(plant.inverse_dynamics(i, q, zeta, dzeta, f), cmd.u, atol=1e-9)
        act = vdc_recursion(robot, q, zeta, zeta, dzeta, th, f)
        dF = cmd.F_cut - act.F_cut
        p = cut_power_flows(robot, cmd.motion, zeta, zeta_r, dF, J_i @ (zeta_r - zeta), tip - f)
        scale = float(np.max(np.abs(p))) + 1.0
        worst = max(worst, float(np.max(np.abs(p[:, 0] - p[:, 1]))) / scale)
        # each body: (V_r - V)^T (F*_r - F*) = p_k(child side) - p_{k+1}(parent side)
        e = cmd.motion.V_r - cmd.motion.V
        for k in range(robot.n_bodies):
            body = e[k] @ (cmd.F_star_r[k] - act.F_star_r[k])
            assert abs(body - (p[k, 1] - p[k + 1, 0])) < 1e-11 * scale
        total = np.sum(np.einsum("ki,ki->k", e[: robot.n_bodies], cmd.F_star_r - act.F_star_r))
        assert abs(total - (p[0, 1] - p[-1, 0])) < 1e-11 * scale
    assert worst < 1e-13


def test_power_flows_detect_a_joint_torque_mismatch() -> None:
    """If the actual joint torque differs from the commanded one, the joint cut no longer
    balances, by exactly Δq̇ (τ_r - τ): the check can fail."""
    rng = np.random.default_rng(51)
    robot = li_ge_wang_2008()
    q = random_q(robot, rng)
    zeta, zeta_r = rng.normal(size=4), rng.normal(size=4)
    cmd = vdc_recursion(robot, q, zeta, zeta_r, np.zeros(4), true_theta(robot), np.zeros(4))
    dF = np.zeros((4, 6))
    dF[2, 4] = -0.7  # joint 2 (axis -y): τ_r - τ = z^T dF = 0.7
    p = cut_power_flows(robot, cmd.motion, zeta, zeta_r, dF)
    assert abs((p[2, 1] - p[2, 0]) - (zeta_r[3] - zeta[3]) * 0.7) < 1e-12
    np.testing.assert_allclose(p[[0, 1, 3], 0], p[[0, 1, 3], 1], atol=1e-15)


# --------------------------------------------------------------------------------------------
# estimates, settings and the registry
# --------------------------------------------------------------------------------------------


def test_default_estimates_follow_design() -> None:
    robots, payload = reference_system(3)
    obj, bodies = default_estimates(robots, payload)
    th_o = payload.inertia.theta()
    np.testing.assert_allclose(obj.theta0, 0.5 * th_o)
    np.testing.assert_allclose(obj.bounds.lower, np.minimum(0.1 * th_o, 3 * th_o) - 0.05)
    np.testing.assert_allclose(obj.bounds.upper, np.maximum(0.1 * th_o, 3 * th_o) + 0.05)
    assert obj.rho == 10.0
    assert len(bodies) == 3
    for robot, est in zip(robots, bodies, strict=True):
        assert len(est) == robot.n_bodies
        for e, th in zip(est, true_theta(robot), strict=True):
            assert e.bounds.contains(th)
            np.testing.assert_allclose(e.theta0, 0.5 * th)
            assert e.bounds.lower[0] > 0.0  # masses stay positive
    with pytest.raises(ConfigError, match="initial_factor"):
        default_estimates(robots, payload, initial_factor=5.0)


def test_body_estimate_validation() -> None:
    b = parameter_bounds(np.ones(13))
    with pytest.raises(ConfigError, match=r"theta0\[0\] = 9 lies outside"):
        BodyEstimate(np.r_[9.0, np.ones(12)], b)
    with pytest.raises(DimensionError, match="shape"):
        BodyEstimate(np.ones(12), b)
    with pytest.raises(ConfigError, match="rho must be >= 0"):
        BodyEstimate(np.ones(13), b, -1.0)
    e = BodyEstimate(np.ones(13), b, 2.0)
    np.testing.assert_array_equal(e.rho_vector(), np.full(13, 2.0))
    assert e.with_rho(0.0).rho == 0.0


def test_settings_mismatches_raise_config_error() -> None:
    robots, payload = reference_system(2)
    obj, bodies = default_estimates(robots, payload)
    traj = brahmi2013_trajectory()
    with pytest.raises(ConfigError, match="Gamma"):
        PaperVDC(
            robots,
            payload,
            traj,
            VDCSettings(Gamma=(np.ones(4),), object_estimate=obj, body_estimates=bodies),
        )
    with pytest.raises(ConfigError, match="body_estimates"):
        PaperVDC(
            robots,
            payload,
            traj,
            VDCSettings(Gamma=(np.ones(4),) * 2, object_estimate=obj, body_estimates=bodies[:1]),
        )
    with pytest.raises(ConfigError, match="lam"):
        VDCSettings(lam=-1.0, Gamma=(np.ones(4),) * 2, object_estimate=obj, body_estimates=bodies)
    with pytest.raises(ConfigError, match="grasps"):
        PaperVDC(
            robots[:1],
            payload,
            traj,
            VDCSettings(Gamma=(np.ones(4),), object_estimate=obj, body_estimates=bodies[:1]),
        )
    c = _controller(robots, payload)
    with pytest.raises(DimensionError, match="one q and one zeta per robot"):
        c.step(0.0, Measurement(0.0, (np.zeros(5),), (np.zeros(4),), X0, np.zeros(4)))
    with pytest.raises(RuntimeError, match="step first"):
        c.diagnostics()


def test_singular_configuration_raises_with_time() -> None:
    robots, payload, q = assembled(2)
    c = _controller(robots, payload)
    bad = (q[0], np.array([*q[1][:4], np.pi / 2]))
    m = Measurement(0.25, bad, (np.zeros(4),) * 2, X0, np.zeros(4))
    with pytest.raises(SingularityError) as info:
        c.step(0.25, m)
    assert info.value.time == 0.25


def test_registry_builds_every_controller_and_rejects_unknown_keys() -> None:
    robots, payload, q = assembled(2)
    traj = brahmi2013_trajectory()
    m = Measurement(0.0, q, (np.zeros(4),) * 2, X0, np.zeros(4))
    assert set(CONTROLLERS) == {"paper", "zhu", "fixed", "oracle", "pd"}
    truth = TruthEstimates.from_models(robots, payload)
    for name, factory in CONTROLLERS.items():
        c = factory(robots, payload, traj, dict(CONTROLLER_OPTIONS[name]), truth)
        c.reset(m)
        cmd = c.step(0.0, m)
        assert len(cmd.tau) == 2 and all(np.all(np.isfinite(t)) for t in cmd.tau)
        assert c.period == 1e-3
        d = c.diagnostics()
        assert d.f_d.shape == (2, 4) and d.s.shape == (2, 4)
        with pytest.raises(ConfigError, match=r"unknown option 'gama'.*allowed keys: .*period"):
            factory(robots, payload, traj, {"gama": 1.0}, truth)
    oracle = make_controller("oracle", robots, payload, traj)
    d = (oracle.step(0.0, m), oracle.diagnostics())[1]
    np.testing.assert_allclose(d.theta_hat_object, payload.inertia.theta())
    with pytest.raises(ConfigError, match="unknown controller 'nope'"):
        make_controller("nope", robots, payload, traj)
    with pytest.raises(ConfigError, match="conflicts with 'estimates'"):
        make_controller(
            "paper", robots, payload, traj, {"rho": 1.0, "estimates": estimates_from_truth(truth)}
        )
    with pytest.raises(ConfigError, match="Gamma"):
        make_controller("paper", robots, payload, traj, {"Gamma": [1.0, 2.0]})
    # Gamma per robot, load weights, explicit estimates, ESTIMATE_OPTIONS keys
    c = make_controller(
        "paper",
        robots,
        payload,
        traj,
        {"Gamma": [[1, 2, 3, 4], [5, 6, 7, 8]], "load_weights": [0.3, 0.7]},
    )
    c.step(0.0, m)
    assert set(ESTIMATE_OPTIONS) == {"initial_factor", "rho", "low", "high", "margin"}
    c = make_controller("paper", robots, payload, traj, {"initial_factor": 1.0})
    c.step(0.0, m)
    np.testing.assert_allclose(c.diagnostics().theta_hat_object, payload.inertia.theta())


def test_load_weights_and_internal_setpoint() -> None:
    """α shifts the weight share (robot 2 carries 3 times robot 1's load) and f_int adds only
    internal wrench: W f_d is unchanged."""
    robots, payload, q = assembled(2)
    traj = brahmi2013_trajectory()
    m = Measurement(0.0, q, (np.zeros(4),) * 2, X0, np.zeros(4))
    base = make_controller("fixed", robots, payload, traj)
    base.step(0.0, m)
    f0 = base.diagnostics().f_d
    c = make_controller("fixed", robots, payload, traj, {"load_weights": [0.25, 0.75]})
    c.step(0.0, m)
    f1 = c.diagnostics().f_d
    assert abs(f1[1, 2] / f1[0, 2] - 3.0) < 1e-9
    squeeze = np.array([[10.0, 0, 0, 0], [-10.0, 0, 0, 0]])
    c = make_controller("fixed", robots, payload, traj, {"f_int": squeeze.tolist()})
    c.step(0.0, m)
    f2 = c.diagnostics().f_d
    np.testing.assert_allclose(f2 - f0, squeeze, atol=1e-12)
    W = grasp_map_blocks(payload, X0)
    np.testing.assert_allclose(
        np.einsum("nij,nj->i", W, f2), np.einsum("nij,nj->i", W, f0), atol=1e-12
    )
