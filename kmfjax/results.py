"""Results as pandas tables: one row per episode, and optional per-step traces."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from .controller import PHASES, REASONS

__all__ = ["episodes_frame", "steps_frame"]


def episodes_frame(results: Mapping[str, np.ndarray], meta: Mapping | None = None, first_index: int = 0) -> pd.DataFrame:
    """One row per episode from ``run_episodes`` output.

    Columns: ``episode``, ``success``, ``steps``, ``explore_steps``,
    ``discovery_steps``, ``failure_reason`` (``none``/``budget``/``numerical``),
    ``final_dist_<i>`` per control point, ``final_dist_max``, ``wall_s``, plus
    one constant column per ``meta`` item (experiment, robot, seed, ...).
    """
    B = len(results["success"])
    df = pd.DataFrame(
        {
            "episode": np.arange(first_index, first_index + B),
            "success": np.asarray(results["success"], bool),
            "steps": np.asarray(results["steps"], int),
            "explore_steps": np.asarray(results["explore_steps"], int),
            "discovery_steps": np.asarray(results["discovery_steps"], int),
            "failure_reason": pd.Categorical([REASONS[int(r)] for r in results["reason"]], categories=list(REASONS)),
        }
    )
    fd = np.asarray(results["final_dist"])
    for i in range(fd.shape[1]):
        df[f"final_dist_{i}"] = fd[:, i]
    df["final_dist_max"] = fd.max(axis=1)
    if "wall_s" in results:
        df["wall_s"] = np.asarray(results["wall_s"])
    for k, v in (meta or {}).items():
        df[k] = v
    return df


def steps_frame(results: Mapping[str, np.ndarray], first_index: int = 0, point_names=None) -> pd.DataFrame:
    """Long table of traces: one row per (episode, step, point).

    Columns: ``episode``, ``step``, ``point``, ``distance``, ``phase`` and the
    joint positions ``q0..q{m-1}`` at the end of the step (for plots).
    """
    tr = results["trace"]
    dist = np.asarray(tr["dist"])  # (B, T, n)
    B, T, n = dist.shape
    q = np.asarray(tr["q"])  # (B, T, m)
    phase = np.asarray(tr["phase"])  # (B, T)
    names = list(point_names) if point_names is not None else list(range(n))
    ep = np.repeat(np.arange(first_index, first_index + B), T * n)
    stp = np.tile(np.repeat(np.arange(T), n), B)
    pt = np.tile(np.asarray(names, dtype=object), B * T)
    df = pd.DataFrame(
        {
            "episode": ep,
            "step": stp,
            "point": pt,
            "distance": dist.reshape(-1),
            "phase": pd.Categorical.from_codes(np.repeat(phase.reshape(-1), n), categories=list(PHASES)),
        }
    )
    qrep = np.repeat(q.reshape(B * T, -1), n, axis=0)
    for j in range(q.shape[-1]):
        df[f"q{j}"] = qrep[:, j]
    return df
