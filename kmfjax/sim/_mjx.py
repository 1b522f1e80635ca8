"""``mujoco.mjx``, imported without its notices about the optional Warp backend.

mujoco-mjx 3.17 prints ``Failed to import warp: ...`` and ``Failed to import mujoco_warp: ...``
on import wherever NVIDIA Warp (an optional MJX backend that kmfjax does not use) is not
installed: on every command, ``--help`` included. ``quiet_import`` drops exactly those two lines
and passes on anything else the import prints. kmfjax imports MJX only through ``mjx`` here.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import sys

__all__ = ["mjx", "quiet_import", "NOTICES"]

#: The start of each line that is dropped.
NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def quiet_import(name: str):
    """``importlib.import_module(name)``, with the ``NOTICES`` lines it prints to stdout dropped."""
    if name in sys.modules:
        return sys.modules[name]
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            return importlib.import_module(name)
    finally:
        kept = [line for line in buf.getvalue().splitlines(keepends=True) if not line.startswith(NOTICES)]
        if kept:
            sys.stdout.write("".join(kept))


mjx = quiet_import("mujoco.mjx")
