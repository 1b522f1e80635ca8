"""The engine benchmark runs at a tiny size and its tables hold measured, consistent numbers."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))


@pytest.mark.slow
def test_bench_quick(capsys):
    import bench

    sweep, split = bench.main(["--quick"])
    out = capsys.readouterr().out
    assert "Reference (NumPy + SciPy SLSQP + C MuJoCo, sequential; the paper's controller" in out
    assert "x the reference's episode throughput" in out and "engine overhead ratio" in out
    assert list(sweep["batch"]) == [2] and list(sweep["plant"]) == ["kinematic"]
    assert (sweep["episodes/s"] > 0).all() and (sweep["compile_s"] >= 0).all() and (sweep["peak_MB"] > 0).all()
    # Each engine iteration runs every episode once: iterations/s = batch x iterations / time.
    assert np.all(sweep["iterations/s"] >= sweep["steps/s"])
    parts = split.set_index("part")["ms/step"]
    assert (parts.drop("bookkeeping (the rest)") > 0).all()
    regression = next(p for p in parts.index if p.startswith("regression (fused, Eq. 29"))
    total = parts[regression] + parts["neighbour search"] + parts["plant (actuate + observe)"]
    np.testing.assert_allclose(total + parts["bookkeeping (the rest)"], parts["full engine step"], rtol=1e-9)
