"""Quaternion algebra (paper Eqs. 1-3): ``(..., 4)`` arrays, ``[w, x, y, z]``.

All functions are pure, broadcast over leading axes, and are jit/vmap safe.
Products are Hamilton products.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._safe import as_float, safe_sqrt, small_threshold


def qmul(p: jnp.ndarray, q: jnp.ndarray) -> jnp.ndarray:
    """Hamilton product ``p q``. ``p, q: (..., 4)`` -> ``(..., 4)`` (broadcast)."""
    p, q = as_float(p), as_float(q)
    pw, px, py, pz = jnp.moveaxis(p, -1, 0)
    qw, qx, qy, qz = jnp.moveaxis(q, -1, 0)
    return jnp.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def qprod(q: jnp.ndarray) -> jnp.ndarray:
    """Ordered product ``q_1 q_2 ... q_k`` over axis -2. ``(..., k, 4)`` -> ``(..., 4)``.

    Multiplied as a balanced tree, pairs of neighbours at once (associativity keeps the order):
    ``ceil(log2 k)`` vectorised products instead of ``k - 1`` in a chain, so the compiled graph
    is several times smaller; the rounding differs from the chain's by a few ulps.
    """
    q = as_float(q)
    while q.shape[-2] > 1:
        if q.shape[-2] % 2:
            one = jnp.zeros_like(q[..., :1, :]).at[..., 0].set(1.0)
            q = jnp.concatenate([q, one], axis=-2)
        q = qmul(q[..., 0::2, :], q[..., 1::2, :])
    return q[..., 0, :]


def qconj(q: jnp.ndarray) -> jnp.ndarray:
    """Conjugate ``s - v`` (Eq. 2). ``(..., 4)`` -> ``(..., 4)``."""
    q = as_float(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def qnorm(q: jnp.ndarray) -> jnp.ndarray:
    """Norm ``sqrt(q* q)`` (Eq. 3). ``(..., 4)`` -> ``(...)``; gradient 0 at 0."""
    q = as_float(q)
    return safe_sqrt(jnp.sum(q * q, axis=-1))


def qnormalize(q: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion ``q / |q|``. ``(..., 4)`` -> ``(..., 4)``.

    The zero quaternion (no direction) maps to the identity ``[1, 0, 0, 0]``.
    """
    q = as_float(q)
    n2 = jnp.sum(q * q, axis=-1, keepdims=True)
    ok = n2 > 0
    unit = q / jnp.sqrt(jnp.where(ok, n2, 1.0))
    identity = jnp.zeros_like(q).at[..., 0].set(1.0)
    return jnp.where(ok, unit, identity)


def qcanonical(q: jnp.ndarray) -> jnp.ndarray:
    """Representative of ``{q, -q}`` with scalar part ``>= 0``. ``(..., 4)``."""
    q = as_float(q)
    return jnp.where(q[..., :1] < 0, -q, q)


def qexp(q: jnp.ndarray) -> jnp.ndarray:
    """Quaternion exponential ``e^s (cos|v| + v sin|v|/|v|)``. ``(..., 4)``.

    A pure quaternion ``[0, theta/2 * axis]`` maps to the unit rotation by
    ``theta`` about ``axis``. Taylor branch for ``|v|^2 < eps`` so values and
    gradients are exact and finite at ``v = 0``.
    """
    q = as_float(q)
    s, v = q[..., 0], q[..., 1:]
    n2 = jnp.sum(v * v, axis=-1)
    small = n2 < small_threshold(q)
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    cos_n = jnp.where(small, 1.0 - n2 / 2.0 + n2 * n2 / 24.0, jnp.cos(n))
    sinc_n = jnp.where(small, 1.0 - n2 / 6.0 + n2 * n2 / 120.0, jnp.sin(n) / n)
    scale = jnp.exp(s)
    return jnp.concatenate(
        [(scale * cos_n)[..., None], (scale * sinc_n)[..., None] * v], axis=-1
    )


def qlog(q: jnp.ndarray) -> jnp.ndarray:
    """Quaternion logarithm ``[log|q|, atan2(|v|, s) v/|v|]``. ``(..., 4)``.

    For a unit quaternion the result is pure: ``[0, theta/2 * axis]`` with the
    half angle ``theta/2 = atan2(|v|, s)`` in ``[0, pi]``; ``qexp(qlog(q)) == q``.
    Exact with finite gradients at the identity, for tiny angles (Taylor
    branch of ``atan(|v|/s)/|v|``) and at a rotation of pi (``s = 0``).
    ``q = -1`` exactly (a full turn) has no unique logarithm: the x axis is
    used, ``[0, pi, 0, 0]``. The zero quaternion has none either and maps to 0.
    """
    q = as_float(q)
    s, v = q[..., 0], q[..., 1:]
    n2 = jnp.sum(v * v, axis=-1)
    norm2 = s * s + n2
    tiny = jnp.finfo(q.dtype).tiny
    log_norm = 0.5 * jnp.log(jnp.where(norm2 > 0, norm2, 1.0))
    small = n2 < small_threshold(q)
    # Generic branch: |v| well away from zero.
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    f_big = jnp.arctan2(n, s) / n
    # |v| -> 0 with s > 0: atan(n/s)/n = 1/s - n^2/(3 s^3) + O(n^4).
    pos = s > 0
    s_pos = jnp.where(small & pos, s, 1.0)
    f_small_pos = 1.0 / s_pos - n2 / (3.0 * s_pos**3)
    # |v| -> 0 with s <= 0 (near a full turn): atan2(n, s)/n grows like pi/n;
    # kept finite with a tiny floor.
    n_neg = jnp.sqrt(jnp.where(small & ~pos, jnp.maximum(n2, tiny), 1.0))
    f_small_neg = jnp.arctan2(n_neg, s) / n_neg
    f = jnp.where(small, jnp.where(pos, f_small_pos, f_small_neg), f_big)
    vec = f[..., None] * v
    full_turn = (n2 == 0) & (s < 0)
    x_axis = jnp.zeros_like(v).at[..., 0].set(jnp.pi)
    vec = jnp.where(full_turn[..., None], x_axis, vec)
    return jnp.concatenate([log_norm[..., None], vec], axis=-1)


def qpow(r: jnp.ndarray, w) -> jnp.ndarray:
    """Quaternion power ``r^w = qexp(w qlog(r))``.

    ``r: (..., 4)``, ``w: (...)`` (broadcast against ``r``'s leading axes).
    For a unit ``r`` rotating by ``theta`` this rotates by ``w theta`` about
    the same axis. No sign canonicalisation: ``r`` and ``-r`` give different
    (both valid) powers; callers that need sign invariance canonicalise first.
    """
    r = as_float(r)
    w = jnp.asarray(w, dtype=r.dtype)
    return qexp(w[..., None] * qlog(r))
