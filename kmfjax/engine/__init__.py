"""Layer 4, the batched episode engine: ``rollout`` (``run_episodes``: ``lax.scan`` over steps,
``vmap`` over episodes, chunks and devices), ``traced`` (a config's structure and numbers),
``program_store`` (programs kept across processes), ``result_store`` (a deterministic program's results
kept across processes), ``compile_time`` and ``jax_settings``.
Imports the layers below it (``dq``, ``control``, ``sim``).
"""

from kmfjax.engine.rollout import EngineConfig, run_episodes  # noqa: F401

__all__ = ["EngineConfig", "run_episodes"]
