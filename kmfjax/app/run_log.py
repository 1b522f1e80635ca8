"""The run directory's log file, written only once the run is known to be this command's.

Hydra's job logging opens ``<run dir>/kmfjax.log`` before the task starts. A command refused at the
start (the directory holds another run, or a finished one) must leave that directory byte for byte
as it was, so the file handler of ``conf/hydra/job_logging/kmfjax.yaml`` is a ``RunFileHandler``: it
holds the records back, opens the file only on ``release()`` (each handler's ``start``) (``kmfjax.app.cli.app`` calls it when the run
starts) and writes what it held then. Records of a refused command reach the console only.
"""

from __future__ import annotations

import logging

__all__ = ["RunFileHandler", "release"]


class RunFileHandler(logging.FileHandler):
    """A ``logging.FileHandler`` (append mode) that opens its file on ``start()``, not before (``Handler.release``
    is the handler's lock: not this)."""

    def __init__(self, filename, mode: str = "a", encoding=None, delay: bool = True, errors=None):
        super().__init__(filename, mode=mode, encoding=encoding, delay=True, errors=errors)
        self.held: list[logging.LogRecord] | None = []

    def emit(self, record: logging.LogRecord) -> None:
        if self.held is not None:
            self.held.append(record)
            return
        super().emit(record)

    def start(self) -> None:
        """Open the file and write the records held so far; from now on records go straight to it."""
        held, self.held = self.held or [], None
        for record in held:
            super().emit(record)


def release() -> None:
    """Release every ``RunFileHandler`` of the root logger (where Hydra's job logging puts them)."""
    for handler in logging.getLogger().handlers:
        if isinstance(handler, RunFileHandler):
            handler.start()
