"""How long this process spent compiling (and tracing) JAX programs, from JAX's own monitoring events.

``kmfjax.app.experiment`` reads it around each chunk of episodes, to say that the first chunk compiles the
episode program and how long that took, and writes the total into ``summary.json`` (``compile_s``).
A listener registered once (at import) adds up the durations JAX records: backend compilation (which
includes a retrieval from the persistent compilation cache where there is one: JAX times
``compile_or_get_cached`` as a whole), jaxpr tracing and lowering, and those retrievals on their own.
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


def _listen(event: str, duration: float, **_) -> None:
    name = EVENTS.get(event)
    if name is not None:
        _sums[name] += float(duration)


jax.monitoring.register_event_duration_secs_listener(_listen)


@dataclasses.dataclass(frozen=True)
class Totals:
    """Seconds since the process started: ``compile_s`` (XLA compiling, or loading the compiled program from
    the persistent cache), ``trace_s`` (tracing and lowering to MLIR), ``cache_s`` (the part of ``compile_s``
    spent loading from the persistent cache). Subtract two to time a span."""

    compile_s: float = 0.0
    trace_s: float = 0.0
    cache_s: float = 0.0

    def __sub__(self, other: "Totals") -> "Totals":
        return Totals(*(getattr(self, f.name) - getattr(other, f.name) for f in dataclasses.fields(self)))

    @property
    def preparing_s(self) -> float:
        """Everything but running: tracing and compiling (loading from the cache included)."""
        return self.compile_s + self.trace_s


def totals() -> Totals:
    """The totals so far."""
    return Totals(_sums["compile_s"], _sums["trace_s"], _sums["cache_s"])
