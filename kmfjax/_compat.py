"""The private APIs of JAX and Hydra that kmfjax uses, in one place (tests/test_compat.py).

- ``jax_backends_started()``: whether JAX has started its backends (a process that must set
  ``XLA_FLAGS`` or ``CUDA_VISIBLE_DEVICES`` has to know it is still in time);
  ``jax._src.xla_bridge.backends_are_initialized``. ``False`` where that API has moved.
- ``split_sweep_arguments(overrides)``: the jobs of a basic-sweeper sweep, as Hydra builds them;
  ``hydra._internal.core_plugins.basic_sweeper.BasicSweeper.split_arguments``.
- ``hydra_command_overrides(argv)``: the overrides of a ``kmfjax`` command line, as Hydra's own argument
  parser reads them (flags such as ``-m`` and ``--cfg job`` left out); ``hydra._internal.utils.get_args_parser``.
"""

from __future__ import annotations

__all__ = ["jax_backends_started", "split_sweep_arguments", "hydra_command_overrides", "filter_config_groups"]


def jax_backends_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except Exception:  # pragma: no cover - the private API moved
        return False


def split_sweep_arguments(overrides) -> list[list[str]]:
    """Parsed Hydra overrides (``OverridesParser.parse_overrides``) -> the override list of each job."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    batches = BasicSweeper.split_arguments(overrides, None)
    return [list(job) for batch in batches for job in batch]


def hydra_command_overrides(argv) -> list[str]:
    """The overrides (``key=value`` arguments) of a command line for a ``hydra.main`` application."""
    from hydra._internal.utils import get_args_parser

    return list(get_args_parser().parse_known_args(list(argv))[0].overrides)


def filter_config_groups(transform) -> None:
    """Pass the help's list of config groups (Hydra's private ``Hydra.format_config_groups``, the
    ``$APP_CONFIG_GROUPS`` of ``conf/hydra/help``) through ``transform(text) -> text``. Idempotent."""
    from hydra._internal.hydra import Hydra

    original = Hydra.format_config_groups
    if getattr(original, "_kmfjax", False):
        return

    def format_config_groups(self, predicate, compact=True):
        return transform(original(self, predicate, compact))

    format_config_groups._kmfjax = True
    Hydra.format_config_groups = format_config_groups
