"""The run directory's log file, written only once the run is known to be this command's.

Hydra's job logging opens ``<run dir>/kmfjax.log`` before the task starts. A command refused at the
start (the directory holds another run, or a finished one) must leave that directory byte for byte
as it was, so the file handler of ``conf/hydra/job_logging/kmfjax.yaml`` is a ``RunFileHandler``: it
holds the records back, opens the file only on ``release()`` (each handler's ``start``) (``kmfjax.app.cli.app`` calls it when the run
starts) and writes what it held then. Records of a refused command reach the console only.

A single run refused before it started (by the plan: a wrong value, an unknown key) leaves nothing behind: not
even the folders Hydra made for it (``RunDirWatch`` notes them, ``remove_made_dirs`` removes them). A run
started from Python (``kmfjax.run_experiment``) logs as the command line does (``for_python``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import OmegaConf

__all__ = ["RunFileHandler", "release", "for_python", "RunDirWatch", "remove_made_dirs", "FORMAT", "LOG_FILE"]

#: The records' format, as ``conf/hydra/job_logging/kmfjax.yaml`` gives it to the command line.
FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"
#: The run directory's log file (``${hydra.job.name}.log`` of the command line).
LOG_FILE = "kmfjax.log"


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


def _cli_logging() -> bool:
    """Whether this is a Hydra job (the command line's ``kmfjax.app.cli.app``, or an ``@hydra.main`` of one's own),
    whose job logging is on. Not after one: Hydra's handlers stay on the root logger when an in-process run ends."""
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.initialized()


@contextlib.contextmanager
def for_python(out_dir):
    """The command line's logging for a run started from Python (``kmfjax.run_experiment``), for its duration.

    Yields ``start``: call it when the run starts (``kmfjax.app.experiment.run`` does), and ``out_dir/kmfjax.log``
    is opened (appended to) with the records so far; a run refused before it does not touch the directory.
    Until the run ends, the ``kmfjax`` logger logs at INFO where its level is not set, and, where no logging
    handler is configured at all (none on ``kmfjax`` or the root logger), its records go to stderr, as the
    command line shows them (and only there: not to a root handler that a library adds meanwhile). Under the
    command line (Hydra's job logging, which writes the same file) this does nothing: no record is logged twice.
    """
    if _cli_logging():
        yield lambda: None
        return
    log = logging.getLogger("kmfjax")
    file = RunFileHandler(Path(out_dir) / LOG_FILE)
    handlers = [file]
    propagate = log.propagate
    if not log.hasHandlers():
        handlers.append(logging.StreamHandler(sys.stderr))
        log.propagate = False  # a root handler added during the run (a library's logging.basicConfig) prints no copy
    level = log.level
    if level == logging.NOTSET:
        log.setLevel(logging.INFO)
    for h in handlers:
        h.setFormatter(logging.Formatter(FORMAT))
        log.addHandler(h)
    try:
        yield file.start
    finally:
        for h in handlers:
            log.removeHandler(h)
            h.close()
        log.setLevel(level)
        log.propagate = propagate


#: The topmost folder of a single run's directory that did not exist before Hydra made it (``RunDirWatch``).
_made_from: Path | None = None


class RunDirWatch(Callback):
    """A Hydra callback (``hydra.callbacks``, added by ``kmfjax.app.cli.main`` to a single run): notes, before Hydra
    makes the run directory, which folders of its path are missing, so that a run refused before it started
    removes the ones this command made (``remove_made_dirs``) and leaves nothing behind."""

    def on_run_start(self, config, **kwargs) -> None:
        global _made_from
        path, _made_from = Path(os.path.abspath(str(OmegaConf.select(config, "hydra.run.dir")))), None
        while not path.exists() and path != path.parent:
            _made_from, path = path, path.parent


def remove_made_dirs(out: Path) -> None:
    """Remove ``out`` and the folders above it that this command made (``RunDirWatch``), where they are empty."""
    top = _made_from
    out = Path(os.path.abspath(out))
    if top is None or not out.is_relative_to(top):
        return
    for d in [out, *out.parents]:
        try:
            d.rmdir()  # only an empty folder
        except OSError:
            return
        if d == top:
            return
