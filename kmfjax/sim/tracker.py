"""The simulated tracker: what a motion-capture system reports of the control points' true poses.

Two effects, each drawn from the episode's own key (so an episode's frames do
not depend on the batch it runs in), with their parameters as data (a sweep
over them compiles once):

- **Gaussian noise** (``noise = [position std (m), rotation std (rad)]``): per
  point, independent normal noise on each position axis, and a random
  rotation whose rotation vector has independent normal components,
  applied on the left (in the world frame). With zero noise the true poses
  are returned bit for bit.
- **Marker dropouts** (``dropout = [rate, burst]``): a control point's pose
  is missing (a NaN row) for a run of frames. At every frame where a point
  is visible, and was visible on the frame before, a dropout starts with
  probability ``p``; its length is uniform in ``1 .. burst`` frames, the
  starting frame included, and at least one visible frame follows (so no run
  of missing frames is longer than ``burst``). ``p`` is chosen so that the
  long-run fraction of missing frames per point is ``rate``: a cycle is a
  dropout (mean length ``L = (1 + burst) / 2``), one visible frame and a
  geometric wait of mean ``(1 - p) / p``, so ``p = rate / (L (1 - rate))``,
  which needs ``rate <= L / (1 + L)``. Points drop out independently.
  ``rate = 0`` never drops a frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.dq import dq_from_pose, dq_translation, qexp, qmul

__all__ = ["noisy", "dropout_start_probability", "max_dropout_rate", "dropouts", "check_tracker"]


def noisy(obs: jax.Array, key: jax.Array, noise: jax.Array) -> jax.Array:
    """Tracker noise on DQ observations ``(n, 8)``: ``noise = [position std (m), rotation std (rad)]``.

    With zero noise the observation is returned bit for bit.
    """
    kp, kr = jax.random.split(key)
    n = obs.shape[0]
    t = dq_translation(obs) + noise[0] * jax.random.normal(kp, (n, 3), obs.dtype)
    rv = noise[1] * jax.random.normal(kr, (n, 3), obs.dtype)
    dr = qexp(jnp.concatenate([jnp.zeros((n, 1), obs.dtype), 0.5 * rv], axis=-1))
    return jnp.where(jnp.any(noise > 0), dq_from_pose(t, qmul(dr, obs[:, :4])), obs)


def max_dropout_rate(burst) -> float:
    """The largest missing fraction with runs of at most ``burst`` frames: ``L / (1 + L)``."""
    mean_len = 0.5 * (1.0 + burst)
    return mean_len / (1.0 + mean_len)


def dropout_start_probability(rate, burst):
    """Per-frame probability that a point visible on this frame and the one before starts a dropout,
    for a long-run missing fraction ``rate``."""
    mean_len = 0.5 * (1.0 + burst)
    return rate / (mean_len * (1.0 - rate))


def dropouts(left: jax.Array, key: jax.Array, dropout: jax.Array):
    """One frame of the dropout process: ``(lost (n,) bool, left (n,) int32)``.

    ``left (n,)`` per point, before this frame: ``k > 0`` frames of the current dropout still to
    come, ``0`` visible (a dropout may start), ``-1`` visible just after a dropout (none may start);
    ``dropout = [rate, burst]``.
    """
    rate, burst = dropout[0], dropout[1]
    ks, kl = jax.random.split(key)
    n = left.shape[0]
    start = (left == 0) & (jax.random.uniform(ks, (n,), dropout.dtype) < dropout_start_probability(rate, burst))
    length = jax.random.randint(kl, (n,), 1, jnp.maximum(burst, 1).astype(jnp.int32) + 1)
    left = jnp.where(start, length, left)
    lost = left > 0
    return lost, jnp.where(left > 1, left - 1, jnp.where(left == 1, -1, 0)).astype(jnp.int32)


def check_tracker(noise_pos: float, noise_rot: float, dropout_rate: float, dropout_burst: int, prefix: str = "engine") -> None:
    """Raise ``ValueError`` naming the key unless the tracker settings are valid."""
    for k, v in (("noise_pos", noise_pos), ("noise_rot", noise_rot)):
        if not v >= 0:
            raise ValueError(f"{prefix}.{k} must be >= 0, got {v}")
    if int(dropout_burst) < 1:
        raise ValueError(f"{prefix}.dropout_burst (the longest dropout, in frames) must be >= 1, got {dropout_burst}")
    top = max_dropout_rate(int(dropout_burst))
    if not 0 <= dropout_rate <= top:
        raise ValueError(f"{prefix}.dropout_rate (the fraction of frames a point is missing) must be in [0, {top:.3g}] "
                         f"with {prefix}.dropout_burst={dropout_burst} (a visible frame follows every dropout), "
                         f"got {dropout_rate}")
