"""Paired statistics (kmfjax.analysis.stats) against independent references on made-up data."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from kmfjax.analysis.paper import points_table
from kmfjax.analysis.stats import paired_comparison


def _exact_wilcoxon_p(d):
    """Two-sided exact signed-rank p-value by enumerating every sign pattern (no ties, no zeros)."""
    r = st.rankdata(np.abs(d))
    t_obs = np.sum(r[d > 0])
    n = d.size
    ts = np.array([np.dot(r, s) for s in itertools.product((0, 1), repeat=n)])
    mean = n * (n + 1) / 4
    return min(1.0, float(np.mean(np.abs(ts - mean) >= abs(t_obs - mean) - 1e-9)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wilcoxon_p_matches_exact_enumeration(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(50, 10, 12) + np.linspace(0, 1e-3, 12)  # distinct |differences|
    b = a + rng.normal(3 * seed, 4, 12)
    r = paired_comparison(a, b)
    assert r["p_value"] == pytest.approx(_exact_wilcoxon_p(a - b), rel=1e-9)
    assert r["median_diff"] == pytest.approx(np.median(a - b))
    assert r["wins"] + r["losses"] + r["ties"] == 12 and r["wins"] == int(np.sum(a < b))


def test_bootstrap_interval_matches_scipy_percentile_bootstrap():
    rng = np.random.default_rng(3)
    a = rng.integers(20, 80, 128).astype(float)
    b = a - rng.integers(-5, 15, 128)
    r = paired_comparison(a, b, n_resamples=20000)
    ref = st.bootstrap(((a - b),), np.median, method="percentile", n_resamples=20000, random_state=7).confidence_interval
    # Two independent resamplings of a median of integers: equal to within one step of the data.
    assert abs(r["ci_low"] - ref.low) <= 1.0 and abs(r["ci_high"] - ref.high) <= 1.0
    assert r["ci_low"] <= r["median_diff"] <= r["ci_high"]
    assert paired_comparison(a, b, n_resamples=20000) == r  # the same numbers every call


def test_paired_comparison_properties_and_errors():
    rng = np.random.default_rng(4)
    a, b = rng.normal(0, 1, 40), rng.normal(0.5, 1, 40)
    ab, ba = paired_comparison(a, b), paired_comparison(b, a)
    assert ab["median_diff"] == pytest.approx(-ba["median_diff"])
    assert ab["p_value"] == pytest.approx(ba["p_value"])
    assert (ab["wins"], ab["losses"]) == (ba["losses"], ba["wins"])
    same = paired_comparison(a, a)
    assert same["p_value"] == 1.0 and same["median_diff"] == 0.0 and same["ties"] == 40
    shift = paired_comparison(a, a + 1.0)
    assert shift["median_diff"] == pytest.approx(-1.0) and shift["p_value"] < 1e-6
    with pytest.raises(ValueError, match="one length"):
        paired_comparison(a, b[:3])
    with pytest.raises(ValueError, match="finite"):
        paired_comparison(np.r_[a[:-1], np.nan], b)


def test_points_table_pairs_by_seed():
    """More points against fewer, seed by seed; failures count at the budget."""
    rng = np.random.default_rng(5)
    rows = []
    one = rng.integers(40, 90, 30)
    for npts, steps in ((1, one), (3, one - 10)):
        for e, s in enumerate(steps):
            rows.append({"task": "table4_task1", "n_points": npts, "episode": e, "steps": int(s),
                         "success": not (npts == 3 and e == 0), "budget": 300})
    df = pd.DataFrame(rows).sample(frac=1.0, random_state=0)  # row order must not matter
    t = points_table(df)
    assert len(t) == 1 and t.loc[0, "points"] == "3 vs 1" and t.loc[0, "seeds"] == 30
    three = np.where(np.arange(30) == 0, 300, one - 10)
    ref = paired_comparison(three, one)
    assert t.loc[0, "diff"] == ref["median_diff"] == -10.0
    assert t.loc[0, "faster"] == 29 and t.loc[0, "slower"] == 1 and t.loc[0, "p"] == pytest.approx(ref["p_value"])
