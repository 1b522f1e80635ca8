"""JAX's process-wide settings, in one place: the compilation cache and the arithmetic's precision.

(The CPU compiler's XLA flags are set earlier, at ``import kmfjax``, by ``kmfjax._xla_flags``: XLA reads
them when its first backend starts.)
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import jax

__all__ = ["use_compilation_cache", "arithmetic", "matmul_precision"]

log = logging.getLogger("kmfjax")


def use_compilation_cache(path) -> str | None:
    """Keep JAX's compiled programs in ``path`` (``~`` expanded) unless a cache folder is already
    set (``JAX_COMPILATION_CACHE_DIR`` or ``jax_compilation_cache_dir``) or ``path`` is ``None``.

    Returns the folder in use. JAX fixes the folder at its first compilation in a process, so
    call this before anything is compiled (``run`` does). A folder set here keeps every program, however
    quick to compile (``jax_persistent_cache_min_compile_time_secs`` 0); one set by you keeps your settings.
    """
    current = jax.config.jax_compilation_cache_dir
    if current or path is None:
        return current or None
    folder = Path(str(path)).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        log.warning("engine.compilation_cache=%s cannot be used (%s); compiling without a cache", path, e)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # Every program is kept, the small ones too (JAX keeps only those that took a second or more to
    # compile): a warm start then loads them rather than compiling a dozen of them anew.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return str(folder)


def matmul_precision(name: str):
    """A context in which float32 matrix products are traced at ``name`` (``EngineConfig.matmul_precision``):
    ``"highest"``, float32 products on every platform (``jax.default_matmul_precision("highest")``);
    ``"default"`` changes nothing (JAX's choice, or one's own setting). JAX keeps the setting per thread:
    enter it in the thread that traces."""
    return jax.default_matmul_precision("highest") if name == "highest" else contextlib.nullcontext()


@contextlib.contextmanager
def arithmetic(dtype: str, precision: str = "highest"):
    """A context in which the engine may compute in ``dtype``: ``"float64"`` switches JAX's x64 mode on
    (make the plants inside it too, so that MJX computes in float64 as well); ``"float32"`` changes nothing;
    and in which matrix products are traced at ``precision`` (``matmul_precision``)."""
    with jax.enable_x64(True) if dtype == "float64" else contextlib.nullcontext(), matmul_precision(precision):
        yield
