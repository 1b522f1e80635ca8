"""Where the configs are: the package's ``conf/`` (in a wheel ``kmfjax/conf``, in a checkout the
repository's ``conf/``) or ``$KMFJAX_CONF_DIR``. Used by the command line (Hydra's primary config) and
by the built-in robots (``conf/robot/*.yaml``); a private helper every layer may use.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["conf_dir", "conf_search_path"]


def conf_dir() -> Path:
    """The Hydra config folder: ``$KMFJAX_CONF_DIR`` where set; else ``kmfjax/conf`` of an installed package
    (a wheel or ``pip install .`` ships the repository's ``conf/`` there, ``pyproject.toml``); else the
    checkout's ``conf/`` (a source tree or an editable install)."""
    env = os.environ.get("KMFJAX_CONF_DIR")
    if env:
        return Path(env)
    packaged = _packaged_conf()
    return packaged if packaged is not None else Path(__file__).resolve().parents[1] / "conf"


def _packaged_conf() -> Path | None:
    path = Path(__file__).resolve().parent / "conf"
    return path if (path / "config.yaml").is_file() else None


def conf_search_path() -> str:
    """Where Hydra finds the primary config: ``pkg://kmfjax.conf`` in an installed package (Hydra's package
    search path), else ``conf_dir()``'s absolute path."""
    if os.environ.get("KMFJAX_CONF_DIR") is None and _packaged_conf() is not None:
        return "pkg://kmfjax.conf"
    return str(conf_dir())
