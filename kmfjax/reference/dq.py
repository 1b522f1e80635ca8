"""Float64 NumPy dual quaternions: plain transcriptions of the paper's equations.

Written independently of ``kmfjax.dq`` (no JAX): the sequential reference
controller runs on these, and the test suite uses them as oracles beside
pytransform3d and SciPy. Layout as everywhere in kmfjax: a pose DQ is
``(..., 8) = [r (w, x, y, z), d]`` with ``d = 1/2 t r`` (Eq. 8).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "qmul", "qconj", "pure", "pose_dq", "translation", "dq_mul", "dq_conj", "dq_rel", "dq_dist",
    "qpow_unit", "dqlc", "dq_pow", "sclerp", "dq_from_mujoco",
]


def qmul(p, q):
    """Hamilton product ``(..., 4) x (..., 4) -> (..., 4)``, scalar first."""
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
    """``(..., 3) -> (..., 4)`` with a zero scalar part."""
    return np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)


def pose_dq(t, r):
    """Eq. 8: ``r + eps/2 t r``; ``t (..., 3)``, ``r (..., 4)`` -> ``(..., 8)``."""
    return np.concatenate([r, 0.5 * qmul(pure(t), r)], axis=-1)


def translation(dq):
    """``t = 2 d r*`` of a unit DQ, ``(..., 8) -> (..., 3)``."""
    return 2.0 * qmul(dq[..., 4:], qconj(dq[..., :4]))[..., 1:]


def dq_mul(p, q):
    """DQ product ``(r_p r_q, r_p d_q + d_p r_q)``."""
    rp, dp = p[..., :4], p[..., 4:]
    rq, dq = q[..., :4], q[..., 4:]
    return np.concatenate([qmul(rp, rq), qmul(rp, dq) + qmul(dp, rq)], axis=-1)


def dq_conj(q):
    """Quaternion conjugate of both parts: the inverse of a unit DQ."""
    return np.concatenate([qconj(q[..., :4]), qconj(q[..., 4:])], axis=-1)


def dq_rel(p, q):
    """Paper Eq. 11: relative rotation (renormalised), world-frame translation difference."""
    r = qmul(qconj(p[..., :4]), q[..., :4])
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    t = translation(q) - translation(p)
    return np.concatenate([r, 0.5 * qmul(pure(t), r)], axis=-1)


def dq_dist(p, q):
    """Paper Eq. 12 with the sign of the relative DQ made scalar-positive. ``(...)``."""
    rel = dq_rel(p, q)
    rel = np.where(rel[..., :1] < 0, -rel, rel)
    null = np.zeros(8)
    null[0] = 1.0
    return np.linalg.norm(null - rel, axis=-1)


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
    """Eq. 16: ``prod r_i^{w_i} + eps/2 (sum w_i t_i) prod``. ``Q (..., k, 8), w (..., k) -> (..., 8)``."""
    Q = np.asarray(Q, dtype=float)
    w = np.broadcast_to(np.asarray(w, dtype=float), Q.shape[:-1])
    rw = qpow_unit(Q[..., :4], w)
    rot = rw[..., 0, :]
    for j in range(1, rw.shape[-2]):
        rot = qmul(rot, rw[..., j, :])
    t = (w[..., None] * translation(Q)).sum(-2)
    return pose_dq(t, rot)


def dq_pow(q, t):
    """Screw power ``q^t`` of unit DQs ``(..., 8)`` (scalar part made >= 0 first).

    With ``q = cos(th/2) + sin(th/2) l`` and its dual part written by the
    pitch distance ``d`` and the moment ``m`` of the screw axis (Plucker
    line ``l, m``): ``q^t`` scales ``th`` and ``d`` by ``t``. A pure
    translation (no rotation) scales the translation.
    """
    q = np.where(q[..., :1] < 0, -q, q)
    t = np.asarray(t, dtype=float)
    r = q[..., :4]
    u = translation(q)  # (..., 3)
    v = r[..., 1:]
    s = np.clip(r[..., 0], -1.0, 1.0)
    sn = np.linalg.norm(v, axis=-1)
    rotating = sn > 1e-9
    safe = np.where(rotating, sn, 1.0)
    lax = v / safe[..., None]
    theta = 2.0 * np.arctan2(sn, s)
    d = np.sum(u * lax, axis=-1)
    cot = np.cos(theta / 2) / np.where(rotating, np.sin(theta / 2), 1.0)
    mom = 0.5 * (np.cross(u, lax) + (u - d[..., None] * lax) * cot[..., None])
    th, dt = t * theta, t * d
    c, sh = np.cos(th / 2), np.sin(th / 2)
    real = np.concatenate([c[..., None], sh[..., None] * lax], axis=-1)
    dual = np.concatenate([(-dt / 2 * sh)[..., None], sh[..., None] * mom + (dt / 2 * c)[..., None] * lax], axis=-1)
    screw = np.concatenate([real, dual], axis=-1)
    ident = np.zeros(8)
    ident[0] = 1.0
    shift = pose_dq(t[..., None] * u, np.broadcast_to(ident[:4], u.shape[:-1] + (4,)))
    return np.where(rotating[..., None], screw, shift)


def sclerp(p, q, t):
    """Screw linear interpolation ``p (p* q)^t`` along the shorter screw."""
    diff = dq_mul(dq_conj(p), q)
    return dq_mul(p, dq_pow(diff, t))


def dq_from_mujoco(xpos, xmat):
    """Pose DQs ``(n, 8)`` from C MuJoCo's ``site_xpos (n, 3)`` and ``site_xmat (n, 9)`` (row-major)."""
    import mujoco

    xpos = np.asarray(xpos, dtype=float).reshape(-1, 3)
    xmat = np.asarray(xmat, dtype=float).reshape(-1, 9)
    quat = np.empty((len(xpos), 4))
    for i in range(len(xpos)):
        mujoco.mju_mat2Quat(quat[i], xmat[i])
    return pose_dq(xpos, quat)
