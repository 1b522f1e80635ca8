"""Tracking episodes in the engine: the error of every step, and the checks of a batch's paths.

A task with a ``path`` (``kmfjax.sim.targets.Task``; ``kmfjax.sim.trajectories`` makes them) is a
tracking episode (``kmfjax.engine.rollout.run_episodes``):

- it runs ``budget + 1`` frames for every controller (``budget`` commands, then the last one's
  result), whatever the controller's extra steps: the same window of time for all;
- the controller is given, at frame ``i``, the path's pose of frame ``i + lookahead``
  (``EngineConfig.lookahead``, default 1: the command sent at frame ``i`` is seen at frame ``i + 1``,
  so that is where it should aim) and is judged at frame ``i`` on the path's pose of frame ``i``;
  past the path's end its last pose holds;
- the episode never ends on success (``kmfjax.control.bookkeeping.Status.tracking``); ``success``
  says the robot is within ``sigma`` of the path's pose at the end;
- every frame's error on the true poses (no tracker noise) is kept, ``tracking_errors``: the
  result ``track`` holds ``pos (B, T, n)`` (m), ``rot (B, T, n)`` (rad) and ``dist (B, T, n)``
  (``dq_dist``), from which ``kmfjax.analysis.tracking`` computes the metrics.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from kmfjax.dq import dq_translation, qcanonical, qconj, qmul

__all__ = ["tracking_errors", "check_paths"]


def tracking_errors(poses: jax.Array, want: jax.Array, dist: jax.Array) -> dict:
    """``{"pos", "rot", "dist"}``, each ``(n,)``: the position error (m, Euclidean), the rotation error
    (rad, the angle of ``r_want* r``, in ``[0, pi]``) of ``poses (n, 8)`` against ``want (n, 8)``, and
    ``dist (n,)`` (their ``dq_dist``, computed by the caller)."""
    pos = jnp.linalg.norm(dq_translation(poses) - dq_translation(want), axis=-1)
    rel = qcanonical(qmul(qconj(want[..., :4]), poses[..., :4]))
    rot = 2.0 * jnp.arctan2(jnp.linalg.norm(rel[..., 1:], axis=-1), rel[..., 0])
    return {"pos": pos, "rot": rot, "dist": dist}


def check_paths(path, B: int, n: int, frames: int) -> None:
    """Raise ``ValueError`` unless ``path`` is ``(B, T, n, 8)`` with ``T >= frames`` (``budget + 1``) and
    finite (a path is data: a NaN in it would read as a lost control point)."""
    shape = np.shape(path)
    if len(shape) != 4 or shape[0] != B or shape[2:] != (n, 8):
        raise ValueError(f"tasks.path must be (B={B}, T, n={n}, 8) for this plant, got {shape}")
    if shape[1] < frames:
        raise ValueError(f"tasks.path has {shape[1]} steps; a tracking episode of budget {frames - 1} needs "
                         f"{frames} (budget + 1)")
    if not np.all(np.isfinite(np.asarray(path))):
        raise ValueError("tasks.path has a non-finite entry")
