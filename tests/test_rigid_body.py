"""Tests of comanip.rigid_body: the VDC rigid body in Zhu's 13-parameter form (DESIGN §2).

The module's matrices are checked against references written here independently: a Newton–Euler
computation with cross products, and the explicit DESIGN §2 formulas for M, C and G in terms of
(m, r, I_c). Inertias are physical and general: a box of random dimensions and mass, rotated by a
random rotation (so I_c has non-zero off-diagonal entries), with a mass centre that is non-zero in
every component. Every randomised test uses ``np.random.default_rng(seed)`` and >= 100 cases.
"""

from __future__ import annotations

import numpy as np
import pytest

from comanip.errors import DimensionError, ModelError
from comanip.rigid_body import (
    N_PARAMETERS,
    THETA_NAMES,
    RigidBodyInertia,
    coriolis_matrix,
    gravity_wrench,
    inertia_problems,
    mass_matrix,
    net_wrench,
    regressor,
)

N_CASES = 200


# --------------------------------------------------------------------------------------------
# Random, physical, general samples (built without comanip)
# --------------------------------------------------------------------------------------------


def S(v: np.ndarray) -> np.ndarray:
    """Skew matrix, written here so the references do not rely on comanip.spatial."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = np.asarray(Q * np.sign(np.diag(R)), dtype=float)
    if np.linalg.det(Q) < 0.0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_vec(rng: np.random.Generator, n: int = 3, scale: float = 2.0) -> np.ndarray:
    """Every component non-zero (|x_i| in [0.1, scale]), random signs."""
    return np.asarray(rng.uniform(0.1, scale, size=n) * rng.choice([-1.0, 1.0], size=n))


def random_body(rng: np.random.Generator) -> tuple[float, np.ndarray, np.ndarray]:
    """(m, r, I_c) of a solid box with sides (a, b, c), rotated by a random rotation."""
    m = rng.uniform(0.5, 10.0)
    a, b, c = rng.uniform(0.1, 2.0, size=3)
    principal = m / 12.0 * np.array([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    Q = random_rotation(rng)
    I_c = Q @ np.diag(principal) @ Q.T
    I_c = 0.5 * (I_c + I_c.T)
    r = random_vec(rng, scale=1.0)
    return m, r, I_c


def random_inertia(rng: np.random.Generator) -> RigidBodyInertia:
    m, r, I_c = random_body(rng)
    return RigidBodyInertia(mass=m, com=r, inertia=I_c)


def random_gravity(rng: np.random.Generator) -> np.ndarray:
    """g_A = R_WA^T (0, 0, +9.81) for a random body orientation R_WA."""
    return np.asarray(random_rotation(rng).T @ np.array([0.0, 0.0, 9.81]))


def reference_M(m: float, r: np.ndarray, I_c: np.ndarray) -> np.ndarray:
    """DESIGN §2: M = [[m I, -m S(r)], [m S(r), I_c - m S(r) S(r)]]."""
    return np.block([[m * np.eye(3), -m * S(r)], [m * S(r), I_c - m * S(r) @ S(r)]])


def reference_C(m: float, r: np.ndarray, I_c: np.ndarray, w: np.ndarray) -> np.ndarray:
    """DESIGN §2: C(ω) = [[m S(ω), -m S(ω)S(r)],
    [m S(r)S(ω), -m S(r)S(ω)S(r) + I_c S(ω) + S(ω) I_c]]."""
    Sw, Sr = S(w), S(r)
    return np.block(
        [[m * Sw, -m * Sw @ Sr], [m * Sr @ Sw, -m * Sr @ Sw @ Sr + I_c @ Sw + Sw @ I_c]]
    )


def reference_G(m: float, r: np.ndarray, g: np.ndarray) -> np.ndarray:
    """DESIGN §2: G = [m g; m S(r) g]."""
    return np.concatenate([m * g, m * S(r) @ g])


def newton_euler(
    m: float, r: np.ndarray, I_c: np.ndarray, dV: np.ndarray, V: np.ndarray, g: np.ndarray
) -> np.ndarray:
    """Net wrench about the frame origin from Newton–Euler with cross products.

    V = [v; ω] (v: velocity of the origin), dV = [a; α] (body-component derivatives),
    g: upward gravity in the body frame. With I_A = I_c + m(|r|² I - r r^T) (parallel axes):
        f = m (a + ω×v + α×r + ω×(ω×r) + g)
        n = I_A α + ω×(I_A ω) + m r×(a + ω×v + g)
    """
    v, w = V[:3], V[3:]
    a, alpha = dV[:3], dV[3:]
    I_A = I_c + m * (r @ r * np.eye(3) - np.outer(r, r))
    f = m * (a + np.cross(w, v) + np.cross(alpha, r) + np.cross(w, np.cross(w, r)) + g)
    n = I_A @ alpha + np.cross(w, I_A @ w) + m * np.cross(r, a + np.cross(w, v) + g)
    return np.concatenate([f, n])


def scale_of(*arrays: np.ndarray) -> float:
    return max(float(np.max(np.abs(x))) for x in arrays)


# --------------------------------------------------------------------------------------------
# θ, RigidBodyInertia
# --------------------------------------------------------------------------------------------


def test_random_inertias_are_general() -> None:
    """The samples used below really are non-symmetric: off-diagonal I_c, non-zero com."""
    rng = np.random.default_rng(100)
    for _ in range(N_CASES):
        m, r, I_c = random_body(rng)
        assert np.min(np.abs(I_c[np.triu_indices(3, 1)])) > 0.0
        assert np.min(np.abs(r)) >= 0.1
        assert inertia_problems(m, r, I_c) == []


def test_theta_order_matches_design() -> None:
    m, r = 2.5, np.array([0.3, -0.2, 0.7])
    I_c = np.array([[1.2, 0.1, -0.05], [0.1, 0.9, 0.02], [-0.05, 0.02, 1.5]])
    th = RigidBodyInertia(mass=m, com=r, inertia=I_c).theta()
    rx, ry, rz = r
    expected = [
        m,
        m * rx,
        m * ry,
        m * rz,
        m * rx**2,
        m * ry**2,
        m * rz**2,
        m * rx * ry - 0.1,
        m * rx * rz + 0.05,
        m * ry * rz - 0.02,
        1.2,
        0.9,
        1.5,
    ]
    np.testing.assert_allclose(th, expected, rtol=1e-15)
    assert th.shape == (N_PARAMETERS,) == (13,)
    assert len(THETA_NAMES) == 13
    assert THETA_NAMES[0] == "m"
    assert THETA_NAMES[4] == "m*rx^2"
    assert THETA_NAMES[7] == "m*rx*ry-Ixy"
    assert THETA_NAMES[12] == "Izz"


def test_from_theta_round_trip() -> None:
    rng = np.random.default_rng(101)
    for _ in range(N_CASES):
        m, r, I_c = random_body(rng)
        body = RigidBodyInertia(mass=m, com=r, inertia=I_c)
        back = RigidBodyInertia.from_theta(body.theta())
        assert back.mass == pytest.approx(m, rel=1e-14)
        np.testing.assert_allclose(back.com, r, rtol=1e-13)
        np.testing.assert_allclose(back.inertia, I_c, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(back.theta(), body.theta(), rtol=1e-12, atol=1e-14)


def test_from_theta_zero_com() -> None:
    body = RigidBodyInertia(mass=3.0)
    back = RigidBodyInertia.from_theta(body.theta())
    np.testing.assert_array_equal(back.com, np.zeros(3))
    np.testing.assert_array_equal(back.inertia, np.eye(3))


@pytest.mark.parametrize("k", [4, 5, 6])
def test_from_theta_rejects_inconsistent_theta(k: int) -> None:
    rng = np.random.default_rng(102 + k)
    for _ in range(N_CASES):
        th = random_inertia(rng).theta()
        th[k] *= 1.0 + rng.uniform(1e-6, 0.5) * rng.choice([-1.0, 1.0])
        with pytest.raises(ModelError, match=rf"theta\[{k}\]"):
            RigidBodyInertia.from_theta(th)


def test_from_theta_rejects_bad_mass_and_shape() -> None:
    th = RigidBodyInertia(mass=2.0, com=np.array([0.1, 0.2, 0.3])).theta()
    for bad_m in (0.0, -1.0):
        t = th.copy()
        t[0] = bad_m
        with pytest.raises(ModelError, match=r"theta\[0\] \(mass\)"):
            RigidBodyInertia.from_theta(t)
    t = th.copy()
    t[9] = np.nan
    with pytest.raises(ModelError, match="finite"):
        RigidBodyInertia.from_theta(t)
    for shape in [(12,), (14,), (13, 1), (2, 13)]:
        with pytest.raises(DimensionError, match="theta must have shape"):
            RigidBodyInertia.from_theta(np.ones(shape))


def test_from_theta_rejects_consistent_but_nonphysical_theta() -> None:
    """m r_i² consistent, but the recovered inertia breaks the triangle inequality."""
    th = RigidBodyInertia(mass=1.0, com=np.array([0.1, 0.2, 0.3])).theta()
    th[12] = 5.0  # Izz = 5 > Ixx + Iyy = 2
    with pytest.raises(ModelError, match="triangle"):
        RigidBodyInertia.from_theta(th)


def test_inertia_is_frozen_and_spatial_inertia_is_M() -> None:
    rng = np.random.default_rng(103)
    for _ in range(N_CASES):
        m, r, I_c = random_body(rng)
        body = RigidBodyInertia(mass=m, com=r, inertia=I_c)
        np.testing.assert_allclose(body.spatial_inertia(), reference_M(m, r, I_c), atol=1e-12)
    with pytest.raises(ValueError, match="read-only"):
        body.com[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        body.inertia[0, 0] = 1.0
    with pytest.raises(AttributeError):
        body.mass = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "substrings"),
    [
        ({"mass": 0.0}, ["mass", "> 0"]),
        ({"mass": -2.0}, ["mass", "> 0"]),
        ({"mass": np.nan}, ["mass", "finite"]),
        ({"mass": np.inf}, ["mass", "finite"]),
        ({"com": [0.1, np.nan, 0.2]}, ["com", "finite"]),
        ({"com": [0.1, 0.2]}, ["com", "shape"]),
        ({"com": np.zeros((3, 1))}, ["com", "shape"]),
        ({"inertia": np.diag([1.0, np.nan, 1.0])}, ["inertia", "finite"]),
        ({"inertia": np.eye(2)}, ["inertia", "shape"]),
        ({"inertia": np.ones(3)}, ["inertia", "shape"]),
        ({"inertia": [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, ["symmetric"]),
        ({"inertia": np.diag([1.0, 1.0, -0.5])}, ["positive definite"]),
        ({"inertia": np.diag([1.0, 1.0, 0.0])}, ["positive definite"]),
        ({"inertia": np.diag([1.0, 1.0, 2.5])}, ["triangle"]),
        ({"inertia": np.diag([0.2, 1.0, 0.7])}, ["triangle"]),
    ],
)
def test_invalid_inertia_raises_model_error_naming_the_problem(
    kwargs: dict[str, object], substrings: list[str]
) -> None:
    args: dict[str, object] = {"mass": 1.0, "com": np.zeros(3), "inertia": np.eye(3)}
    args.update(kwargs)
    with pytest.raises(ModelError) as info:
        RigidBodyInertia(**args)  # type: ignore[arg-type]
    msg = str(info.value)
    for sub in substrings:
        assert sub in msg, f"{sub!r} not in {msg!r}"
    assert inertia_problems(args["mass"], args["com"], args["inertia"])  # type: ignore[arg-type]


def test_rotated_nonphysical_inertia_is_detected() -> None:
    """Triangle violation hidden by a general rotation (no diagonal test would see it)."""
    rng = np.random.default_rng(104)
    for _ in range(N_CASES):
        Q = random_rotation(rng)
        p = rng.uniform(0.1, 1.0, size=2)
        bad = np.array([p[0], p[1], (p[0] + p[1]) * rng.uniform(1.01, 3.0)])
        I = Q @ np.diag(bad) @ Q.T
        I = 0.5 * (I + I.T)
        with pytest.raises(ModelError, match="triangle"):
            RigidBodyInertia(mass=1.0, com=random_vec(rng), inertia=I)


def test_triangle_equality_is_accepted() -> None:
    """A thin plate (I_zz = I_xx + I_yy) is physical."""
    RigidBodyInertia(mass=1.0, inertia=np.diag([0.3, 0.7, 1.0]))


# --------------------------------------------------------------------------------------------
# M, C, G against the explicit formulas and Newton–Euler
# --------------------------------------------------------------------------------------------


def test_matrices_match_design_formulas() -> None:
    rng = np.random.default_rng(105)
    for _ in range(N_CASES):
        m, r, I_c = random_body(rng)
        th = RigidBodyInertia(mass=m, com=r, inertia=I_c).theta()
        w, g = random_vec(rng), random_gravity(rng)
        np.testing.assert_allclose(mass_matrix(th), reference_M(m, r, I_c), atol=1e-12)
        np.testing.assert_allclose(
            coriolis_matrix(th, w), reference_C(m, r, I_c, w), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(gravity_wrench(th, g), reference_G(m, r, g), atol=1e-12)


def test_net_wrench_equals_newton_euler() -> None:
    """M dV + C(ω) V + G with ω = V[3:] is the Newton–Euler wrench about the frame origin."""
    rng = np.random.default_rng(106)
    for _ in range(N_CASES):
        m, r, I_c = random_body(rng)
        th = RigidBodyInertia(mass=m, com=r, inertia=I_c).theta()
        dV, V, g = random_vec(rng, 6), random_vec(rng, 6), random_gravity(rng)
        ref = newton_euler(m, r, I_c, dV, V, g)
        tol = 1e-12 * scale_of(ref)
        np.testing.assert_allclose(net_wrench(th, dV, V, V[3:], g), ref, atol=tol)
        np.testing.assert_allclose(regressor(dV, V, V[3:], g) @ th, ref, atol=tol)
        # The explicit DESIGN formulas give the same wrench.
        explicit = (
            reference_M(m, r, I_c) @ dV + reference_C(m, r, I_c, V[3:]) @ V + reference_G(m, r, g)
        )
        np.testing.assert_allclose(explicit, ref, atol=tol)


def test_regressor_times_theta_is_net_wrench() -> None:
    """Y(dV_r, V_r, ω, g) θ = M dV_r + C(ω) V_r + G with a measured ω ≠ V_r[3:]."""
    rng = np.random.default_rng(107)
    for _ in range(N_CASES):
        m, r, I_c = random_body(rng)
        th = RigidBodyInertia(mass=m, com=r, inertia=I_c).theta()
        dV_r, V_r, w, g = (
            random_vec(rng, 6),
            random_vec(rng, 6),
            random_vec(rng),
            random_gravity(rng),
        )
        assert np.min(np.abs(w - V_r[3:])) > 0.0
        Y = regressor(dV_r, V_r, w, g)
        assert Y.shape == (6, 13)
        ref = reference_M(m, r, I_c) @ dV_r + reference_C(m, r, I_c, w) @ V_r + reference_G(m, r, g)
        tol = 1e-12 * scale_of(ref)
        np.testing.assert_allclose(Y @ th, net_wrench(th, dV_r, V_r, w, g), atol=tol)
        np.testing.assert_allclose(Y @ th, ref, atol=tol)


def test_regressor_is_linear_for_arbitrary_theta() -> None:
    """Y θ = net_wrench(θ) holds for every θ, not only physical ones (the model is linear)."""
    rng = np.random.default_rng(108)
    for _ in range(N_CASES):
        th = rng.normal(size=13)
        dV_r, V_r, w, g = (
            rng.normal(size=6),
            rng.normal(size=6),
            rng.normal(size=3),
            rng.normal(size=3),
        )
        np.testing.assert_allclose(
            regressor(dV_r, V_r, w, g) @ th, net_wrench(th, dV_r, V_r, w, g), atol=1e-12
        )


def test_mass_matrix_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(109)
    for _ in range(N_CASES):
        M = mass_matrix(random_inertia(rng).theta())
        np.testing.assert_allclose(M, M.T, atol=1e-15)
        assert np.min(np.linalg.eigvalsh(M)) > 0.0


def test_coriolis_matrix_skew_symmetric() -> None:
    rng = np.random.default_rng(110)
    for _ in range(N_CASES):
        th = random_inertia(rng).theta()
        C = coriolis_matrix(th, random_vec(rng))
        tol = 1e-13 * scale_of(C)
        np.testing.assert_allclose(C + C.T, np.zeros((6, 6)), atol=tol)
        e = random_vec(rng, 6)
        assert abs(e @ C @ e) <= tol * float(e @ e)


def test_triple_skew_identity() -> None:
    """-S(r)S(ω)S(r) + S(r)²S(ω) + S(ω)S(r)² = -|r|² S(ω): why only m|r|² enters C."""
    rng = np.random.default_rng(111)
    for _ in range(N_CASES):
        r, w = random_vec(rng), random_vec(rng)
        Sr, Sw = S(r), S(w)
        lhs = -Sr @ Sw @ Sr + Sr @ Sr @ Sw + Sw @ Sr @ Sr
        np.testing.assert_allclose(lhs, -(r @ r) * Sw, atol=1e-13)


# --------------------------------------------------------------------------------------------
# Rank of the stacked regressor
# --------------------------------------------------------------------------------------------


def _stacked_regressor(rng: np.random.Generator, n_samples: int) -> np.ndarray:
    return np.vstack(
        [
            regressor(random_vec(rng, 6), random_vec(rng, 6), random_vec(rng), random_gravity(rng))
            for _ in range(n_samples)
        ]
    )


# The two θ-directions that keep m, m r, I_A (about the origin) and m|r|² unchanged:
# I_A,xx = θ10 + θ5 + θ6, I_A,yy = θ11 + θ4 + θ6, I_A,zz = θ12 + θ4 + θ5, m|r|² = θ4 + θ5 + θ6.
_NULL = np.zeros((2, 13))
_NULL[0, [4, 5, 10, 11]] = [1.0, -1.0, 1.0, -1.0]
_NULL[1, [5, 6, 11, 12]] = [1.0, -1.0, 1.0, -1.0]


def test_stacked_regressor_has_rank_11() -> None:
    """The stacked regressor of many random samples has rank 11, not 13.

    This is expected, not a defect. The wrench M dV + C(ω) V + G depends on θ only through
    m (1), m r (3), the inertia about the frame origin I_A = I_c - m S(r)S(r) (6 entries) and
    m|r|² (1) = 11 combinations: M and G use m, m r and I_A; in C the m r r products appear only
    as -m S(r)S(ω)S(r) + m S(r)²S(ω) + m S(ω)S(r)² = -m|r|² S(ω). The 13 parameters
    therefore have 13 - 11 = 2 directions that no motion excites, so adaptive estimates need not
    converge to the true θ (the projection bounds keep them sane).
    """
    rng = np.random.default_rng(112)
    for n_samples in (20, 40):
        Y = _stacked_regressor(rng, n_samples)
        assert Y.shape == (6 * n_samples, 13)
        sv = np.linalg.svd(Y, compute_uv=False)
        assert np.linalg.matrix_rank(Y) == 11
        assert sv[10] / sv[0] > 1e-3  # 11 well-excited directions
        assert sv[11] / sv[0] < 1e-13  # and 2 exactly unexcited ones


def test_null_directions_leave_every_wrench_unchanged() -> None:
    """The two null directions of the stacked regressor are the analytic ones (_NULL), and
    moving θ along them changes no wrench for fresh samples that were not stacked."""
    rng = np.random.default_rng(113)
    Y = _stacked_regressor(rng, 30)
    _, _, Vt = np.linalg.svd(Y)
    null = Vt[11:]  # numerical null space, 2 × 13
    # Same subspace: each analytic direction lies in the numerical null space and vice versa.
    P = null.T @ null
    for n in _NULL:
        np.testing.assert_allclose(P @ n, n, atol=1e-12)
        np.testing.assert_allclose(Y @ n, np.zeros(Y.shape[0]), atol=1e-11)
    Q, _ = np.linalg.qr(_NULL.T)
    np.testing.assert_allclose(Q @ (Q.T @ null.T), null.T, atol=1e-12)
    # The 11 other singular directions are excited: moving along them changes wrenches.
    assert np.linalg.norm(Y @ Vt[10]) > 1e-3 * np.linalg.norm(Y @ Vt[0])

    for _ in range(N_CASES):
        th = random_inertia(rng).theta()
        t = rng.normal(size=2)
        th_moved = th + t @ null
        dV_r, V_r, w, g = (
            random_vec(rng, 6),
            random_vec(rng, 6),
            random_vec(rng),
            random_gravity(rng),
        )
        ref = net_wrench(th, dV_r, V_r, w, g)
        tol = 1e-12 * scale_of(ref)
        np.testing.assert_allclose(net_wrench(th_moved, dV_r, V_r, w, g), ref, atol=tol)
        np.testing.assert_allclose(mass_matrix(th_moved), mass_matrix(th), atol=1e-12)
        np.testing.assert_allclose(coriolis_matrix(th_moved, w), coriolis_matrix(th, w), atol=1e-12)


# --------------------------------------------------------------------------------------------
# Batched calls
# --------------------------------------------------------------------------------------------

N_BATCH = 1000


def test_batched_calls_equal_per_sample_results() -> None:
    rng = np.random.default_rng(114)
    th = np.stack([random_inertia(rng).theta() for _ in range(N_BATCH)])
    dV = rng.normal(size=(N_BATCH, 6))
    V = rng.normal(size=(N_BATCH, 6))
    w = rng.normal(size=(N_BATCH, 3))
    g = np.stack([random_gravity(rng) for _ in range(N_BATCH)])

    Y, M = regressor(dV, V, w, g), mass_matrix(th)
    C, G = coriolis_matrix(th, w), gravity_wrench(th, g)
    F = net_wrench(th, dV, V, w, g)
    assert Y.shape == (N_BATCH, 6, 13)
    assert M.shape == C.shape == (N_BATCH, 6, 6)
    assert G.shape == F.shape == (N_BATCH, 6)
    for k in range(N_BATCH):
        np.testing.assert_allclose(Y[k], regressor(dV[k], V[k], w[k], g[k]), rtol=0, atol=1e-13)
        np.testing.assert_allclose(M[k], mass_matrix(th[k]), rtol=0, atol=1e-13)
        np.testing.assert_allclose(C[k], coriolis_matrix(th[k], w[k]), rtol=0, atol=1e-13)
        np.testing.assert_allclose(G[k], gravity_wrench(th[k], g[k]), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", Y, th), F, atol=1e-11)


def test_batched_broadcasting_of_one_body() -> None:
    """One θ (13,) against a batch of motions, and a 2-D batch shape."""
    rng = np.random.default_rng(115)
    th = random_inertia(rng).theta()
    w = rng.normal(size=(4, 25, 3))
    g = rng.normal(size=3)
    C = coriolis_matrix(th, w)
    G = gravity_wrench(th, np.broadcast_to(g, (4, 25, 3)))
    assert C.shape == (4, 25, 6, 6)
    assert G.shape == (4, 25, 6)
    for i in range(4):
        for j in range(25):
            np.testing.assert_allclose(C[i, j], coriolis_matrix(th, w[i, j]), atol=1e-13)
            np.testing.assert_allclose(G[i, j], gravity_wrench(th, g), atol=1e-13)
    dV = rng.normal(size=(4, 25, 6))
    Vr = rng.normal(size=6)  # broadcast against the batch
    Y = regressor(dV, Vr, w, g)
    assert Y.shape == (4, 25, 6, 13)
    np.testing.assert_allclose(Y[3, 7], regressor(dV[3, 7], Vr, w[3, 7], g), atol=1e-13)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: mass_matrix(np.ones(12)), "theta"),
        (lambda: coriolis_matrix(np.ones(13), np.ones(4)), "omega"),
        (lambda: gravity_wrench(np.ones(13), np.ones(2)), "g_A"),
        (lambda: regressor(np.ones(5), np.ones(6), np.ones(3), np.ones(3)), "dV_r"),
        (lambda: regressor(np.ones(6), np.ones(7), np.ones(3), np.ones(3)), "V_r"),
        (lambda: regressor(np.ones(6), np.ones(6), np.ones(2), np.ones(3)), "omega"),
        (lambda: regressor(np.ones(6), np.ones(6), np.ones(3), np.ones(4)), "g_A"),
        (lambda: net_wrench(np.ones(13), np.ones(3), np.ones(6), np.ones(3), np.ones(3)), "dV"),
    ],
)
def test_wrong_shapes_raise_dimension_error(call: object, name: str) -> None:
    with pytest.raises(DimensionError, match=rf"^{name} must have shape"):
        call()  # type: ignore[operator]
