"""How long this process spent compiling (and tracing) JAX programs, from JAX's own monitoring events.

``kmfjax.app.experiment`` reads it around each chunk of episodes, to say that the first chunk compiles the
episode program and how long that took, and writes the total into ``summary.json`` (``compile_s``).
A listener registered once (at import) adds up the durations JAX records: backend compilation (which
includes a retrieval from the persistent compilation cache where there is one: JAX times
``compile_or_get_cached`` as a whole), jaxpr tracing and lowering, and those retrievals on their own; and it
counts the programs handed to XLA and those of them read back from the cache (the rest were compiled).
"""

from __future__ import annotations

import collections
import dataclasses

import jax

__all__ = ["Totals", "totals", "EVENTS"]

#: JAX's duration events (``jax._src.dispatch`` and ``jax._src.compiler``) and what each adds up to.
EVENTS = {
    "/jax/core/compile/backend_compile_duration": "compile_s",
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "trace_s",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_s",
}

_sums: collections.Counter = collections.Counter()
_counts: collections.Counter = collections.Counter()

#: JAX's count events: a program read back from the persistent compilation cache.
HIT = "/jax/compilation_cache/cache_hits"


def _listen(event: str, duration: float, **_) -> None:
    name = EVENTS.get(event)
    if name is not None:
        _sums[name] += float(duration)
    if name == "compile_s":  # one program handed to XLA: compiled, or read back from the cache
        _counts["programs"] += 1


def _count(event: str, **_) -> None:
    if event == HIT:
        _counts["cached"] += 1


jax.monitoring.register_event_duration_secs_listener(_listen)
jax.monitoring.register_event_listener(_count)


@dataclasses.dataclass(frozen=True)
class Totals:
    """Seconds since the process started: ``compile_s`` (XLA compiling, or loading the compiled program from
    the persistent cache), ``trace_s`` (tracing and lowering to MLIR), ``cache_s`` (the part of ``compile_s``
    spent loading from the persistent cache), ``programs`` (programs handed to XLA) and ``cached`` (of
    which read back from the persistent cache; the others were compiled). Subtract two to time a span."""

    compile_s: float = 0.0
    trace_s: float = 0.0
    cache_s: float = 0.0
    programs: int = 0
    cached: int = 0

    def __sub__(self, other: "Totals") -> "Totals":
        return Totals(*(getattr(self, f.name) - getattr(other, f.name) for f in dataclasses.fields(self)))

    @property
    def preparing_s(self) -> float:
        """Everything but running: tracing and compiling (loading from the cache included)."""
        return self.compile_s + self.trace_s

    @property
    def compiled(self) -> int:
        """Programs XLA compiled (not read back from the persistent cache)."""
        return self.programs - self.cached


def totals() -> Totals:
    """The totals so far."""
    return Totals(_sums["compile_s"], _sums["trace_s"], _sums["cache_s"], _counts["programs"], _counts["cached"])
