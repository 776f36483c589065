"""Tests of the compiled plant (comanip.compiled, issue 12 plant part) against the Pinocchio plant
(comanip.plant, the reference) and against the physics checks of the plant issue."""

from __future__ import annotations

import subprocess
import sys
import zlib

import numpy as np
import pytest

from comanip.compiled import CompiledPlant
from comanip.errors import ConfigError, SingularityError
from comanip.payload import Grasp, Payload, brahmi2013_payload, circular_grasps, grasp_velocities
from comanip.plant import Plant
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import (
    Arm,
    Joint,
    JointType,
    Link,
    MobileManipulator,
    Transform,
    li_ge_wang_2008,
)

PI = np.pi
Q_REF = ([-0.5, 0.1, PI / 2, -PI / 2, 0.0], [2.5, 0.1, PI / 2, PI / 2, 0.0])
X_REF = [1.0, 1.1, 1.0, 0.0]


def reference_robots():
    return (li_ge_wang_2008("robot1"), li_ge_wang_2008("robot2"))


def both(robots=None, payload=None, **kw):
    robots = reference_robots() if robots is None else robots
    payload = brahmi2013_payload() if payload is None else payload
    return Plant(robots, payload, **kw), CompiledPlant(robots, payload, **kw)


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def random_inertia(rng, scale=1.0):
    """A physical inertia: Ixx = v + w etc. (triangle inequality), rotated, off-centre."""
    u, v, w = rng.uniform(0.01, 0.2, size=3) * scale
    R = random_rotation(rng)
    mass = rng.uniform(0.5, 5.0) * scale
    return RigidBodyInertia(
        mass, rng.normal(scale=0.2, size=3), R @ np.diag([v + w, u + w, u + v]) @ R.T
    )


def random_robot(name, kinds, rng):
    """A platform with an arm of the given joint kinds ('R'/'P'), oblique unit axes, rotated
    origins, random inertias and tip."""
    ref = li_ge_wang_2008("ref")
    joints = []
    links = []
    for k, kind in enumerate(kinds):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        joints.append(
            Joint(
                f"j{k}",
                JointType.PRISMATIC if kind == "P" else JointType.REVOLUTE,
                axis,
                Transform(random_rotation(rng), rng.normal(scale=0.4, size=3)),
            )
        )
        links.append(Link(f"l{k}", random_inertia(rng)))
    tip = Transform(random_rotation(rng), rng.normal(scale=0.3, size=3))
    platform = type(ref.platform)(0.1, 0.3, random_inertia(rng, 5.0))
    mount = Transform(random_rotation(rng), rng.normal(scale=0.3, size=3))
    return MobileManipulator(name, platform, Arm(tuple(joints), tuple(links), tip), mount)


def random_state(plant, rng, attached):
    q = [rng.normal(size=r.nq) for r in plant.robots]
    zeta = [rng.normal(size=r.n_dof) for r in plant.robots]
    X = rng.normal(size=4)
    V = rng.normal(size=4)
    return plant.initial_state(q, X, zeta, V, t=0.5, attached=attached, tolerance=None)


def assert_close(a, b, rtol=1e-10):
    scale = max(1.0, float(np.max(np.abs(b))))
    err = float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
    assert err <= rtol * scale, (err, scale)


CASES = {
    "N1_one_joint": (["R"], [True]),
    "N2_reference": ("reference", [True, True]),
    "N3_mixed": (["R", "P", "R"], "reference", ["P", "R", "R", "R", "P", "R"], [True, False, True]),
    "N5_mixed": (
        ["R", "R", "P", "R", "R", "R"],
        ["R", "P", "R"],
        "reference",
        ["R"],
        ["P", "R", "R"],
        [True, True, False, True, True],
    ),
}


def case_robots(spec, rng):
    *kinds, attached = spec
    if kinds == ["reference"]:
        return reference_robots(), attached
    robots = tuple(
        li_ge_wang_2008(f"r{i}") if k == "reference" else random_robot(f"r{i}", k, rng)
        for i, k in enumerate(kinds)
    )
    return robots, attached


@pytest.mark.parametrize("case", list(CASES))
def test_accelerations_and_wrenches_equal_pinocchio_at_50_random_states(case):
    rng = np.random.default_rng(zlib.crc32(case.encode()))
    robots, attached = case_robots(CASES[case], rng)
    N = len(robots)
    payload = Payload(
        RigidBodyInertia(2.0, np.zeros(3), np.diag([0.3, 0.4, 0.7])),
        circular_grasps(N, 0.6, 0.1) if N > 1 else (Grasp.at([0.1, 0.0, 0.0], 0.3),),
    )
    ref, cpl = both(robots, payload)
    worst = 0.0
    for _ in range(50):
        s = random_state(ref, rng, attached)
        tau = [rng.normal(size=r.n_dof) * 5.0 for r in robots]
        a_ref = ref.forward_dynamics(s, tau)
        a = cpl.forward_dynamics(s, tau)
        for dz, dz_ref in zip(a.dzeta, a_ref.dzeta, strict=True):
            assert_close(dz, dz_ref)
        assert_close(a.dV_o, a_ref.dV_o)
        assert_close(a.grasp_wrenches, a_ref.grasp_wrenches)
        worst = max(worst, float(np.max(np.abs(a.grasp_wrenches - a_ref.grasp_wrenches))))
        assert np.all(a.grasp_wrenches[~np.array(attached)] == 0.0)
        # per-robot terms and reports
        i = int(rng.integers(N))
        for x, x_ref in zip(
            cpl.reduced_dynamics(i, s.q[i], s.zeta[i]),
            ref.reduced_dynamics(i, s.q[i], s.zeta[i]),
            strict=True,
        ):
            assert_close(x, x_ref, 1e-12)
        assert_close(cpl.grasp_jacobian(i, s.q[i]), ref.grasp_jacobian(i, s.q[i]), 1e-12)
        assert_close(cpl.grasp_drift(i, s.q[i], s.zeta[i]), ref.grasp_drift(i, s.q[i], s.zeta[i]))
        assert_close(cpl.grasp_residual(s), ref.grasp_residual(s), 1e-12)
        assert_close(cpl.grasp_velocity_error(s), ref.grasp_velocity_error(s), 1e-12)
        e, e_ref = cpl.energy(s), ref.energy(s)
        assert abs(e.kinetic - e_ref.kinetic) <= 1e-12 * max(1.0, e_ref.kinetic)
        assert abs(e.potential - e_ref.potential) <= 1e-12 * max(1.0, abs(e_ref.potential))
        assert cpl.actuator_power(s, tau) == pytest.approx(ref.actuator_power(s, tau), rel=1e-14)
    assert worst > 0.0 or not any(attached)


def test_steps_equal_pinocchio_for_both_integrators():
    rng = np.random.default_rng(3)
    ref, cpl = both()
    s = ref.initial_state(Q_REF, X_REF)
    tau = [rng.normal(size=4) * 5.0 for _ in range(2)]
    for method in ("rk4", "semi_implicit_euler"):
        a, fa = ref.step_with_wrenches(s, tau, 1e-3, method)
        b, fb = cpl.step_with_wrenches(s, tau, 1e-3, method)
        assert_close(fb, fa)
        np.testing.assert_array_equal(fb, cpl.forward_dynamics(s, tau).grasp_wrenches)
        for x, x_ref in zip(
            (*b.q, *b.zeta, b.X_o, b.V_o), (*a.q, *a.zeta, a.X_o, a.V_o), strict=True
        ):
            assert_close(x, x_ref, 1e-13)
        assert b.t == a.t and b.attached == a.attached
    with pytest.raises(ConfigError, match="method"):
        cpl.step(s, tau, 1e-3, "euler")
    with pytest.raises(ConfigError, match="dt"):
        cpl.step(s, tau, 0.0)


def test_6dof_payload_builds_the_6dof_plant_and_bad_options_are_refused():
    from comanip.compiled import _sixdof
    from comanip.compiled.plant import CompiledSixDofPlant

    assert tuple(CompiledSixDofPlant._TASK_ROWS) == _sixdof.TASK_ROW
    assert tuple(CompiledSixDofPlant._DRIFT_COLS) == _sixdof.DRIFT_COL
    p6 = Payload(brahmi2013_payload().inertia, brahmi2013_payload().grasps, 6)
    assert type(CompiledPlant(reference_robots(), p6)) is CompiledSixDofPlant
    assert type(CompiledPlant(reference_robots(), payload=p6)) is CompiledSixDofPlant
    with pytest.raises(ConfigError, match="robots"):
        CompiledPlant(reference_robots()[:1], brahmi2013_payload())
    with pytest.raises(ConfigError, match="singularity_tolerance"):
        CompiledPlant(reference_robots(), brahmi2013_payload(), singularity_tolerance=0.0)


# ---------------------------------------------------------------------------- physics checks
def run(plant, state, T, dt, tau=None, method="rk4", callback=None):
    tau = [np.zeros(r.n_dof) for r in plant.robots] if tau is None else tau
    for _ in range(round(T / dt)):
        state = plant.step(state, tau, dt, method)
        if callback is not None:
            callback(state)
    return state


def energy_drift(plant, state, T, dt):
    E0 = plant.energy(state).total
    worst = [0.0]

    def cb(s):
        worst[0] = max(worst[0], abs(plant.energy(s).total - E0) / abs(E0))

    final = run(plant, state, T, dt, callback=cb)
    return worst[0], final


def test_passive_fall_conserves_energy_and_the_grasps_for_1s():
    _, cpl = both()
    drift, s = energy_drift(cpl, cpl.initial_state(Q_REF, X_REF), 1.0, 1e-3)
    assert drift < 1e-8
    assert s.X_o[2] < 0.3  # it really fell
    assert np.max(np.abs(cpl.grasp_residual(s))) < 1e-9


def no_gravity_start(plant):
    rng = np.random.default_rng(31)
    s = plant.initial_state(Q_REF, X_REF)
    V = rng.normal(size=4) * [0.3, 0.3, 0.1, 0.3]
    target = grasp_velocities(plant.payload, s.X_o, V)
    zeta = [np.linalg.solve(plant.grasp_jacobian(i, q), target[i]) for i, q in enumerate(s.q)]
    return plant.initial_state(s.q, s.X_o, zeta, V)


@pytest.mark.slow
def test_passive_run_without_gravity_conserves_energy_at_4th_order():
    _, cpl = both(gravity=0.0)
    s0 = no_gravity_start(cpl)
    assert cpl.energy(s0).kinetic > 0.1
    drifts = [energy_drift(cpl, s0, 5.0, dt)[0] for dt in (2e-3, 1e-3, 5e-4)]
    assert drifts[1] < 1e-8
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert np.all((orders > 3.0) & (orders < 5.0)), (drifts, orders)


def test_semi_implicit_euler_is_first_order():
    _, cpl = both(gravity=0.0)
    s0 = no_gravity_start(cpl)
    d = []
    for dt in (2e-3, 1e-3):
        E0 = cpl.energy(s0).total
        s = run(cpl, s0, 0.5, dt, method="semi_implicit_euler")
        d.append(abs(cpl.energy(s).total - E0))
    assert 1.5 < d[0] / d[1] < 2.6


def test_energy_change_equals_actuator_work_with_random_torques():
    _, cpl = both()
    s = cpl.initial_state(Q_REF, X_REF)
    rng = np.random.default_rng(41)
    dt, per = 1e-3, 20
    E0 = cpl.energy(s).total
    work = 0.0
    for _ in range(50):
        tau = [rng.normal(size=4) * 10.0 for _ in range(2)]
        P = [cpl.actuator_power(s, tau)]
        for _ in range(per):
            s = cpl.step(s, tau, dt)
            P.append(cpl.actuator_power(s, tau))
        w = np.ones(per + 1)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        work += dt / 3.0 * float(w @ np.array(P))
    gap = abs(cpl.energy(s).total - E0 - work)
    assert abs(work) > 1.0
    assert gap < 1e-6 * abs(work), (gap, work)
    assert np.max(np.abs(cpl.grasp_residual(s))) < 1e-8


# ---------------------------------------------------------------------------- singular arms
def test_one_singular_arm_with_a_regular_closed_chain_equals_pinocchio():
    """Arm 0 at q2 = −π/2 exactly (its J_0 M⁻¹ J_0ᵀ is singular: it cannot be eliminated onto
    the payload alone) but arm 1 regular: the dense fallback gives Pinocchio's solution."""
    rng = np.random.default_rng(8)
    ref, cpl = both()
    for _ in range(20):
        s = random_state(ref, rng, [True, True])
        q0 = np.array(s.q[0])
        q0[4] = -PI / 2
        s = ref.initial_state([q0, s.q[1]], s.X_o, s.zeta, s.V_o, tolerance=None)
        assert np.linalg.matrix_rank(ref.grasp_jacobian(0, s.q[0])) == 3
        tau = [rng.normal(size=4) * 5.0 for _ in range(2)]
        a_ref, a = ref.forward_dynamics(s, tau), cpl.forward_dynamics(s, tau)
        assert_close(a.grasp_wrenches, a_ref.grasp_wrenches)
        assert_close(a.dV_o, a_ref.dV_o)
        for dz, dz_ref in zip(a.dzeta, a_ref.dzeta, strict=True):
            assert_close(dz, dz_ref)


def singular_state(plant, t=3.25):
    """Both arms straight down (q2 = −π/2) under an object at z = 0 (tests/test_plant.py)."""
    from comanip.payload import grasp_poses

    X_o = np.array([1.0, 1.1, 0.0, 0.0])
    q = []
    for g in grasp_poses(plant.payload, X_o):
        axle = g[:2] - np.array([0.0, 1.0])
        q.append([axle[0], axle[1], PI / 2, g[3] - PI / 2, -PI / 2])
    return plant.initial_state(q, X_o, t=t)


def test_exactly_singular_chain_raises_naming_the_time_and_one_singular_arm_is_fine():
    _, cpl = both()
    s = singular_state(cpl)
    zero = [np.zeros(4), np.zeros(4)]
    with pytest.raises(SingularityError, match=r"t = 3\.25") as info:
        cpl.forward_dynamics(s, zero)
    assert info.value.time == 3.25
    with pytest.raises(SingularityError) as info:
        cpl.step(s, zero, 1e-3)
    assert info.value.time == 3.25
    acc = cpl.forward_dynamics(cpl.release(s, 1), zero)
    assert np.all(np.isfinite(acc.dV_o))


@pytest.mark.slow
def test_passive_fall_through_the_double_singularity_twice_for_5s():
    """tests/test_plant.py's fall: both arms pass q2 = −π/2 (near there both take the dense
    fallback); energy and grasps hold, and the trajectory equals the Pinocchio plant's."""
    ref, cpl = both()
    s = cpl.initial_state(Q_REF, X_REF)
    E0 = cpl.energy(s).total
    q2 = [s.q[0][4]]
    worst = [0.0]

    def cb(st):
        q2.append(st.q[0][4])
        worst[0] = max(worst[0], abs(cpl.energy(st).total - E0) / abs(E0))

    s_end = run(cpl, s, 5.0, 1e-3, callback=cb)
    crossings = np.count_nonzero(np.diff(np.sign(np.array(q2) + PI / 2)) != 0)
    assert crossings >= 2
    assert worst[0] < 1e-8
    assert np.max(np.abs(cpl.grasp_residual(s_end))) < 1e-9
    s_ref = run(ref, s, 2.0, 1e-3)  # past the first crossing (t ≈ 1.55 s)
    s_cpl = run(cpl, s, 2.0, 1e-3)
    for x, x_ref in zip(
        (*s_cpl.q, *s_cpl.zeta, s_cpl.V_o), (*s_ref.q, *s_ref.zeta, s_ref.V_o), strict=True
    ):
        assert_close(x, x_ref, 1e-9)


# ---------------------------------------------------------------------------- events
def test_release_attach_and_projection_equal_pinocchio():
    rng = np.random.default_rng(12)
    ref, cpl = both()
    s = ref.initial_state(Q_REF, X_REF)
    zero = [np.zeros(4), np.zeros(4)]
    s = ref.release(s, 1)
    assert cpl.release(s, 1).attached == (True, False)
    a = cpl.forward_dynamics(s, zero)
    assert np.all(a.grasp_wrenches[1] == 0.0)
    # the released robot moves freely: its acceleration is its own dynamics' alone
    M, b = cpl.reduced_dynamics(1, s.q[1], s.zeta[1])
    np.testing.assert_allclose(a.dzeta[1], np.linalg.solve(M, -b), rtol=1e-12, atol=1e-12)
    # projection and attach against the Pinocchio plant
    V = rng.normal(size=4) * 0.2
    zeta = [rng.normal(size=4) * 0.3 for _ in range(2)]
    s = ref.initial_state(Q_REF, X_REF, zeta, V)
    p_ref, p = ref.project_velocities(s), cpl.project_velocities(s)
    for x, x_ref in zip((*p.zeta, p.V_o), (*p_ref.zeta, p_ref.V_o), strict=True):
        assert_close(x, x_ref, 1e-12)
    assert np.max(np.abs(cpl.grasp_velocity_error(p))) < 1e-12
    assert cpl.energy(p).kinetic <= cpl.energy(s).kinetic
    at_ref, at = ref.attach(ref.release(s, 0), 0), cpl.attach(cpl.release(s, 0), 0)
    assert at.attached == (True, True)
    for x, x_ref in zip((*at.zeta, at.V_o), (*at_ref.zeta, at_ref.V_o), strict=True):
        assert_close(x, x_ref, 1e-12)
    far = ref.initial_state(Q_REF, [1.0, 1.2, 1.0, 0.0], attached=[True, False], tolerance=None)
    with pytest.raises(ConfigError, match="attach"):
        cpl.attach(far, 1)


def test_lateral_velocity_is_zero_and_measure_matches():
    rng = np.random.default_rng(2)
    ref, cpl = both()
    s = random_state(ref, rng, [True, True])
    np.testing.assert_array_equal(cpl.lateral_velocities(s), np.zeros(2))
    tau = [rng.normal(size=4) for _ in range(2)]
    m, m_ref = cpl.measure(s, tau), ref.measure(s, tau)
    assert_close(m.grasp_wrenches, m_ref.grasp_wrenches)
    assert cpl.measure(s).grasp_wrenches is None
    new = cpl.with_payload_inertia(RigidBodyInertia(3.0, np.zeros(3), np.eye(3)))
    assert isinstance(new, CompiledPlant) and new.payload_inertia.mass == 3.0
    assert cpl.payload_inertia.mass == 1.0


# ---------------------------------------------------------------------------- closed loop
# Scenarios whose grasp event comes after the first second: the event moved to t = 0.5 s so that
# the 1 s comparison includes it (attach, payload change, release).
EVENT_AT_HALF_SECOND = {"join_midway", "join_midway_force_feedback", "payload_triples"}
EVENT_AT_HALF_SECOND |= {"three_robots_one_fails"}


def run_scenario_on(name, engine, duration=1.0):
    from comanip.scenario import build, load_scenario
    from comanip.scenario.run import run_scenario

    sets = [f"scenario.duration={duration}", f'plant.engine="{engine}"']
    if name in EVENT_AT_HALF_SECOND:
        sets.append("events[0].time=0.5")
    result = run_scenario(build(load_scenario(name, sets)), progress=False)
    if name in EVENT_AT_HALF_SECOND:
        assert len(result.meta["events"]) == 1, result.meta["events"]
    return result


def assert_same_trajectory(a, b, tol=1e-9):
    assert a.success == b.success and a.message == b.message
    np.testing.assert_array_equal(a.t, b.t)
    worst = 0.0
    for x, y in zip((a.X_o, a.V_o, *a.q, *a.zeta), (b.X_o, b.V_o, *b.q, *b.zeta), strict=True):
        worst = max(worst, float(np.nanmax(np.abs(x - y))))
    assert worst <= tol, worst
    return worst


@pytest.mark.slow
def test_closed_loop_reference_scenario_equals_pinocchio_for_1s():
    a = run_scenario_on("brahmi2013", "compiled")
    b = run_scenario_on("brahmi2013", "pinocchio")
    assert a.success
    assert_same_trajectory(a, b)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        "four_robots",
        "join_midway",
        "join_midway_force_feedback",
        "payload_triples",
        "six_robots",
        "three_robots",
        "three_robots_one_fails",
    ],
)
def test_closed_loop_builtin_scenarios_equal_pinocchio_for_1s(name):
    assert_same_trajectory(run_scenario_on(name, "compiled"), run_scenario_on(name, "pinocchio"))


def test_command_line_backend_switch(tmp_path):
    """``comanip run --backend compiled`` sets plant.engine (recorded in meta["plant"]);
    ``comanip compare --backend`` takes it too; an unknown backend is a usage error (exit 2)."""
    import io
    import json

    from comanip.cli import main

    out, err = io.StringIO(), io.StringIO()
    args = ["run", "brahmi2013", "--backend", "compiled", "--set", "scenario.duration=0.02"]
    code = main([*args, "--out", str(tmp_path / "run"), "--no-plots"], stdout=out, stderr=err)
    assert code == 0, err.getvalue()
    meta = json.loads((tmp_path / "run" / "meta.json").read_text(encoding="utf-8"))
    assert meta["plant"] == "compiled"
    err = io.StringIO()
    code = main(["compare", "brahmi2013", "--backend", "bullet"], stdout=out, stderr=err)
    assert code == 2
    assert err.getvalue().count("\n") == 1 and "--backend" in err.getvalue()


# ---------------------------------------------------------------------------- 4×4 algebra
def _lower(A):
    return [A[r, c] for r in range(4) for c in range(r + 1)]


def test_scalar_4x4_inverse_condition_and_solve_equal_numpy():
    """The straight-line 4×4 kernels of the elimination against numpy: the reciprocal 1-norm
    condition number of B = D A D (D = diag(d)^-½) from numpy.linalg.cond, the inverse
    against numpy's inverse of the well-scaled B, the Cholesky solve by its residual (backward
    stable); 0 / not ok for matrices that are not positive definite (indefinite, NaN, a
    non-positive scaling entry)."""
    from comanip.compiled._kernels import _spd4_inverse_rcond, _spd4_solve

    rng = np.random.default_rng(12)
    for k in range(200):
        C = rng.normal(size=(4, 4)) * 10.0 ** rng.uniform(-3, 3, size=(4, 1))
        A = C @ C.T + 10.0 ** rng.uniform(-10, 0) * np.diag(np.diag(C @ C.T))
        d = np.diag(A) * rng.uniform(1.0, 3.0, size=4)
        *inv, rc = _spd4_inverse_rcond(*_lower(A), *d)
        D = np.diag(d**-0.5)
        B = D @ A @ D
        rc_ref = 1.0 / np.linalg.cond(B, 1)
        if rc_ref > 1e-8:
            assert rc == pytest.approx(rc_ref, rel=1e-6), k
            Dinv = np.diag(d**0.5)
            inv_B = Dinv @ np.array([[inv[max(r, c) * (max(r, c) + 1) // 2 + min(r, c)]
                                      for c in range(4)] for r in range(4)]) @ Dinv  # fmt: skip
            ref = np.linalg.inv(B)
            assert np.max(np.abs(inv_B - ref)) <= 1e-14 / rc_ref * np.max(np.abs(ref)), k
        else:
            assert rc < 1e-6, k
        r = rng.normal(size=4)
        *x, ok = _spd4_solve(*_lower(A), *r)
        assert ok
        x = np.array(x)
        res = np.max(np.abs(A @ x - r))
        assert res <= 1e-13 * (np.max(np.abs(A)) * np.max(np.abs(x)) + np.max(np.abs(r))), k
    indefinite = np.diag([1.0, 2.0, -0.5, 3.0])
    assert _spd4_inverse_rcond(*_lower(indefinite), 1.0, 2.0, 0.5, 3.0)[-1] == 0.0
    assert not _spd4_solve(*_lower(indefinite), 1.0, 1.0, 1.0, 1.0)[-1]
    nan = np.eye(4)
    nan[2, 1] = nan[1, 2] = np.nan
    assert _spd4_inverse_rcond(*_lower(nan), 1.0, 1.0, 1.0, 1.0)[-1] == 0.0
    assert _spd4_inverse_rcond(*_lower(np.eye(4)), 1.0, 0.0, 1.0, 1.0)[-1] == 0.0
    assert _spd4_inverse_rcond(*_lower(np.eye(4)), 1.0, 1.0, 1.0, 1.0)[-1] == 1.0


# ---------------------------------------------------------------------------- independence
def test_compiled_plant_and_controllers_share_no_module():
    """comanip.compiled is plant-side: none of its modules (the 4-DoF and the 6-DoF kernels)
    imports anything of comanip.control, and no comanip.control module imports it (issue 12,
    acceptance 5)."""
    code = (
        "import sys, pkgutil, importlib, comanip.compiled\n"
        "for m in pkgutil.walk_packages(comanip.compiled.__path__, 'comanip.compiled.'):\n"
        "    importlib.import_module(m.name)\n"
        "assert 'comanip.compiled._sixdof' in sys.modules\n"
        "bad = [m for m in sys.modules if m.startswith('comanip.control')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    code = (
        "import sys, pkgutil, importlib, comanip.control\n"
        "for m in pkgutil.walk_packages(comanip.control.__path__, 'comanip.control.'):\n"
        "    importlib.import_module(m.name)\n"
        "bad = [m for m in sys.modules if m.startswith(('comanip.compiled', 'comanip.plant'))]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------------- 6-DoF payload
SIXDOF_BUILTINS = ("panda_quad", "tiago_pair", "ur5_pair")
_SIX_CACHE: dict = {}


def six_plants(name, **options):
    """The Pinocchio plant of a 6-DoF built-in scenario, the compiled plant on the same robots
    and payload, and the scenario's initial state."""
    key = (name, tuple(sorted(options.items())))
    if key not in _SIX_CACHE:
        from comanip.scenario import build, load_scenario

        built = build(load_scenario(name, ['plant.engine="pinocchio"']))
        ref = built.plant
        opts = {
            "gravity": ref.gravity,
            "baumgarte": ref.baumgarte,
            "singularity_tolerance": ref.singularity_tolerance,
        }
        opts.update(options)
        ref = Plant(ref.robots, ref.payload, **opts)
        _SIX_CACHE[key] = (ref, CompiledPlant(ref.robots, ref.payload, **opts), built.initial_state)
    return _SIX_CACHE[key]


def random_rotation_matrix(rng, angle):
    from comanip.plant import _so3_exp

    return _so3_exp(rng.normal(size=3) * angle)


def six_random_state(ref, start, rng, attached=None):
    """Near the scenario's start: joints moved by ~0.3 rad, the object's pose moved (grasp
    residuals of cm and 0.1 rad), random velocities."""
    q = [np.array(qi) + rng.normal(size=len(qi)) * 0.3 for qi in start.q]
    zeta = [rng.normal(size=len(zi)) * 0.5 for zi in start.zeta]
    X = np.array(start.X_o)
    X[:3] += rng.normal(size=3) * 0.02
    X[3:] = (random_rotation_matrix(rng, 0.1) @ X[3:].reshape(3, 3)).ravel()
    V = rng.normal(size=6) * 0.3
    att = start.attached if attached is None else attached
    return ref.initial_state(q, X, zeta, V, t=0.25, attached=att, tolerance=None)


def mass_weighted_close(M, a, b, u_scale, rtol=1e-10):
    """``‖M (a − b)‖∞ <= rtol · scale``: the accelerations' difference in the generalized
    forces, where the mass matrix's conditioning does not amplify rounding."""
    err = float(np.max(np.abs(M @ (np.asarray(a) - np.asarray(b)))))
    assert err <= rtol * max(1.0, u_scale), (err, u_scale)


@pytest.mark.parametrize("name", SIXDOF_BUILTINS)
def test_6dof_accelerations_and_wrenches_equal_pinocchio_at_random_states(name):
    """20 random states of each 6-DoF built-in (one grasp released in every fourth):
    accelerations, object acceleration and grasp wrenches to 1e-10 relative, per-robot terms
    and reports to 1e-12. ζ̇ is compared directly where the robot's reduced mass matrix has a
    condition number below 1e6 (UR5, Panda) and in the generalized forces M_r Δζ̇ always
    (TIAGo's M_r has κ ≈ 1.6e7 from its light wrist links: rounding of either solve then moves
    ζ̇ by up to κ·ε ≈ 4e-9 relative; measured 6e-10)."""
    from comanip.compiled import _kernels as kern
    from comanip.compiled import _sixdof as kern6

    ref, cpl, start = six_plants(name)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    N = ref.n_robots
    fallbacks = 0
    for trial in range(20):
        attached = [True] * N
        if trial % 4 == 3:
            attached[int(rng.integers(N))] = False
        s = six_random_state(ref, start, rng, attached)
        tau = [rng.normal(size=r.n_dof) * 5.0 for r in ref.robots]
        a_ref = ref.forward_dynamics(s, tau)
        a = cpl.forward_dynamics(s, tau)
        assert_close(a.dV_o, a_ref.dV_o)
        assert_close(a.grasp_wrenches, a_ref.grasp_wrenches)
        assert a.grasp_wrenches.shape == (N, 6)
        assert np.all(a.grasp_wrenches[~np.array(attached)] == 0.0)
        for i, (dz, dz_ref) in enumerate(zip(a.dzeta, a_ref.dzeta, strict=True)):
            M, b = ref.reduced_dynamics(i, s.q[i], s.zeta[i])
            u = np.asarray(ref._inputs(tau)[i, : len(dz)])
            mass_weighted_close(M, dz, dz_ref, float(np.max(np.abs(u - b))))
            if np.linalg.cond(M) < 1e6:
                assert_close(dz, dz_ref)
        # which path the solve took (the dense fallback for an ill-conditioned A_i)
        y = cpl._pack(s)
        P, W = cpl.kernel_params, cpl.kernel_workspace
        kern._terms(
            P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, y.reshape(1, -1), 0, 0, N, True
        )  # the robot terms _evaluate6 works on (its callers compute them first)
        st, _ = kern6._evaluate6(
            P.ints, P.rows, P.glob, W.rob, W.jac, W.vec, W.mat, W.glob, W.S,
            y.reshape(1, -1), 0, cpl._inputs(tau), cpl._att(s.attached),
            np.empty((1, y.size)), 0, np.zeros((N, 6)), W.aux[1:2], 0,
        )  # fmt: skip
        fallbacks += st == kern.FALLBACK
        i = int(rng.integers(N))
        for x, x_ref in zip(
            cpl.reduced_dynamics(i, s.q[i], s.zeta[i]),
            ref.reduced_dynamics(i, s.q[i], s.zeta[i]),
            strict=True,
        ):
            assert_close(x, x_ref, 1e-12)
        assert_close(cpl.grasp_jacobian(i, s.q[i]), ref.grasp_jacobian(i, s.q[i]), 1e-12)
        assert_close(cpl.grasp_drift(i, s.q[i], s.zeta[i]), ref.grasp_drift(i, s.q[i], s.zeta[i]))
        assert_close(cpl.grasp_pose(i, s.q[i]), ref.grasp_pose(i, s.q[i]), 1e-12)
        dz = rng.normal(size=ref.robots[i].n_dof)
        f = rng.normal(size=6) * 3.0
        assert_close(
            cpl.inverse_dynamics(i, s.q[i], s.zeta[i], dz, f),
            ref.inverse_dynamics(i, s.q[i], s.zeta[i], dz, f),
            1e-12,
        )
        assert_close(cpl.grasp_residual(s), ref.grasp_residual(s), 1e-12)
        assert np.max(np.abs(ref.grasp_residual(s))) > 1e-3  # a real residual was compared
        assert_close(cpl.grasp_velocity_error(s), ref.grasp_velocity_error(s), 1e-12)
        e, e_ref = cpl.energy(s), ref.energy(s)
        assert abs(e.kinetic - e_ref.kinetic) <= 1e-12 * max(1.0, e_ref.kinetic)
        assert abs(e.potential - e_ref.potential) <= 1e-12 * max(1.0, abs(e_ref.potential))
    if name == "tiago_pair":  # TIAGo's random states exercise the 6-D dense fallback
        assert fallbacks >= 3, fallbacks


@pytest.mark.parametrize("name", SIXDOF_BUILTINS)
def test_6dof_steps_equal_pinocchio_for_both_integrators(name):
    """One RKMK RK4 and one semi-implicit Euler step from a random state (the object turning
    at 0.3 rad/s): every state entry to 1e-12 (ζ in the generalized forces M_r Δζ / dt where
    κ(M_r) > 1e6, TIAGo: see the test above), the rotation orthonormal to rounding."""
    ref, cpl, start = six_plants(name)
    rng = np.random.default_rng(5)
    s = six_random_state(ref, start, rng)
    tau = [rng.normal(size=r.n_dof) * 5.0 for r in ref.robots]
    dt = 1e-3
    for method in ("rk4", "semi_implicit_euler"):
        a, fa = ref.step_with_wrenches(s, tau, dt, method)
        b, fb = cpl.step_with_wrenches(s, tau, dt, method)
        assert_close(fb, fa)
        np.testing.assert_array_equal(fb, cpl.forward_dynamics(s, tau).grasp_wrenches)
        for x, x_ref in zip((*b.q, b.X_o, b.V_o), (*a.q, a.X_o, a.V_o), strict=True):
            assert_close(x, x_ref, 1e-12)
        for i, (z, z_ref) in enumerate(zip(b.zeta, a.zeta, strict=True)):
            M, bias = ref.reduced_dynamics(i, s.q[i], s.zeta[i])
            if np.linalg.cond(M) < 1e6:
                assert_close(z, z_ref, 1e-12)
            u = np.asarray(ref._inputs(tau)[i, : len(z)])
            mass_weighted_close(M, z / dt, z_ref / dt, float(np.max(np.abs(u - bias))))
        R = np.asarray(b.X_o[3:]).reshape(3, 3)
        assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-14
        assert b.t == a.t and b.attached == a.attached


def six_consistent_start(cpl, start, rng):
    """The start pose with random velocities projected onto the welds (consistent)."""
    zeta = [rng.normal(size=len(z)) * 0.3 for z in start.zeta]
    V = rng.normal(size=6) * [0.2, 0.2, 0.1, 0.3, 0.3, 0.3]
    s = cpl.initial_state(start.q, start.X_o, zeta, V)
    return cpl.project_velocities(s)


def test_6dof_passive_run_conserves_energy_and_the_welds_for_1s():
    """ur5_pair, zero torques, from a consistent moving start (the object turning at up to
    0.3 rad/s): |ΔE|/E < 1e-7 over 1 s at 1 ms (measured 1.8e-8: RK4's truncation, which the
    4th-order test below shows) and the weld residuals at the Baumgarte/truncation level
    (< 1e-9)."""
    _, cpl, start = six_plants("ur5_pair")
    s0 = six_consistent_start(cpl, start, np.random.default_rng(17))
    assert np.max(np.abs(cpl.grasp_velocity_error(s0))) < 1e-12
    drift, s = energy_drift(cpl, s0, 1.0, 1e-3)
    assert drift < 1e-7, drift
    assert abs(s.X_o[2] - s0.X_o[2]) > 0.05  # it really moved
    assert np.max(np.abs(cpl.grasp_residual(s))) < 1e-9


def test_6dof_passive_run_without_gravity_conserves_energy_at_4th_order():
    """ur5_pair without gravity, consistent velocities, RKMK RK4: the energy drift over 1 s
    falls by 2⁴ per halving of dt."""
    _, cpl, start = six_plants("ur5_pair", gravity=0.0)
    s0 = six_consistent_start(cpl, start, np.random.default_rng(23))
    assert cpl.energy(s0).kinetic > 0.1
    drifts = [energy_drift(cpl, s0, 1.0, dt)[0] for dt in (8e-3, 4e-3, 2e-3)]
    orders = np.log2(np.array(drifts[:-1]) / np.array(drifts[1:]))
    assert np.all((orders > 3.0) & (orders < 5.0)), (drifts, orders)


def test_6dof_energy_change_equals_actuator_work_with_random_torques():
    """ur5_pair under random piecewise-constant torques for 0.5 s: E(T) − E(0) equals the
    actuators' work (Simpson's rule over the 1 ms steps) to 1e-6 relative."""
    _, cpl, start = six_plants("ur5_pair")
    s = cpl.initial_state(start.q, start.X_o)
    rng = np.random.default_rng(43)
    dt, per = 1e-3, 20
    E0 = cpl.energy(s).total
    work = 0.0
    for _ in range(25):
        tau = [rng.normal(size=r.n_dof) * 10.0 for r in cpl.robots]
        P = [cpl.actuator_power(s, tau)]
        for _ in range(per):
            s = cpl.step(s, tau, dt)
            P.append(cpl.actuator_power(s, tau))
        w = np.ones(per + 1)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        work += dt / 3.0 * float(w @ np.array(P))
    gap = abs(cpl.energy(s).total - E0 - work)
    assert abs(work) > 1.0
    assert gap < 1e-6 * abs(work), (gap, work)
    assert np.max(np.abs(cpl.grasp_residual(s))) < 1e-8


def test_6dof_release_attach_and_projection_equal_pinocchio():
    ref, cpl, start = six_plants("ur5_pair")
    rng = np.random.default_rng(19)
    zeta = [rng.normal(size=len(z)) * 0.3 for z in start.zeta]
    V = rng.normal(size=6) * 0.2
    s = ref.initial_state(start.q, start.X_o, zeta, V)
    p_ref, p = ref.project_velocities(s), cpl.project_velocities(s)
    for x, x_ref in zip((*p.zeta, p.V_o), (*p_ref.zeta, p_ref.V_o), strict=True):
        assert_close(x, x_ref, 1e-12)
    assert np.max(np.abs(cpl.grasp_velocity_error(p))) < 1e-12
    assert cpl.energy(p).kinetic <= cpl.energy(s).kinetic
    at_ref, at = ref.attach(ref.release(s, 0), 0), cpl.attach(cpl.release(s, 0), 0)
    assert at.attached == (True, True)
    for x, x_ref in zip((*at.zeta, at.V_o), (*at_ref.zeta, at_ref.V_o), strict=True):
        assert_close(x, x_ref, 1e-12)
    open_ = cpl.release(s, 1)
    a = cpl.forward_dynamics(open_, [np.zeros(r.n_dof) for r in cpl.robots])
    assert np.all(a.grasp_wrenches[1] == 0.0)
    M, b = cpl.reduced_dynamics(1, s.q[1], s.zeta[1])
    np.testing.assert_allclose(a.dzeta[1], np.linalg.solve(M, -b), rtol=1e-12, atol=1e-12)
    X = np.array(start.X_o)
    X[0] += 0.1
    with pytest.raises(ConfigError, match="attach"):
        cpl.attach(cpl.initial_state(start.q, X, attached=[True, False], tolerance=None), 1)
    bad = X.copy()
    bad[3] = 2.0
    with pytest.raises(ConfigError, match="rotation"):
        cpl.initial_state(start.q, bad)


def test_6dof_one_arm_at_its_wrist_singularity_takes_the_dense_fallback_and_equals_pinocchio():
    """UR5 arm 0 at its wrist singularity wrist_2 = 0 (q[7]: wrist 1 and 3 axes aligned) in
    the start's other joints, where J_0 has rank 5 even with the platform's columns, so
    A_0 = J_0 M⁻¹ J_0ᵀ is singular and robot 0 cannot be eliminated onto the payload, arm 1
    regular: the closed chain is regular, the
    6-D dense fallback runs and gives Pinocchio's solution."""
    from comanip.compiled import _kernels as kern
    from comanip.compiled import _sixdof as kern6

    ref, cpl, start = six_plants("ur5_pair")
    rng = np.random.default_rng(29)
    for _ in range(10):
        s = six_random_state(ref, start, rng)
        q0 = np.array(start.q[0])  # at the start's heading and shoulder, where the platform's
        q0[7] = 0.0  # columns do not restore the lost rank (elsewhere they do)
        s = ref.initial_state([q0, s.q[1]], s.X_o, s.zeta, s.V_o, tolerance=None)
        assert np.linalg.matrix_rank(ref.grasp_jacobian(0, s.q[0]), 1e-10) == 5
        tau = [rng.normal(size=r.n_dof) * 5.0 for r in ref.robots]
        y = cpl._pack(s)
        P, W = cpl.kernel_params, cpl.kernel_workspace
        kern._terms(
            P.ints, P.rows, P.glob, W.body, W.rob, W.jac, W.vec, y.reshape(1, -1), 0, 0, 2, True
        )  # the robot terms _evaluate6 works on (its callers compute them first)
        st, n_s = kern6._evaluate6(
            P.ints, P.rows, P.glob, W.rob, W.jac, W.vec, W.mat, W.glob, W.S,
            y.reshape(1, -1), 0, cpl._inputs(tau), cpl._att(s.attached),
            np.empty((1, y.size)), 0, np.zeros((2, 6)), W.aux[1:2], 0,
        )  # fmt: skip
        assert st == kern.FALLBACK and n_s == 1 and W.S[0] == 0
        a_ref, a = ref.forward_dynamics(s, tau), cpl.forward_dynamics(s, tau)
        assert_close(a.grasp_wrenches, a_ref.grasp_wrenches)
        assert_close(a.dV_o, a_ref.dV_o)
        for dz, dz_ref in zip(a.dzeta, a_ref.dzeta, strict=True):
            assert_close(dz, dz_ref)


@pytest.mark.slow
@pytest.mark.parametrize("name", SIXDOF_BUILTINS)
def test_closed_loop_6dof_builtin_scenarios_equal_pinocchio_for_1s(name):
    """The 6-DoF built-ins on the compiled plant (the Python loop of comanip.sim, its default
    now) against the Pinocchio plant, same controller: the state trajectories to 1e-9 over
    1 s."""
    a = run_scenario_on(name, "compiled")
    b = run_scenario_on(name, "pinocchio")
    assert a.success
    assert a.meta["plant"] == "compiled"
    assert_same_trajectory(a, b)
