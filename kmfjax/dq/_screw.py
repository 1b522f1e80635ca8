"""Dual-quaternion logarithm, exponential, power and ScLERP (paper Eq. 9).

A unit DQ ``q = r + eps d`` is a screw motion: rotation by ``theta`` about a
line, with translation ``d_s`` along it. Its power ``q^t`` is the screw with
the same axis, angle ``t theta`` and translation ``t d_s``. We obtain it
from the dual-number extension of the quaternion log/exp: for any analytic
quaternion function ``f``, ``f(r + eps d) = f(r) + eps Df(r)[d]`` (``eps^2 = 0``
kills every higher term), so ``log q = qlog(r) + eps Dqlog(r)[d]``, computed
exactly with ``jax.jvp``. The screw parameters (axis, moment, angle, pitch)
are implicit in ``log q = (theta/2) l + eps (d_s/2 l + theta/2 m)``; the
tests compare with pytransform3d's explicit screw-parameter formulas.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._dual import _split, dq_conj, dq_from_pose, dq_mul, dq_translation
from ._quat import qconj, qexp, qlog, qmul, qpow
from ._safe import as_float


def dq_log(q: jnp.ndarray) -> jnp.ndarray:
    """Logarithm of a unit DQ. ``(..., 8) -> (..., 8)`` (both parts pure).

    Defined for every unit DQ except a full turn (real part ``-1``), where
    the quaternion log has no unique axis (see ``qlog``).
    """
    r, d = _split(q)
    log_r, dlog = jax.jvp(qlog, (r,), (d,))
    return jnp.concatenate([log_r, dlog], axis=-1)


def dq_exp(x: jnp.ndarray) -> jnp.ndarray:
    """Exponential of a dual quaternion ``x = a + eps b``. ``(..., 8) -> (..., 8)``."""
    a, b = _split(x)
    exp_a, dexp = jax.jvp(qexp, (a,), (b,))
    return jnp.concatenate([exp_a, dexp], axis=-1)


def dq_pow(q: jnp.ndarray, t) -> jnp.ndarray:
    """Screw power ``q^t = exp(t log q)`` of a unit DQ.

    ``q: (..., 8)``, ``t: (...)`` broadcast against the leading axes.
    ``q^0`` is the identity, ``q^1 = q``, ``q^a q^b = q^(a+b)``. Like
    ``qpow`` it does not canonicalise the sign of ``q``.
    """
    q = as_float(q)
    t = jnp.asarray(t, dtype=q.dtype)
    return dq_exp(t[..., None] * dq_log(q))


def sclerp(p: jnp.ndarray, q: jnp.ndarray, t) -> jnp.ndarray:
    """Screw linear interpolation ``p (p* q)^t`` (Eq. 9 for DQs).

    ``p, q: (..., 8)`` unit DQs, ``t: (...)`` in ``[0, 1]``. Returns
    ``(..., 8)``: ``p`` at ``t = 0`` and ``q`` (up to sign) at ``t = 1``.
    Takes the shorter screw: ``p* q`` is flipped to a non-negative scalar part
    first, so ``sclerp(p, q, t)`` and ``sclerp(p, -q, t)`` are the same pose.
    """
    diff = dq_mul(dq_conj(p), q)
    diff = jnp.where(diff[..., :1] < 0, -diff, diff)
    return dq_mul(p, dq_pow(diff, t))


def sclerp_decoupled(p: jnp.ndarray, q: jnp.ndarray, t) -> jnp.ndarray:
    """Decoupled interpolation: the rotation slerps, the position moves on a straight line.

    ``p, q: (..., 8)`` unit DQs, ``t: (...)``. Rotation ``r_p (r_p* r_q)^t`` (the shorter arc:
    ``r_p* r_q`` flipped to a non-negative scalar part), position ``(1 - t) t_p + t t_q``. This is
    what DQ Robotics' ``x^t = exp(t log x)`` with its decoupled log (``0.5 theta n + eps 0.5 t``)
    gives for the paper's "ScLERP" (docs/design.md section 2): it agrees with ``sclerp`` on the
    rotation, at ``t = 0`` and ``t = 1``, and for pure rotations about the origin or pure
    translations; for a large rotation with a far translation the screw's position swings along a
    helix while this one keeps the straight line.
    """
    t = jnp.asarray(t)
    rp, rq = p[..., :4], q[..., :4]
    rel = qmul(qconj(rp), rq)
    rel = jnp.where(rel[..., :1] < 0, -rel, rel)
    r = qmul(rp, qpow(rel, t))
    tt = t[..., None]
    pos = (1.0 - tt) * dq_translation(p) + tt * dq_translation(q)
    return dq_from_pose(pos, r)
