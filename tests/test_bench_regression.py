"""The regression benchmark runs (tiny size) and prints its table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_bench_regression_quick_runs():
    out = subprocess.run(
        [sys.executable, str(ROOT / "experiments" / "bench_regression.py"), "--quick"],
        capture_output=True, text=True, timeout=600, check=True,
    ).stdout
    assert "SLSQP f64 (Python loop)" in out and "PGD gauss_newton x25" in out
    assert "b=8" in out
