"""Float64 NumPy references and random generators for the DQ tests.

Written independently of ``kmfjax.dq``: plain transcriptions of the paper's
equations, used as oracles beside pytransform3d and SciPy.
"""

from __future__ import annotations

import numpy as np


def qmul(p, q):
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def qconj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def pure(v):
    return np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)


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


def pose_dq(t, r):
    """Eq. 8: ``r + eps/2 t r``."""
    return np.concatenate([r, 0.5 * qmul(pure(t), r)], axis=-1)


def translation(dq):
    return 2.0 * qmul(dq[..., 4:], qconj(dq[..., :4]))[..., 1:]


def dq_rel(p, q):
    """Paper Eq. 11, world-frame translation difference, renormalised rotation."""
    r = qmul(qconj(p[..., :4]), q[..., :4])
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    t = translation(q) - translation(p)
    return np.concatenate([r, 0.5 * qmul(pure(t), r)], axis=-1)


def dq_dist(p, q):
    """Paper Eq. 12 with the sign of the relative DQ made scalar-positive."""
    rel = dq_rel(p, q)
    rel = np.where(rel[..., :1] < 0, -rel, rel)
    null = np.zeros(8)
    null[0] = 1.0
    return np.linalg.norm(null - rel, axis=-1)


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


def qpow_unit(r, w):
    """Power of unit quaternions by axis-angle: ``(cos(w a), sin(w a) axis)``, ``a = acos(s)``."""
    r = np.where(r[..., :1] < 0, -r, r)
    s = np.clip(r[..., 0], -1.0, 1.0)
    v = r[..., 1:]
    n = np.linalg.norm(v, axis=-1)
    half = np.arctan2(n, s)
    axis = np.where(n[..., None] > 1e-300, v / np.maximum(n, 1e-300)[..., None], 0.0)
    wh = np.asarray(w) * half
    return np.concatenate([np.cos(wh)[..., None], np.sin(wh)[..., None] * axis], axis=-1)


def dqlc(Q, w):
    """Eq. 16 in float64 NumPy: ``prod r_i^{w_i} + eps/2 (sum w_i t_i) prod``. ``Q (k, 8), w (k,)``."""
    rw = qpow_unit(Q[:, :4], w)
    rot = rw[0]
    for j in range(1, len(rw)):
        rot = qmul(rot, rw[j])
    t = (np.asarray(w)[:, None] * translation(Q)).sum(0)
    return pose_dq(t[None], rot[None])[0]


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
