"""Small statistics helpers for reporting distributions over episodes.

- ``wilson_interval``: the Wilson score interval of a success rate;
- ``paired_comparison``: two settings run on the same episodes (same targets and the same
  controller keys, episode by episode): the median of the paired differences with a bootstrap
  interval, and the two-sided Wilcoxon signed-rank test (SciPy's).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wilson_interval", "paired_comparison"]


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (default 95%).

    ``successes`` of ``n`` trials; returns ``(low, high)`` in [0, 1].
    """
    if n <= 0:
        raise ValueError(f"wilson_interval needs n >= 1 trials, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def paired_comparison(a, b, confidence: float = 0.95, n_resamples: int = 9999, seed: int = 0) -> dict:
    """Paired comparison of ``a (n,)`` with ``b (n,)`` (``a[i]`` and ``b[i]`` measured on the same episode).

    The differences are ``d = a - b``. Returns ``n``, ``median_a``, ``median_b``, ``median_diff``
    (the median of ``d``), ``ci_low`` / ``ci_high`` (a percentile bootstrap interval of the median of
    ``d`` at ``confidence``, ``n_resamples`` resamples of the pairs drawn with ``seed``: the same
    numbers every call), ``wins`` (pairs with ``a < b``), ``losses`` (``a > b``), ``ties`` and
    ``p_value``: the two-sided Wilcoxon signed-rank test of ``d`` (``scipy.stats.wilcoxon``, zero
    differences dropped, exact for small samples without ties, else the normal approximation);
    1 when every difference is zero. Non-finite entries are an error (count failures at the budget
    before calling, as the tables do).
    """
    from scipy import stats as st

    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"paired_comparison needs two samples of one length, got {a.size} and {b.size}")
    if a.size < 2:
        raise ValueError(f"paired_comparison needs at least 2 pairs, got {a.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("paired_comparison: the samples must be finite")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    d = a - b
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, d.size, size=(int(n_resamples), d.size))
    boot = np.median(d[pick], axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    nonzero = d[d != 0]
    p = 1.0 if nonzero.size == 0 else float(st.wilcoxon(nonzero, zero_method="wilcox").pvalue)
    return {"n": int(d.size), "median_a": float(np.median(a)), "median_b": float(np.median(b)),
            "median_diff": float(np.median(d)), "ci_low": float(lo), "ci_high": float(hi),
            "wins": int(np.sum(d < 0)), "losses": int(np.sum(d > 0)), "ties": int(np.sum(d == 0)),
            "p_value": p}
