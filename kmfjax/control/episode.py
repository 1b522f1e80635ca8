"""What every controller and the engine share about an episode: phases, failure reasons and the
validation of the settings every controller has (``sigma``, ``budget``, ``confirm``, ``step_size``).

``SharedSettings`` is the one definition of the shared trio (``sigma``, ``budget``, ``confirm``: their
types and defaults): every built-in controller's config takes its defaults from ``SHARED_DEFAULTS``,
``kmfjax.control.registry.SHARED`` its names and the run schema (``kmfjax.app.config.schema``) its top-level
keys. ``check_choices`` validates a config's ``Literal`` fields from its type hints (every config uses it;
it lives in ``kmfjax._choices``, below the layers, and is re-exported here).

The controllers (``kmfjax.control.kmf``, ``kmfjax.control.baselines``), the engine and the result tables
import these from here; ``kmfjax.control.kmf`` re-exports them for older code.
"""

from __future__ import annotations

import dataclasses

from kmfjax._choices import check_choices, literal_choices

__all__ = ["DISCOVERY", "EXPLORE", "EXPLOIT", "DONE", "HOLD", "PHASES", "REASON_NONE", "REASON_BUDGET",
           "REASON_NUMERICAL", "REASON_TRACKER", "REASON_UNSETTLED", "REASONS", "check_episode_settings", "check_shared_settings",
           "SharedSettings", "SHARED_DEFAULTS", "literal_choices", "check_choices"]

DISCOVERY, EXPLORE, EXPLOIT, DONE, HOLD = 0, 1, 2, 3, 4
# HOLD: a frame with a control point missing (reported in traces; never a state's phase).
PHASES = ("discovery", "exploration", "exploitation", "done", "hold")
# Failure reasons (0 = none), the last two set by the engine:
# "tracker": the controller stopped on "reached" by its (noisy) observations, but the true
# distance exceeded sigma at that frame; "unsettled": it was truly within sigma when the
# controller stopped, but not once the servos had settled (a dynamic plant still moving).
REASON_NONE, REASON_BUDGET, REASON_NUMERICAL, REASON_TRACKER, REASON_UNSETTLED = 0, 1, 2, 3, 4
REASONS = ("none", "budget", "numerical", "tracker", "unsettled")


def check_shared_settings(sigma, budget, confirm=None) -> None:
    """Raise ``ValueError`` naming the key unless ``sigma > 0``, ``budget >= 1`` and (where given) ``confirm >= 1``
    (the success criterion, step budget and confirmation frames every controller shares; top-level keys of a
    run). The rule for ``confirm`` is ``kmfjax.control.termination.check_confirm``'s."""
    if not sigma > 0:
        raise ValueError(f"sigma: (success threshold) must be > 0, got {sigma}")
    if int(budget) < 1:
        raise ValueError(f"budget: (step budget) must be >= 1, got {budget}")
    if confirm is not None:
        from kmfjax.control.termination import check_confirm  # JAX's module: imported only when asked

        check_confirm(confirm)


def check_episode_settings(cfg) -> None:
    """Raise ``ValueError`` naming the key unless the shared trio is valid (``check_shared_settings``: ``sigma``,
    ``budget``, ``confirm``) and ``cfg.step_size > 0`` (the settings every built-in controller shares)."""
    check_shared_settings(cfg.sigma, cfg.budget, cfg.confirm)
    if not cfg.step_size > 0:
        raise ValueError(f"controller.step_size must be > 0, got {cfg.step_size}")


@dataclasses.dataclass(frozen=True)
class SharedSettings:
    """The settings every controller shares, top-level keys of a run: ``sigma`` the success threshold
    (``dq_dist``; the paper's 0.03), ``budget`` the step budget (the paper's 150) and ``confirm`` the held
    frames whose mean pose must be within ``sigma`` for success (``kmfjax.control.termination``)."""

    sigma: float = 0.03
    budget: int = 150
    confirm: int = 3

    def __post_init__(self):
        check_shared_settings(self.sigma, self.budget, self.confirm)


#: The shared trio's defaults: the built-in controllers' configs take theirs from here.
SHARED_DEFAULTS = SharedSettings()
