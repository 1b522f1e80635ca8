"""The paper's definitions (Eqs. 11-12, 16) and its printed numbers."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import kmfjax.dq as kd
from dqref import (
    CONTINUUM9_ALPHA,
    dh_chain,
    near_identity_pose,
    pose_dq,
    random_pose,
    same_up_to_sign,
    translation,
)
from dqref import dq_dist as ref_dist
from dqref import dq_rel as ref_rel


def test_dq_rel_matches_numpy_transcription(rng, dtype, tol):
    p, q = random_pose(rng, 128), random_pose(rng, 128)
    got = np.asarray(kd.dq_rel(p.astype(dtype), q.astype(dtype)))
    assert got.dtype == dtype
    ok, err = same_up_to_sign(got, ref_rel(p, q), 10 * tol)
    assert ok, err


def test_dq_dist_matches_numpy_transcription(rng, dtype, tol):
    p, q = random_pose(rng, 128), random_pose(rng, 128)
    got = np.asarray(kd.dq_dist(p.astype(dtype), q.astype(dtype)))
    np.testing.assert_allclose(got, ref_dist(p, q), atol=10 * tol)
    np.testing.assert_allclose(np.asarray(kd.dq_dist_sq(p, q)), ref_dist(p, q) ** 2, atol=10 * tol)


def test_dq_dist_sign_invariant(rng, dtype, tol):
    p, q = random_pose(rng, 64).astype(dtype), random_pose(rng, 64).astype(dtype)
    d = np.asarray(kd.dq_dist(p, q))
    for a, b in [(-p, q), (p, -q), (-p, -q)]:
        np.testing.assert_allclose(np.asarray(kd.dq_dist(a, b)), d, atol=tol)
    np.testing.assert_allclose(np.asarray(kd.dq_dist(p, p)), 0.0, atol=tol)
    np.testing.assert_allclose(np.asarray(kd.dq_dist(p, -p)), 0.0, atol=tol)


def test_dq_dist_scale_facts(dtype):
    ident = kd.dq_identity(dtype)
    one_cm = kd.dq_from_pose(jnp.array([0.0, 0.01, 0.0], dtype), jnp.array([1.0, 0, 0, 0], dtype))
    assert float(kd.dq_dist(ident, one_cm)) == pytest.approx(0.005, abs=1e-7)
    one_deg = kd.dq_from_pose(
        jnp.zeros(3, dtype), Rotation.from_euler("z", 1, degrees=True).as_quat(scalar_first=True).astype(dtype)
    )
    assert float(kd.dq_dist(ident, one_deg)) == pytest.approx(0.0087, abs=5e-5)


def test_dq_rel_is_world_frame_not_p_conj_q(rng):
    """Eq. 11 differs from ``p* q`` exactly when translations are involved."""
    with jax.enable_x64(True):
        p, q = random_pose(rng, 32), random_pose(rng, 32)
        rel = np.asarray(kd.dq_rel(p, q))
        pq = np.asarray(kd.dq_mul(kd.dq_conj(p), q))
        # Same rotation part ...
        np.testing.assert_allclose(rel[:, :4], pq[:, :4], atol=1e-12)
        # ... different translation: world-frame difference vs p's frame.
        np.testing.assert_allclose(np.asarray(kd.dq_translation(rel)), translation(q) - translation(p), atol=1e-12)
        assert np.abs(rel[:, 4:] - pq[:, 4:]).max(axis=-1).min() > 1e-3
        # Pure rotations about the origin: the two definitions agree.
        zero_t = lambda d: pose_dq(np.zeros((32, 3)), d[:, :4])  # noqa: E731
        p0, q0 = zero_t(p), zero_t(q)
        np.testing.assert_allclose(
            np.asarray(kd.dq_rel(p0, q0)), np.asarray(kd.dq_mul(kd.dq_conj(p0), q0)), atol=1e-12
        )


def test_dqlc_matches_eq16_transcription(rng, dtype, tol):
    """Eq. 16 transcribed with scipy rotation powers, float64."""
    n, k = 32, 4
    Q = near_identity_pose(rng, n * k, angle=0.5, trans=0.1).reshape(n, k, 8)
    w = rng.uniform(-1.5, 1.5, size=(n, k))
    got = np.asarray(kd.dqlc(Q.astype(dtype), w.astype(dtype)))
    want = []
    for Qi, wi in zip(Q, w):
        rot = Rotation.identity()
        for qj, wj in zip(Qi, wi):
            rot = rot * Rotation.from_rotvec(wj * Rotation.from_quat(qj[:4], scalar_first=True).as_rotvec())
        r = rot.as_quat(scalar_first=True)
        t = (wi[:, None] * translation(Qi)).sum(0)
        want.append(pose_dq(t[None], r[None])[0])
    ok, err = same_up_to_sign(got, np.stack(want), 10 * tol)
    assert ok, err


def test_paper_table2_target_is_the_dh_pose_at_q8_q9():
    """docs/design.md section 1: the printed target equals the DH pose at q8=0.7, q9=-0.5."""
    q = np.zeros(9)
    q[7], q[8] = 0.7, -0.5
    T = dh_chain(q, a=0.05, alpha=CONTINUUM9_ALPHA)[-1]
    with jax.enable_x64(True):
        printed = kd.dq_from_pose(
            jnp.array([0.4218, 0.0240, 0.0605]), kd.euler_zyx_to_quat(jnp.array([0.6202, -0.6009, 2.7578]))
        )
        ee = kd.dq_from_matrix(T)
        np.testing.assert_allclose(np.asarray(kd.dq_translation(ee)), [0.4218, 0.0240, 0.0605], atol=6e-5)
        np.testing.assert_allclose(
            np.asarray(kd.quat_to_euler_zyx(ee[:4])), [0.6202, -0.6009, 2.7578], atol=6e-5
        )
        assert float(kd.dq_dist(printed, ee)) < 1e-4


def test_continuum9_home_pose():
    """docs/design.md section 4: q = 0 puts the end effector at (0.45, 0, 0), ZYX (0, 0, pi)."""
    T = dh_chain(np.zeros(9), a=0.05, alpha=CONTINUUM9_ALPHA)[-1]
    with jax.enable_x64(True):
        ee = kd.dq_from_matrix(T)
        np.testing.assert_allclose(np.asarray(kd.dq_translation(ee)), [0.45, 0, 0], atol=1e-12)
        home = kd.dq_from_pose(jnp.array([0.45, 0, 0]), kd.euler_zyx_to_quat(jnp.array([0.0, 0.0, np.pi])))
        assert float(kd.dq_dist(home, ee)) < 1e-12
