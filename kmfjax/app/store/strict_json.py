"""JSON that every parser reads: what a run writes (``summary.json``, ``manifest.json``, ``error.json``,
``run.lock``).

RFC 8259 has no NaN or infinity, and Python's ``json`` writes them as bare ``NaN`` and ``Infinity``,
which jq, JavaScript's ``JSON.parse`` and other strict parsers refuse. ``dumps`` writes a non-finite
number as ``null`` (a median over no successful episode, say) and NumPy scalars as plain numbers;
``finite`` is that conversion alone, for a value returned beside the file (``kmfjax.run``'s summary).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["dumps", "finite"]


def finite(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, +-inf) as ``None``, NumPy scalars and arrays as Python
    numbers and lists, tuples as lists; mappings and sequences converted all the way down."""
    if isinstance(value, np.ndarray):
        return finite(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def dumps(value: Any, **kwargs) -> str:
    """``json.dumps`` of ``finite(value)``, refusing any NaN left (``allow_nan=False``)."""
    return json.dumps(finite(value), allow_nan=False, **kwargs)
