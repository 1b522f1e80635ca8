"""Float64 NumPy references and random generators for the DQ tests.

The DQ operations live in ``kmfjax.reference.dq`` (written independently of
``kmfjax.dq``: plain transcriptions of the paper's equations, no JAX), which
the sequential reference controller also runs on; this module adds random
inputs, a DH chain and an SLSQP regression oracle.
"""

from __future__ import annotations

import numpy as np

from kmfjax.reference.dq import dq_dist, dq_rel, dqlc, pose_dq, pure, qconj, qmul, qpow_unit, translation  # noqa: F401








def random_quat(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def random_pose(rng, n, scale=1.0):
    """``n`` random unit pose DQs (uniform rotations, Gaussian translations)."""
    r = random_quat(rng, n)
    t = scale * rng.normal(size=(n, 3))
    return pose_dq(t, r)


def near_identity_pose(rng, n, angle=0.05, trans=0.02):
    """Small displacements: rotation angle <= ``angle``, translation ~ ``trans``."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    theta = rng.uniform(0, angle, size=(n, 1))
    r = np.concatenate([np.cos(theta / 2), np.sin(theta / 2) * axis], axis=-1)
    t = trans * rng.normal(size=(n, 3))
    return pose_dq(t, r)










def same_up_to_sign(a, b, atol):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    return err.max() <= atol, err.max()


def dh_chain(q, a=0.05, alpha=None, d=None):
    """Standard DH forward kinematics ``T_i = Rz(q) Tz(d) Tx(a) Rx(alpha)``.

    Returns the list of 4x4 link-end transforms (float64).
    """
    n = len(q)
    alpha = np.zeros(n) if alpha is None else np.asarray(alpha, dtype=float)
    d = np.zeros(n) if d is None else np.asarray(d, dtype=float)
    T = np.eye(4)
    out = []
    for qi, ai, di, al in zip(q, np.broadcast_to(a, n), d, alpha):
        c, s = np.cos(qi), np.sin(qi)
        ca, sa = np.cos(al), np.sin(al)
        A = np.array(
            [
                [c, -s * ca, s * sa, ai * c],
                [s, c * ca, -c * sa, ai * s],
                [0, sa, ca, di],
                [0, 0, 0, 1],
            ]
        )
        T = T @ A
        out.append(T.copy())
    return out


CONTINUUM9_ALPHA = np.array([1, 1, -1, 1, -1, 1, -1, 1, 0]) * np.pi / 2






def slsqp_dqreg(d, Q, lo, hi, mask=None, starts=(None,)):
    """Float64 SciPy SLSQP solve of ``min_w dq_dist(d, dqlc(Q, w))`` on a box.

    ``d (8,)`` or ``(n, 8)`` with ``Q (k, 8)`` or ``(n, k, 8)`` (fused: summed
    distances). Returns ``(w, value)`` of the best of the given starts.
    """
    from scipy.optimize import minimize

    fused = np.ndim(d) == 2
    D = np.atleast_2d(d)
    Qs = Q if fused else Q[None]
    k = Qs.shape[1]
    mask = np.ones(k) if mask is None else np.asarray(mask, dtype=float)
    bounds = [(lo, hi) if m else (0.0, 0.0) for m in mask]

    def value(w):
        return sum(dq_dist(Di[None], dqlc(Qi, w)[None])[0] for Di, Qi in zip(D, Qs))

    def objective(w):
        # Per point: squared distance (same minimiser, smooth); fused: Eq. 29.
        return value(w) if fused else value(w) ** 2

    best = None
    for s in starts:
        x0 = np.zeros(k) if s is None else np.asarray(s, dtype=float) * mask
        res = minimize(objective, x0, method="SLSQP", bounds=bounds, options={"ftol": 1e-14, "maxiter": 500})
        w = np.clip(res.x, [b[0] for b in bounds], [b[1] for b in bounds])
        v = value(w)
        if best is None or v < best[1]:
            best = (w, v)
    return best
