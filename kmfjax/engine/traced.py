"""Float settings as data: a config split into its structure (static) and its numbers (traced).

A controller config is a static argument of the compiled episode: a new value of any field is a
new program. Only some fields change the program's shape or structure (``k``, ``capacity``,
``combine``, ``discovery``, ``budget``, iteration counts, ...); the ``float`` fields (``sigma``,
``tau``, ``step_size``, thresholds, the learning rates, ...) are only numbers in its arithmetic.
The engine compiles once per **structure**: the config with every ``float`` field (of it and of
its nested dataclass configs, such as KMF's ``regression``) replaced by ``TRACED``, and passes the
**numbers** as arrays, so that a sweep over them (``sigma=0.01,0.02,0.03``) shares one program.

- ``numbers(config) -> {path: float}``: the float fields, by dotted path (``"regression.ridge"``);
- ``structure(config)``: the config with those fields set to ``TRACED`` (hashable, equal for
  configs that differ only in numbers);
- ``with_numbers(struct, values)``: the config the controller's code sees inside the trace, its
  float fields set to the traced arrays.

The copies bypass the dataclasses' ``__post_init__`` validation (it ran on the real config, and it
cannot run on tracers). A controller of one's own gets the same treatment; code that needs a float
setting as a Python number (a shape, a Python ``if``) must declare it another type (``int``,
``Literal``) or name it in the config class's ``__static_fields__``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import typing

__all__ = ["TRACED", "numbers", "structure", "with_numbers", "traced_fields"]


class _Traced:
    """The placeholder of a traced number in a config's structure."""

    _instance = None

    def __new__(cls):
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "TRACED"

    def __reduce__(self):
        return (_Traced, ())


TRACED = _Traced()


@functools.lru_cache(maxsize=None)
def traced_fields(cls: type) -> tuple[tuple[str, bool], ...]:
    """``((name, nested), ...)``: the ``float`` fields of dataclass ``cls`` (``nested=False``) and its fields
    that are dataclasses themselves (``nested=True``), less ``cls.__static_fields__``."""
    hints = typing.get_type_hints(cls)
    static = set(getattr(cls, "__static_fields__", ()))
    out = []
    for f in dataclasses.fields(cls):
        if f.name in static:
            continue
        tp = hints[f.name]
        if tp is float:
            out.append((f.name, False))
        elif isinstance(tp, type) and dataclasses.is_dataclass(tp):
            out.append((f.name, True))
    return tuple(out)


def numbers(config, prefix: str = "") -> dict[str, float]:
    """The float settings of ``config`` (a dataclass) by dotted path, nested configs included."""
    out = {}
    for name, nested in traced_fields(type(config)):
        value = getattr(config, name)
        if nested:
            out.update(numbers(value, f"{prefix}{name}."))
        elif value is not TRACED:
            out[f"{prefix}{name}"] = float(value)
    return out


def _replace(config, values: dict, prefix: str):
    new = copy.copy(config)
    for name, nested in traced_fields(type(config)):
        if nested:
            object.__setattr__(new, name, _replace(getattr(config, name), values, f"{prefix}{name}."))
        else:
            object.__setattr__(new, name, values.get(f"{prefix}{name}", TRACED) if values is not None else TRACED)
    return new


def structure(config):
    """``config`` with every traced float field set to ``TRACED``: the compiled program's static key."""
    return _replace(config, None, "")


def with_numbers(struct, values: dict):
    """``struct`` (a ``structure``) with its float fields set to ``values`` (path -> array or tracer)."""
    return _replace(struct, values, "")
