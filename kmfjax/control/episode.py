"""What every controller and the engine share about an episode: phases, failure reasons and the
validation of the settings every controller has (``sigma``, ``budget``, ``step_size``).

The controllers (``kmfjax.control.kmf``, ``kmfjax.control.baselines``), the engine and the result tables
import these from here; ``kmfjax.control.kmf`` re-exports them for older code.
"""

from __future__ import annotations

__all__ = ["DISCOVERY", "EXPLORE", "EXPLOIT", "DONE", "HOLD", "PHASES", "REASON_NONE", "REASON_BUDGET",
           "REASON_NUMERICAL", "REASON_TRACKER", "REASON_UNSETTLED", "REASONS", "check_episode_settings", "check_shared_settings"]

DISCOVERY, EXPLORE, EXPLOIT, DONE, HOLD = 0, 1, 2, 3, 4
# HOLD: a frame with a control point missing (reported in traces; never a state's phase).
PHASES = ("discovery", "exploration", "exploitation", "done", "hold")
# Failure reasons (0 = none), the last two set by the engine:
# "tracker": the controller stopped on "reached" by its (noisy) observations, but the true
# distance exceeded sigma at that frame; "unsettled": it was truly within sigma when the
# controller stopped, but not once the servos had settled (a dynamic plant still moving).
REASON_NONE, REASON_BUDGET, REASON_NUMERICAL, REASON_TRACKER, REASON_UNSETTLED = 0, 1, 2, 3, 4
REASONS = ("none", "budget", "numerical", "tracker", "unsettled")


def check_shared_settings(sigma, budget) -> None:
    """Raise ``ValueError`` naming the key unless ``sigma > 0`` and ``budget >= 1`` (the success criterion and
    step budget every controller shares; top-level keys of a run)."""
    if not sigma > 0:
        raise ValueError(f"sigma: (success threshold) must be > 0, got {sigma}")
    if int(budget) < 1:
        raise ValueError(f"budget: (step budget) must be >= 1, got {budget}")


def check_episode_settings(cfg) -> None:
    """Raise ``ValueError`` naming the key unless ``cfg.sigma > 0``, ``cfg.budget >= 1`` and ``cfg.step_size > 0``
    (the settings every built-in controller shares)."""
    check_shared_settings(cfg.sigma, cfg.budget)
    if not cfg.step_size > 0:
        raise ValueError(f"controller.step_size must be > 0, got {cfg.step_size}")
