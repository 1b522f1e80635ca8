"""Results of a deterministic program kept on disk, so that a warm start need not even load the program.

The target draw (``kmfjax.sim.targets.random_tasks``, the tracking paths of ``kmfjax.sim.path_tasks``) is a
pure function of its inputs (the plant, the key, the task indices and ranges): a second start with the same
inputs would load its program from ``kmfjax.engine.program_store`` (about 1 s on the 2-core CPU: a CPU
executable is linked in at load) only to compute the same arrays again. ``call`` keeps those arrays instead.

An entry is keyed by the program's key in the program store (``program_store.entry_meta``: the program's
name and static key, the argument tree, shapes and dtypes, the platform and device, the versions, the XLA
flags and the package's source) and by the SHA-256 of every argument's bytes. Its results are the ones the
program computed under that key on this machine, so a hit returns them bit for bit. Results are kept only
while the program store is on (``engine.programs``, under ``<engine.compilation_cache>/programs/results``),
and only for a call whose results total at most ``MAX_BYTES``. Entries not used for
``program_store.MAX_AGE_DAYS`` are removed when another is written, and at most ``MAX_ENTRIES`` are kept
(the least recently used go first). Entries are read with ``pickle``, as the programs are: the same trust
note applies. ``stats`` counts hits and misses.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pickle

import jax
import numpy as np

from kmfjax.engine import program_store

__all__ = ["call", "stats", "MAX_BYTES", "MAX_ENTRIES"]

log = logging.getLogger("kmfjax")

#: Bumped when the layout of an entry changes.
FORMAT = 1
MAX_BYTES = 64 << 20
MAX_ENTRIES = 4096
#: ``hit``: results read from disk; ``miss``: computed (and stored when small enough).
stats = {"hit": 0, "miss": 0}
_pruned: set = set()


def _is_key(x) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _host(x) -> np.ndarray:
    """An argument or result leaf as a NumPy array (a typed PRNG key as its key data)."""
    if _is_key(x):
        x = jax.random.key_data(x)
    return np.asarray(x)


def _digest(meta: dict, leaves) -> str:
    h = hashlib.sha256(program_store._digest(meta).encode() + f"results{FORMAT}".encode())
    for x in leaves:
        a = np.ascontiguousarray(_host(x))
        h.update(f"{a.dtype}{a.shape}".encode() + a.tobytes())
    return h.hexdigest()[:40]


def _prune(folder, keep) -> None:
    """Once per process and folder: entries past ``MAX_ENTRIES`` or ``MAX_AGE_DAYS`` are removed."""
    if folder in _pruned:
        return
    _pruned.add(folder)
    for p in program_store.stale(folder.glob("*.results"), keep, MAX_ENTRIES):
        p.unlink(missing_ok=True)


def _restore(x):
    """A kept leaf as a device array (a typed PRNG key from its data and implementation's name)."""
    if isinstance(x, tuple):
        data, impl = x
        return jax.random.wrap_key_data(jax.device_put(data), impl=impl)
    return jax.device_put(x)


def _read(path, meta):
    try:
        with open(path, "rb") as f:
            stored_meta, leaves, tree = pickle.load(f)
    except Exception:  # none yet, or a truncated or foreign file: computed again, and written over
        return None
    if stored_meta != meta:
        return None
    try:
        os.utime(path)
    except OSError:
        pass
    return jax.tree_util.tree_unflatten(tree, [_restore(x) for x in leaves])


def _write(path, meta, out) -> None:
    leaves, tree = jax.tree_util.tree_flatten(out)
    if any(getattr(jax.typeof(x), "weak_type", False) for x in leaves):
        return  # a weakly typed result would come back strongly typed: not kept
    host = [(_host(x), str(jax.random.key_impl(x))) if _is_key(x) else _host(x) for x in leaves]
    if sum((a[0] if isinstance(a, tuple) else a).nbytes for a in host) > MAX_BYTES:
        return
    try:
        blob = pickle.dumps((meta, host, tree))
    except Exception:  # results that cannot be pickled are simply not kept
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        program_store.write_atomic(path, blob)
        _prune(path.parent, path)
    except OSError as e:  # a full or read-only disk: the run goes on, the results are not kept
        log.info("results of %s not kept (%s)", meta["program"], e)


def call(name: str, static, jitted, args):
    """``program_store.call(name, static, jitted, args)``, or the results it gave before for the same program
    and the same argument values. ``jitted`` must be deterministic (no host callbacks, no state). Without a
    program store (``program_store.folder()`` is ``None``) it is ``jitted(*args)``."""
    if program_store.folder() is None:
        return jitted(*args)
    try:
        meta = program_store.entry_meta(name, static, args)
    except program_store.Unkeyable:
        return program_store.call(name, static, jitted, args)
    path = program_store.folder() / "results" / f"{_digest(meta, jax.tree_util.tree_leaves(args))}.results"
    out = _read(path, meta)
    if out is not None:
        stats["hit"] += 1
        return out
    stats["miss"] += 1
    out = program_store.call(name, static, jitted, args)
    _write(path, meta, out)
    return out
