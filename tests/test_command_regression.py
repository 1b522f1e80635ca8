"""The least-norm command regression and the robust (Huber) neighbour weights, against SciPy."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares, minimize

from dqref import dq_dist as np_dist
from dqref import dqlc as np_dqlc
from dqref import near_identity_pose
from kmfjax.control.regression import RegressionConfig, command_lift, dqreg_command, robust_weights

CFG = RegressionConfig()


def _linear_memory(rng, k, m, n=2, noise=0.0, outliers=()):
    """Neighbours whose displacement features are exactly ``J a_j`` (pure translations), ``k x m`` actuations."""
    J = rng.normal(0.0, 0.2, (3 * n, m))
    A = rng.uniform(-0.05, 0.05, (k, m))
    T = (A @ J.T).reshape(k, n, 3) + noise * rng.normal(size=(k, n, 3))
    for j in outliers:
        T[j] += rng.choice([-1, 1]) * 0.05
    Q = np.zeros((n, k, 8))
    Q[..., 0] = 1.0
    Q[..., 5:8] = 0.5 * np.swapaxes(T, 0, 1)  # dual part t r / 2 with r = 1
    return J, A, Q, T


@functools.lru_cache(maxsize=None)
def _command(bound):
    return jax.jit(lambda D, Q, A: dqreg_command(D, Q, A, CFG, bound=bound))


def test_command_regression_recovers_a_linear_command(dtype, rng):
    """Exactly linear neighbours: the command that produces the desired displacement is found, its
    weights are the least-norm ones for it (in the span of the actuations), and A^T w is the command."""
    J, A, Q, _ = _linear_memory(rng, k=12, m=5)
    b_true = rng.uniform(-0.04, 0.04, 5)
    t = (J @ b_true).reshape(2, 3)
    D = np.zeros((2, 8))
    D[:, 0] = 1.0
    D[:, 5:8] = 0.5 * t
    b, w, dist = _command(0.1)(D.astype(dtype), Q.astype(dtype), A.astype(dtype))
    tol = 2e-3 if dtype == np.float32 else 2e-5
    np.testing.assert_allclose(np.asarray(b), b_true, atol=tol * 0.05 / 0.01)
    np.testing.assert_allclose(np.asarray(A.T @ np.asarray(w, float)), np.asarray(b), atol=1e-5)
    # Least norm: w lies in the span of the neighbours' actuations (no part that commands nothing).
    wn = np.asarray(w, float)
    np.testing.assert_allclose(A @ np.linalg.lstsq(A, wn, rcond=None)[0], wn, atol=1e-4)
    assert float(dist) < 5 * tol


def test_command_regression_against_slsqp_on_the_command_box(rng):
    """Rotating neighbours, a bound that binds: the objective is within 1e-3 of SciPy SLSQP's optimum
    over the same box of commands (float64 oracle, the same lift)."""
    k, m, n = 10, 4, 2
    gaps = []
    for p in range(12):
        Q = near_identity_pose(rng, n * k, angle=0.1, trans=0.01).reshape(n, k, 8)
        A = rng.uniform(-0.03, 0.03, (k, m))
        D = near_identity_pose(rng, n, angle=0.15, trans=0.015)
        bound = 0.05
        b, w, dist = _command(bound)(D.astype(np.float32), Q.astype(np.float32), A.astype(np.float32))
        W = np.asarray(command_lift(jnp.asarray(A), jnp.ones(k), 1e-3), float)

        def value(x):
            ww = W @ x
            return sum(np_dist(D[i][None], np_dqlc(Q[i], ww)[None])[0] for i in range(n))

        best = min((minimize(value, x0, method="SLSQP", bounds=[(-bound, bound)] * m,
                             options={"ftol": 1e-12, "maxiter": 500}) for x0 in (np.zeros(m), np.asarray(b, float))),
                   key=lambda r: r.fun)
        gaps.append(value(np.asarray(b, float)) - best.fun)
        np.testing.assert_allclose(float(dist), value(np.asarray(b, float)), atol=1e-4)
        assert np.all(np.abs(np.asarray(b)) <= bound + 1e-6)
    assert max(gaps) < 1e-3, gaps


def test_huber_weights_match_scipy_least_squares(dtype, rng):
    """IRLS with a fixed delta reaches SciPy's Huber M-estimate of the local Jacobian (residual = the norm
    of a whole neighbour's misfit), and down-weights planted outliers."""
    k, m, delta = 16, 3, 0.004
    for trial in range(4):
        J, A, Q, T = _linear_memory(rng, k, m, n=2, noise=0.001, outliers=(2, 9))
        F = T.reshape(k, -1)  # translation features (the rotation part is zero)
        omega = np.asarray(robust_weights(jnp.asarray(F, dtype), jnp.asarray(A, dtype), jnp.ones(k, dtype),
                                          ridge=1e-9, iterations=40, delta=delta))

        def resid(x):
            return np.linalg.norm(F - A @ x.reshape(-1, m).T, axis=1)

        ref = least_squares(resid, np.linalg.lstsq(A, F, rcond=None)[0].T.reshape(-1), loss="huber",
                            f_scale=delta, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        Jref = ref.x.reshape(-1, m)
        Jirls = (F.T @ (omega[:, None] * A)) @ np.linalg.inv(A.T @ (omega[:, None] * A))
        tol = 2e-3 if dtype == np.float32 else 1e-6
        np.testing.assert_allclose(Jirls, Jref, atol=tol * np.abs(Jref).max())
        assert omega[2] < 0.5 and omega[9] < 0.5
        assert np.median(np.delete(omega, [2, 9])) == 1.0
        # The robust fit is closer to the truth than plain least squares.
        Jls = np.linalg.lstsq(A, F, rcond=None)[0].T
        assert np.abs(Jirls - J).max() < np.abs(Jls - J).max()
