"""Tests of comanip.payload: grasps, grasp map W, load distribution, internal wrenches (DESIGN §4).

The net object wrench, the grasp-point velocities and their rates are computed here from first
principles (sums of forces, moments Σ (m_i + r_i × f_i), v + ω × r_i, finite differences) and
compared with the grasp map. Every property is checked for N = 1, 2, 3, 5 and both tasks.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comanip.errors import ConfigError, DimensionError, ModelError
from comanip.payload import (
    Grasp,
    Payload,
    brahmi2013_payload,
    circular_grasps,
    grasp_map,
    grasp_map_blocks,
    grasp_poses,
    grasp_velocities,
    grasp_velocity_drift,
    internal_part,
    internal_wrench_basis,
    internal_wrenches,
    load_distribution,
    object_rotation,
)
from comanip.rigid_body import RigidBodyInertia
from comanip.spatial import axis_angle, rot_z

N_VALUES = (1, 2, 3, 5)
TASKS = (4, 6)
CASES = [(N, k) for N in N_VALUES for k in TASKS]
N_TRIALS = 20


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation, built without comanip (QR of a Gaussian matrix)."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0.0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_payload(rng: np.random.Generator, N: int, k: int) -> Payload:
    grasps = tuple(
        Grasp(rng.uniform(-1.0, 1.0, size=3), random_rotation(rng) if k == 6 else rot_z(y))
        for y in rng.uniform(-np.pi, np.pi, size=N)
    )
    return Payload(RigidBodyInertia(2.0, np.zeros(3), np.diag([1.0, 1.5, 2.0])), grasps, k)


def random_pose(rng: np.random.Generator, k: int) -> np.ndarray:
    p = rng.uniform(-3.0, 3.0, size=3)
    if k == 4:
        return np.array([*p, rng.uniform(-np.pi, np.pi)])
    return np.concatenate([p, random_rotation(rng).reshape(9)])


def world_lever_arms(payload: Payload, X: np.ndarray) -> np.ndarray:
    """r_i = R_WO p_i, with R_WO written out from the pose (no comanip)."""
    if payload.task_dim == 4:
        c, s = np.cos(X[3]), np.sin(X[3])
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    else:
        R = X[3:].reshape(3, 3)
    return np.array([R @ g.position for g in payload.grasps])


def net_wrench(payload: Payload, X: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Net force and moment about O from grasp wrenches f (world-aligned at the grasp points)."""
    k = payload.task_dim
    fi = f.reshape(payload.n_grasps, k)
    r = world_lever_arms(payload, X)
    force = fi[:, :3].sum(axis=0)
    moments = np.zeros((payload.n_grasps, 3))
    if k == 4:
        moments[:, 2] = fi[:, 3]
    else:
        moments = fi[:, 3:]
    moment = (moments + np.cross(r, fi[:, :3])).sum(axis=0)
    if k == 4:
        return np.array([*force, moment[2]])
    return np.concatenate([force, moment])


def point_velocities(payload: Payload, X: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Task velocity of each grasp point of a rigid body: (v + ω × r_i, ω) or (…, ω_z)."""
    r = world_lever_arms(payload, X)
    omega = np.array([0.0, 0.0, V[3]]) if payload.task_dim == 4 else V[3:]
    lin = V[:3] + np.cross(omega, r)
    if payload.task_dim == 4:
        return np.column_stack([lin, np.full(payload.n_grasps, V[3])])
    return np.column_stack([lin, np.tile(omega, (payload.n_grasps, 1))])


# --------------------------------------------------------------------------------------------
# Descriptions
# --------------------------------------------------------------------------------------------


def test_grasp_validation_and_yaw() -> None:
    g = Grasp.at([0.1, 0.2, 0.3], 0.7)
    assert g.yaw == pytest.approx(0.7)
    np.testing.assert_array_equal(g.position, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(g.rotation, rot_z(0.7))
    with pytest.raises(ValueError, match="read-only"):
        g.position[0] = 1.0
    with pytest.raises(ModelError, match="grasp position"):
        Grasp(np.zeros(2))
    with pytest.raises(ModelError, match="grasp position"):
        Grasp(np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ModelError, match="grasp rotation"):
        Grasp(np.zeros(3), np.diag([1.0, 2.0, 1.0]))


def test_payload_validation() -> None:
    inertia = RigidBodyInertia(1.0, np.zeros(3), np.eye(3))
    grasps = (Grasp.at([0.5, 0.0, 0.0]),)
    with pytest.raises(ModelError, match=r"payload\.task_dim must be 4 or 6, got 5"):
        Payload(inertia, grasps, 5)
    with pytest.raises(ModelError, match=r"payload\.grasps must hold at least one grasp"):
        Payload(inertia, ())
    with pytest.raises(ModelError, match=r"payload\.inertia\.com must be \(0, 0, 0\)"):
        Payload(RigidBodyInertia(1.0, np.array([0.1, 0.0, 0.0]), np.eye(3)), grasps)
    payload = Payload(inertia, list(grasps))  # type: ignore[arg-type]
    assert isinstance(payload.grasps, tuple)
    assert (payload.n_grasps, payload.pose_size) == (1, 4)
    assert Payload(inertia, grasps, 6).pose_size == 12
    with pytest.raises(dataclasses.FrozenInstanceError):
        payload.task_dim = 6  # type: ignore[misc]
    other = payload.with_grasps((Grasp.at([0.0, 1.0, 0.0]), Grasp.at([0.0, -1.0, 0.0])))
    assert other.n_grasps == 2 and other.inertia is inertia and other.task_dim == 4


def test_brahmi2013_payload_matches_design() -> None:
    payload = brahmi2013_payload()
    assert payload.task_dim == 4 and payload.n_grasps == 2
    assert payload.inertia.mass == 1.0
    np.testing.assert_array_equal(payload.inertia.inertia, np.eye(3))
    g1, g2 = payload.grasps
    np.testing.assert_array_equal(g1.position, [-0.5, 0.0, 0.0])
    np.testing.assert_array_equal(g2.position, [0.5, 0.0, 0.0])
    # Robot 1's tip points along +x of O, robot 2's along -x.
    np.testing.assert_allclose(g1.rotation[:, 0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(g2.rotation[:, 0], [-1.0, 0.0, 0.0], atol=1e-15)


def test_circular_grasps_reproduce_brahmi2013() -> None:
    for mine, ref in zip(
        circular_grasps(2, 0.5, phase=np.pi), brahmi2013_payload().grasps, strict=True
    ):
        np.testing.assert_allclose(mine.position, ref.position, atol=1e-15)
        np.testing.assert_allclose(mine.rotation, ref.rotation, atol=1e-15)


@pytest.mark.parametrize("n", [1, 3, 5])
def test_circular_grasps_geometry(n: int) -> None:
    radius, height, phase = 0.7, 0.2, 0.3
    grasps = circular_grasps(n, radius, height, phase)
    assert len(grasps) == n
    for i, g in enumerate(grasps):
        phi = phase + 2.0 * np.pi * i / n
        np.testing.assert_allclose(
            g.position, [radius * np.cos(phi), radius * np.sin(phi), height], atol=1e-15
        )
        # The grasp frame's x axis (the tip direction) points from the grasp at the z axis of O.
        inward = -g.position[:2] / np.linalg.norm(g.position[:2])
        np.testing.assert_allclose(g.rotation[:2, 0], inward, atol=1e-15)
        np.testing.assert_allclose(g.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-15)


def test_circular_grasps_validation() -> None:
    for bad_n in (0, -1, 2.0, True):
        with pytest.raises(ModelError, match="circular_grasps: n must be an integer >= 1"):
            circular_grasps(bad_n, 0.5)  # type: ignore[arg-type]
    for bad_r in (0.0, -0.5, np.inf, np.nan):
        with pytest.raises(ModelError, match="circular_grasps: radius must be > 0"):
            circular_grasps(3, bad_r)
    with pytest.raises(ModelError, match="height and phase must be finite"):
        circular_grasps(3, 0.5, height=np.nan)
    with pytest.raises(ModelError, match="height and phase must be finite"):
        circular_grasps(3, 0.5, phase=np.inf)


def test_pose_shape_and_object_rotation() -> None:
    rng = np.random.default_rng(30)
    p4 = random_payload(rng, 2, 4)
    with pytest.raises(DimensionError, match=r"object pose must have shape \(4,\) for task_dim 4"):
        grasp_map(p4, np.zeros(12))
    p6 = random_payload(rng, 2, 6)
    with pytest.raises(DimensionError, match=r"object pose must have shape \(12,\)"):
        grasp_map(p6, np.zeros(4))
    np.testing.assert_allclose(object_rotation(p4, [1.0, 2.0, 3.0, 0.4]), rot_z(0.4))
    R = random_rotation(rng)
    np.testing.assert_array_equal(object_rotation(p6, np.concatenate([np.ones(3), R.ravel()])), R)


# --------------------------------------------------------------------------------------------
# Grasp map (acceptance 3)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("N", "k"), CASES)
def test_grasp_map_gives_the_net_object_wrench(N: int, k: int) -> None:
    rng = np.random.default_rng(31 + 10 * N + k)
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        W = grasp_map(payload, X)
        assert W.shape == (k, k * N)
        np.testing.assert_array_equal(W, np.concatenate(list(grasp_map_blocks(payload, X)), 1))
        f = rng.normal(size=k * N)
        np.testing.assert_allclose(W @ f, net_wrench(payload, X, f), atol=1e-12)


@pytest.mark.parametrize(("N", "k"), CASES)
def test_grasp_velocities_are_rigid_body_point_velocities(N: int, k: int) -> None:
    rng = np.random.default_rng(32 + 10 * N + k)
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        V = rng.normal(size=k)
        Vg = grasp_velocities(payload, X, V)
        np.testing.assert_allclose(Vg, point_velocities(payload, X, V), atol=1e-12)
        # W_i^T V_o, and power duality: Σ f_i·(W_i^T V) = (W f)·V.
        blocks = grasp_map_blocks(payload, X)
        np.testing.assert_allclose(Vg, [B.T @ V for B in blocks], atol=1e-14)
        f = rng.normal(size=k * N)
        assert float(f @ Vg.ravel()) == pytest.approx(float(V @ (grasp_map(payload, X) @ f)))
    with pytest.raises(DimensionError, match=rf"V_o must have shape \({k},\)"):
        grasp_velocities(payload, X, np.zeros(k + 1))


def _pose_along(X0: np.ndarray, V: np.ndarray, t: float, k: int) -> np.ndarray:
    """Object pose after moving for time t with constant world-aligned velocity V."""
    if k == 4:
        return X0 + t * V
    R0 = X0[3:].reshape(3, 3)
    w = V[3:]
    R = axis_angle(w, float(np.linalg.norm(w)) * t) @ R0  # Ṙ = S(ω) R, ω in world axes
    return np.concatenate([X0[:3] + t * V[:3], R.reshape(9)])


@pytest.mark.parametrize(("N", "k"), CASES)
def test_grasp_velocity_drift_equals_finite_differences(N: int, k: int) -> None:
    rng = np.random.default_rng(33 + 10 * N + k)
    h = 1e-5
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        V, V_other = rng.normal(size=(2, k))
        for Vx, drift in (
            (V_other, grasp_velocity_drift(payload, X, V, V_other)),
            (V, grasp_velocity_drift(payload, X, V)),
        ):
            plus = grasp_velocities(payload, _pose_along(X, V, h, k), Vx)
            minus = grasp_velocities(payload, _pose_along(X, V, -h, k), Vx)
            np.testing.assert_allclose(drift, (plus - minus) / (2.0 * h), atol=1e-8)


# --------------------------------------------------------------------------------------------
# Internal wrenches and load distribution (acceptance 3)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("N", "k"), CASES)
def test_internal_basis_spans_null_space(N: int, k: int) -> None:
    rng = np.random.default_rng(34 + 10 * N + k)
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        W = grasp_map(payload, X)
        B = internal_wrench_basis(payload, X)
        assert B.shape == (k * N, k * N - k)
        np.testing.assert_allclose(W @ B, 0.0, atol=1e-12)
        np.testing.assert_allclose(B.T @ B, np.eye(k * N - k), atol=1e-12)
        assert np.linalg.matrix_rank(W) == k
        # B and the row space of W together fill R^{kN}: B spans all of null(W).
        assert np.linalg.matrix_rank(np.column_stack([B, W.T])) == k * N


@pytest.mark.parametrize(("N", "k"), CASES)
def test_load_distribution_reproduces_the_object_wrench(N: int, k: int) -> None:
    rng = np.random.default_rng(35 + 10 * N + k)
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        W = grasp_map(payload, X)
        F = rng.normal(size=k) * 10.0
        Wp_equal = load_distribution(payload, X)
        np.testing.assert_allclose(Wp_equal, np.linalg.pinv(W), atol=1e-12)
        weights = rng.uniform(0.1, 2.0, size=N)
        for Wp in (Wp_equal, load_distribution(payload, X, weights)):
            assert Wp.shape == (k * N, k)
            np.testing.assert_allclose(W @ Wp, np.eye(k), atol=1e-12)
            np.testing.assert_allclose(W @ (Wp @ F), F, atol=1e-11)


@pytest.mark.parametrize(("N", "k"), [(2, 4), (3, 6), (5, 4)])
def test_weighted_distribution_minimises_the_weighted_norm(N: int, k: int) -> None:
    """W⁺_α F minimises Σ |f_i|² / α_i over all f with W f = F: checked against the minimiser
    over the null-space parametrisation f = f_p + B z (an independent least-squares solve)."""
    rng = np.random.default_rng(36 + N)
    payload = random_payload(rng, N, k)
    X = random_pose(rng, k)
    W = grasp_map(payload, X)
    B = internal_wrench_basis(payload, X)
    alpha = rng.uniform(0.1, 2.0, size=N)
    F = rng.normal(size=k)
    f_p = np.linalg.lstsq(W, F, rcond=None)[0]
    Dinv_sqrt = np.repeat(1.0 / np.sqrt(alpha), k)
    z = np.linalg.lstsq(Dinv_sqrt[:, None] * B, -Dinv_sqrt * f_p, rcond=None)[0]
    np.testing.assert_allclose(load_distribution(payload, X, alpha) @ F, f_p + B @ z, atol=1e-10)


@pytest.mark.parametrize(("N", "k"), CASES)
def test_internal_part(N: int, k: int) -> None:
    rng = np.random.default_rng(37 + 10 * N + k)
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        W = grasp_map(payload, X)
        B = internal_wrench_basis(payload, X)
        F = rng.normal(size=k)
        # Equal sharing produces no internal wrench.
        np.testing.assert_allclose(
            internal_part(payload, X, load_distribution(payload, X) @ F), 0.0, atol=1e-12
        )
        f = rng.normal(size=k * N)
        fi = internal_part(payload, X, f)
        np.testing.assert_allclose(W @ fi, 0.0, atol=1e-12)  # it is internal
        np.testing.assert_allclose(internal_part(payload, X, fi), fi, atol=1e-12)  # a projector
        np.testing.assert_allclose(fi, B @ (B.T @ f), atol=1e-12)  # the orthogonal one
        z = rng.normal(size=k * N - k)
        np.testing.assert_allclose(internal_part(payload, X, B @ z), B @ z, atol=1e-12)
    with pytest.raises(DimensionError, match=rf"f must have shape \({k * N},\)"):
        internal_part(payload, X, np.zeros(k * N + 1))


@pytest.mark.parametrize(("N", "k"), CASES)
def test_batched_internal_wrenches_equal_the_per_sample_internal_part(N: int, k: int) -> None:
    """internal_wrenches (the closed-form Schur solve over many samples at once) equals the
    readable internal_part (W and the pseudo-inverse W⁺ built and applied per sample) over the
    attached grasps of each sample, to 1e-12; open grasps get zero rows, a sample with nothing
    attached is all zero, a sample with a non-finite pose or wrench is NaN."""
    rng = np.random.default_rng(41 + 10 * N + k)
    payload = random_payload(rng, N, k)
    m = 40
    X = np.array([random_pose(rng, k) for _ in range(m)])
    f = rng.normal(scale=10.0, size=(m, N, k))
    attached = (rng.uniform(size=(m, N)) < 0.6).astype(float)
    attached[0] = 0.0  # nothing held
    attached[1] = 1.0  # everything held
    X[2, 0] = np.nan  # failure samples
    f[3, N - 1, k - 1] = np.inf
    for mask in (None, attached):
        out = internal_wrenches(payload, X, f, mask)
        assert out.shape == f.shape
        assert np.all(np.isnan(out[2])) and np.all(np.isnan(out[3]))
        for j in range(m):
            if j in (2, 3):
                continue
            held = np.ones(N, dtype=bool) if mask is None else mask[j] != 0.0
            assert np.all(out[j][~held] == 0.0)
            if not held.any():
                continue
            sub = payload.with_grasps(
                tuple(g for g, h in zip(payload.grasps, held, strict=True) if h)
            )
            ref = internal_part(sub, X[j], f[j][held].ravel()).reshape(-1, k)
            np.testing.assert_allclose(out[j][held], ref, rtol=0.0, atol=1e-12)
    # every sample finite: the same as computing the finite ones alone
    good = np.arange(4, m)
    np.testing.assert_array_equal(
        internal_wrenches(payload, X[good], f[good], attached[good]),
        internal_wrenches(payload, X, f, attached)[good],
    )


@pytest.mark.parametrize(("N", "k"), [(2, 4), (3, 6)])
def test_internal_wrenches_in_blocks_equal_one_block(
    N: int, k: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Many samples are taken in blocks (their temporaries small): blocks of 16 samples give
    the one-block values bit for bit, masks and NaN samples included."""
    import comanip.payload as payload_module

    rng = np.random.default_rng(43 + N)
    payload = random_payload(rng, N, k)
    m = 70
    X = np.array([random_pose(rng, k) for _ in range(m)])
    f = rng.normal(size=(m, N, k))
    f[33, 0, 0] = np.nan
    attached = (rng.uniform(size=(m, N)) < 0.7).astype(float)
    whole = internal_wrenches(payload, X, f, attached)
    monkeypatch.setattr(payload_module, "_BLOCK_ENTRIES", 1)  # blocks of 16 samples
    np.testing.assert_array_equal(internal_wrenches(payload, X, f, attached), whole)


def test_symmetric_two_grasp_payload_equal_sharing_does_not_squeeze() -> None:
    """brahmi2013: equal sharing splits forces equally, with no squeeze along the grasp line;
    unequal weights squeeze."""
    payload = brahmi2013_payload()
    rng = np.random.default_rng(38)
    X = np.array([1.0, 1.1, 1.0, 0.0])
    squeeze = np.array([1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0]) / np.sqrt(2.0)
    np.testing.assert_allclose(grasp_map(payload, X) @ squeeze, 0.0, atol=1e-15)
    for _ in range(N_TRIALS):
        F = rng.normal(size=4) * 10.0
        f = (load_distribution(payload, X) @ F).reshape(2, 4)
        np.testing.assert_allclose(f[0, [0, 2]], 0.5 * F[[0, 2]], atol=1e-12)
        np.testing.assert_allclose(f[1, [0, 2]], 0.5 * F[[0, 2]], atol=1e-12)
        assert abs(squeeze @ f.ravel()) < 1e-12
        np.testing.assert_allclose(internal_part(payload, X, f.ravel()), 0.0, atol=1e-12)
    F = np.array([10.0, 0.0, 9.81, 0.0])
    f_w = load_distribution(payload, X, [0.7, 0.3]) @ F
    assert abs(squeeze @ f_w) > 1.0  # (0.7 - 0.3) · 10 / √2 ≈ 2.8 N of squeeze
    assert abs(squeeze @ internal_part(payload, X, f_w)) > 1.0


def test_load_weights_validation() -> None:
    payload = brahmi2013_payload()
    X = np.zeros(4)
    with pytest.raises(ConfigError, match=r"load weights must have one entry per grasp \(2\)"):
        load_distribution(payload, X, [1.0, 1.0, 1.0])
    for bad in ([1.0, 0.0], [1.0, -1.0], [1.0, np.nan]):
        with pytest.raises(ConfigError, match="load weights must be finite and > 0"):
            load_distribution(payload, X, bad)


# --------------------------------------------------------------------------------------------
# Grasp poses
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("N", "k"), CASES)
def test_grasp_poses(N: int, k: int) -> None:
    rng = np.random.default_rng(39 + 10 * N + k)
    for _ in range(N_TRIALS):
        payload = random_payload(rng, N, k)
        X = random_pose(rng, k)
        G = grasp_poses(payload, X)
        r = world_lever_arms(payload, X)
        assert G.shape == (N, 4 if k == 4 else 12)
        np.testing.assert_allclose(G[:, :3], X[:3] + r, atol=1e-14)
        for i, g in enumerate(payload.grasps):
            if k == 4:
                yaw = X[3] + np.arctan2(g.rotation[1, 0], g.rotation[0, 0])
                assert np.cos(G[i, 3] - yaw) == pytest.approx(1.0, abs=1e-14)
                assert -np.pi <= G[i, 3] <= np.pi
            else:
                R_WO = X[3:].reshape(3, 3)
                np.testing.assert_allclose(G[i, 3:].reshape(3, 3), R_WO @ g.rotation, atol=1e-14)


def test_brahmi2013_grasp_poses_at_the_initial_pose() -> None:
    G = grasp_poses(brahmi2013_payload(), [1.0, 1.1, 1.0, 0.0])
    np.testing.assert_allclose(G[0], [0.5, 1.1, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(G[1, :3], [1.5, 1.1, 1.0], atol=1e-15)
    assert abs(abs(G[1, 3]) - np.pi) < 1e-15
