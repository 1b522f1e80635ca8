"""Dual quaternions (paper Eqs. 4-8): ``(..., 8)`` = ``vec8`` = ``[real(4), dual(4)]``.

A pose with rotation ``r`` and translation ``t`` (pure quaternion
``[0, tx, ty, tz]``) is ``r + eps/2 t r`` (Eq. 8), the same convention as
pytransform3d. ``q`` and ``-q`` are the same pose.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._quat import qconj, qmul, qnormalize
from ._rotation import quat_from_matrix, quat_to_matrix
from ._safe import as_float


def _split(dq: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    dq = as_float(dq)
    if dq.shape[-1] != 8:
        raise ValueError(f"a dual quaternion has 8 components in its last axis, got shape {dq.shape}")
    return dq[..., :4], dq[..., 4:]


def _pure(v: jnp.ndarray) -> jnp.ndarray:
    """``(..., 3)`` vector -> pure quaternion ``[0, v]`` ``(..., 4)``."""
    return jnp.concatenate([jnp.zeros_like(v[..., :1]), v], axis=-1)


def dq_identity(dtype=None) -> jnp.ndarray:
    """The identity pose ``[1, 0, 0, 0, 0, 0, 0, 0]`` (the paper's "null" DQ)."""
    return jnp.zeros(8, dtype=dtype if dtype is not None else jnp.result_type(float)).at[0].set(1.0)


def dq_mul(p: jnp.ndarray, q: jnp.ndarray) -> jnp.ndarray:
    """Dual quaternion product ``p q``: ``(pr + eps pd)(qr + eps qd)``.

    ``(..., 8), (..., 8) -> (..., 8)``. For poses, ``dq_mul(p, q)`` applies
    ``q`` first, then ``p`` (like ``T_p @ T_q``).
    """
    pr, pd = _split(p)
    qr, qd = _split(q)
    return jnp.concatenate([qmul(pr, qr), qmul(pr, qd) + qmul(pd, qr)], axis=-1)


def dq_conj(q: jnp.ndarray) -> jnp.ndarray:
    """Quaternion conjugate of both parts ``p* + eps q*`` (Eq. 5). ``(..., 8)``.

    For a unit DQ this is the inverse pose. (pytransform3d: ``dq_q_conj``.)
    """
    r, d = _split(q)
    return jnp.concatenate([qconj(r), qconj(d)], axis=-1)


def dq_normalize(q: jnp.ndarray) -> jnp.ndarray:
    """Nearest unit DQ: real part normalised, dual part made orthogonal to it.

    ``(..., 8) -> (..., 8)``. The result satisfies ``|r| = 1`` and
    ``<r, d> = 0``; the translation ``2 d r*`` keeps its vector part.
    """
    r, d = _split(q)
    n2 = jnp.sum(r * r, axis=-1, keepdims=True)
    n = jnp.sqrt(jnp.where(n2 > 0, n2, 1.0))
    r_u = qnormalize(r)
    d_u = d / n
    d_u = d_u - jnp.sum(r_u * d_u, axis=-1, keepdims=True) * r_u
    return jnp.concatenate([r_u, d_u], axis=-1)


def dq_from_pose(position: jnp.ndarray, quat: jnp.ndarray) -> jnp.ndarray:
    """Pose DQ ``r + eps/2 t r`` from a position ``(..., 3)`` and a quaternion ``(..., 4)``.

    The quaternion is normalised. Returns ``(..., 8)`` (leading axes broadcast).
    """
    position, quat = as_float(position), as_float(quat)
    r = qnormalize(quat)
    t = _pure(position)
    r, t = jnp.broadcast_arrays(r, t)
    return jnp.concatenate([r, 0.5 * qmul(t, r)], axis=-1)


def dq_translation(q: jnp.ndarray) -> jnp.ndarray:
    """Translation ``t = 2 d r*`` of a unit DQ, as a vector. ``(..., 8) -> (..., 3)``."""
    r, d = _split(q)
    return 2.0 * qmul(d, qconj(r))[..., 1:]


def dq_to_pose(q: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(position (..., 3), quaternion (..., 4))`` of a unit DQ ``(..., 8)``.

    The quaternion is returned as stored (its sign is that of the DQ).
    """
    r, _ = _split(q)
    return dq_translation(q), r


def dq_from_matrix(T: jnp.ndarray) -> jnp.ndarray:
    """Pose DQ of a homogeneous transform ``(..., 4, 4)`` -> ``(..., 8)``."""
    T = as_float(T)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"a homogeneous transform is (..., 4, 4), got shape {T.shape}")
    return dq_from_pose(T[..., :3, 3], quat_from_matrix(T[..., :3, :3]))


def dq_to_matrix(q: jnp.ndarray) -> jnp.ndarray:
    """Homogeneous transform ``(..., 4, 4)`` of a unit DQ ``(..., 8)``."""
    pos, r = dq_to_pose(q)
    R = quat_to_matrix(r)
    top = jnp.concatenate([R, pos[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(
        jnp.array([0.0, 0.0, 0.0, 1.0], dtype=top.dtype), top.shape[:-2] + (1, 4)
    )
    return jnp.concatenate([top, bottom], axis=-2)


def dq_from_mujoco(xpos: jnp.ndarray, xmat: jnp.ndarray) -> jnp.ndarray:
    """Pose DQ from MuJoCo world poses, e.g. ``data.site_xpos, data.site_xmat``.

    ``xpos: (..., 3)``; ``xmat: (..., 3, 3)`` as MJX gives it or ``(..., 9)``
    (row-major) as C MuJoCo gives it. Returns ``(..., 8)``.
    """
    xmat = as_float(xmat)
    if xmat.shape[-1] == 9:
        xmat = xmat.reshape(xmat.shape[:-1] + (3, 3))
    if xmat.shape[-2:] != (3, 3):
        raise ValueError(f"xmat must be (..., 3, 3) or (..., 9), got shape {xmat.shape}")
    return dq_from_pose(xpos, quat_from_matrix(xmat))
