"""Compiled episode programs kept on disk, so that a warm start does not trace them.

XLA's persistent compilation cache (``engine.compilation_cache``) keeps compiled programs, but a
process must still trace and lower the episode program in Python to find its entry: on the 2-core
CPU that was most of a warm start. This store keeps the program itself, exported with
``jax.export`` (its StableHLO, serialised), and on the next start loads it and hands it to XLA,
which finds the compiled executable in its cache: no Python tracing at all.
(``jax.experimental.serialize_executable``, which would skip XLA's cache lookup as well, crashed
the process when a loaded CPU executable ran, with jaxlib 0.10.2.)

An entry is keyed by a SHA-256 of everything that can change the program (``entry_meta``):

- the program's name and its static key (the controller's structure, ``kmfjax.engine.traced``, and the
  engine's flags), the argument tree and every argument's shape and dtype;
- the platform, device kind and device count; the versions of jax, jaxlib, mujoco and mujoco-mjx;
  ``XLA_FLAGS``, x64 mode and the default matmul precision;
- a hash of the package's source (every ``.py`` file under ``kmfjax/``) and of the source file of a
  controller defined outside the package, so that a code change is a different key.

A different key is simply a miss: the program is traced and compiled as usual and stored under
its own key. A program that ``jax.export`` refuses (a custom call it does not guarantee, say) runs
as the plain jitted function, and a ``<key>.unexportable`` note keeps later starts from trying again. An entry that cannot be read or loaded (truncated, from a jaxlib that cannot load it)
is reported with a warning, removed and compiled again. Entries not used for ``MAX_AGE_DAYS`` are
removed when another is written, and at most ``MAX_ENTRIES`` are kept (the least recently used
go first). An entry is read with ``pickle``, which can run code: point the store only at a folder you
trust (it lives beside the compilation cache, under your home by default).

``use(folder)`` turns it on for this process and ``use(None)`` off; ``using(folder)`` for a ``with``
block. ``experiment.run`` uses ``<engine.compilation_cache>/programs`` during a run, unless
``engine.programs=false``; a ``run_episodes`` of your own uses the store only where you turn it on.
``stats`` counts hits, misses and rejects (``tests/test_program_store.py`` checks them).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import hashlib
import json
import logging
import os
import pickle
import sys
import tempfile
import time
import warnings
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import jax
import numpy as np

__all__ = ["use", "using", "folder", "call", "forget", "entry_meta", "source_hash", "tree_hash", "stats", "stale", "write_atomic",
           "MAX_AGE_DAYS", "MAX_ENTRIES"]

log = logging.getLogger("kmfjax")

#: Bumped when the layout of an entry changes.
FORMAT = 1
MAX_AGE_DAYS = 14
#: An entry is 0.1-0.4 MB (the episode programs of the built-in experiments); 256 of them hold a sweep over many
#: structures, or the test suite's programs, in well under 100 MB.
MAX_ENTRIES = 256

_folder: Path | None = None
_loaded: dict[str, object] = {}


def forget() -> None:
    """Drop the programs this process has loaded or exported (as a new process would start); the stored
    files stay."""
    _loaded.clear()

#: In ``_loaded``: a program ``jax.export`` refused, run as the caller's own function.
_UNEXPORTABLE = object()
#: ``hit``: loaded from disk; ``miss``: compiled (and stored); ``reject``: an entry that could not be used.
stats = {"hit": 0, "miss": 0, "reject": 0}


def use(path) -> Path | None:
    """Keep compiled programs in ``path`` (created if needed); ``None`` turns the store off.

    Returns the folder in use, or ``None`` if it cannot be created (a warning says why).
    """
    global _folder
    if path is None:
        _folder = None
        return None
    if not str(path).strip():
        raise ValueError("the program store needs a folder (None turns it off), got an empty path")
    p = Path(str(path)).expanduser()
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        log.warning("the program store %s cannot be used (%s); programs are traced and compiled as usual", p, e)
        _folder = None
        return None
    _folder = p
    return p


@contextlib.contextmanager
def using(path):
    """``use(path)`` inside a ``with`` block; the setting before it is restored after it."""
    before = _folder
    try:
        yield use(path)
    finally:
        globals()["_folder"] = before


def folder() -> Path | None:
    """The folder in use, or ``None`` when the store is off."""
    return _folder


def tree_hash(root: Path) -> str:
    """SHA-256 of every ``.py`` file under ``root`` (relative path and contents), sorted by path."""
    root = Path(root)
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0")
        data = path.read_bytes()
        h.update(len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def source_hash() -> str:
    """``tree_hash`` of the whole package (``kmfjax/``, every layer: a change to a controller must not load
    a program traced from the code before it; computed once per process)."""
    return tree_hash(Path(__file__).resolve().parents[1])


def _module_source(obj) -> str | None:
    """Hash of the source file of ``obj``'s module when it is not part of kmfjax (a user's controller)."""
    name = getattr(type(obj), "__module__", "") or ""
    if name.split(".")[0] == "kmfjax":
        return None
    file = getattr(sys.modules.get(name), "__file__", None)
    return hashlib.sha256(Path(file).read_bytes()).hexdigest() if file and Path(file).is_file() else f"unhashable:{name}"


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "absent"


class Unkeyable(TypeError):
    """Static data of the program that has no stable description (its repr is an address)."""


def _canonical(x) -> str:
    """A description of static data that is the same in every process (arrays by content)."""
    if isinstance(x, (np.ndarray, np.generic)):
        a = np.ascontiguousarray(x)
        return f"array[{a.dtype}{list(a.shape)}:{hashlib.sha256(a.tobytes()).hexdigest()[:24]}]"
    if isinstance(getattr(x, "array", None), np.ndarray):  # MJX's hashable wrapper of a static array
        return _canonical(x.array)
    if x is None or isinstance(x, (str, int, float, bool, complex, enum.Enum)):
        return repr(x)
    if isinstance(x, type):
        return f"{x.__module__}.{x.__qualname__}"
    if isinstance(x, (tuple, list)):
        return type(x).__name__ + "(" + ",".join(_canonical(v) for v in x) + ")"
    if isinstance(x, dict):
        return "{" + ",".join(f"{_canonical(k)}:{_canonical(v)}" for k, v in sorted(x.items(), key=lambda kv: repr(kv[0]))) + "}"
    if dataclasses.is_dataclass(x):
        fields = ",".join(f"{f.name}={_canonical(getattr(x, f.name))}" for f in dataclasses.fields(x))
        return f"{_canonical(type(x))}({fields})"
    r = repr(x)
    if " at 0x" in r:
        raise Unkeyable(f"static data of type {type(x).__qualname__} has no stable description")
    return f"{_canonical(type(x))}:{r}"


def _tree_key(td) -> str:
    """The argument tree with its static node data (``PyTreeDef``'s ``str`` shows addresses)."""
    nd = td.node_data()
    if nd is None:
        return "*"
    typ, aux = nd
    return f"{_canonical(typ)}[{_canonical(aux)}](" + ",".join(_tree_key(c) for c in td.children()) + ")"


def entry_meta(name: str, static, args) -> dict:
    """Everything the compiled program depends on (see the module doc), as a JSON-able dict.

    Raises ``Unkeyable`` when some static data has no stable description.
    """
    leaves, treedef = jax.tree_util.tree_flatten(args)
    devices = jax.local_devices()
    return {
        "format": FORMAT,
        "program": name,
        "static": _canonical(static),
        "static_source": _module_source(static),
        "treedef": hashlib.sha256(_tree_key(treedef).encode()).hexdigest(),
        "avals": [str(jax.typeof(x)) for x in leaves],
        "platform": devices[0].platform,
        "device_kind": getattr(devices[0], "device_kind", ""),
        "devices": len(devices),
        "versions": {d: _version(d) for d in ("jax", "jaxlib", "mujoco", "mujoco-mjx")},
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "x64": bool(jax.config.jax_enable_x64),
        "matmul_precision": str(jax.config.jax_default_matmul_precision),
        "source": source_hash(),
    }


def _digest(meta: dict) -> str:
    return hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()[:40]


def _remove(path: Path) -> None:
    """An entry's files (``.program`` and its ``.json``), as far as they can be removed."""
    for p in (path, path.with_suffix(".json")):
        try:
            p.unlink(missing_ok=True)
        except OSError:
            pass


def _reject(path: Path, why) -> None:
    stats["reject"] += 1
    warnings.warn(f"kmfjax: the stored program {path.name} cannot be used ({why}); compiling it again",
                  RuntimeWarning, stacklevel=4)
    _remove(path)


def _load(path: Path, meta: dict):
    try:
        with open(path, "rb") as f:
            stored_meta, payload, out_tree = pickle.load(f)
    except Exception as e:  # a truncated or foreign file
        _reject(path, f"unreadable: {type(e).__name__}")
        return None
    if stored_meta != meta:  # a hash collision or a hand-edited file: never run it
        _reject(path, "its recorded key differs")
        return None
    try:
        exported = jax.export.deserialize(bytearray(payload))
    except Exception as e:
        _reject(path, f"{type(e).__name__}: {e}")
        return None
    try:
        os.utime(path)
    except OSError:
        pass
    return _Program(jax.jit(exported.call), out_tree)


def stale(entries, keep: Path, max_entries: int) -> list[Path]:
    """Of ``entries`` (files), those to remove: beyond the ``max_entries`` most recently used, or not used for
    ``MAX_AGE_DAYS``; never ``keep`` (the one just written). Shared with ``kmfjax.engine.result_store``."""
    entries = sorted(entries, key=lambda p: p.stat().st_mtime, reverse=True)
    old = time.time() - MAX_AGE_DAYS * 86400
    return [p for i, p in enumerate(entries) if p != keep and (i >= max_entries or p.stat().st_mtime < old)]


def write_atomic(path: Path, data: bytes) -> None:
    """``data`` into ``path`` through a temporary file beside it and a rename, so that a concurrent job sees
    the old file or the new one, never part of one. An ``OSError`` (a full or read-only disk) leaves no
    temporary file behind and is raised."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        Path(tmp).unlink(missing_ok=True)
        raise


def _prune(keep: Path) -> None:
    for p in stale(_folder.glob("*.program"), keep, MAX_ENTRIES):
        _remove(p)
    old = time.time() - MAX_AGE_DAYS * 86400
    for note in _folder.glob("*.unexportable"):  # tried again after a while (a newer jax may export it)
        if note.stat().st_mtime < old:
            note.unlink(missing_ok=True)


def _store(path: Path, meta: dict, exported, out_tree) -> None:
    try:
        blob = pickle.dumps((meta, exported.serialize(), out_tree))
    except Exception as e:  # a program that cannot be serialised: run without the store
        log.info("program %s not stored (%s: %s)", meta["program"], type(e).__name__, e)
        return
    for target, data in ((path, blob), (path.with_suffix(".json"), json.dumps(meta, indent=1).encode())):
        write_atomic(target, data)
    _prune(path)


class _Program:
    """A program over flat arguments, ``fn(*leaves) -> leaves``, and the tree of its results."""

    def __init__(self, fn, out_tree):
        self.fn, self.out_tree = fn, out_tree

    def __call__(self, leaves):
        return jax.tree_util.tree_unflatten(self.out_tree, self.fn(*leaves))


def _export(jitted, args):
    """``jitted`` over the flat leaves of ``args``, exported (traced and lowered once)."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    out_tree = []

    def flat(*leaves):
        out, tree = jax.tree_util.tree_flatten(jitted(*jax.tree_util.tree_unflatten(treedef, leaves)))
        out_tree.append(tree)
        return out

    exported = jax.export.export(jax.jit(flat))(*leaves)
    return exported, out_tree[0]


def call(name: str, static, jitted, args):
    """``jitted(*args)``, through a program loaded from the store when there is one.

    ``jitted``: a ``jax.jit`` function whose program depends only on ``static`` and the arguments'
    tree, shapes and dtypes (and the package source). Without a store it is called as is.
    """
    if _folder is None:
        return jitted(*args)
    try:
        meta = entry_meta(name, static, args)
    except Unkeyable as e:
        log.info("program %s not stored: %s", name, e)
        return jitted(*args)
    digest = _digest(meta)
    program = _loaded.get(digest)
    if program is None:
        path = _folder / f"{digest}.program"
        if path.with_suffix(".unexportable").is_file():  # an earlier start could not export it
            program = _UNEXPORTABLE
        elif path.is_file():
            program = _load(path, meta)
            if program is not None:
                stats["hit"] += 1
        if program is None:
            stats["miss"] += 1
            try:
                exported, out_tree = _export(jitted, args)
            except Exception as e:  # e.g. a custom call that jax.export does not allow
                log.info("program %s not stored (%s: %s)", name, type(e).__name__, e)
                # Remembered, so that later starts do not trace it twice (once to try).
                path.with_suffix(".unexportable").write_text(f"{type(e).__name__}: {e}\n")
                _loaded[digest] = _UNEXPORTABLE
                return jitted(*args)
            _store(path, meta, exported, out_tree)
            program = _Program(jax.jit(exported.call), out_tree)
        _loaded[digest] = program
    if program is _UNEXPORTABLE:  # the caller's function of this call (it may be a new closure each time)
        return jitted(*args)
    return program(jax.tree_util.tree_leaves(args))
