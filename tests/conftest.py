"""Shared fixtures: dtype switching and seeded random inputs.

float64 tests run inside ``jax.enable_x64(True)``; float32 tests run with
JAX's default (x64 off) and float32 inputs, so each dtype is exercised as a
user would get it.
"""

from __future__ import annotations

import contextlib

import jax
import numpy as np
import pytest

# Absolute tolerances per dtype, for results of order one that went through a
# few products and a log/exp (measured errors are well below these).
TOL = {np.float32: 2e-5, np.float64: 1e-10}


@pytest.fixture(params=[np.float32, np.float64], ids=["f32", "f64"])
def dtype(request):
    """Run the test once per dtype, with x64 switched on for float64."""
    ctx = jax.enable_x64(True) if request.param == np.float64 else contextlib.nullcontext()
    with ctx:
        yield request.param


@pytest.fixture
def tol(dtype):
    return TOL[dtype]


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
