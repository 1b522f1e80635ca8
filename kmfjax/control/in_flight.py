"""What a controller told the tracker's latency keeps (``controller.latency = d``, KMF and Broyden): the commands
in flight.

A frame shows the pose of ``d`` steps ago, so the last ``d`` commands sent are still in flight (sent, not yet
seen), and the displacement between two frames was made by the commands sent ``d + 1`` steps before (several,
summed, when a frame in between was lost). ``sent (d + 1, m)`` holds the last commands, newest first;
``pending (m,)`` the commands shown since the last frame the controller learnt from.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["init", "shown", "in_flight", "advance"]


def init(d: int, m: int, dtype):
    """``(sent, pending)`` before the first command: zeros; ``(None, None)`` without latency (``d = 0``)."""
    return (jnp.zeros((d + 1, m), dtype), jnp.zeros((m,), dtype)) if d else (None, None)


def shown(sent: jax.Array, pending: jax.Array) -> jax.Array:
    """``(m,)``: the commands this frame is the first to show the effect of (with those of lost frames before it)."""
    return pending + sent[-1]


def in_flight(sent: jax.Array) -> jax.Array:
    """``(m,)``: the sum of the commands sent that no frame shows yet."""
    return jnp.sum(sent[:-1], axis=0)


def advance(sent: jax.Array, pending: jax.Array, b: jax.Array, learnt) -> tuple[jax.Array, jax.Array]:
    """``(sent, pending)`` after a step that sent ``b`` (zero on a held frame: time passes all the same); where
    ``learnt`` (the controller learnt from this frame) nothing is pending any more."""
    made = shown(sent, pending)
    return jnp.concatenate([b[None], sent[:-1]]), jnp.where(learnt, jnp.zeros_like(made), made)
