"""The intermediate target every built-in controller steps toward: the shared per-step motion bound.

Each step aims at ``interpolate(pose, target, t)`` with ``t = min(1, step_size / dq_dist(pose,
target))`` per control point (the paper's ScLERP toward the target, Eq. 21): at most ``step_size``
of ``dq_dist`` per step, the whole way once the target is nearer. KMF, Broyden and DLS use it alike,
so that a comparison between them is one of methods, not of step lengths.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.dq import sclerp

__all__ = ["intermediate_target"]


def intermediate_target(pose: jax.Array, target: jax.Array, step_size, dist: jax.Array, interpolate=sclerp) -> jax.Array:
    """``(n, 8)`` the poses to aim at this step, from ``pose (n, 8)`` toward ``target (n, 8)``.

    ``dist (n,)``: ``dq_dist(pose, target)`` (computed once by the caller); ``interpolate``: ``sclerp``
    (along the screw) or ``kmfjax.dq.sclerp_decoupled`` (rotation slerped, position on a line).
    """
    t = jnp.minimum(1.0, step_size / jnp.maximum(dist, 1e-12))
    return interpolate(pose, target, t)
