"""kmfjax.control.regression against a float64 SciPy SLSQP oracle, plus properties."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kmfjax.dq as kd
from dqref import dqlc as np_dqlc
from dqref import dq_dist as np_dist
from dqref import near_identity_pose, slsqp_dqreg
from kmfjax.control.regression import RegressionConfig, dqreg, dqreg_fused

CFG = RegressionConfig()
solve = jax.jit(dqreg, static_argnums=2)


@functools.lru_cache(maxsize=None)
def batched(cfg: RegressionConfig = CFG, fused: bool = False):
    """One compiled, vmapped solver per configuration (reused across tests)."""
    if fused:
        return jax.jit(jax.vmap(lambda D, Qs, pm, m: dqreg_fused(D, Qs, cfg, point_mask=pm, mask=m)))
    return jax.jit(jax.vmap(lambda d, Q, m: dqreg(d, Q, cfg, mask=m)))


def run(d, Q, cfg=CFG, mask=None):
    mask = np.ones(Q.shape[:-1], Q.dtype) if mask is None else np.broadcast_to(mask, Q.shape[:-1]).astype(Q.dtype)
    return batched(cfg)(d, Q, mask)


def run_fused(D, Qs, cfg=CFG, point_mask=None):
    P, n, k = Qs.shape[:3]
    pm = np.ones((P, n), Qs.dtype) if point_mask is None else np.broadcast_to(point_mask, (P, n)).astype(Qs.dtype)
    return batched(cfg, True)(D, Qs, pm, np.ones((P, k), Qs.dtype))


def _problems(seed, n, k=4, angle=0.1, trans=0.01):
    """Observations near the identity; d in their span (even i) or out of it (odd i)."""
    rng = np.random.default_rng(seed)
    Q = near_identity_pose(rng, n * k, angle=angle, trans=trans).reshape(n, k, 8)
    w_true = rng.uniform(-1.5, 1.5, (n, k))
    d = []
    for i in range(n):
        x = np_dqlc(Q[i], w_true[i])
        if i % 2:
            x = np.asarray(kd.dq_mul(x, near_identity_pose(rng, 1, 0.02, 0.002)[0]))
        d.append(x)
    return np.stack(d), Q, w_true


def _np_value(d, Q, w):
    return np_dist(d[None], np_dqlc(Q, np.asarray(w, dtype=float))[None])[0]


@pytest.fixture(scope="module")
def oracle():
    d, Q, w_true = _problems(0, 100)  # SciPy's SLSQP, twice each: about 0.4 s a problem
    ref = [slsqp_dqreg(d[i], Q[i], CFG.w_min, CFG.w_max, starts=(None, 0.5 * w_true[i])) for i in range(len(d))]
    return d, Q, w_true, np.array([r[1] for r in ref])


def test_pgd_matches_slsqp_oracle(oracle):
    d, Q, _, ref = oracle
    w, dist = run(d.astype(np.float32), Q.astype(np.float32))
    got = np.array([_np_value(d[i], Q[i], w[i]) for i in range(len(d))])
    gap = got - ref
    assert np.mean(gap <= 1e-3) >= 0.99, np.sort(gap)[-5:]
    np.testing.assert_allclose(np.asarray(dist), got, atol=1e-5)  # reported distance is the true one
    # Never worse than w = 0 (the identity, "do nothing").
    zero = np.array([_np_value(d[i], Q[i], np.zeros(4)) for i in range(len(d))])
    assert np.all(got <= zero + 1e-6)


def test_zero_start_is_never_worse_than_zero():
    d, Q, _ = _problems(1, 64)
    d, Q = d.astype(np.float32), Q.astype(np.float32)
    cfg = RegressionConfig(warm_start="zero", iterations=10)
    w, dist = run(d, Q, cfg)
    zero = np.asarray(kd.dq_dist(d, kd.dqlc(Q, jnp.zeros((64, 4)))))
    assert np.all(np.asarray(dist) <= zero + 1e-7)


@pytest.mark.parametrize("opt", ["adam", "sgd"])
def test_recovery_of_true_weights(dtype, opt):
    rng = np.random.default_rng(5)
    n, k = 64, 4
    # Well-conditioned observations: rotations about distinct axes, translations distinct.
    Q = near_identity_pose(rng, n * k, angle=0.3, trans=0.05).reshape(n, k, 8)
    w_true = rng.uniform(-1.0, 1.0, (n, k))
    d = np.stack([np_dqlc(Q[i], w_true[i]) for i in range(n)])
    cfg = RegressionConfig(optimizer=opt, iterations=200 if opt == "adam" else 400, learning_rate=0.05 if opt == "adam" else 5.0)
    w, dist = run(d.astype(dtype), Q.astype(dtype), cfg)
    assert np.asarray(w).dtype == dtype
    recon = np.asarray(jax.vmap(kd.dqlc)(Q.astype(dtype), w))
    err = np.array([np_dist(d[i][None], recon[i][None].astype(float))[0] for i in range(n)])
    assert err.max() < 1e-4, err.max()
    np.testing.assert_allclose(np.asarray(w), w_true, atol=1e-2)


def test_box_is_respected_exactly():
    d, Q, _ = _problems(2, 64)
    cfg = RegressionConfig(w_min=-0.3, w_max=0.25)
    w, _ = run(d.astype(np.float32), Q.astype(np.float32), cfg)
    w = np.asarray(w)
    assert w.min() >= -0.3 and w.max() <= 0.25
    assert np.any(np.isclose(w, -0.3)) or np.any(np.isclose(w, 0.25))  # the box is active somewhere


def test_masked_observations_get_zero_weight():
    d, Q, _ = _problems(3, 64)
    d, Q = d.astype(np.float32), Q.astype(np.float32)
    mask = np.array([1, 0, 1, 0], dtype=np.float32)
    w, dist = run(d, Q, CFG, mask)
    assert np.all(np.asarray(w)[:, [1, 3]] == 0)
    # Same as solving on the two valid observations only.
    w2, dist2 = run(d, Q[:, [0, 2]])
    np.testing.assert_allclose(np.asarray(dist), np.asarray(dist2), atol=2e-4)


def test_vmap_equals_loop_and_jit_equals_eager(dtype, tol):
    d, Q, _ = _problems(4, 64)
    d, Q = d.astype(dtype), Q.astype(dtype)
    batched = run(d, Q)
    batched = (batched[0][:3], batched[1][:3])
    jitted = [solve(d[i], Q[i], CFG) for i in range(3)]
    # The achieved distance and the displacement the weights produce are the same to rounding;
    # the weights themselves only to what the iterative solver's rounding leaves in the
    # objective's flattest direction (seen: up to 1.1e-3 in f32 between the programs, and 4.2e-4
    # between eager and jitted on an AMD EPYC with AVX-512, where the weights were once compared).
    eager = dqreg(d[0], Q[0], CFG)  # not jitted (lax.scan still compiles its body)
    np.testing.assert_allclose(float(eager[1]), float(jitted[0][1]), atol=1e-5)
    moved = kd.dq_dist(kd.dqlc(Q[0], np.asarray(eager[0])), kd.dqlc(Q[0], np.asarray(jitted[0][0])))
    assert float(moved) < 20 * tol, float(moved)
    eager = jitted
    np.testing.assert_allclose(np.asarray(batched[1]), np.array([float(e[1]) for e in eager]), atol=1e-5)
    wl = np.stack([np.asarray(e[0]) for e in eager])
    moved = kd.dq_dist(kd.dqlc(Q[:3], np.asarray(batched[0])), kd.dqlc(Q[:3], wl))
    assert np.max(np.asarray(moved)) < 20 * tol, np.asarray(moved)


def test_degenerate_observations_no_nan(dtype):
    ident = np.asarray(kd.dq_identity(dtype))
    rng = np.random.default_rng(6)
    one = near_identity_pose(rng, 1, 0.1, 0.01)[0].astype(dtype)
    d = near_identity_pose(rng, 1, 0.05, 0.01)[0].astype(dtype)
    for Q in [np.stack([ident] * 4), np.stack([one] * 4), np.stack([one, one, ident, ident])]:
        for ws in ("zero", "linear"):
            w, dist = solve(d, Q.astype(dtype), RegressionConfig(warm_start=ws), np.ones(4, dtype))
            assert np.all(np.isfinite(np.asarray(w))) and np.isfinite(float(dist))
    w, dist = solve(d, np.stack([one] * 4), CFG, np.zeros(4))
    assert np.all(np.asarray(w) == 0) and np.isfinite(float(dist))


def test_fused_with_identical_points_equals_single_point():
    d, Q, _ = _problems(7, 48)
    d, Q = d.astype(np.float32), Q.astype(np.float32)
    n = 3
    single = run(d, Q)
    fused = run_fused(np.repeat(d[:, None], n, 1), np.repeat(Q[:, None], n, 1))
    np.testing.assert_allclose(np.asarray(fused[1]) / n, np.asarray(single[1]), atol=2e-4)


def test_fused_never_worse_than_per_point_solutions():
    rng = np.random.default_rng(8)
    P, n, k = 48, 3, 4
    Qs = near_identity_pose(rng, P * n * k, 0.1, 0.01).reshape(P, n, k, 8)
    w_true = rng.uniform(-1, 1, (P, k))
    D = np.stack([[np_dqlc(Qs[p, i], w_true[p] + 0.3 * rng.normal(size=k)) for i in range(n)] for p in range(P)])
    D, Qs = D.astype(np.float32), Qs.astype(np.float32)
    wf, sf = run_fused(D, Qs)
    summed = jax.jit(jax.vmap(lambda a, b, w: jnp.sum(kd.dq_dist(a, kd.dqlc(b, jnp.broadcast_to(w, (n, k)))))))
    for i in range(n):
        wi, _ = run(np.ascontiguousarray(D[:, i]), np.ascontiguousarray(Qs[:, i]))
        applied = np.asarray(summed(D, Qs, wi))
        assert np.all(np.asarray(sf) <= applied + 1e-5), (i, (np.asarray(sf) - applied).max())
    np.testing.assert_allclose(np.asarray(summed(D, Qs, wf)), np.asarray(sf), atol=1e-5)


def test_fused_matches_slsqp():
    rng = np.random.default_rng(9)
    P, n, k = 48, 3, 4
    Qs = near_identity_pose(rng, P * n * k, 0.1, 0.01).reshape(P, n, k, 8)
    D = np.stack([[np_dqlc(Qs[p, i], rng.uniform(-1, 1, k)) for i in range(n)] for p in range(P)])
    _, sf = run_fused(D.astype(np.float32), Qs.astype(np.float32))
    sf = np.asarray(sf)[:16]
    ref = np.array([slsqp_dqreg(D[p], Qs[p], CFG.w_min, CFG.w_max)[1] for p in range(16)])
    assert np.all(np.asarray(sf) <= ref + 2e-3), (np.asarray(sf) - ref).max()


def test_fused_point_mask():
    d, Q, _ = _problems(10, 48)
    d, Q = d.astype(np.float32), Q.astype(np.float32)
    D = np.stack([d, np.roll(d, 1, axis=0), np.roll(d, 2, axis=0)], axis=1)
    Qs = np.stack([Q, np.roll(Q, 1, axis=0), np.roll(Q, 2, axis=0)], axis=1)
    masked = run_fused(D, Qs, point_mask=np.array([1.0, 0.0, 0.0]))
    single = run(d, Q)
    np.testing.assert_allclose(np.asarray(masked[1]), np.asarray(single[1]), atol=2e-4)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"optimizer": "lbfgs"}, "optimizer"),
        ({"iterations": 0}, "iterations"),
        ({"w_min": 1.0, "w_max": -1.0}, "w_min"),
        ({"w_min": 0.5, "w_max": 1.0}, "contain 0"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"warm_start": "random"}, "warm_start"),
    ],
)
def test_bad_config_is_a_clear_error(kwargs, key):
    with pytest.raises(ValueError, match=key):
        RegressionConfig(**kwargs)


def test_bad_shapes_are_clear_errors():
    with pytest.raises(ValueError, match="dqreg takes"):
        dqreg(np.zeros(8), np.zeros((2, 4, 8)))
    with pytest.raises(ValueError, match="mask must have shape"):
        dqreg(np.zeros(8), np.zeros((4, 8)), mask=np.ones(3))
    with pytest.raises(ValueError, match="dqreg_fused takes D"):
        dqreg_fused(np.zeros((2, 8)), np.zeros((3, 4, 8)))
