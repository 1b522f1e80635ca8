"""Numerical helpers shared by the kernels: the "safe where" pattern.

A ``jnp.where`` only selects values; gradients of the branch that is not
selected still flow, so a NaN there (``sqrt(0)'``, ``0/0``) poisons the
result. Each helper here feeds the unused branch a harmless value first.
"""

from __future__ import annotations

import jax.numpy as jnp


def small_threshold(x: jnp.ndarray) -> jnp.ndarray:
    """Squared-norm threshold below which Taylor branches are used.

    ``eps`` of the dtype: the first omitted Taylor term is then O(eps**2),
    far below the dtype's resolution.
    """
    return jnp.asarray(jnp.finfo(x.dtype).eps, dtype=x.dtype)


def safe_sqrt(x: jnp.ndarray) -> jnp.ndarray:
    """``sqrt(x)`` for ``x >= 0`` whose gradient is 0 (not inf/NaN) at 0."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def safe_norm(x: jnp.ndarray, axis: int = -1) -> jnp.ndarray:
    """Euclidean norm along ``axis`` with a finite (zero) gradient at 0."""
    return safe_sqrt(jnp.sum(x * x, axis=axis))


def as_float(x) -> jnp.ndarray:
    """Convert to a JAX array, promoting integers to the default float."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x
