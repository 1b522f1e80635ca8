"""Fixed-capacity observation memory (a ring buffer with a validity mask).

Every controller step stores, for every control point, the pose before the
step and the displacement ``dq_rel(before, after)``, plus the actuation
vector ``b`` that caused it. Shapes are static, so the memory lives inside
``lax.scan`` and ``vmap``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from kmfjax.dq import dq_dist

__all__ = ["Memory", "init_memory", "push", "nearest", "nearest_fused"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Memory:
    """Ring buffer of ``C`` observations for ``n`` points and ``m`` actuators.

    Attributes:
      pose: ``(C, n, 8)`` each point's pose before the step.
      disp: ``(C, n, 8)`` each point's displacement ``dq_rel(before, after)``.
      act: ``(C, m)`` the actuation ``b`` sent.
      valid: ``(C,)`` bool, which slots hold an observation.
      head: ``()`` int32, the slot written next.
      stamp: ``(C,)`` int32, the controller's step count when the observation was stored.
      source: ``(C,)`` int32, the phase of the command that caused it (``episode.PHASES``).
    """

    pose: jax.Array
    disp: jax.Array
    act: jax.Array
    valid: jax.Array
    head: jax.Array
    stamp: jax.Array
    source: jax.Array

    @property
    def capacity(self) -> int:
        return self.valid.shape[-1]


def init_memory(capacity: int, n_points: int, n_actuators: int, dtype=jnp.float32) -> Memory:
    """An empty memory."""
    if int(capacity) < 1:
        raise ValueError(f"memory capacity must be >= 1, got {capacity}")
    return Memory(
        pose=jnp.zeros((capacity, n_points, 8), dtype),
        disp=jnp.zeros((capacity, n_points, 8), dtype),
        act=jnp.zeros((capacity, n_actuators), dtype),
        valid=jnp.zeros((capacity,), bool),
        head=jnp.zeros((), jnp.int32),
        stamp=jnp.zeros((capacity,), jnp.int32),
        source=jnp.zeros((capacity,), jnp.int32),
    )


def push(mem: Memory, pose: jax.Array, disp: jax.Array, act: jax.Array, write=True, stamp=0, source=0) -> Memory:
    """Store one observation (``pose, disp: (n, 8)``, ``act: (m,)``), overwriting the oldest.

    ``write`` (a traced bool) makes the push conditional without branching; ``stamp`` and
    ``source`` are kept for diagnostics (when, and by which kind of command).
    """
    write = jnp.asarray(write)
    h = mem.head
    return Memory(
        pose=mem.pose.at[h].set(jnp.where(write, pose, mem.pose[h])),
        disp=mem.disp.at[h].set(jnp.where(write, disp, mem.disp[h])),
        act=mem.act.at[h].set(jnp.where(write, act, mem.act[h])),
        valid=mem.valid.at[h].set(mem.valid[h] | write),
        head=jnp.where(write, (h + 1) % mem.capacity, h),
        stamp=mem.stamp.at[h].set(jnp.where(write, jnp.asarray(stamp, jnp.int32), mem.stamp[h])),
        source=mem.source.at[h].set(jnp.where(write, jnp.asarray(source, jnp.int32), mem.source[h])),
    )


def _top_k_smallest(dist: jax.Array, valid: jax.Array, k: int):
    big = jnp.asarray(jnp.inf, dist.dtype)
    neg, idx = jax.lax.top_k(-jnp.where(valid, dist, big), k)
    return idx, valid[idx]


def nearest(mem: Memory, point: int, pose: jax.Array, k: int):
    """The ``k`` valid entries whose stored pose of ``point`` is nearest (``dq_dist``) to ``pose (8,)``.

    Returns ``(idx (k,), mask (k,))``; ``mask`` is False for padding when
    fewer than ``k`` entries are valid. ``k`` must not exceed the capacity.
    """
    d = dq_dist(mem.pose[:, point], pose[None])
    return _top_k_smallest(d, mem.valid, k)


def nearest_fused(mem: Memory, poses: jax.Array, k: int, point_mask=None):
    """The ``k`` valid entries nearest by the summed ``dq_dist`` over points (``poses (n, 8)``)."""
    d = dq_dist(mem.pose, poses[None])  # (C, n)
    if point_mask is not None:
        d = d * jnp.asarray(point_mask, d.dtype)[None]
    return _top_k_smallest(jnp.sum(d, axis=-1), mem.valid, k)
