"""Acceptance 4: the plant's per-robot truth (Pinocchio) against a model written out here.

The reference robot (DESIGN §3) is written by hand: positions of the three mass centres and the
grasp point as functions of q = (x, y, θ, q1, q2), their velocities by rigid-body propagation
(checked against complex-step derivatives of the positions), accelerations at ζ̇ = 0 by complex
step along q̇ = T(q) ζ (exact to rounding), and the generalized forces by Kane's equations
(d'Alembert projected on the partial velocities of ζ):

    u_k = Σ_b v_b(e_k) · m_b (a_b + g ẑ) + ω_b(e_k) · (I_w α_b + ω_b × I_w ω_b),  I_w = R I_c Rᵀ.

Nothing here uses Pinocchio, comanip.robots.kinematics or comanip.rigid_body's dynamics.
"""

from __future__ import annotations

import numpy as np
import pytest

from comanip.payload import brahmi2013_payload
from comanip.plant import Plant
from comanip.robots import li_ge_wang_2008

# DESIGN §3 numbers, written out (not read from the description).
D, H, L1, L2 = 1.0, 0.0, 1.0, 1.0
R_WHEEL, B_HALF = 0.5, 0.5
MASSES = (6.0, 1.0, 1.0)
INERTIAS = (np.diag([10.0, 10.0, 19.0]), np.eye(3), np.eye(3))
G = 9.81
STEP = 1e-30  # complex step


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = 0.0 * a, 1.0 + 0.0 * a
    return np.array([[c, -s, z], [s, c, z], [z, z, o]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    z, o = 0.0 * a, 1.0 + 0.0 * a
    return np.array([[c, z, s], [z, o, z], [-s, z, c]])


def frames(q):
    """Positions (platform origin p, joint-1 origin B1, joint-2 origin B2, mass centres c_P, c_1,
    c_2, grasp E) and orientations (R_P, R_1, R_2) of the reference robot; accepts complex q."""
    x, y, th, q1, q2 = q
    p = np.array([x, y, 0.0 * x])
    R_P = _rz(th)
    R_1 = _rz(th + q1)
    # Joint 2 turns about -y of link 1's frame: positive q2 raises the tip.
    R_2 = R_1 @ _ry(-q2)
    B1 = p + R_P @ np.array([D, 0.0, H])
    B2 = B1 + R_1 @ np.array([0.0, 0.0, L1])
    c_P = p + R_P @ np.array([D, 0.0, 0.0])
    c_1 = B1 + R_1 @ np.array([0.0, 0.0, 0.5 * L1])
    c_2 = B2 + R_2 @ np.array([0.5 * L2, 0.0, 0.0])
    E = B2 + R_2 @ np.array([L2, 0.0, 0.0])
    return dict(p=p, B1=B1, B2=B2, c=(c_P, c_1, c_2), E=E, R=(R_P, R_1, R_2))


def qdot(q, zeta):
    """Configuration rate T(q) ζ (no side slip)."""
    th = q[2]
    return np.array([zeta[0] * np.cos(th), zeta[0] * np.sin(th), zeta[1], zeta[2], zeta[3]])


def velocities(q, zeta):
    """Mass-centre velocities, angular velocities and the grasp velocity by rigid-body
    propagation from the platform origin (v along the heading, no lateral component)."""
    f = frames(q)
    v, w, dq1, dq2 = zeta
    th = q[2]
    v_p = np.array([v * np.cos(th), v * np.sin(th), 0.0 * v])
    z = np.array([0.0, 0.0, 1.0])
    w_P = w * z
    w_1 = (w + dq1) * z
    w_2 = w_1 + dq2 * (f["R"][1] @ np.array([0.0, -1.0, 0.0]))
    v_B1 = v_p + np.cross(w_P, f["B1"] - f["p"])
    v_B2 = v_B1 + np.cross(w_1, f["B2"] - f["B1"])
    v_c = (
        v_p + np.cross(w_P, f["c"][0] - f["p"]),
        v_B1 + np.cross(w_1, f["c"][1] - f["B1"]),
        v_B2 + np.cross(w_2, f["c"][2] - f["B2"]),
    )
    v_E = v_B2 + np.cross(w_2, f["E"] - f["B2"])
    return v_c, (w_P, w_1, w_2), v_E


def rate_along(fun, q, zeta):
    """d/dt fun(q) along q̇ = T(q) ζ with ζ held (complex step; exact for analytic fun)."""
    return np.imag(fun(q + 1j * STEP * qdot(q, zeta))) / STEP


def independent_inverse_dynamics(q, zeta, dzeta, g=G):
    """u = Σ_b [v_b(e_k)·m(a + g ẑ) + ω_b(e_k)·(I_w α + ω × I_w ω)] for k = 0..3 (Kane)."""
    q = np.asarray(q, dtype=float)
    _, w_b, _ = velocities(q, zeta)
    # Accelerations: the part at ζ̇ = 0 by complex step, plus the partial velocities times ζ̇.
    a_c = [rate_along(lambda qq, b=b: velocities(qq, zeta)[0][b], q, zeta) for b in range(3)]
    alpha = [rate_along(lambda qq, b=b: velocities(qq, zeta)[1][b], q, zeta) for b in range(3)]
    partial = [velocities(q, e) for e in np.eye(4)]
    for b in range(3):
        a_c[b] = a_c[b] + sum(dzeta[k] * partial[k][0][b] for k in range(4))
        alpha[b] = alpha[b] + sum(dzeta[k] * partial[k][1][b] for k in range(4))
    R = frames(q)["R"]
    u = np.zeros(4)
    for b in range(3):
        I_w = R[b] @ INERTIAS[b] @ R[b].T
        F = MASSES[b] * (a_c[b] + np.array([0.0, 0.0, g]))
        Mom = I_w @ alpha[b] + np.cross(w_b[b], I_w @ w_b[b])
        for k in range(4):
            u[k] += partial[k][0][b] @ F + partial[k][1][b] @ Mom
    return u


def independent_mass_matrix(q):
    partial = [velocities(np.asarray(q, float), e) for e in np.eye(4)]
    R = frames(np.asarray(q, float))["R"]
    M = np.zeros((4, 4))
    for b in range(3):
        I_w = R[b] @ INERTIAS[b] @ R[b].T
        for k in range(4):
            for j in range(4):
                M[k, j] += MASSES[b] * partial[k][0][b] @ partial[j][0][b]
                M[k, j] += partial[k][1][b] @ I_w @ partial[j][1][b]
    return M


def task(q, zeta):
    """Grasp task velocity (ẋ, ẏ, ż, ω_z) of the hand-written model."""
    _, w_b, v_E = velocities(q, zeta)
    return np.array([*v_E, w_b[2][2]])


def random_state(rng):
    q = np.array(
        [
            rng.uniform(-2, 2),
            rng.uniform(-2, 2),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-1.4, 1.4),
        ]
    )
    return q, rng.normal(size=4), rng.normal(size=4) * 2.0


@pytest.fixture(scope="module")
def plant():
    return Plant([li_ge_wang_2008("r1"), li_ge_wang_2008("r2")], brahmi2013_payload())


def test_hand_model_velocities_match_complex_step_of_positions():
    # A test of the test: the propagated velocities are the time derivatives of the positions.
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, zeta, _ = random_state(rng)
        v_c, _, v_E = velocities(q, zeta)
        for b in range(3):
            np.testing.assert_allclose(
                rate_along(lambda qq, b=b: frames(qq)["c"][b], q, zeta), v_c[b], atol=1e-14
            )
        np.testing.assert_allclose(rate_along(lambda qq: frames(qq)["E"], q, zeta), v_E, atol=1e-14)
        # The grasp yaw θ + q1 has rate ω_z of link 2.
        assert task(q, zeta)[3] == pytest.approx(zeta[1] + zeta[2], abs=1e-15)


def test_inverse_dynamics_matches_independent_model_at_60_random_states(plant):
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(60):
        q, zeta, dzeta = random_state(rng)
        u_ref = independent_inverse_dynamics(q, zeta, dzeta)
        u = plant.inverse_dynamics(0, q, zeta, dzeta, np.zeros(4))
        scale = max(1.0, float(np.max(np.abs(u_ref))))
        worst = max(worst, float(np.max(np.abs(u - u_ref))) / scale)
    # Values are O(10-100) N / N·m; both sides are exact to rounding.
    assert worst < 1e-12


def test_reduced_dynamics_and_forward_terms_match_independent_model(plant):
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, zeta, dzeta = random_state(rng)
        M_r, b_r = plant.reduced_dynamics(1, q, zeta)
        np.testing.assert_allclose(M_r, independent_mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(M_r, M_r.T, atol=0.0)
        np.testing.assert_allclose(
            b_r, independent_inverse_dynamics(q, zeta, np.zeros(4)), atol=1e-11
        )
        np.testing.assert_allclose(
            M_r @ dzeta + b_r, independent_inverse_dynamics(q, zeta, dzeta), atol=1e-11
        )


def test_grasp_jacobian_drift_and_pose_match_independent_kinematics(plant):
    rng = np.random.default_rng(4)
    for _ in range(50):
        q, zeta, _ = random_state(rng)
        J_ref = np.column_stack([task(q, e) for e in np.eye(4)])
        np.testing.assert_allclose(plant.grasp_jacobian(0, q), J_ref, atol=1e-14)
        drift_ref = rate_along(lambda qq, z=zeta: task(qq, z), q, zeta)
        np.testing.assert_allclose(plant.grasp_drift(0, q, zeta), drift_ref, atol=1e-12)
        pose = plant.grasp_pose(0, q)
        np.testing.assert_allclose(pose[:3], frames(q)["E"], atol=1e-14)
        yaw_ref = np.arctan2(np.sin(q[2] + q[3]), np.cos(q[2] + q[3]))
        assert pose[3] == pytest.approx(yaw_ref, abs=1e-14)
        # DESIGN §3: det J = -d L2 cos q2.
        assert np.linalg.det(J_ref) == pytest.approx(-D * L2 * np.cos(q[4]), abs=1e-12)


def test_inverse_dynamics_with_grasp_wrench_adds_jacobian_transpose(plant):
    # Virtual work: u·ζ' = (u_free)·ζ' + f·(J ζ') for any ζ', with J from the hand model.
    rng = np.random.default_rng(5)
    for _ in range(50):
        q, zeta, dzeta = random_state(rng)
        f = rng.normal(size=4) * 10.0
        u = plant.inverse_dynamics(0, q, zeta, dzeta, f)
        u_free = independent_inverse_dynamics(q, zeta, dzeta)
        for e in np.eye(4):
            assert u @ e == pytest.approx(u_free @ e + f @ task(q, e), abs=1e-11)


def test_energy_matches_independent_model(plant):
    rng = np.random.default_rng(6)
    q1, z1, _ = random_state(rng)
    q2, z2, _ = random_state(rng)
    X_o = rng.normal(size=4)
    V_o = rng.normal(size=4)
    state = plant.initial_state([q1, q2], X_o, [z1, z2], V_o, tolerance=None)
    E = plant.energy(state)
    kin = 0.5 * z1 @ independent_mass_matrix(q1) @ z1 + 0.5 * z2 @ independent_mass_matrix(q2) @ z2
    kin += 0.5 * (V_o[:3] @ V_o[:3]) * 1.0 + 0.5 * V_o[3] ** 2 * 1.0
    pot = 0.0
    for q in (q1, q2):
        c = frames(q)["c"]
        pot += sum(MASSES[b] * G * c[b][2] for b in range(3))
    pot += 1.0 * G * X_o[2]
    assert E.kinetic == pytest.approx(kin, rel=1e-13)
    assert E.potential == pytest.approx(pot, rel=1e-13, abs=1e-12)
    assert E.total == pytest.approx(kin + pot, rel=1e-13)


def test_actuator_map_matches_design_wheel_formulas(plant):
    rng = np.random.default_rng(7)
    for _ in range(10):
        u = rng.normal(size=4) * 10.0
        tau = plant.actuator_torques(0, u)
        # DESIGN §3: τ_R,L = (r/2)(F_v ± M_ω/b); inversely F_v = (τR+τL)/r, M_ω = b(τR−τL)/r.
        assert tau[0] == pytest.approx(0.5 * R_WHEEL * (u[0] + u[1] / B_HALF), rel=1e-14)
        assert tau[1] == pytest.approx(0.5 * R_WHEEL * (u[0] - u[1] / B_HALF), rel=1e-14)
        assert (tau[0] + tau[1]) / R_WHEEL == pytest.approx(u[0], rel=1e-13)
        assert B_HALF * (tau[0] - tau[1]) / R_WHEEL == pytest.approx(u[1], rel=1e-13, abs=1e-13)
        np.testing.assert_array_equal(tau[2:], u[2:])
