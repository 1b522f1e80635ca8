"""``ConfigError``: a configuration value that is wrong for kmfjax, and the check of a config's choices."""

from __future__ import annotations

from kmfjax._choices import check_choices

__all__ = ["ConfigError", "check_config_choices"]


class ConfigError(ValueError):
    """A configuration value that is wrong for kmfjax; the message starts with the key."""


def check_config_choices(config, prefix: str) -> None:
    """``check_choices`` (``kmfjax.control.episode``), its ``ValueError`` a ``ConfigError``."""
    try:
        check_choices(config, prefix)
    except ValueError as e:
        raise ConfigError(str(e)) from None
