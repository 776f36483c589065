"""The compiled controller step (comanip.control._kernels) against the readable oracles.

Every controller's step (``paper``, ``zhu``, ``fixed``, ``oracle``, ``pd``) and the safe stop run
in one compiled kernel. Here each is recomputed from the readable functions it replaces --
``object_required_velocity``, ``object_body_motion``, ``regressor`` and ``object_task_wrench``
for the object, the payload's grasp maps, load distribution and internal part,
``chain_motion``/``task_jacobian``/``task_jacobian_rate``/``required_reduced_motion``/
``vdc_recursion`` per robot, ``adaptation.projected_step`` -- at random states (random q, ζ,
object state, estimates drawn inside their bounds), for the reference robot and arms with 1, 2,
3 and 6 joints mixing revolute and prismatic joints about oblique axes, N = 1, 2, 3, 5, with
grasps released and left open. The torques, required velocities, the estimates after the step
and the diagnostics must agree to 1e-10 (relative for large values).
"""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from comanip.adaptation import projected_step
from comanip.control import GraspPD, PaperVDC, SafeStop, ZhuVDC, make_controller
from comanip.control.recursion import actuator_torques as oracle_torques
from comanip.control.recursion import (
    backward_recursion,
    body_gravity,
    generalized_forces,
    object_body_motion,
    object_required_velocity,
    object_task_wrench,
    required_reduced_motion,
    tip_wrench,
    vdc_recursion,
)
from comanip.errors import ConfigError, SingularityError
from comanip.payload import (
    Payload,
    brahmi2013_payload,
    circular_grasps,
    grasp_map_blocks,
    grasp_poses,
    grasp_velocity_drift,
)
from comanip.rigid_body import N_PARAMETERS, RigidBodyInertia, gravity_wrench, regressor
from comanip.robots import (
    Arm,
    DifferentialDrivePlatform,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    chain_motion,
    li_ge_wang_2008,
    task_jacobian,
    task_jacobian_rate,
)
from comanip.robots.kinematics import chain_poses
from comanip.signals import Measurement
from comanip.spatial import rot_x, rot_y, rot_z, wrap_angle, yaw_of
from comanip.trajectories import brahmi2013_trajectory

RTOL = ATOL = 1e-10

# --------------------------------------------------------------------------------------------
# robots: the reference one and arms of 1, 2, 3 and 6 joints with oblique axes
# --------------------------------------------------------------------------------------------


def _unit(v: list[float]) -> np.ndarray:
    a = np.array(v, dtype=float)
    return a / np.linalg.norm(a)


def arm_robot(name: str, kinds: str, seed: int) -> MobileManipulator:
    """A robot whose arm has one joint per letter of ``kinds`` (R revolute, P prismatic), with
    oblique axes, tilted fixed transforms, off-axis mass centres and full inertia tensors."""
    rng = np.random.default_rng(seed)
    joints, links = [], []
    for j, kind in enumerate(kinds):
        axis = _unit([0.0, 0.0, 1.0] if j == 0 else list(rng.normal(size=3)))
        origin = Transform(
            rot_x(rng.uniform(-0.4, 0.4)) @ rot_y(rng.uniform(-0.4, 0.4)),
            np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.1, 0.4)]),
        )
        jt = JointType.PRISMATIC if kind == "P" else JointType.REVOLUTE
        joints.append(Joint(f"j{j}", jt, axis, origin))
        # a full tensor: principal moments in [0.1, 0.2] (triangle inequality) rotated
        R = rot_x(rng.uniform(-1, 1)) @ rot_y(rng.uniform(-1, 1)) @ rot_z(rng.uniform(-1, 1))
        inertia = R @ np.diag(rng.uniform(0.1, 0.2, 3)) @ R.T
        links.append(
            Link(
                f"l{j}",
                RigidBodyInertia(rng.uniform(0.5, 2.0), rng.normal(scale=0.1, size=3), inertia),
            )
        )
    arm = Arm(tuple(joints), tuple(links), tip=Transform(rot_z(0.3), np.array([0.5, 0.05, 0.1])))
    platform = DifferentialDrivePlatform(
        0.25, 0.35, RigidBodyInertia(9.0, np.array([0.2, 0.05, 0.1]), np.diag([3.0, 4.0, 5.0]))
    )
    return MobileManipulator(name, platform, arm, Transform(rot_z(0.2), np.array([0.3, 0.1, 0.25])))


def robot_of(kind: str, name: str, seed: int) -> MobileManipulator:
    if kind == "ref":
        return li_ge_wang_2008(name)
    return arm_robot(name, kind, seed)


def payload_of(n: int) -> Payload:
    if n == 2:
        return brahmi2013_payload()
    return Payload(RigidBodyInertia(1.5, np.zeros(3), np.eye(3)), circular_grasps(n, 0.6, 0.05), 4)


# Systems: robot kinds per grasp (R revolute, P prismatic; "ref" the reference robot).
SYSTEMS = {
    "ref-2": ("ref", "ref"),
    "ref-1": ("ref",),
    "mixed-3": ("ref", "RPR", "RRRPRR"),
    "oblique-5": ("RR", "PRR", "ref", "RRRPRR", "RPR"),
}


def random_state(
    robots: tuple[MobileManipulator, ...], rng: np.random.Generator, t: float
) -> Measurement:
    q = []
    for r in robots:
        qi = rng.uniform(-1.2, 1.2, r.nq)
        qi[:2] = rng.uniform(-3.0, 3.0, 2)
        q.append(qi)
    N = len(robots)
    return Measurement(
        t=t,
        q=tuple(q),
        zeta=tuple(rng.normal(scale=0.3, size=r.n_dof) for r in robots),
        X_o=np.array([*rng.uniform(-2.0, 2.0, 3), rng.uniform(-np.pi, np.pi)]),
        V_o=rng.normal(scale=0.3, size=4),
        grasp_wrenches=rng.normal(scale=2.0, size=(N, 4)),
    )


# --------------------------------------------------------------------------------------------
# the readable oracle of one VDC step
# --------------------------------------------------------------------------------------------


def active_right_inverse(W: np.ndarray, alpha: np.ndarray, active: np.ndarray) -> np.ndarray:
    """W⁺ = Λ_a W_a^T (W_a Λ_a W_a^T)^{-1} of the active grasps, zero rows for the others,
    shape (N, 4, 4): f_i = W⁺_i F (paper eq. 8, docs/reconfiguration.md)."""
    out = np.zeros((len(W), 4, 4))
    if not active.any():
        return out
    G = sum(alpha[i] * W[i] @ W[i].T for i in np.flatnonzero(active))
    Ginv = np.linalg.inv(G)
    for i in np.flatnonzero(active):
        out[i] = alpha[i] * W[i].T @ Ginv
    return out


def internal(W: np.ndarray, active: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``f - W⁺ W f`` over the active grasps with the Moore-Penrose W⁺ (np.linalg.pinv)."""
    out = np.zeros_like(f)
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return out
    Wa = np.hstack([W[i] for i in idx])  # (4, 4 n_a)
    fa = np.concatenate([f[i] for i in idx])
    fi = fa - np.linalg.pinv(Wa) @ (Wa @ fa)
    out[idx] = fi.reshape(-1, 4)
    return out


@dataclass
class OracleStep:
    tau: list[np.ndarray]
    zeta_r: list[np.ndarray]
    dzeta_r: list[np.ndarray]
    F_cut: list[np.ndarray]
    f_d: np.ndarray
    s: np.ndarray
    V_o_r: np.ndarray
    theta_next: np.ndarray
    f_internal: np.ndarray


def oracle_vdc_step(
    c: PaperVDC | ZhuVDC,
    m: Measurement,
    theta: np.ndarray,
    active: np.ndarray,
    commanded: np.ndarray,
    f_internal: np.ndarray,
) -> OracleStep:
    """One step of the VDC (vdc module docstring, steps 1-6) from the readable functions."""
    robots, payload = c.robots, c.payload
    N = len(robots)
    nominal = bool(active.all() and commanded.all())
    zhu = isinstance(c, ZhuVDC)
    offsets = np.cumsum([1] + [r.n_bodies for r in robots])
    X_d, V_d, A_d = c.trajectory.evaluate(m.t)
    V_o_r, dV_o_r = object_required_velocity(X_d, V_d, A_d, m.X_o, m.V_o, c.lam)
    obj = object_body_motion(m.X_o, m.V_o, V_o_r, dV_o_r, c.gravity)
    Y_o = regressor(obj.dV_O_r, obj.V_O_r, obj.omega, obj.g_O)
    F_O = Y_o @ theta[0]
    if zhu:
        F_O = F_O + c.settings.K_object * (obj.V_O_r - obj.V_O)
    F_o_r = object_task_wrench(obj.R_WO, F_O)
    W = grasp_map_blocks(payload, m.X_o)
    act = np.ones(N, bool) if nominal else active
    alpha = c._alpha
    f_d = np.einsum("nij,j->ni", active_right_inverse(W, alpha, act), F_o_r)
    if c.f_int is not None:
        f_d = f_d + internal(W, act, c.f_int)
    tip_load = f_d.copy()
    f_int_next = f_internal.copy()
    gain = getattr(c.settings, "internal_force_gain", 0.0)
    if gain > 0.0 and m.grasp_wrenches is not None:
        f_int_next = internal(W, act, f_internal + gain * (f_d - m.grasp_wrenches))
        tip_load = f_d + f_int_next
    V_g_r = np.einsum("nji,j->ni", W, V_o_r)
    dV_g_r = np.einsum("nji,j->ni", W, dV_o_r) + grasp_velocity_drift(payload, m.X_o, m.V_o, V_o_r)
    s_theta = np.zeros_like(theta)
    s_theta[0] = Y_o.T @ (obj.V_O_r - obj.V_O)
    out = OracleStep([], [], [], [], f_d, np.zeros((N, 4)), V_o_r, theta.copy(), f_int_next)
    for i, robot in enumerate(robots):
        q, zeta = m.q[i], m.zeta[i]
        J_i = task_jacobian(robot, q)
        dJ_i = task_jacobian_rate(robot, q, zeta)
        vg, dvg = V_g_r[i].copy(), dV_g_r[i].copy()
        if not nominal and not active[i] and commanded[i]:
            # position feedback on the own grasp (docs/reconfiguration.md)
            R_E = chain_poses(robot, q).R_W[-1]
            p_E = chain_poses(robot, q).p_W[-1]
            target = grasp_poses(payload, m.X_o)[i]
            e = np.array([*(target[:3] - p_E), wrap_angle(target[3] - yaw_of(R_E))])
            vg = vg + c.lam * e
            dvg = dvg + c.lam * (W[i].T @ m.V_o - J_i @ zeta)
        out.s[i] = vg - J_i @ zeta
        zeta_r, dzeta_r = required_reduced_motion(J_i, dJ_i, vg, dvg, c.max_condition, m.t)
        if J_i.shape[1] > J_i.shape[0]:
            # The compiled 4-DoF step keeps the minimum-norm derivative for a redundant robot
            # (docs/deviations.md (e)): J⁺ (dV_g_r - dJ_i ζ_r), without the null-space term of
            # d(J⁺) that the readable (6-DoF) resolution adds.
            dzeta_r = np.linalg.pinv(J_i) @ (dvg - dJ_i @ zeta_r)
        th = theta[offsets[i] : offsets[i + 1]]
        if zhu:
            extra = {
                "K_bodies": np.array([np.diag(k) for k in c.settings.K_bodies[i]]),
                "joint_damping": c.settings.joint_damping[i],
            }
            tip = tip_load[i]
        else:
            extra = {}
            tip = tip_load[i] + c._Gamma[i] * out.s[i]
        rec = vdc_recursion(robot, q, zeta, zeta_r, dzeta_r, th, tip, gravity=c.gravity, **extra)
        commanded_i = nominal or commanded[i]
        out.tau.append(rec.tau if commanded_i else np.zeros_like(rec.tau))
        out.zeta_r.append(zeta_r)
        out.dzeta_r.append(dzeta_r)
        out.F_cut.append(rec.F_cut)
        assert rec.motion.V_r is not None
        nb = robot.n_bodies
        e_b = rec.motion.V_r[:nb] - rec.motion.V[:nb]
        if commanded_i:
            s_theta[offsets[i] : offsets[i + 1]] = np.einsum("kij,ki->kj", rec.Y, e_b)
    if not active.any():
        s_theta[0] = 0.0  # the object's estimate is frozen when no grasp carries it
    if c.adapt:
        out.theta_next = projected_step(
            theta.ravel(), s_theta.ravel(), c._rho, c.bounds, c.period
        ).reshape(theta.shape)
    return out


def assert_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Equal to 1e-10 relative to the array's scale: the kernels reorder the float operations,
    so an entry that is a cancelling sum of large terms (a cut force of a few N among 1e5 N at
    a random state with a huge required acceleration) differs by round-off of the large terms,
    not of the entry."""
    scale = max(1.0, float(np.max(np.abs(expected), initial=0.0)))
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=ATOL * scale, err_msg=what)


# (controller, options) of the cases; "fixed" and "oracle" are PaperVDC with adaptation off.
VDC_CASES = {
    "paper": {},
    "zhu": {},
    "fixed": {},
    "oracle": {},
    "paper-fint": {"internal_force_gain": 0.3},  # f_int set below, feedback on wrenches
}


def build(name: str, system: str, seed: int) -> PaperVDC | ZhuVDC:
    robots = tuple(robot_of(k, f"r{i}", seed + i) for i, k in enumerate(SYSTEMS[system]))
    payload = payload_of(len(robots))
    base = name.split("-")[0]
    options = dict(VDC_CASES[name])
    if "internal_force_gain" in options:
        rng = np.random.default_rng(seed)
        options["f_int"] = rng.normal(size=(len(robots), 4)).tolist()
        options["load_weights"] = rng.uniform(0.3, 1.0, len(robots)).tolist()
    c = make_controller(base, robots, payload, brahmi2013_trajectory(), options)
    assert isinstance(c, PaperVDC | ZhuVDC)
    c.start_tolerance = np.inf  # random states: the algebra, not a start
    return c


def masks(N: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Every other state all active; otherwise a random grasp released (not active, not
    commanded) and/or one left open but driven (not active, commanded)."""
    active = np.ones(N, bool)
    commanded = np.ones(N, bool)
    if k % 2 == 1:
        i = rng.integers(N)
        active[i] = False
        commanded[i] = bool(rng.integers(2))
        if N > 2 and rng.integers(2):
            j = (i + 1) % N
            active[j] = commanded[j] = False
    return active, commanded


@pytest.mark.slow
@pytest.mark.parametrize("system", list(SYSTEMS))
@pytest.mark.parametrize("name", list(VDC_CASES))
def test_vdc_step_equals_the_readable_oracle(name: str, system: str) -> None:
    """100 random states per (controller, system), every mask combination: torques, required
    velocities and accelerations, cut forces, f_d, s, the estimates after the step and the
    internal-wrench state equal the oracle's to 1e-10."""
    seed = 1000 + 17 * list(SYSTEMS).index(system) + list(VDC_CASES).index(name)
    rng = np.random.default_rng(seed)
    c = build(name, system, seed)
    N = len(c.robots)
    m0 = random_state(c.robots, rng, 0.0)
    c.reset(m0)
    lower, upper = c.bounds.lower.reshape(-1, 13), c.bounds.upper.reshape(-1, 13)
    checked = 0
    for k in range(100):
        t = (k + 1) * c.period
        m = random_state(c.robots, rng, t)
        theta = rng.uniform(lower, upper)
        c._theta_hat = theta.copy()
        active, commanded = masks(N, k, rng)
        c._reset_activity()
        for i in range(N):
            c.set_grasp_active(i, bool(active[i]))
            c.set_robot_commanded(i, bool(commanded[i]))
        f_internal = rng.normal(size=(N, 4)) if k % 3 == 0 else np.zeros((N, 4))
        c._f_internal = f_internal.copy()
        try:
            ref = oracle_vdc_step(c, m, theta, active, commanded, f_internal)
        except SingularityError:
            with pytest.raises(SingularityError):
                c.step(t, m)
            c._forget_time()
            continue
        cmd = c.step(t, m)
        checked += 1
        diag = c.diagnostics(power_flows=False)
        for i in range(N):
            d = c.step_details(i)
            assert_close(cmd.tau[i], ref.tau[i], f"tau[{i}] at state {k}")
            if commanded[i] or (active.all() and commanded.all()):
                assert_close(d["zeta_r"], ref.zeta_r[i], f"zeta_r[{i}] at state {k}")
                assert_close(d["dzeta_r"], ref.dzeta_r[i], f"dzeta_r[{i}] at state {k}")
                assert_close(d["F_cut"], ref.F_cut[i], f"F_cut[{i}] at state {k}")
                assert_close(diag.zeta_r[i], ref.zeta_r[i], f"diag zeta_r[{i}] at state {k}")
        assert_close(diag.f_d, ref.f_d, f"f_d at state {k}")
        assert_close(diag.s, ref.s, f"s at state {k}")
        assert_close(diag.V_o_r, ref.V_o_r, f"V_o_r at state {k}")
        assert_close(diag.theta_hat_object, theta[0], f"theta used at state {k}")
        assert_close(c.theta_hat, ref.theta_next, f"theta after the step at state {k}")
        assert_close(c._f_internal, ref.f_internal, f"internal-wrench state at state {k}")
        if name in ("fixed", "oracle"):
            np.testing.assert_array_equal(c.theta_hat, theta)
    assert checked >= 90  # nearly every random state is regular


# --------------------------------------------------------------------------------------------
# the grasp PD and the safe stop
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("system", list(SYSTEMS))
def test_pd_step_equals_the_readable_oracle(system: str) -> None:
    seed = 2000 + list(SYSTEMS).index(system)
    rng = np.random.default_rng(seed)
    robots = tuple(robot_of(k, f"r{i}", seed + i) for i, k in enumerate(SYSTEMS[system]))
    payload = payload_of(len(robots))
    c = make_controller("pd", robots, payload, brahmi2013_trajectory())
    assert isinstance(c, GraspPD)
    c.start_tolerance = np.inf
    N = len(robots)
    st = c.settings
    c.reset(random_state(robots, rng, 0.0))
    for k in range(100):
        t = (k + 1) * st.period
        m = random_state(robots, rng, t)
        active, commanded = masks(N, k, rng)
        c._reset_activity()
        for i in range(N):
            c.set_grasp_active(i, bool(active[i]))
            c.set_robot_commanded(i, bool(commanded[i]))
        nominal = bool(active.all() and commanded.all())
        cmd = c.step(t, m)
        X_d, V_d, _ = c.trajectory.evaluate(t)
        W = grasp_map_blocks(payload, m.X_o)
        act = np.ones(N, bool) if nominal else active
        weight = np.array([0.0, 0.0, st.object_theta[0] * st.gravity, 0.0])
        f_share = np.einsum("nij,j->ni", active_right_inverse(W, c._alpha, act), weight)
        X_gd = grasp_poses(payload, X_d)
        W_d = grasp_map_blocks(payload, X_d)
        diag = c.diagnostics()
        assert_close(diag.f_d, f_share, f"f_share at state {k}")
        for i, robot in enumerate(robots):
            poses = chain_poses(robot, m.q[i])
            R_E = poses.R_W[-1]
            X_g = np.array([*poses.p_W[-1], np.arctan2(R_E[1, 0], R_E[0, 0])])
            e_x = X_gd[i] - X_g
            e_x[3] = wrap_angle(e_x[3])
            s = W_d[i].T @ V_d - task_jacobian(robot, m.q[i]) @ m.zeta[i]
            assert_close(diag.s[i], s, f"s[{i}] at state {k}")
            tip = f_share[i] + st.Kp * e_x + st.Kd * s
            G_B = gravity_wrench(st.body_thetas[i], body_gravity(poses.R_W[: robot.n_bodies]))
            F_cut = backward_recursion(robot, poses, G_B, tip_wrench(R_E, tip))
            tau = oracle_torques(robot, generalized_forces(robot, F_cut))
            assert_close(cmd.tau[i], tau if commanded[i] else 0.0 * tau, f"tau[{i}] at {k}")


@pytest.mark.parametrize("kind", ["ref", "RPR", "RRRPRR", "P"])
def test_safe_stop_equals_the_readable_oracle(kind: str) -> None:
    rng = np.random.default_rng(3000 + len(kind))
    robot = robot_of(kind, "r", 7)
    theta = np.array([b.theta() for b in robot.body_inertias()]) * rng.uniform(0.5, 1.5)
    q_hold = rng.uniform(-1.0, 1.0, robot.nq)
    stop = SafeStop(robot, theta, q_hold)
    st = stop.settings
    for _ in range(100):
        q = rng.uniform(-1.2, 1.2, robot.nq)
        zeta = rng.normal(size=robot.n_dof)
        poses = chain_poses(robot, q)
        G_B = gravity_wrench(theta, body_gravity(poses.R_W[: robot.n_bodies]))
        u = generalized_forces(robot, backward_recursion(robot, poses, G_B, np.zeros(6)))
        u[0] -= st.k_v * zeta[0]
        u[1] -= st.k_omega * zeta[1]
        u[2:] += st.Kp * (q_hold[3:] - q[3:]) - st.Kd * zeta[2:]
        assert_close(stop.generalized_forces(q, zeta), u, "u")
        assert_close(stop.command(q, zeta), oracle_torques(robot, u), "tau")


# --------------------------------------------------------------------------------------------
# pieces of the kernels on their own
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kinds", [("P",), ("R",), ("ref", "RPR", "RRRPRR")])
def test_chain_kinematics_equal_chain_motion(kinds: tuple[str, ...]) -> None:
    """Poses, velocities and the 4-DoF task Jacobian (even of a 1-joint arm, which the VDC task
    refuses) equal kinematics.chain_motion's and task_jacobian's."""
    from comanip.control import _kernels as kernels

    rng = np.random.default_rng(len(kinds))
    robots = tuple(robot_of(k, f"r{i}", 40 + i) for i, k in enumerate(kinds))
    p = kernels.pack_chains(robots)
    fr, frame = p.frame_buffers[0], p.frames[0]
    bs = p.i["body_start"]
    for _ in range(20):
        q = [rng.uniform(-1.2, 1.2, r.nq) for r in robots]
        zeta = [rng.normal(size=r.n_dof) for r in robots]
        frame["q"][:], frame["zeta"][:] = np.concatenate(q), np.concatenate(zeta)
        for i, robot in enumerate(robots):
            kernels._kinematics(p.layout, p.ib, p.fb, fr, i)
            ref = chain_motion(robot, q[i], zeta[i])
            rows = slice(bs[i], bs[i + 1])
            assert_close(p.f["R_W"][rows], ref.poses.R_W, "R_W")
            assert_close(p.f["p_W"][rows], ref.poses.p_W, "p_W")
            assert_close(p.f["V"][rows], ref.V, "V")
            J_i = task_jacobian(robot, q[i])
            assert_close(frame["J_i"][i, :, : robot.n_dof], J_i, "J_i")


def test_regressor_kernel_applies_the_readable_regressor() -> None:
    """``Y θ`` and ``Y^T (V_r - V)`` of the closed-form kernel equal the readable regressor's
    at random arguments (the measured ω is V's angular part)."""
    from comanip.control import _kernels as kernels

    rng = np.random.default_rng(5)
    for _ in range(50):
        dV, V_r, V = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
        g, th = rng.normal(size=3), rng.normal(size=13)
        F, s = kernels.regress(dV, V_r, V, g, th)
        Y = regressor(dV, V_r, V[3:], g)
        assert_close(F, Y @ th, "Y θ")
        assert_close(s, Y.T @ (V_r - V), "Y^T e")


def test_reconfig_helpers_equal_the_payload_inverses() -> None:
    from comanip.control import active_internal_part, active_load_share

    rng = np.random.default_rng(8)
    payload = payload_of(5)
    for _ in range(20):
        X = rng.normal(size=4)
        W = grasp_map_blocks(payload, X)
        alpha = rng.uniform(0.2, 1.0, 5)
        active = rng.integers(0, 2, 5).astype(bool)
        F, f = rng.normal(size=4), rng.normal(size=(5, 4))
        expected = np.einsum("nij,j->ni", active_right_inverse(W, alpha, active), F)
        assert_close(active_load_share(W, alpha, active, F), expected, "W⁺ F")
        assert_close(active_internal_part(W, active, f), internal(W, active, f), "internal")


def test_a_one_joint_arm_is_refused_and_a_singular_jacobian_raises() -> None:
    robots = (robot_of("R", "a", 1), li_ge_wang_2008("b"))
    with pytest.raises(Exception, match="fewer than the 4-D grasp task"):
        make_controller("paper", robots, brahmi2013_payload(), brahmi2013_trajectory())
    robots2 = (li_ge_wang_2008("a"), li_ge_wang_2008("b"))
    c = make_controller("paper", robots2, brahmi2013_payload(), brahmi2013_trajectory())
    assert isinstance(c, PaperVDC)
    c.start_tolerance = np.inf
    rng = np.random.default_rng(2)
    m = random_state(robots2, rng, 0.0)
    c.reset(m)
    q = list(m.q)
    q[1] = q[1].copy()
    q[1][4] = np.pi / 2  # cos q2 = 0: the reference arm's task Jacobian is singular
    before = c.theta_hat
    with pytest.raises(SingularityError, match="ill-conditioned"):
        c.step(c.period, Measurement(c.period, tuple(q), m.zeta, m.X_o, m.V_o))
    np.testing.assert_array_equal(c.theta_hat, before)  # a refused step changes nothing


def test_a_non_finite_adaptation_input_raises_and_changes_no_estimate() -> None:
    """A NaN velocity of robot 1 makes its bodies' Y^T (V_r - V) non-finite: the step raises
    naming the first non-finite entry (every entry before it finite: the object's and robot 0's
    bodies were updated before robot 1's were reached) and leaves θ̂ as it was."""
    robots = (li_ge_wang_2008("a"), li_ge_wang_2008("b"))
    c = make_controller("paper", robots, brahmi2013_payload(), brahmi2013_trajectory())
    assert isinstance(c, PaperVDC)
    c.start_tolerance = np.inf
    m = random_state(robots, np.random.default_rng(3), 0.0)
    c.reset(m)
    c.step(0.0, m)  # a good step first: θ̂ moves
    before = c.theta_hat.copy()
    zeta = list(m.zeta)
    zeta[1] = zeta[1].copy()
    zeta[1][3] = np.nan  # robot 1's second arm joint rate
    with pytest.raises(ConfigError, match=r"s must be finite, got s\[(\d+)\] = nan") as info:
        c.step(c.period, Measurement(c.period, m.q, tuple(zeta), m.X_o, m.V_o))
    bad = int(re.search(r"s\[(\d+)\]", str(info.value)).group(1))  # type: ignore[union-attr]
    s_theta = c._fast_state().frames[1 - c._fast_state().current].v["s_theta"].ravel()
    assert bad >= N_PARAMETERS * c._offsets[1]  # in robot 1's bodies
    assert np.all(np.isfinite(s_theta[:bad])) and not np.isfinite(s_theta[bad])
    np.testing.assert_array_equal(c.theta_hat, before)  # a refused step changes nothing


def test_kernels_are_controller_side_only() -> None:
    """control._kernels imports neither the plant side (comanip.plant, comanip.compiled,
    pinocchio, mujoco) nor is it imported by it."""
    code = (
        "import sys\n"
        "import comanip.control._kernels\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('pinocchio', 'mujoco')\n"
        "       or m.startswith(('comanip.plant', 'comanip.compiled', 'comanip.mujoco'))]\n"
        "assert not bad, bad\n"
        "for m in [m for m in list(sys.modules) if m.startswith('comanip')]:\n"
        "    del sys.modules[m]\n"
        "import comanip.plant\n"
        "try:\n"
        "    import comanip.compiled\n"
        "except ImportError:\n"
        "    pass\n"
        "assert 'comanip.control._kernels' not in sys.modules\n"
        "assert 'comanip.control' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_controller_advance_runs_inside_another_compiled_function() -> None:
    """The fused entry point: a compiled loop that calls controller_advance for several steps
    (the desired motion held fixed, as a compiled loop would pass its own) gives the torques and
    estimates of the Python step driven the same way."""
    from numba import njit

    from comanip.control import _kernels as kernels

    @njit
    def loop(n, lay, ib, fb, fr, theta, f_internal):  # type: ignore[no-untyped-def]
        status = 0
        for _ in range(n):
            status = kernels.controller_advance(lay, ib, fb, fr, theta, f_internal)
            if status != 0:
                break
        return status

    rng = np.random.default_rng(77)
    c = build("paper", "mixed-3", 5)
    ref = build("paper", "mixed-3", 5)
    m = random_state(c.robots, rng, 0.0)
    c.reset(m)
    ref.reset(m)
    X_d, V_d, A_d = c.trajectory.evaluate(0.0)

    class Frozen:  # the same desired motion at every step
        def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return X_d, V_d, A_d

    ref.trajectory = Frozen()  # type: ignore[assignment]
    for k in range(5):
        cmd = ref.step(k * ref.period, m)
    fast = c._fast_state()
    p, fr = fast.packed, fast.frames[0]
    np.concatenate(m.q, out=fr.v["q"])
    np.concatenate(m.zeta, out=fr.v["zeta"])
    fr.v["f_meas"][:] = m.grasp_wrenches
    for name, value in (("X_o", m.X_o), ("V_o", m.V_o), ("X_d", X_d), ("V_d", V_d), ("A_d", A_d)):
        p.f[name][:] = value
    p.i["flags"][kernels.FLAG_NOMINAL] = 1
    p.i["flags"][kernels.FLAG_F_MEAS] = 1
    theta, f_internal = c._theta_hat.copy(), c._f_internal.copy()
    assert loop(5, p.layout, p.ib, p.fb, fr.buffer, theta, f_internal) == kernels.OK
    ds = fast.dof_start
    for i in range(len(c.robots)):
        assert_close(fr.v["tau"][ds[i] : ds[i + 1]], cmd.tau[i], f"tau[{i}]")
    assert_close(theta, ref.theta_hat, "theta after 5 steps")


SPECIALISATIONS = r"""
import numpy as np
from numba.core.registry import CPUDispatcher
from comanip.control import _kernels as kernels, make_controller, active_load_share
from comanip.control import active_internal_part, SafeStop
from comanip.payload import grasp_map_blocks
from comanip.robots import li_ge_wang_2008
from comanip.trajectories import brahmi2013_trajectory
from tests.test_control_kernels import SYSTEMS, payload_of, random_state, robot_of

rng = np.random.default_rng(3)
robots = tuple(robot_of(k, f"r{i}", 9 + i) for i, k in enumerate(SYSTEMS["mixed-3"]))
payload = payload_of(len(robots))
for name, options in (("paper", {"internal_force_gain": 0.3, "f_int": np.ones((3, 4)).tolist()}),
                      ("zhu", {}), ("pd", {})):
    c = make_controller(name, robots, payload, brahmi2013_trajectory(), options)
    c.start_tolerance = np.inf
    c.reset(random_state(robots, rng, 0.0))
    for k in range(4):
        c._reset_activity()
        if k % 2:
            c.set_grasp_active(1, False)
            c.set_robot_commanded(2, False)
        try:
            c.step((k + 1) * c.period, random_state(robots, rng, (k + 1) * c.period))
        except Exception as exc:  # a singular random state: the kernel ran all the same
            assert "ill-conditioned" in str(exc), exc
robot = li_ge_wang_2008("s")
theta = np.array([b.theta() for b in robot.body_inertias()])
SafeStop(robot, theta, np.zeros(robot.nq)).command(np.zeros(robot.nq), np.zeros(robot.n_dof))
W = grasp_map_blocks(payload, np.zeros(4))
active_load_share(W, np.ones(3), np.array([True, False, True]), np.ones(4))
active_internal_part(W, np.ones(3, dtype=bool), np.ones((3, 4)))
kernels.regress(np.ones(6), np.ones(6), np.ones(6), np.ones(3), np.ones(13))
p = kernels.pack_chains(robots)
kernels._kinematics(p.layout, p.ib, p.fb, p.frame_buffers[0], 0)
many = {n: [str(s) for s in f.signatures] for n, f in vars(kernels).items()
        if isinstance(f, CPUDispatcher) and len(f.signatures) > 1}
assert not many, many
print(sorted(n for n, f in vars(kernels).items() if isinstance(f, CPUDispatcher) and f.signatures))
"""


def test_every_kernel_is_compiled_for_one_signature() -> None:
    """The VDC (nominal and reconfigured, with the internal-wrench feedback), Zhu, PD and safe
    stop steps and the Python-facing helpers call every compiled function with the same
    argument types: none is compiled (or loaded from the cache) twice, e.g. once for a
    constant argument (numba specialises on literal ints and bools) and once for a variable."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", SPECIALISATIONS], check=True, capture_output=True, text=True,
        cwd=root,
    ).stdout  # fmt: skip
    for name in ("controller_advance", "pd_step", "safe_stop_command", "_kinematics", "_share"):
        assert f"'{name}'" in out
