"""Tests of comanip.spatial (DESIGN §1) and of the exception hierarchy in comanip.errors.

Every randomised test draws from ``np.random.default_rng(seed)`` with general values: rotations
are random (not about a coordinate axis), translations and vectors are non-zero in every
component, and each test runs at least 100 cases.
"""

from __future__ import annotations

import numpy as np
import pytest

from comanip.errors import (
    ComanipError,
    ConfigError,
    DimensionError,
    ModelError,
    SimulationDivergedError,
    SingularityError,
)
from comanip.spatial import (
    GRAVITY,
    axis_angle,
    force_transform,
    joint_motion_vector,
    rot_x,
    rot_y,
    rot_z,
    skew,
    unskew,
    velocity_transform,
    velocity_transform_rate,
    wrap_angle,
    yaw_of,
)

N_CASES = 200


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation, built without comanip (QR of a Gaussian matrix)."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = np.asarray(Q * np.sign(np.diag(R)), dtype=float)
    if np.linalg.det(Q) < 0.0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_vec(rng: np.random.Generator, n: int = 3, scale: float = 2.0) -> np.ndarray:
    """A vector with every component non-zero (|x_i| in [0.1, scale]) and random signs."""
    return np.asarray(rng.uniform(0.1, scale, size=n) * rng.choice([-1.0, 1.0], size=n))


def random_unit(rng: np.random.Generator) -> np.ndarray:
    a = random_vec(rng)
    return np.asarray(a / np.linalg.norm(a))


# --------------------------------------------------------------------------------------------
# skew / unskew / rotations
# --------------------------------------------------------------------------------------------


def test_skew_is_cross_product_and_unskew_inverts_it() -> None:
    rng = np.random.default_rng(1)
    for _ in range(N_CASES):
        v, x = random_vec(rng), random_vec(rng)
        S = skew(v)
        assert S.shape == (3, 3)
        np.testing.assert_array_equal(S, -S.T)
        np.testing.assert_allclose(S @ x, np.cross(v, x), rtol=1e-14, atol=1e-14)
        np.testing.assert_array_equal(unskew(S), v)


def test_skew_unskew_batched() -> None:
    rng = np.random.default_rng(2)
    v = rng.normal(size=(N_CASES, 3))
    x = rng.normal(size=(N_CASES, 3))
    S = skew(v)
    assert S.shape == (N_CASES, 3, 3)
    np.testing.assert_allclose((S @ x[..., None])[..., 0], np.cross(v, x), atol=1e-14)
    np.testing.assert_array_equal(unskew(S), v)


def test_unskew_projects_onto_the_antisymmetric_part() -> None:
    rng = np.random.default_rng(3)
    for _ in range(N_CASES):
        v = random_vec(rng)
        B = rng.normal(size=(3, 3))
        sym = B + B.T
        np.testing.assert_allclose(unskew(skew(v) + sym), v, atol=1e-14)


def test_skew_unskew_reject_wrong_shapes() -> None:
    with pytest.raises(DimensionError, match="v must have shape"):
        skew(np.zeros(2))
    with pytest.raises(DimensionError, match="S must have shape"):
        unskew(np.zeros((3, 2)))


def test_axis_angle_is_a_rotation_that_fixes_its_axis() -> None:
    rng = np.random.default_rng(4)
    for _ in range(N_CASES):
        a = random_vec(rng)  # deliberately not unit: axis_angle normalises
        q = rng.uniform(-4.0, 4.0)
        R = axis_angle(a, q)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(R @ a, a, atol=1e-14)
        # Rotation angle from the trace: 1 + 2 cos q.
        assert np.trace(R) == pytest.approx(1.0 + 2.0 * np.cos(q), abs=1e-13)
        # Right-hand sense: a vector x ⟂ a turns towards a × x.
        u = a / np.linalg.norm(a)
        x = np.cross(u, random_vec(rng))
        x /= np.linalg.norm(x)
        np.testing.assert_allclose(R @ x, np.cos(q) * x + np.sin(q) * np.cross(u, x), atol=1e-14)


def test_axis_angle_rejects_zero_and_batched_axes() -> None:
    with pytest.raises(DimensionError, match="axis must be non-zero"):
        axis_angle(np.zeros(3), 0.3)
    with pytest.raises(DimensionError, match="axis must have shape"):
        axis_angle(np.ones((2, 3)), 0.3)
    with pytest.raises(DimensionError, match="axis must have shape"):
        axis_angle(np.ones(4), 0.3)


def test_rot_xyz_equal_axis_angle_on_unit_axes() -> None:
    rng = np.random.default_rng(5)
    for q in rng.uniform(-7.0, 7.0, size=N_CASES):
        np.testing.assert_allclose(rot_x(q), axis_angle([1.0, 0.0, 0.0], q), atol=1e-15)
        np.testing.assert_allclose(rot_y(q), axis_angle([0.0, 1.0, 0.0], q), atol=1e-15)
        np.testing.assert_allclose(rot_z(q), axis_angle([0.0, 0.0, 1.0], q), atol=1e-15)
    # Sense of rotation: +90° about z takes x to y, about x takes y to z, about y takes z to x.
    e = np.eye(3)
    np.testing.assert_allclose(rot_z(np.pi / 2) @ e[0], e[1], atol=1e-15)
    np.testing.assert_allclose(rot_x(np.pi / 2) @ e[1], e[2], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ e[2], e[0], atol=1e-15)


def test_wrap_angle_range_and_equivalence() -> None:
    rng = np.random.default_rng(6)
    a = np.concatenate([rng.uniform(-100.0, 100.0, size=1000), rng.uniform(-4.0, 4.0, size=200)])
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.all(w >= -np.pi)
    assert np.all(w < np.pi)
    turns = (a - w) / (2.0 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    # Already in range: unchanged.
    inside = rng.uniform(-3.0, 3.0, size=200)
    np.testing.assert_allclose(wrap_angle(inside), inside, atol=1e-15)
    # Half-open interval: +π maps to -π.
    assert float(wrap_angle(np.pi)) == pytest.approx(-np.pi)
    assert float(wrap_angle(-np.pi)) == pytest.approx(-np.pi)


def test_yaw_of_recovers_the_yaw_of_a_yaw_pitch_frame() -> None:
    rng = np.random.default_rng(7)
    for _ in range(N_CASES):
        psi = rng.uniform(-np.pi, np.pi)
        pitch = rng.uniform(-1.5, 1.5)
        assert yaw_of(rot_z(psi) @ rot_y(pitch)) == pytest.approx(psi, abs=1e-12)


def test_gravity_constant() -> None:
    assert GRAVITY == 9.81


# --------------------------------------------------------------------------------------------
# U transforms
# --------------------------------------------------------------------------------------------


def test_force_transform_block_structure() -> None:
    rng = np.random.default_rng(8)
    for _ in range(N_CASES):
        R, r = random_rotation(rng), random_vec(rng)
        U = force_transform(R, r)
        assert U.shape == (6, 6)
        np.testing.assert_array_equal(U[:3, :3], R)
        np.testing.assert_array_equal(U[3:, 3:], R)
        np.testing.assert_array_equal(U[:3, 3:], np.zeros((3, 3)))
        np.testing.assert_allclose(U[3:, :3], np.cross(r, R.T).T, atol=1e-14)  # S(r) R
        np.testing.assert_array_equal(velocity_transform(R, r), U.T)


def test_force_transform_moves_a_wrench_and_velocity_transform_a_twist() -> None:
    """U_AB against the rigid-body formulas written with cross products.

    F_A = U_AB F_B: f_A = R f_B, n_A = R n_B + r × (R f_B) (moment moved from B's origin to A's).
    V_B = U_AB^T V_A: ω_B = R^T ω_A, v_B = R^T (v_A + ω_A × r) (velocity of B's origin).
    """
    rng = np.random.default_rng(9)
    for _ in range(N_CASES):
        R, r = random_rotation(rng), random_vec(rng)
        f_B, n_B, v_A, w_A = (random_vec(rng) for _ in range(4))
        F_A = force_transform(R, r) @ np.concatenate([f_B, n_B])
        np.testing.assert_allclose(F_A[:3], R @ f_B, atol=1e-13)
        np.testing.assert_allclose(F_A[3:], R @ n_B + np.cross(r, R @ f_B), atol=1e-13)
        V_B = velocity_transform(R, r) @ np.concatenate([v_A, w_A])
        np.testing.assert_allclose(V_B[3:], R.T @ w_A, atol=1e-13)
        np.testing.assert_allclose(V_B[:3], R.T @ (v_A + np.cross(w_A, r)), atol=1e-13)


def test_compose_transforms() -> None:
    """U_AB U_BC = U_AC with R_AC = R_AB R_BC and r_AC = r_AB + R_AB r_BC."""
    rng = np.random.default_rng(10)
    for _ in range(N_CASES):
        R_AB, R_BC = random_rotation(rng), random_rotation(rng)
        r_AB, r_BC = random_vec(rng), random_vec(rng)
        U_AC = force_transform(R_AB @ R_BC, r_AB + R_AB @ r_BC)
        np.testing.assert_allclose(
            force_transform(R_AB, r_AB) @ force_transform(R_BC, r_BC), U_AC, atol=1e-13
        )
        np.testing.assert_allclose(
            velocity_transform(R_BC, r_BC) @ velocity_transform(R_AB, r_AB),
            velocity_transform(R_AB @ R_BC, r_AB + R_AB @ r_BC),
            atol=1e-13,
        )


def test_inverse_transform() -> None:
    """U_AB^{-1} = U_BA with R_BA = R_AB^T and r_BA = -R_AB^T r_AB."""
    rng = np.random.default_rng(11)
    for _ in range(N_CASES):
        R, r = random_rotation(rng), random_vec(rng)
        U_AB = force_transform(R, r)
        U_BA = force_transform(R.T, -R.T @ r)
        np.testing.assert_allclose(U_AB @ U_BA, np.eye(6), atol=1e-13)
        np.testing.assert_allclose(U_BA @ U_AB, np.eye(6), atol=1e-13)
        np.testing.assert_allclose(np.linalg.inv(U_AB), U_BA, atol=1e-12)


def test_power_is_invariant() -> None:
    """V_B^T F_B = V_A^T F_A with V_B = U_AB^T V_A and F_A = U_AB F_B."""
    rng = np.random.default_rng(12)
    for _ in range(N_CASES):
        R, r = random_rotation(rng), random_vec(rng)
        V_A, F_B = random_vec(rng, 6), random_vec(rng, 6)
        V_B = velocity_transform(R, r) @ V_A
        F_A = force_transform(R, r) @ F_B
        np.testing.assert_allclose(V_B @ F_B, V_A @ F_A, rtol=1e-12, atol=1e-12)


def test_transforms_batched() -> None:
    rng = np.random.default_rng(13)
    R = np.stack([random_rotation(rng) for _ in range(N_CASES)])
    r = rng.normal(size=(N_CASES, 3))
    U = force_transform(R, r)
    Ut = velocity_transform(R, r)
    assert U.shape == (N_CASES, 6, 6)
    for k in range(N_CASES):
        np.testing.assert_array_equal(U[k], force_transform(R[k], r[k]))
        np.testing.assert_array_equal(Ut[k], velocity_transform(R[k], r[k]))
    # Broadcasting one rotation over many translations.
    np.testing.assert_array_equal(force_transform(R[0], r)[5], force_transform(R[0], r[5]))


def test_force_transform_rejects_wrong_shapes() -> None:
    with pytest.raises(DimensionError, match="R_AB"):
        force_transform(np.eye(2), np.zeros(3))
    with pytest.raises(DimensionError, match="r_AB"):
        force_transform(np.eye(3), np.zeros(2))


# --------------------------------------------------------------------------------------------
# velocity_transform_rate against finite differences along joint motions
# --------------------------------------------------------------------------------------------

_H = 1e-5  # central-difference step; truncation error O(h²) ~ 1e-10 for these smooth functions


def _Ut_revolute(q: float, R0: np.ndarray, p0: np.ndarray, a: np.ndarray) -> np.ndarray:
    return velocity_transform(R0 @ axis_angle(a, q), p0)


def _Ut_prismatic(q: float, R0: np.ndarray, p0: np.ndarray, a: np.ndarray) -> np.ndarray:
    return velocity_transform(R0, p0 + R0 @ a * q)


def test_velocity_transform_rate_revolute_matches_finite_differences() -> None:
    """R_AB(q) = R0 axis_angle(a, q), r_AB = p0: ω_rel = a q̇ (in B), v_rel = 0."""
    rng = np.random.default_rng(14)
    for _ in range(N_CASES):
        R0, p0, a = random_rotation(rng), random_vec(rng), random_unit(rng)
        q, qd = rng.uniform(-3.0, 3.0), rng.uniform(0.2, 3.0) * rng.choice([-1.0, 1.0])
        fd = (_Ut_revolute(q + _H, R0, p0, a) - _Ut_revolute(q - _H, R0, p0, a)) / (2 * _H) * qd
        D = velocity_transform_rate(R0 @ axis_angle(a, q), p0, a * qd)
        np.testing.assert_allclose(D, fd, atol=1e-8)
        np.testing.assert_array_equal(
            D, velocity_transform_rate(R0 @ axis_angle(a, q), p0, a * qd, np.zeros(3))
        )
        assert np.max(np.abs(D)) > 0.1  # not trivially zero


def test_velocity_transform_rate_prismatic_matches_finite_differences() -> None:
    """R_AB = R0, r_AB(q) = p0 + R0 a q: ω_rel = 0, v_rel = a q̇ (in B)."""
    rng = np.random.default_rng(15)
    for _ in range(N_CASES):
        R0, p0, a = random_rotation(rng), random_vec(rng), random_unit(rng)
        q, qd = rng.uniform(-2.0, 2.0), rng.uniform(0.2, 3.0) * rng.choice([-1.0, 1.0])
        fd = (_Ut_prismatic(q + _H, R0, p0, a) - _Ut_prismatic(q - _H, R0, p0, a)) / (2 * _H) * qd
        D = velocity_transform_rate(R0, p0 + R0 @ a * q, np.zeros(3), a * qd)
        np.testing.assert_allclose(D, fd, atol=1e-8)
        assert np.max(np.abs(D)) > 0.1


def test_velocity_transform_rate_general_motion_and_batch() -> None:
    """Simultaneous rotation and translation (both ω_rel and v_rel), batched over samples."""
    rng = np.random.default_rng(16)
    n = N_CASES
    R0 = np.stack([random_rotation(rng) for _ in range(n)])
    p0 = rng.normal(size=(n, 3))
    w = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))

    def pose(t: float) -> tuple[np.ndarray, np.ndarray]:
        # B rotates with constant ω_rel (in B) and its origin moves with R_AB(t) v_rel.
        R = np.stack([R0[k] @ axis_angle(w[k], t * float(np.linalg.norm(w[k]))) for k in range(n)])
        # r(t) = p0 + ∫ R(τ) v dτ: use the exact second-order expansion of the integral.
        Sw = skew(w)
        Rv_int = t * v + 0.5 * t**2 * (Sw @ v[..., None])[..., 0]
        return R, p0 + (R0 @ Rv_int[..., None])[..., 0]

    R_t, r_t = pose(0.0)
    fd = (velocity_transform(*pose(_H)) - velocity_transform(*pose(-_H))) / (2.0 * _H)
    D = velocity_transform_rate(R_t, r_t, w, v)
    assert D.shape == (n, 6, 6)
    np.testing.assert_allclose(D, fd, atol=1e-8)
    for k in range(0, n, 17):
        np.testing.assert_array_equal(D[k], velocity_transform_rate(R_t[k], r_t[k], w[k], v[k]))


def test_forward_recursion_of_accelerations_across_a_joint() -> None:
    """dV_B = U^T dV_A + (d/dt U^T) V_A + z q̈ equals the finite-difference derivative of
    V_B(t) = U_AB(q(t))^T V_A(t) + z q̇(t) for a revolute joint (body-component derivatives)."""
    rng = np.random.default_rng(17)
    for _ in range(N_CASES):
        R0, p0, a = random_rotation(rng), random_vec(rng), random_unit(rng)
        V_A0, dV_A = random_vec(rng, 6), random_vec(rng, 6)
        q0, qd0, qdd = rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-2, 2)
        z = joint_motion_vector(a, prismatic=False)
        # V_B(t) along q(t) = q0 + qd0 t + qdd t²/2 and V_A(t) = V_A0 + dV_A t.
        V_B = [
            _Ut_revolute(q0 + qd0 * t + 0.5 * qdd * t**2, R0, p0, a) @ (V_A0 + dV_A * t)
            + z * (qd0 + qdd * t)
            for t in (_H, -_H)
        ]
        fd = (V_B[0] - V_B[1]) / (2.0 * _H)
        R = R0 @ axis_angle(a, q0)
        dV_B = (
            velocity_transform(R, p0) @ dV_A
            + velocity_transform_rate(R, p0, a * qd0) @ V_A0
            + z * qdd
        )
        np.testing.assert_allclose(dV_B, fd, atol=1e-8)


def test_joint_motion_vector() -> None:
    rng = np.random.default_rng(18)
    for _ in range(N_CASES):
        a = random_unit(rng)
        np.testing.assert_array_equal(joint_motion_vector(a, prismatic=False), np.r_[0, 0, 0, a])
        np.testing.assert_array_equal(joint_motion_vector(a, prismatic=True), np.r_[a, 0, 0, 0])
        # The joint torque carried by a cut force is z^T F: the moment about the axis.
        F = random_vec(rng, 6)
        assert joint_motion_vector(a, prismatic=False) @ F == pytest.approx(a @ F[3:])
    with pytest.raises(DimensionError, match="axis"):
        joint_motion_vector(np.ones(2), prismatic=False)


# --------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cls", "builtin"),
    [
        (ConfigError, ValueError),
        (DimensionError, ValueError),
        (ModelError, ValueError),
        (SingularityError, ArithmeticError),
        (SimulationDivergedError, RuntimeError),
    ],
)
def test_error_hierarchy(cls: type[Exception], builtin: type[Exception]) -> None:
    assert issubclass(cls, ComanipError)
    assert issubclass(cls, builtin)
    assert issubclass(ComanipError, Exception)
    for other in (ValueError, ArithmeticError, RuntimeError):
        if other is not builtin:
            assert not issubclass(cls, other)


def test_error_attributes_and_catching() -> None:
    with pytest.raises(SingularityError, match="det J = 0") as info:
        raise SingularityError("det J = 0", time=1.25)
    assert isinstance(info.value, ArithmeticError)
    assert info.value.time == 1.25
    assert SingularityError("x").time is None

    with pytest.raises(SimulationDivergedError, match="diverged") as info2:
        raise SimulationDivergedError("run diverged", time=3.5, step=3500, quantity="tau")
    err = info2.value
    assert isinstance(err, RuntimeError)
    assert (err.time, err.step, err.quantity) == (3.5, 3500, "tau")
    assert str(err) == "run diverged"

    for cls in (ConfigError, DimensionError, ModelError):
        with pytest.raises(ComanipError, match="bad"):
            raise cls("bad value")


def test_wrap_angle_just_below_minus_pi_stays_in_range() -> None:
    a = np.nextafter(-np.pi, -4.0)  # -3.1415926535897936
    w = float(wrap_angle(a))
    assert -np.pi <= w < np.pi


def test_yaw_of_is_continuous_through_vertical_pitch() -> None:
    """yaw_of(rot_z(ψ) rot_y(θ)) = ψ for pitches past ±π/2 (the x-axis yaw would jump by π)."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        psi = rng.uniform(-np.pi + 1e-3, np.pi - 1e-3)
        theta = rng.uniform(-np.pi + 1e-2, np.pi - 1e-2)
        assert abs(yaw_of(rot_z(psi) @ rot_y(theta)) - psi) < 1e-12
