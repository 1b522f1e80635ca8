"""The closed-form Jacobian of ``dq_rel(D, dqlc(Q, w))`` (``kmfjax.dq.dq_rel_dqlc_jacobian``) and the
tree product ``qprod``: against float64 NumPy central differences of the sequential reference
(``kmfjax.reference.dq``), against ``jax.jacrev``, in float32 and float64."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kmfjax.dq as kd
from dqref import near_identity_pose, random_pose, random_quat
from kmfjax.reference import dq as ref
from kmfjax.control.regression import residual_and_jacobian


def _ref_rel(D, Q, w):
    rel = ref.dq_rel(D, ref.dqlc(Q, w))
    return np.where(rel[..., :1] < 0, -rel, rel)


def _central_differences(D, Q, w, h=1e-6):
    cols = []
    for j in range(w.shape[-1]):
        e = np.zeros_like(w)
        e[..., j] = h
        cols.append((_ref_rel(D, Q, w + e) - _ref_rel(D, Q, w - e)) / (2 * h))
    return np.stack(cols, axis=-1)  # (..., 8, k)


@pytest.mark.parametrize("k", [1, 3, 16])
@pytest.mark.parametrize("angle", [0.05, 0.6])
def test_jacobian_matches_central_differences_of_the_reference(k, angle):
    rng = np.random.default_rng(k * 10 + int(angle * 10))
    n = 3
    D = random_pose(rng, n, scale=0.2)
    Q = near_identity_pose(rng, n * k, angle, 0.05).reshape(n, k, 8) * rng.choice([-1.0, 1.0], (n, k, 1))
    w = rng.uniform(-1.5, 1.5, k)
    with jax.enable_x64(True):
        rel, J = jax.jit(kd.dq_rel_dqlc_jacobian)(D, Q, w)
    np.testing.assert_allclose(np.asarray(rel), _ref_rel(D, Q, w), atol=1e-12)
    np.testing.assert_allclose(np.asarray(J), _central_differences(D, Q, w), atol=1e-7)


@pytest.mark.parametrize("dtype,atol", [(jnp.float32, 2e-6), (jnp.float64, 1e-13)])
def test_jacobian_equals_reverse_mode_autodiff(dtype, atol):
    rng = np.random.default_rng(5)
    n, k = 3, 6

    @jax.jit
    def both(D, Q, w):
        auto = jax.jacrev(lambda w: kd.dq_canonical(kd.dq_rel(D, kd.dqlc(Q, jnp.broadcast_to(w, (n, k))))))(w)
        return auto, kd.dq_rel_dqlc_jacobian(D, Q, w)[1]

    with jax.enable_x64(dtype == jnp.float64):
        D = jnp.asarray(random_pose(rng, n, scale=0.3), dtype)
        Q = jnp.asarray(near_identity_pose(rng, n * k, 0.4, 0.05).reshape(n, k, 8), dtype)
        for w in (jnp.zeros(k, dtype), jnp.asarray(rng.uniform(-2, 2, k), dtype)):
            auto, J = both(D, Q, w)
            assert J.dtype == dtype and J.shape == (n, 8, k)
            np.testing.assert_allclose(np.asarray(J), np.asarray(auto), atol=atol)


def test_jacobian_batches_with_vmap():
    rng = np.random.default_rng(6)
    B, n, k = 5, 2, 6
    D = jnp.asarray(random_pose(rng, B * n).reshape(B, n, 8), jnp.float32)
    Q = jnp.asarray(near_identity_pose(rng, B * n * k, 0.3, 0.05).reshape(B, n, k, 8), jnp.float32)
    w = jnp.asarray(rng.uniform(-1, 1, (B, k)), jnp.float32)
    one = jax.jit(kd.dq_rel_dqlc_jacobian)
    _, J = jax.jit(jax.vmap(kd.dq_rel_dqlc_jacobian))(D, Q, w)
    for b in range(B):
        np.testing.assert_allclose(np.asarray(J[b]), np.asarray(one(D[b], Q[b], w[b])[1]), atol=1e-6)


def test_regression_residual_jacobian_through_a_lift():
    """``residual_and_jacobian`` with weights ``w = L u``: the chain rule ``J_w L``, point weights included."""
    rng = np.random.default_rng(8)
    n, k, p = 2, 5, 3
    with jax.enable_x64(True):
        D = jnp.asarray(random_pose(rng, n, scale=0.2))
        Q = jnp.asarray(near_identity_pose(rng, n * k, 0.3, 0.05).reshape(n, k, 8))
        L = jnp.asarray(rng.normal(size=(k, p)))
        pw = jnp.asarray(rng.uniform(0.1, 2.0, n))
        u = jnp.asarray(rng.uniform(-0.3, 0.3, p))

        def residual(u):
            rel = kd.dq_canonical(kd.dq_rel(D, kd.dqlc(Q, jnp.broadcast_to(L @ u, (n, k)))))
            return (jnp.sqrt(pw)[:, None] * (rel - kd.dq_identity(rel.dtype))).reshape(-1)

        r, J = jax.jit(residual_and_jacobian)(D, Q, pw, u, L)
        np.testing.assert_allclose(np.asarray(r), np.asarray(residual(u)), atol=1e-14)
        np.testing.assert_allclose(np.asarray(J), np.asarray(jax.jit(jax.jacrev(residual))(u)), atol=1e-12)


@pytest.mark.parametrize("k", [1, 2, 5, 16])
@pytest.mark.parametrize("dtype,atol", [(np.float32, 2e-6), (np.float64, 1e-14)])
def test_qprod_is_the_ordered_chain(k, dtype, atol):
    rng = np.random.default_rng(k)
    q = random_quat(rng, 7 * k).reshape(7, k, 4)
    chain = q[:, 0]
    for j in range(1, k):
        chain = ref.qmul(chain, q[:, j])
    with jax.enable_x64(dtype == np.float64):
        out = np.asarray(kd.qprod(jnp.asarray(q, dtype)))
    assert out.dtype == dtype
    np.testing.assert_allclose(out, chain, atol=atol)
