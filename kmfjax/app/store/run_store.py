"""A run directory written chunk by chunk, so that a killed run loses nothing and resumes.

Layout of ``out_dir`` while a run is in progress:

- ``manifest.json``: the run's fingerprint (a hash of the resolved config,
  less the keys that cannot change a result: ``progress``,
  ``engine.devices``, ``engine.compilation_cache`` and ``engine.programs``), the chunk plan (cell, first and last episode of every
  chunk) and one record per finished chunk (``wall_s``, the ``attempt`` that
  computed it, and the SHA-256 of each of its files). Rewritten atomically after every chunk;
- ``chunks/c<cell>_e<first>.parquet`` (episodes) and, with tracing,
  ``chunks/c<cell>_e<first>.steps.parquet``: one chunk's rows, each written to
  a temporary name and renamed.

A chunk is finished once its record is in the manifest (its files are renamed
into place before the record is written, so a record never points at a
missing or partial file). Running the same config into the same directory
again computes only the chunks without a record, and those whose file is missing, truncated or
altered (its checksum differs from the record's; a warning names it); a different config is
refused with the keys that differ. At the end the chunks are combined into
``episodes.parquet`` and ``steps.parquet`` (streamed, one chunk in memory at a
time), ``summary.json`` is written, the manifest is marked ``complete`` and
``chunks/`` is removed.

While a process writes a run it holds ``run.lock`` (``run_lock``: its host and pid), so a second
process started on the same directory is refused instead of writing the same chunks; a lock
left by a process that has gone (same host, pid no longer alive) is taken over.

A run is **complete** (``is_complete``) when ``summary.json`` and ``episodes.parquet`` are both
there: they are written last, each atomically. The experiment, ``kmfjax.ensure_run`` and
``kmfjax-jobs`` all ask ``is_complete``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import logging
import os
import shutil
import socket
from pathlib import Path

import pandas as pd

from kmfjax.app.store import strict_json

__all__ = ["Chunk", "RunStore", "atomic_write", "file_sha256", "fingerprint_config", "free_folder", "is_complete",
           "run_lock", "RunLocked", "IGNORED_KEYS", "NULL_UNLESS_SET", "DEFAULT_UNLESS_SET", "SUMMARY", "EPISODES", "LOCK"]

FORMAT = 1
log = logging.getLogger("kmfjax")
# Keys that cannot change any episode's result (device count: tests/test_sharding.py).
IGNORED_KEYS = ("progress", "engine.devices", "engine.compilation_cache", "engine.programs")
# Keys added after runs were stored, whose null default is how every earlier run behaved: left out of the
# fingerprint while null, so that a run folder from before the key still resumes (``plant.module``: a plant
# mode of one's own; ``task.label``: a path's name in the results, where it is not its shape).
NULL_UNLESS_SET = ("plant.module", "task.label")
# Keys added later whose default is not null (``engine.latency``: 0, no latency): left out while at it.
DEFAULT_UNLESS_SET = {"engine.latency": 0, "engine.latency_slots": 0, "engine.wait": 0, "controller.latency": 0}


SUMMARY, EPISODES, LOCK, MANIFEST = "summary.json", "episodes.parquet", "run.lock", "manifest.json"


class RunLocked(RuntimeError):
    """Another process holds the run directory's ``run.lock``."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


@contextlib.contextmanager
def run_lock(run_dir):
    """Hold ``run_dir/run.lock`` for the body (re-entrant within one process).

    Raises ``RunLocked`` naming the holder when another live process on this host holds it, or
    when a process on another host does (its liveness cannot be checked: delete the file if no
    run is going on there). A lock of a process that has gone is taken over.
    """
    path = Path(run_dir) / LOCK
    me = {"host": socket.gethostname(), "pid": os.getpid()}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                holder = json.loads(path.read_text())
            except (OSError, ValueError):
                holder = {}
            if holder == me:  # this process already holds it
                yield
                return
            if holder.get("host") == me["host"] and isinstance(holder.get("pid"), int) and not _alive(holder["pid"]):
                path.unlink(missing_ok=True)  # left by a process that is gone
                continue
            raise RunLocked(f"{run_dir} is being written by process {holder.get('pid')} on "
                            f"{holder.get('host')!r} ({path}); wait for it, or delete {LOCK} if no run is going on")
        with os.fdopen(fd, "w") as f:
            f.write(strict_json.dumps(me))
        try:
            yield
        finally:
            path.unlink(missing_ok=True)
        return
    raise RunLocked(f"{path}: could not take the lock")


def is_complete(run_dir) -> bool:
    """Whether ``run_dir`` holds a finished run (``summary.json`` and ``episodes.parquet``)."""
    run_dir = Path(run_dir)
    return (run_dir / SUMMARY).is_file() and (run_dir / EPISODES).is_file()


def free_folder(path, tag: str = "") -> tuple[Path, Path | None]:
    """``(run_dir, None)``: a folder beside ``path`` that does not exist, to start another run in: ``<path>_<tag>``,
    then ``<path>_<tag>_2``, ``_3``, ... (without ``tag``: ``<path>_2``, ``<path>_3``, ...). For a sweep's job (its
    folder holds ``multirun.yaml``) ``(<sweep dir>/<job>, sweep dir)``, in such a folder beside the sweep: not among
    the sweep's jobs."""
    path = Path(path) if Path(path).name else Path(path).resolve()  # "." has no name to add to
    if (path.parent / "multirun.yaml").is_file():
        sweep, _ = free_folder(path.parent, tag)
        return sweep / path.name, sweep
    stem = f"{path.name}_{tag}" if tag else path.name
    names = itertools.chain([stem] if tag else [], (f"{stem}_{i}" for i in itertools.count(2)))
    return next(p for p in map(path.with_name, names) if not p.exists()), None


def atomic_write(path: Path, write) -> None:
    """``write(tmp)`` to a temporary name beside ``path``, then rename it to ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


def file_sha256(path) -> str:
    """The SHA-256 of a file's bytes (hex), read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def fingerprint_config(config: dict) -> tuple[str, dict]:
    """``(sha256, flat)`` of a resolved config ``dict``, without ``IGNORED_KEYS`` and without the
    ``NULL_UNLESS_SET`` keys that are null and the ``DEFAULT_UNLESS_SET`` keys at their default."""
    flat = {k: v for k, v in _flatten(config).items()
            if k not in IGNORED_KEYS and not (k in NULL_UNLESS_SET and v is None)
            and not (k in DEFAULT_UNLESS_SET and v == DEFAULT_UNLESS_SET[k])}
    text = json.dumps(flat, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest(), json.loads(text)


@dataclasses.dataclass(frozen=True)
class Chunk:
    """Episodes ``start .. stop - 1`` of cell ``cell``."""

    cell: int
    start: int
    stop: int

    @property
    def name(self) -> str:
        return f"c{self.cell:04d}_e{self.start:09d}"


class RunStore:
    """The manifest and chunk files of one run directory (see the module doc).

    ``RunStore(out_dir, config, n_cells, episodes, chunk_size)`` opens (or
    starts) the run; raises ``ValueError`` if ``out_dir`` holds another run.
    """

    def __init__(self, out_dir, config: dict, n_cells: int, episodes: int, chunk_size: int):
        self.dir = Path(out_dir)
        self.chunk_dir = self.dir / "chunks"
        self.path = self.dir / MANIFEST
        digest, flat = fingerprint_config(config)
        self.chunk_size = int(chunk_size)
        self.plan = [Chunk(c, s, min(s + self.chunk_size, episodes))
                     for c in range(n_cells) for s in range(0, episodes, self.chunk_size)]
        old = json.loads(self.path.read_text()) if self.path.is_file() else None
        if old is not None:
            if old.get("fingerprint") != digest:
                keys = sorted(k for k in set(flat) | set(old.get("config", {}))
                              if flat.get(k, "<absent>") != old.get("config", {}).get(k, "<absent>"))
                shown = ", ".join(f"{k}: {old.get('config', {}).get(k, '<absent>')!r} -> {flat.get(k, '<absent>')!r}"
                                  for k in keys[:8])
                raise ValueError(f"{self.dir} holds another run (its manifest.json differs in {shown}"
                                 f"{', ...' if len(keys) > 8 else ''}); use a new output directory to start this one")
            if int(old.get("chunk_size", -1)) != self.chunk_size:
                raise ValueError(f"{self.dir}: the run there was chunked by {old.get('chunk_size')}, not "
                                 f"{self.chunk_size} (engine.chunk_size); resume it with that chunk size")
            self.attempt = int(old.get("attempts", 0)) + 1
            self.records = dict(old.get("chunks", {}))
            self.complete = bool(old.get("complete", False))
            if not self.complete:
                self._check_chunks()
        else:
            self.attempt, self.records, self.complete = 1, {}, False
        self._header = {"format": FORMAT, "fingerprint": digest, "config": flat, "chunk_size": self.chunk_size,
                        "cells": int(n_cells), "episodes": int(episodes), "total_chunks": len(self.plan)}
        if not self.complete:
            self.chunk_dir.mkdir(parents=True, exist_ok=True)
            self._save()

    def _check_chunks(self) -> None:
        """Drop the record of every chunk whose files are missing or differ from their checksums (recomputed)."""
        for ch in self.plan:
            rec = self.records.get(ch.name)
            if rec is None:
                continue
            for table, digest in rec.get("sha256", {}).items():
                f = self._file(ch, table)
                if not f.is_file() or file_sha256(f) != digest:
                    what = "missing" if not f.is_file() else "truncated or altered (its checksum differs)"
                    log.warning("%s: chunk %s: %s is %s; computing the chunk again", self.dir, ch.name, f.name, what)
                    del self.records[ch.name]
                    break

    def forget(self) -> None:
        """A complete run whose combined tables are gone: forget its chunks, to run it again."""
        self.records, self.complete = {}, False
        self.chunk_dir.mkdir(parents=True, exist_ok=True)
        self._save()

    # -- state ---------------------------------------------------------------------------------
    def finished(self, chunk: Chunk) -> bool:
        """The chunk's record is in the manifest and its files are in place."""
        return chunk.name in self.records and self._file(chunk).is_file()

    def pending(self, cell: int) -> list[Chunk]:
        return [ch for ch in self.plan if ch.cell == cell and not self.finished(ch)]

    @property
    def done_episodes(self) -> int:
        return sum(ch.stop - ch.start for ch in self.plan if self.finished(ch))

    def cell_wall(self, cell: int) -> float:
        """Seconds spent on the cell's finished chunks (in whichever attempt computed them)."""
        return float(sum(self.records[ch.name]["wall_s"] for ch in self.plan if ch.cell == cell and self.finished(ch)))

    # -- writing -------------------------------------------------------------------------------
    def _file(self, chunk: Chunk, table: str = "episodes") -> Path:
        suffix = ".parquet" if table == "episodes" else ".steps.parquet"
        return self.chunk_dir / f"{chunk.name}{suffix}"

    def _save(self) -> None:
        body = {**self._header, "attempts": self.attempt, "complete": self.complete, "chunks": self.records}
        atomic_write(self.path, lambda f: f.write_text(strict_json.dumps(body, indent=1)))

    def write(self, chunk: Chunk, episodes: pd.DataFrame, steps: pd.DataFrame | None, wall_s: float) -> None:
        """Store one finished chunk: its files (steps first), then its record."""
        if len(episodes) != chunk.stop - chunk.start:
            raise ValueError(f"chunk {chunk.name}: {len(episodes)} rows for {chunk.stop - chunk.start} episodes")
        if steps is not None:
            atomic_write(self._file(chunk, "steps"), lambda f: steps.to_parquet(f, index=False))
        atomic_write(self._file(chunk), lambda f: episodes.to_parquet(f, index=False))
        sums = {"episodes": file_sha256(self._file(chunk))}
        if steps is not None:
            sums["steps"] = file_sha256(self._file(chunk, "steps"))
        self.records[chunk.name] = {"cell": chunk.cell, "start": chunk.start, "stop": chunk.stop,
                                    "wall_s": float(wall_s), "attempt": self.attempt, "sha256": sums}
        self._save()

    def episodes(self) -> pd.DataFrame:
        """All episode rows, in plan order."""
        missing = [ch.name for ch in self.plan if not self.finished(ch)]
        if missing:
            raise RuntimeError(f"{self.dir}: chunks not finished: {missing[:5]}")
        return pd.concat([pd.read_parquet(self._file(ch)) for ch in self.plan], ignore_index=True)

    def combine_steps(self, path: Path) -> bool:
        """Stream every chunk's steps into ``path`` (one chunk in memory at a time); ``False`` if none."""
        import pyarrow.parquet as pq

        files = [self._file(ch, "steps") for ch in self.plan]
        if not all(f.is_file() for f in files):
            return False

        def write(tmp):
            writer = None
            try:
                for f in files:
                    table = pq.read_table(f)
                    if writer is None:
                        writer = pq.ParquetWriter(tmp, table.schema)
                    writer.write_table(table.cast(writer.schema))
            finally:
                if writer is not None:
                    writer.close()

        atomic_write(path, write)
        return True

    def finish(self) -> None:
        """Mark the run complete and remove the chunk files (the combined tables hold everything)."""
        self.complete = True
        self._save()
        shutil.rmtree(self.chunk_dir, ignore_errors=True)
