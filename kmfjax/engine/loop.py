"""The episode's loop over its steps: a scan, or a loop that ends when the episode has finished.

An episode that has finished (its controller stopped, its plant failed, or it is past its budget's own
scan) changes nothing from then on: ``kmfjax.control.bookkeeping.episode_step`` holds a stopped
controller's state, and the engine then neither commands nor moves the plant. Its results are those of
the step it finished at, so a loop may end there. Under ``vmap`` a ``while_loop`` runs until every episode
of the batch has finished: a batch that stops at step 25 of a budget of 150 runs 25 steps, not 150. Each
step is the scan's own step, so the results are the scan's to the bit on the CPU.

Given the ``vmap`` axis's name (``axis_name``; the engine's is ``EPISODES_AXIS``), the loop asks once for
the whole axis whether every episode has finished, so the loop itself is not batched, and an episode that
has finished takes the body's own steps (which hold it). Without it, JAX batches a loop whose condition
differs per episode: a select between the old and the new value of every part of the carry on every
trip, and the body traced again to find which parts are batched (the same results, a larger program).

Where steps matter after the stop, the scan stays: per-step traces, tracking (a path goes on after the
stop), a plant that settles after it (dynamic), and a mid-episode change (the controller's memory may be
reset at the change after it stopped).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["episode_loop", "EPISODES_AXIS"]

#: The name of the episodes' ``vmap`` axis in the engine's program (``rollout.compiled_chunk``).
EPISODES_AXIS = "episodes"


def episode_loop(body, init, first: int, length: int, finished=None, axis_name=None):
    """``body(carry, i) -> (carry, out)`` for ``i = first .. length - 1``: ``(carry, outs)``.

    ``finished(carry, i) -> bool``: where given, the loop ends at the first ``i`` where it is true, and
    ``outs`` is ``{}`` (``body``'s outputs are not kept; give no ``finished`` where they are wanted).
    ``axis_name``: the ``vmap`` axis the loop runs under; it then ends at the first ``i`` where
    ``finished`` is true for every element of that axis, and ``body`` must change nothing that matters
    for an element that has finished. ``first`` and ``length`` are Python ints.
    """
    if finished is None:
        return jax.lax.scan(body, init, jnp.arange(first, length))

    def going(c):
        i, carry = c
        done = finished(carry, i)
        if axis_name is not None:  # all of them: one answer for the whole axis
            done = jax.lax.psum((~done).astype(jnp.int32), axis_name) == 0
        return (i < length) & ~done

    def step(c):
        i, carry = c
        return i + 1, body(carry, i)[0]

    _, carry = jax.lax.while_loop(going, step, (jnp.asarray(first, jnp.int32), init))
    return carry, {}
