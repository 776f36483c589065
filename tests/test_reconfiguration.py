"""N robots, robot loss, robot join and payload change (issue 7).

Quick tests (short runs via overrides) check the load distribution over the active grasps against
an independently built payload, the per-robot VDC parts against a controller built on the
remaining robots only, the inactive robot's required motion against finite differences along a
plant trajectory, the safe stop against Pinocchio's gravity torques, the segment metrics against
hand-computed series, and the built-in scenarios (geometry, events). The full-length runs of the
acceptance items are marked slow; docs/reconfiguration.md reports their numbers.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from comanip.cli import main
from comanip.control import (
    GraspPD,
    PaperVDC,
    SafeStop,
    SafeStopSettings,
    VDCSettings,
    active_internal_part,
    active_load_share,
    default_estimates,
    make_controller,
)
from comanip.errors import ConfigError
from comanip.payload import (
    Payload,
    circular_grasps,
    grasp_map,
    grasp_map_blocks,
    grasp_poses,
    internal_part,
    internal_wrenches,
    load_distribution,
)
from comanip.plant import Plant
from comanip.plots import EVENT_FIGURES, FIGURES, plot_result
from comanip.results import SimResult, compute_metrics, event_metrics, tracking_error
from comanip.rigid_body import RigidBodyInertia
from comanip.robots import assemble, li_ge_wang_2008
from comanip.scenario import (
    build,
    builtin_scenarios,
    load_scenario,
    parse_scenario,
    scenario_to_dict,
    with_controller,
)
from comanip.scenario.run import run_scenario
from comanip.signals import Command, Measurement
from comanip.spatial import GRAVITY, wrap_angle
from comanip.trajectories import brahmi2013_trajectory

X0 = np.array([1.0, 1.1, 1.0, 0.0])
HEADING = float(np.pi / 2)
BUILTINS = (
    "three_robots",
    "four_robots",
    "six_robots",
    "three_robots_one_fails",
    "payload_triples",
    "join_midway",
)


def system(n: int, radius: float = 0.5) -> tuple[tuple[Any, ...], Payload, tuple[np.ndarray, ...]]:
    """n reference robots on a circular grasp layout, assembled on X0 at heading π/2."""
    robots = tuple(li_ge_wang_2008(name=f"robot{i + 1}") for i in range(n))
    payload = Payload(
        RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(n, radius, 0.0, 0.3), 4
    )
    return robots, payload, assemble(robots, payload, X0, [HEADING] * n)


def vdc(robots: Any, payload: Payload, **kw: Any) -> PaperVDC:
    obj, bodies = default_estimates(robots, payload)
    settings = VDCSettings(
        Gamma=tuple(np.full(4, 200.0) for _ in robots),
        object_estimate=obj,
        body_estimates=bodies,
        **kw,
    )
    return PaperVDC(robots, payload, brahmi2013_trajectory(), settings)


def random_measurement(
    q: tuple[np.ndarray, ...], rng: np.random.Generator, t: float = 0.4
) -> Measurement:
    return Measurement(
        t=t,
        q=tuple(qi + rng.normal(scale=1e-3, size=qi.shape) for qi in q),
        zeta=tuple(rng.normal(scale=0.2, size=4) for _ in q),
        X_o=X0 + rng.normal(scale=1e-3, size=4),
        V_o=rng.normal(scale=0.2, size=4),
    )


def robots_override(n: int, attached: tuple[bool, ...] | None = None) -> str:
    flags = attached or (True,) * n
    items = ", ".join(
        f'{{preset = "li_ge_wang_2008", heading = {HEADING!r}, attached = {str(a).lower()}}}'
        for a in flags
    )
    return f"robots=[{items}]"


# --------------------------------------------------------------------------------------------
# load distribution over the active grasps
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_active_load_share_is_the_inverse_of_the_active_grasps_only(n: int) -> None:
    """W⁺ over the active grasps equals payload.load_distribution of a payload that HAS only
    those grasps (built independently), with their weights; inactive grasps get nothing."""
    rng = np.random.default_rng(n)
    _, payload, _ = system(n)
    for _ in range(5):
        X = X0 + rng.normal(scale=0.3, size=4)
        active = rng.random(n) < 0.6
        active[rng.integers(n)] = True  # at least one grasp holds
        alpha = rng.uniform(0.2, 2.0, n)
        F = rng.normal(size=4)
        W = grasp_map_blocks(payload, X)
        f = active_load_share(W, alpha, active, F)
        sub = payload.with_grasps(
            tuple(g for g, a in zip(payload.grasps, active, strict=True) if a)
        )
        ref = (load_distribution(sub, X, alpha[active]) @ F).reshape(-1, 4)
        np.testing.assert_allclose(f[active], ref, atol=1e-12)
        assert np.all(f[~active] == 0.0)
        np.testing.assert_allclose(grasp_map(payload, X) @ f.ravel(), F, atol=1e-12)
        # scaling every weight changes nothing (no renormalisation needed)
        np.testing.assert_allclose(active_load_share(W, 7.0 * alpha, active, F), f, atol=1e-12)
        fi = rng.normal(size=(n, 4))
        ref_int = internal_part(sub, X, fi[active].ravel()).reshape(-1, 4)
        got = active_internal_part(W, active, fi)
        np.testing.assert_allclose(got[active], ref_int, atol=1e-12)
        assert np.all(got[~active] == 0.0)
    assert np.all(active_load_share(W, alpha, np.zeros(n, bool), F) == 0.0)


def test_internal_wrenches_over_the_attached_grasps() -> None:
    rng = np.random.default_rng(5)
    _, payload, _ = system(3)
    X = X0 + rng.normal(scale=0.2, size=(4, 4))
    f = rng.normal(size=(4, 3, 4))
    attached = np.array([[1, 1, 1], [1, 0, 1], [0, 0, 1], [0, 0, 0]], dtype=float)
    f = f * attached[:, :, None]  # an open grasp transmits nothing
    out = internal_wrenches(payload, X, f, attached)
    for j in range(4):
        held = attached[j] != 0
        if held.any():
            sub = payload.with_grasps(
                tuple(g for g, h in zip(payload.grasps, held, strict=True) if h)
            )
            ref = internal_part(sub, X[j], f[j][held].ravel()).reshape(-1, 4)
            np.testing.assert_allclose(out[j][held], ref, atol=1e-12)
        assert np.all(out[j][~held] == 0.0)
    np.testing.assert_allclose(out[3], 0.0)  # nothing held: nothing internal
    # all attached: the same as without the mask
    np.testing.assert_allclose(
        internal_wrenches(payload, X[:1], f[:1], attached[:1]),
        internal_wrenches(payload, X[:1], f[:1]),
        atol=1e-13,
    )


# --------------------------------------------------------------------------------------------
# the controllers' runtime API
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("n", "inactive"), [(2, (1,)), (3, (0,)), (6, (2, 5))])
def test_inactive_grasp_changes_only_the_load_distribution(
    n: int, inactive: tuple[int, ...]
) -> None:
    """With grasps left out, the active robots get exactly the torques (and the estimates move
    exactly as) of a controller built from scratch on the active robots and grasps only: the
    per-robot VDC parts are untouched, only W⁺ changes."""
    rng = np.random.default_rng(10 + n)
    robots, payload, q = system(n)
    full = vdc(robots, payload)
    keep = [i for i in range(n) if i not in inactive]
    sub = vdc(
        tuple(robots[i] for i in keep), payload.with_grasps(tuple(payload.grasps[i] for i in keep))
    )

    def restrict(m: Measurement) -> Measurement:
        return Measurement(
            m.t, tuple(m.q[i] for i in keep), tuple(m.zeta[i] for i in keep), m.X_o, m.V_o
        )

    m = random_measurement(q, rng)
    full.start_tolerance = sub.start_tolerance = (
        np.inf
    )  # random measurements: the algebra, not a start
    full.reset(m)
    sub.reset(restrict(m))
    for i in inactive:
        full.set_grasp_active(i, False)
    for k in range(3):  # several steps: the adaptation of both must agree too
        m = random_measurement(q, rng, t=0.4 + 1e-3 * k)
        m_sub = restrict(m)
        tau_full = full.step(m.t, m).tau
        tau_sub = sub.step(m.t, m_sub).tau
        for j, i in enumerate(keep):
            np.testing.assert_allclose(tau_full[i], tau_sub[j], rtol=1e-12, atol=1e-9)
        d = full.diagnostics(power_flows=False)
        assert np.all(d.f_d[list(inactive)] == 0.0)
        np.testing.assert_allclose(d.f_d[keep], sub.diagnostics().f_d, atol=1e-10)
    np.testing.assert_allclose(full.theta_hat[0], sub.theta_hat[0], rtol=1e-12)
    for j, i in enumerate(keep):  # each robot's bodies: rows 1 + 3 i .. 1 + 3 (i + 1)
        np.testing.assert_allclose(
            full.theta_hat[1 + 3 * i : 4 + 3 * i], sub.theta_hat[1 + 3 * j : 4 + 3 * j], rtol=1e-12
        )
    assert full.grasp_active == tuple(i not in inactive for i in range(n))
    full.reset(m)  # back to the constructed configuration
    assert all(full.grasp_active) and all(full.robot_commanded)


def test_inactive_robot_feeds_back_its_own_grasp_position() -> None:
    """s_i of an inactive robot is W_iᵀ V_o_r + λ (X_g,target - X_g) - J_i ζ_i, with the grasp
    pose from the plant (Pinocchio) and the target from payload.grasp_poses."""
    rng = np.random.default_rng(3)
    robots, payload, q = system(3)
    plant = Plant(robots, payload)
    c = vdc(robots, payload)
    c.start_tolerance = np.inf  # random measurements: the algebra, not a start
    m = random_measurement(q, rng)
    c.reset(m)
    c.set_grasp_active(1, False)
    c.step(m.t, m)
    d = c.diagnostics(power_flows=False)
    target = grasp_poses(payload, m.X_o)[1]
    e = target - plant.grasp_pose(1, m.q[1])
    e[3] = float(wrap_angle(e[3]))
    W = grasp_map_blocks(payload, m.X_o)
    s_ref = W[1].T @ d.V_o_r + 180.0 * e - plant.grasp_jacobian(1, m.q[1]) @ m.zeta[1]
    np.testing.assert_allclose(d.s[1], s_ref, atol=1e-10)
    assert np.all(d.f_d[1] == 0.0)
    np.testing.assert_allclose(c.step_details(1)["tip"], 200.0 * d.s[1], atol=1e-10)
    # the active ones: no position term
    for i in (0, 2):
        s0 = W[i].T @ d.V_o_r - plant.grasp_jacobian(i, m.q[i]) @ m.zeta[i]
        np.testing.assert_allclose(d.s[i], s0, atol=1e-10)


def test_inactive_robot_required_motion_derivative_matches_finite_differences() -> None:
    """dζ_r of a robot with an open grasp (position feedback included) is the exact time
    derivative of its ζ_r along a motion of the plant (central differences)."""
    rng = np.random.default_rng(21)
    robots, payload, q = system(3)
    plant = Plant(robots, payload)
    zeta = [rng.normal(scale=0.3, size=4) for _ in robots]
    state = plant.initial_state(q, X0 + 1e-3, zeta, rng.normal(scale=0.3, size=4), t=0.7)
    state = plant.project_velocities(plant.release(state, 2))
    tau = [rng.normal(scale=3.0, size=4) for _ in robots]
    h = 1e-4
    samples = [state]
    for _ in range(4):
        s = samples[-1]
        for _ in range(10):
            s = plant.step(s, tau, h / 10)
        samples.append(s)

    def required(s: Any) -> tuple[np.ndarray, np.ndarray]:
        c = vdc(robots, payload, adapt=False)
        c.set_grasp_active(2, False)
        c.step(s.t, plant.measure(s))
        d = c.step_details(2)
        return d["zeta_r"], d["dzeta_r"]

    vals = [required(s) for s in samples]
    f = [v[0] for v in vals]
    fd = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)
    np.testing.assert_allclose(vals[2][1], fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_robot_not_commanded_gets_no_torque_and_frozen_estimates() -> None:
    rng = np.random.default_rng(4)
    robots, payload, q = system(3)
    c = vdc(robots, payload)
    c.start_tolerance = np.inf  # random measurements: the algebra, not a start
    m = random_measurement(q, rng)
    c.reset(m)
    c.on_event("release", 1, 0.4)
    assert c.grasp_active == (True, False, True) and c.robot_commanded == (True, False, True)
    before = c.theta_hat
    for k in range(3):
        tau = c.step(m.t + k * 1e-3, m).tau
        assert np.all(tau[1] == 0.0) and np.any(tau[0] != 0.0)
    after = c.theta_hat
    np.testing.assert_array_equal(after[4:7], before[4:7])  # robot 1's platform and links
    assert np.any(after[1:4] != before[1:4]) and np.any(after[0] != before[0])
    # a singular arm of a robot the controller does not command is not its business
    q_bad = list(m.q)
    q_bad[1] = q_bad[1].copy()
    q_bad[1][4] = np.pi / 2  # cos q2 = 0
    t_next = m.t + 3e-3  # the next control step
    c.step(t_next, Measurement(t_next, tuple(q_bad), m.zeta, m.X_o, m.V_o))
    c.on_event("attach", 1, 0.5)
    assert all(c.grasp_active) and all(c.robot_commanded)
    c.on_event("payload_change", 0, 0.6)  # not announced to controllers: ignored
    for bad in (3, -1, 1.0, True):
        with pytest.raises(ConfigError, match=r"robot index must be an int in 0\.\.2"):
            c.set_grasp_active(bad, False)  # type: ignore[arg-type]


def test_grasp_pd_shares_the_weight_over_the_active_grasps() -> None:
    rng = np.random.default_rng(6)
    robots, payload, q = system(3)
    pd = make_controller("pd", robots, payload, brahmi2013_trajectory())
    assert isinstance(pd, GraspPD)
    pd.start_tolerance = np.inf  # random measurements: the algebra, not a start
    m = random_measurement(q, rng)
    pd.reset(m)
    pd.set_grasp_active(0, False)
    pd.set_robot_commanded(2, False)
    tau = pd.step(m.t, m).tau
    f = pd.diagnostics().f_d
    assert np.all(f[0] == 0.0) and np.all(tau[2] == 0.0)
    m_hat = 0.5  # θ̂(0) = 0.5 θ_true of the 1 kg object
    np.testing.assert_allclose(f[:, 2].sum(), m_hat * GRAVITY, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# the safe stop
# --------------------------------------------------------------------------------------------


def test_safe_stop_at_rest_with_true_parameters_is_the_gravity_torque() -> None:
    """At rest in its held configuration the stop commands exactly the gravity torques of the
    robot's bodies (Pinocchio's inverse dynamics with ζ = ζ̇ = 0 and no grasp wrench)."""
    rng = np.random.default_rng(8)
    robots, payload, q = system(1)
    plant = Plant(robots, payload)
    theta = np.array([b.theta() for b in robots[0].body_inertias()])
    for _ in range(3):
        qi = q[0] + rng.normal(scale=0.4, size=5)
        stop = SafeStop(robots[0], theta, qi)
        u = plant.inverse_dynamics(0, qi, np.zeros(4), np.zeros(4), np.zeros(4))
        np.testing.assert_allclose(stop.generalized_forces(qi, np.zeros(4)), u, atol=1e-10)
        np.testing.assert_allclose(
            stop.command(qi, np.zeros(4)), plant.actuator_torques(0, u), atol=1e-10
        )
        zeta = rng.normal(size=4)
        st = SafeStopSettings()
        du = stop.generalized_forces(qi, zeta) - u
        np.testing.assert_allclose(
            du, [-st.k_v * zeta[0], -st.k_omega * zeta[1], *(-st.Kd * zeta[2:])], atol=1e-10
        )
    with pytest.raises(ConfigError, match="Kp"):
        SafeStopSettings(Kp=-1.0)


def test_safe_stop_brings_a_free_robot_to_rest() -> None:
    """A released robot moving at 0.5 m/s and 0.3 rad/s with its arm swinging stops within 2 s
    under the stop law with the estimates θ̂ = 0.5 θ (the arm then droops by the gravity-model
    error over K_p, about 0.01 rad)."""
    robots, payload, q = system(1)
    plant = Plant(robots, payload)
    s = plant.initial_state(q, X0, [np.array([0.5, 0.3, 0.4, -0.6])], attached=[False])
    theta = 0.5 * np.array([b.theta() for b in robots[0].body_inertias()])
    stop = SafeStop(robots[0], theta, s.q[0])
    for _ in range(2000):
        s = plant.step(s, [stop.command(s.q[0], s.zeta[0])], 1e-3)
    assert np.max(np.abs(s.zeta[0])) < 1e-3, s.zeta[0]
    # Held where it was, but for the droop of the gravity-model error at joint 2: the estimated
    # m r_x of link 2 is half the true 0.5 kg·m, g · 0.25 / K_p below (joint 1 is vertical).
    np.testing.assert_allclose(s.q[0][3], q[0][3], atol=1e-4)
    np.testing.assert_allclose(s.q[0][4], q[0][4] - GRAVITY * 0.25 / 200.0, atol=1e-4)


# --------------------------------------------------------------------------------------------
# scenarios: schema, built-ins, geometry
# --------------------------------------------------------------------------------------------


def test_builtin_reconfiguration_scenarios_exist_and_validate() -> None:
    names = builtin_scenarios()
    for name in BUILTINS:
        assert names.get(name), name
    sc = load_scenario("join_midway")
    assert [r.attached for r in sc.robots] == [True, True, False]
    assert [(e.kind, e.time, e.robot) for e in sc.events] == [("attach", 6.0, 2)]
    sc = load_scenario("three_robots_one_fails")
    ev = sc.events[0]
    assert (ev.kind, ev.time, ev.detection_delay) == ("release", 5.0, 0.02)
    sc = load_scenario("payload_triples")
    assert sc.events[0].mass_factor == 3.0 and sc.events[0].mass is None
    # a round trip of the new keys
    for name in ("join_midway", "payload_triples"):
        sc = load_scenario(name)
        assert parse_scenario(json.loads(json.dumps(scenario_to_dict(sc)))) == sc


@pytest.mark.parametrize(
    ("name", "n"), [("three_robots", 3), ("four_robots", 4), ("six_robots", 6)]
)
def test_layout_scenarios_keep_the_platforms_apart(name: str, n: int) -> None:
    """Axle midpoints at least 2 m apart and footprints (axle with its wheels, axle-to-mount
    body) at least 0.85 m apart at the start (the criterion: not closer than ~0.8 m)."""
    built = build(load_scenario(name))
    assert built.plant.n_robots == n
    q = built.initial_state.q
    segs = []
    for qi in q:
        a = qi[:2]
        head = np.array([np.cos(qi[2]), np.sin(qi[2])])
        lat = 0.5 * np.array([-head[1], head[0]])
        segs.append([(a - lat, a + lat), (a, a + head)])
    s = np.linspace(0.0, 1.0, 101)[:, None]

    def dist(p: Any, r: Any) -> float:
        P = p[0] + s * (p[1] - p[0])
        R = r[0] + s * (r[1] - r[0])
        return float(np.min(np.linalg.norm(P[:, None] - R[None], axis=2)))

    axle = min(np.linalg.norm(q[i][:2] - q[j][:2]) for i, j in itertools.combinations(range(n), 2))
    foot = min(
        dist(a, b) for i, j in itertools.combinations(range(n), 2) for a in segs[i] for b in segs[j]
    )
    assert axle >= 2.0 - 1e-9 and foot >= 0.85, (axle, foot)


def test_attached_false_and_mass_factor_in_the_schema() -> None:
    raw_ok = load_scenario("three_robots", [robots_override(3, (True, False, True))])
    assert [r.attached for r in raw_ok.robots] == [True, False, True]
    built = build(raw_ok)
    assert built.initial_state.attached == (True, False, True)
    with pytest.raises(ConfigError, match=r"events\[0\]: expected exactly one of 'mass' or"):
        load_scenario(
            "three_robots",
            ["events=[{kind = 'payload_change', time = 1.0, mass = 2.0, mass_factor = 2.0}]"],
        )
    with pytest.raises(ConfigError, match="got neither"):
        load_scenario("three_robots", ["events=[{kind = 'payload_change', time = 1.0}]"])
    with pytest.raises(ConfigError, match=r"robots\[1\]\.attached: expected true or false"):
        load_scenario("three_robots", ["robots[1].attached=1"])


def test_open_grasp_needs_a_controller_that_can_leave_it_out() -> None:
    built = build(load_scenario("join_midway", ["scenario.duration=0.01", "events=[]"]))

    class Plain:  # the bare Controller protocol, no reconfiguration API
        def __init__(self, inner: Any) -> None:
            self.inner = inner
            self.period = inner.period

        def reset(self, m: Measurement) -> None:
            self.inner.reset(m)

        def step(self, t: float, m: Measurement) -> Command:
            return self.inner.step(t, m)  # type: ignore[no-any-return]

        def diagnostics(self, power_flows: bool = True) -> Any:
            return self.inner.diagnostics(power_flows)

    with pytest.raises(ConfigError, match=r"robots\[2\]\.attached = false.*set_grasp_active"):
        run_scenario(built, Plain(built.make_controller()), progress=False)


# --------------------------------------------------------------------------------------------
# short closed-loop runs of the events
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_n_robots_on_a_layout_track_the_slow_path(n: int) -> None:
    """N = 1 (one robot carries the object alone on a single 4-D grasp), 2, 3, 6 robots on the
    three_robots layout rule: 0.3 s of the slow path with bounded error."""
    radius = 1.0 if n == 6 else 0.5
    sc = load_scenario(
        "three_robots",
        [
            "scenario.duration=0.3",
            robots_override(n),
            f"payload.layout.n={n}",
            f"payload.layout.radius={radius}",
        ],
    )
    r = run_scenario(build(sc), progress=False)
    assert r.success, r.message
    m = r.metrics()
    assert m["error"]["position"]["max_abs"] < 3e-4, m["error"]["position"]
    assert m["max_grasp_residual"] < 1e-9
    # the object's weight is carried: Σ f_z = m g + m z̈ (z̈ small on this path)
    np.testing.assert_allclose(r.grasp_wrenches[-1, :, 2].sum(), GRAVITY, rtol=2e-3)


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_fixed_estimates_sag_by_the_missing_weight_over_n_loops(n: int) -> None:
    """With θ̂ = 0.5 θ frozen, the N grasp-level loops hold the vertical force the model misses
    -- the object's 0.5 kg and each robot's link-2 first moment 0.25 kg·m (at q2 ≈ 0, over
    L2 = 1 m) -- with a steady sag e_z = (Δm_o g + N g Δ(m r_x)) / (N Γ λ): a load balance
    written independently of the code (docs/reconfiguration.md)."""
    radius = 1.0 if n == 6 else 0.5
    sc, _ = with_controller(
        load_scenario(
            "three_robots",
            [
                "scenario.duration=0.3",
                robots_override(n),
                f"payload.layout.n={n}",
                f"payload.layout.radius={radius}",
            ],
        ),
        "fixed",
    )
    r = run_scenario(build(sc), progress=False)
    assert r.success, r.message
    expected = (0.5 * GRAVITY + n * 0.25 * GRAVITY) / (n * 200.0 * 180.0)
    np.testing.assert_allclose(r.error[-1, 2], expected, rtol=0.02)


def test_release_short_run() -> None:
    """Robot 1 of three lets go at 0.2 s, detected 20 ms later: the run continues, the released
    robot is driven by its safe stop from 0.2 s, the controller gives it a share until 0.22 s and
    none after, and the two others take up its third of the weight."""
    sc = load_scenario("three_robots_one_fails", ["scenario.duration=0.6", "events[0].time=0.2"])
    built = build(sc)
    r = run_scenario(built, progress=False)
    assert r.success, r.message
    t = r.t
    det = r.meta["detections"]
    assert [(d["kind"], d["robot"]) for d in det] == [("release", 1)]
    np.testing.assert_allclose(det[0]["time"], 0.22, atol=1e-9)
    f_d = r.extras["f_d"]
    pending = (t >= 0.2 - 1e-9) & (t < 0.22 - 1e-9)
    assert np.all(f_d[pending, 1, 2] > 1.0)  # still given a share: the detection delay
    assert np.all(f_d[t >= 0.22 - 1e-9, 1] == 0.0)
    assert np.all(r.grasp_wrenches[t >= 0.2 - 1e-9, 1] == 0.0)
    assert np.all(r.extras["attached"][t >= 0.2 - 1e-9] == [1.0, 0.0, 1.0])
    assert np.all(r.extras["attached"][t < 0.2 - 1e-9] == 1.0)
    # the released robot's torques are its safe stop's: rebuild it from the same data
    k = int(np.flatnonzero(t >= 0.2 - 1e-9)[0])
    stop = SafeStop(built.robots[1], r.theta_hat_bodies[1][k], r.q[1][k], gravity=GRAVITY)
    for j in (k, k + 50, len(t) - 1):
        q_j = r.q[1][j]
        np.testing.assert_allclose(r.tau[1][j], stop.command(q_j, r.zeta[1][j]), atol=1e-9)
    assert abs(r.zeta[1][-1][0]) < abs(r.zeta[1][k][0]) + 1e-9  # braking
    # vertical shares: thirds before, halves after (the fixed-point values, measured)
    ev = r.metrics()["events"][0]
    np.testing.assert_allclose(ev["vertical_share_before"], [1 / 3] * 3, atol=2e-3)
    np.testing.assert_allclose(ev["vertical_share_after"], [0.5, 0.0, 0.5], atol=2e-3)
    assert ev["transient_peak"] < 1e-4 and ev["time_to_1mm_s"] == 0.0
    assert 0.0 < ev["transient_peak_time_s"] < 0.05
    assert ev["recovery_time_s"] is not None and ev["recovery_time_s"] < 0.2


@pytest.mark.parametrize("controller", ["fixed", "paper"])
def test_join_short_run(controller: str) -> None:
    """Robot 2 rides along with its grasp open and attaches at 0.3 s: before, it carries nothing
    and stays within 0.1 mm of its grasp point; after, the controller asks equal thirds. With
    fixed estimates (the same model error in every robot) the plant's shares are thirds; with
    adaptation the two robots that carried the object alone have absorbed part of its weight in
    their link-2 estimate, and the difference of the vertical forces is that estimate's gravity
    torque over the arm length (docs/reconfiguration.md)."""
    sc, _ = with_controller(
        load_scenario("join_midway", ["scenario.duration=1.3", "events[0].time=0.3"]), controller
    )
    built = build(sc)
    r = run_scenario(built, progress=False)
    assert r.success, r.message
    t = r.t
    before = t < 0.3 - 1e-9
    assert np.all(r.grasp_wrenches[before, 2] == 0.0) and np.all(r.extras["f_d"][before, 2] == 0)
    gaps = [
        np.abs(built.plant.grasp_pose(2, r.q[2][k]) - grasp_poses(built.payload, r.X_o[k])[2])
        for k in np.flatnonzero(before)
    ]
    assert np.max(gaps) < 1e-4
    log = r.meta["events"][0]
    assert log["kind"] == "attach" and 0.0 <= log["gap"] < 1e-4
    after = t >= 0.3 - 1e-9
    fd = r.extras["f_d"][after, :, 2]
    np.testing.assert_allclose(fd / fd.sum(axis=1, keepdims=True), 1 / 3, atol=1e-12)
    ev = r.metrics()["events"][0]
    shares = np.array(ev["vertical_share_after"])
    fz = np.array(ev["vertical_force_after"])
    if controller == "fixed":
        np.testing.assert_allclose(shares, 1 / 3, atol=1e-5)  # 1 s after the impact
    else:
        # At q2 ≈ 0 a vertical tip force f_z balances L2 f_z of joint-2 torque, and the gravity
        # model of link 2 about joint 2 is g (m r_x)^: an excess Δ(m r_x) pushes g Δ/L2 harder.
        mrx = [th[-1, 2, 1] for th in r.theta_hat_bodies]  # link 2's m r_x, estimated
        assert abs(r.q[0][-1][4]) < 1e-3
        np.testing.assert_allclose(fz[0] - fz[2], GRAVITY * (mrx[0] - mrx[2]) / 1.0, rtol=0.05)
        assert shares[2] < 1 / 3 < shares[0]


def test_join_with_internal_force_feedback_reaches_thirds() -> None:
    """With the internal-wrench feedback on measured grasp wrenches (not in the paper), the
    adaptive controller's measured load shares reach thirds after the join, which feed-forward
    alone does not (test_join_short_run); the feedback stays in the internal subspace, so the
    net object wrench the tips ask for is the one f_d asks for."""
    short = ["scenario.duration=1.3", "events[0].time=0.3"]
    runs = {}
    for gain in ("0.05", "0.0"):
        sc = load_scenario(
            "join_midway_force_feedback", [*short, f"controller.internal_force_gain={gain}"]
        )
        assert sc.controller.name == "paper"
        r = run_scenario(build(sc), progress=False)
        assert r.success, r.message
        fz = r.grasp_wrenches[:, :, 2]
        runs[gain] = (r, fz / fz.sum(axis=1, keepdims=True))
    r, shares = runs["0.05"]
    late = r.t >= 0.5  # 0.2 s after the join
    assert np.max(np.abs(shares[late] - 1 / 3)) < 1e-3
    np.testing.assert_allclose(r.metrics()["events"][0]["vertical_share_after"], 1 / 3, atol=1e-4)
    # Without the feedback (the paper's scheme) the internal wrench keeps the shares unequal.
    _, shares0 = runs["0.0"]
    assert np.max(np.abs(shares0[late] - 1 / 3)) > 1e-2


def test_internal_force_feedback_leaves_the_net_object_wrench_alone() -> None:
    """Tip loads minus Γ s equal f_d plus an internal wrench of the active grasps: W (tip - Γ s)
    = W f_d at every step, with measured wrenches that differ from f_d."""
    robots = tuple(li_ge_wang_2008(f"robot{i}") for i in range(3))
    payload = Payload(
        RigidBodyInertia(1.0, np.zeros(3), np.eye(3)), circular_grasps(3, 0.5), task_dim=4
    )
    X_o = np.array([1.0, 1.1, 1.0, 0.2])
    qs = assemble(robots, payload, X_o, [np.pi / 2] * 3)
    obj, bodies = default_estimates(robots, payload)
    settings = VDCSettings(
        Gamma=(np.full(4, 200.0),) * 3,
        object_estimate=obj,
        body_estimates=bodies,
        internal_force_gain=0.3,
    )
    ctrl = PaperVDC(robots, payload, brahmi2013_trajectory(), settings)
    rng = np.random.default_rng(4)
    W = grasp_map(payload, X_o)
    for k in range(5):
        f_meas = rng.normal(scale=3.0, size=(3, 4))
        m = Measurement(
            t=k * 1e-3,
            q=qs,
            zeta=tuple(np.zeros(r.n_dof) for r in robots),
            X_o=X_o,
            V_o=np.zeros(4),
            grasp_wrenches=f_meas,
        )
        ctrl.step(m.t, m)
        d = ctrl.diagnostics(power_flows=False)
        tips = np.array([ctrl.step_details(i)["tip"] for i in range(3)])
        extra = tips - 200.0 * d.s - d.f_d
        assert np.max(np.abs(extra)) > 1e-3  # the feedback acts
        np.testing.assert_allclose(W @ extra.ravel(), 0.0, atol=1e-10)


def test_payload_change_by_factor_short_run() -> None:
    sc = load_scenario("payload_triples", ["scenario.duration=1.0", "events[0].time=0.3"])
    r = run_scenario(build(sc), progress=False)
    assert r.success, r.message
    t = r.t
    total = r.grasp_wrenches[:, :, 2].sum(axis=1)
    np.testing.assert_allclose(total[t > 0.9], 3.0 * GRAVITY, rtol=2e-3)
    np.testing.assert_allclose(total[(t > 0.2) & (t < 0.3 - 1e-9)], GRAVITY, rtol=2e-3)
    m_hat = r.theta_hat_object[:, 0]
    assert m_hat[-1] > m_hat[int(np.flatnonzero(t >= 0.3 - 1e-9)[0])] + 0.2  # adapts upward
    ev = r.metrics()["events"][0]
    assert ev["kind"] == "payload_change" and ev["robot"] is None
    assert ev["detection_time"] is None


# --------------------------------------------------------------------------------------------
# metrics, figures, command line
# --------------------------------------------------------------------------------------------


def _synthetic(events: list[dict[str, Any]], detections: list[dict[str, Any]]) -> SimResult:
    """t = 0, 0.1, ..., 10; |e_pos| = 1e-5 before t = 4, a 2 mm spike at 4.0-4.2 s, 3e-5 after
    4.2 s; f_z = (3, 3, 3) before 4 s and (4.5, 0, 4.5) after."""
    n = 101
    t = np.linspace(0.0, 10.0, n)
    e = np.where(t < 4.0 - 1e-9, 1e-5, np.where(t < 4.2 + 1e-9, 2e-3, 3e-5))
    X_d = np.zeros((n, 4))
    X_o = X_d.copy()
    X_o[:, 2] = -e
    f = np.zeros((n, 3, 4))
    f[:, :, 2] = np.where(t[:, None] < 4.0 - 1e-9, 3.0, [4.5, 0.0, 4.5])
    f_int = np.zeros_like(f)
    f_int[:, 0, 0] = 0.45  # a squeeze of 10 % of robot 0's wrench
    f_int[:, 2, 0] = -0.45
    f_d = f.copy()
    f_d[:, :, 2] *= 0.5
    return SimResult(
        t=t,
        X_d=X_d,
        V_d=np.zeros((n, 4)),
        X_o=X_o,
        V_o=np.zeros((n, 4)),
        error=tracking_error(X_d, X_o),
        q=tuple(np.zeros((n, 5)) for _ in range(3)),
        zeta=tuple(np.zeros((n, 4)) for _ in range(3)),
        tau=tuple(np.zeros((n, 4)) for _ in range(3)),
        grasp_wrenches=f + f_int,
        internal_wrenches=f_int,
        grasp_residual=np.zeros((n, 3, 4)),
        theta_hat_object=np.zeros((n, 13)),
        theta_hat_bodies=tuple(np.zeros((n, 3, 13)) for _ in range(3)),
        success=True,
        message="completed",
        extras={"f_d": f_d},
        meta={"events": events, "detections": detections},
    )


def test_event_metrics_hand_computed() -> None:
    ev = {"time": 4.0, "kind": "release", "robot": 1, "detection_delay": 0.1}
    r = _synthetic([ev], [{"time": 4.1, "kind": "release", "robot": 1}])
    (m,) = event_metrics(r)
    assert m["kind"] == "release" and m["robot"] == 1
    np.testing.assert_allclose(m["detection_time"], 4.1)
    np.testing.assert_allclose(m["before"]["rms"], 1e-5)
    np.testing.assert_allclose(m["before"]["max_abs"], 1e-5)
    after = np.array([2e-3] * 3 + [3e-5] * 58)  # t = 4.0 .. 10.0
    np.testing.assert_allclose(m["after"]["rms"], np.sqrt(np.mean(after**2)))
    np.testing.assert_allclose(m["after"]["rms_last_2s"], 3e-5)
    np.testing.assert_allclose([m["peak_after"], m["transient_peak"]], 2e-3)
    np.testing.assert_allclose(m["transient_peak_time_s"], 0.0, atol=1e-12)
    np.testing.assert_allclose(m["time_to_1mm_s"], 0.3)  # last sample >= 1 mm at 4.2 s
    np.testing.assert_allclose(m["pre_event_level"], 1e-5)
    assert m["recovery_time_s"] is None  # 3e-5 after: never back under 2 × 1e-5
    np.testing.assert_allclose(m["vertical_force_before"], [3.0, 3.0, 3.0])
    np.testing.assert_allclose(m["vertical_force_after"], [4.5, 0.0, 4.5])
    np.testing.assert_allclose(m["vertical_share_after"], [0.5, 0.0, 0.5])
    np.testing.assert_allclose(m["desired_vertical_share_after"], [0.5, 0.0, 0.5])
    np.testing.assert_allclose(m["equal_share_deviation_after"], 0.1)
    # a second event ends the first one's load window; metrics.json carries both
    ev2 = {"time": 7.0, "kind": "payload_change", "mass": 2.0}
    r2 = _synthetic([ev, ev2], [])
    m1, m2 = compute_metrics(r2)["events"]
    assert m1["detection_time"] is None and m2["kind"] == "payload_change"
    np.testing.assert_allclose(m2["recovery_time_s"], 0.0)  # 3e-5 stays under 2 × 3e-5
    assert compute_metrics(_synthetic([], []))["events"] == []


def test_event_figures_mark_the_events(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import comanip.plots as plots

    saved: list[str] = []

    def record(base: Path, files: Any) -> list[Path]:
        saved.append(base.name)  # the figure is made; drawing it is not what is tested here
        return [base]

    monkeypatch.setattr(plots, "_figure_bytes", lambda fig, formats: [])
    monkeypatch.setattr(plots, "_write_figure", record)
    ev = {"time": 4.0, "kind": "release", "robot": 1, "detection_delay": 0.1}
    r = _synthetic([ev], [{"time": 4.1, "kind": "release", "robot": 1}])
    plot_result(r, tmp_path, formats=("png",))
    assert saved == [*FIGURES, *EVENT_FIGURES]
    saved.clear()
    plot_result(_synthetic([], []), tmp_path, formats=("png",))
    assert saved == list(FIGURES)
    for make in (EVENT_FIGURES["load_shares"], FIGURES["errors_log"], FIGURES["wrenches"]):
        fig = make(r)
        xs = {
            float(ln.get_xdata()[0])
            for ax in fig.axes
            for ln in ax.get_lines()
            if len(set(np.asarray(ln.get_xdata(), float))) == 1
        }
        assert {4.0, 4.1} <= xs  # the event and its detection
    # the true mass is a step at each payload change: 2 kg, then ×1.5 = 3 kg at 7 s
    changes = [
        {"time": 5.0, "kind": "payload_change", "mass": 2.0, "inertia": None},
        {"time": 7.0, "kind": "payload_change", "mass": None, "mass_factor": 1.5},
    ]
    r = dataclasses.replace(_synthetic(changes, []), scenario={"payload": {"mass": 1.0}})
    (step,) = [
        ln
        for ln in EVENT_FIGURES["object_mass"](r).axes[0].get_lines()
        if ln.get_label() == "true mass"
    ]
    ts, ms = np.asarray(step.get_xdata(), float), np.asarray(step.get_ydata(), float)
    np.testing.assert_allclose(ts, [0.0, 5.0, 7.0, 10.0])
    np.testing.assert_allclose(ms, [1.0, 2.0, 3.0, 3.0])


def test_cli_run_prints_the_event_table(tmp_path: Path) -> None:
    import io

    out, err = io.StringIO(), io.StringIO()
    code = main(
        [
            "run",
            "three_robots_one_fails",
            "--set",
            "scenario.duration=0.3",
            "--set",
            "events[0].time=0.1",
            "--out",
            str(tmp_path / "r"),
            "--no-plots",
            "--quiet",
        ],
        stdout=out,
        stderr=err,
    )
    assert code == 0, err.getvalue()
    text = out.getvalue()
    assert "release robots[1] @ 0.1 s" in text and "f_z shares after" in text
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["events"][0]["kind"] == "release"
    assert metrics["events"][0]["detection_time"] == pytest.approx(0.12)


# --------------------------------------------------------------------------------------------
# full-length runs (acceptance items; numbers in docs/reconfiguration.md)
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_payload_triples_adaptation_beats_fixed_by_far() -> None:
    """Acceptance 3: after the object's mass triples at 4 s, the object-mass estimate moves
    toward 3 kg and the final-2-s RMS position error is at least 5× lower than fixed's."""
    results = {}
    for name in ("paper", "fixed"):
        sc, _ = with_controller(load_scenario("payload_triples"), name)
        results[name] = run_scenario(build(sc), progress=False)
        assert results[name].success, results[name].message
    paper, fixed = (results[n].metrics()["error"]["position"] for n in ("paper", "fixed"))
    assert 5.0 * paper["rms_last_2s"] < fixed["rms_last_2s"], (paper, fixed)
    r = results["paper"]
    m_hat = r.theta_hat_object[:, 0]
    k = int(np.flatnonzero(r.t >= 4.0 - 1e-9)[0])
    assert m_hat[-1] > m_hat[k] + 0.5 and m_hat[-1] < 3.05


@pytest.mark.slow
def test_one_of_three_fails_and_six_robots_stay_bounded() -> None:
    """Acceptance 1-2, shortened: the failure at 5 s of a 7 s run, and six robots for 6 s."""
    r = run_scenario(
        build(load_scenario("three_robots_one_fails", ["scenario.duration=7.0"])), progress=False
    )
    assert r.success, r.message
    ev = r.metrics()["events"][0]
    assert ev["transient_peak"] < 1e-4 and ev["time_to_1mm_s"] == 0.0
    np.testing.assert_allclose(ev["vertical_share_after"], [0.5, 0.0, 0.5], atol=5e-3)
    r6 = run_scenario(build(load_scenario("six_robots", ["scenario.duration=6.0"])), progress=False)
    assert r6.success, r6.message
    assert r6.metrics()["error"]["position"]["max_abs"] < 3e-4
