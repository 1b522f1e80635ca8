"""kmfjax.engine.compile_time adds up JAX's own compile and trace events, and nothing when nothing compiles."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.engine import compile_time


def test_a_new_program_adds_compile_and_trace_time_and_a_cached_call_adds_none():
    f = jax.jit(lambda x: jnp.cumsum(jnp.sin(x) * 3.0) ** 2)
    before = compile_time.totals()
    f(jnp.arange(7.0)).block_until_ready()
    first = compile_time.totals() - before
    assert first.compile_s > 0 and first.trace_s > 0
    assert first.preparing_s == first.compile_s + first.trace_s and 0 <= first.cache_s <= first.compile_s
    x = (jnp.arange(7.0) + 1).block_until_ready()
    again = compile_time.totals()
    f(x).block_until_ready()  # the same shapes: the program in memory, no event
    assert (compile_time.totals() - again).preparing_s == 0
