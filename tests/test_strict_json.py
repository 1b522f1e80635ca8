"""What a run writes as JSON parses with a strict parser: a NaN or an infinity is ``null``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kmfjax.app.store import strict_json


def _strict(text: str):
    """``json.loads`` that refuses ``NaN``, ``Infinity`` and ``-Infinity`` (what jq and JavaScript refuse)."""

    def refuse(token):
        raise ValueError(f"not JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_are_null_and_numpy_scalars_plain():
    value = {"median": float("nan"), "hi": math.inf, "lo": -np.inf, "n": np.int64(3), "x": np.float32(0.5),
             "rows": [(1, float("nan")), np.asarray([1.0, np.nan])], "name": "kmf", "ok": True, "none": None}
    got = _strict(strict_json.dumps(value))
    assert got == {"median": None, "hi": None, "lo": None, "n": 3, "x": 0.5, "rows": [[1, None], [1.0, None]],
                   "name": "kmf", "ok": True, "none": None}
    assert strict_json.finite(value)["rows"] == [[1, None], [1.0, None]]
    with pytest.raises(ValueError, match="not JSON: NaN"):
        _strict(json.dumps({"median": float("nan")}))  # what Python's json writes by default
