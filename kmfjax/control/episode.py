"""What every controller and the engine share about an episode: phases, failure reasons and the
episode's own settings.

``EpisodeSettings`` holds the episode's settings (``sigma``, ``budget``, ``confirm``: what success is,
how many commands an episode may send, and how success is confirmed). They belong to the episode, not to
a controller: no controller's config has them. The engine (``kmfjax.engine.rollout.run_episodes``'s
``episode``) and the online loop take them, and give them to the controller they build
(``kmfjax.control.registry.build(config, episode)``); ``kmfjax.control.registry.SHARED`` holds their
names and the run schema (``kmfjax.app.config.schema``) makes them top-level keys of a run. ``check_choices`` validates a config's ``Literal`` fields from its type hints (every config uses it;
it lives in ``kmfjax._choices``, below the layers, and is re-exported here).

The controllers (``kmfjax.control.kmf``, ``kmfjax.control.baselines``), the engine and the result tables
import these from here; ``kmfjax.control.kmf`` re-exports them for older code.
"""

from __future__ import annotations

import dataclasses

from kmfjax._choices import check_choices, literal_choices

__all__ = ["DISCOVERY", "EXPLORE", "EXPLOIT", "DONE", "HOLD", "PHASES", "REASON_NONE", "REASON_BUDGET",
           "REASON_NUMERICAL", "REASON_TRACKER", "REASON_UNSETTLED", "REASONS", "check_step_size", "check_shared_settings",
           "EpisodeSettings", "literal_choices", "check_choices"]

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
    (``EpisodeSettings``: the success criterion, step budget and confirmation frames; top-level keys of a
    run). The rule for ``confirm`` is ``kmfjax.control.termination.check_confirm``'s."""
    if not sigma > 0:
        raise ValueError(f"sigma: (success threshold) must be > 0, got {sigma}")
    if int(budget) < 1:
        raise ValueError(f"budget: (step budget) must be >= 1, got {budget}")
    if confirm is not None:
        from kmfjax.control.termination import check_confirm  # JAX's module: imported only when asked

        check_confirm(confirm)


def check_step_size(cfg) -> None:
    """Raise ``ValueError`` naming the key unless ``cfg.step_size > 0`` (a setting every built-in controller has)."""
    if not cfg.step_size > 0:
        raise ValueError(f"controller.step_size must be > 0, got {cfg.step_size}")


@dataclasses.dataclass(frozen=True)
class EpisodeSettings:
    """The episode's settings (hashable), top-level keys of a run: ``sigma`` the success threshold
    (``dq_dist``; the paper's 0.03: success when every point is within it of its target), ``budget`` the
    step budget (the paper's 150: at most this many commands, probe discovery excluded) and ``confirm``
    the held frames whose mean pose must be within ``sigma`` for success with a noisy tracker or servos
    that settle (``kmfjax.control.termination``). ``sigma`` is a float, so a sweep over it compiles once
    (``kmfjax.engine.traced``); budgets of one bucket share a program (``kmfjax.engine.config``)."""

    sigma: float = 0.03
    budget: int = 150
    confirm: int = 3

    def __post_init__(self):
        check_shared_settings(self.sigma, self.budget, self.confirm)

