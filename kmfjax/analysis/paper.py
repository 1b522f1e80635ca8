"""The paper's reported numbers (docs/design.md section 5) and tables of ours beside them.

The paper reports one run per setting; we report distributions over
episodes. "steps" in our columns is the median number of commands over all
episodes of a cell with failures counted at the budget (a censored median:
it equals the median of the successful runs' steps whenever more than half
succeed early), with the quartiles, and the success rate with its Wilson 95%
interval.

Each ``*_table`` function takes the episode table of a run
(``episodes.parquet``, see ``kmfjax.app.experiment``) and returns a DataFrame;
``format_table`` renders any of them as fixed-width text.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from kmfjax.analysis.stats import paired_comparison, wilson_interval

__all__ = ["TABLE2", "TABLE4", "ROBUSTNESS", "table2_table", "table4_table", "robustness_table", "paper_table",
           "points_table", "format_table", "cell_stats", "censored_steps"]

#: Table 2: steps to reach the target with the last n joints enabled (one control point).
TABLE2 = {2: 21, 3: 40, 4: 42, 5: 35, 6: 41, 7: 76, 8: 127, 9: 150}
#: Table 4: steps, keyed by (task, number of control points).
TABLE4 = {
    (1, 1): 70, (1, 2): 64, (1, 3): 46,
    (2, 1): 93, (2, 2): 59, (2, 3): 35,
    (3, 1): 185, (3, 2): 147, (3, 3): 92,
}
#: Robustness: successes of runs (3 control points, random reachable targets, budget 150).
ROBUSTNESS = (82, 100)


def censored_steps(df: pd.DataFrame) -> np.ndarray:
    """Steps per episode with failures counted at the budget (what the medians here are of)."""
    return np.where(df["success"], df["steps"], df["budget"])


def cell_stats(df: pd.DataFrame) -> dict:
    """Success rate, Wilson 95% interval and step quantiles of one group of episodes."""
    n = len(df)
    s = int(df["success"].sum())
    lo, hi = wilson_interval(s, n)
    q25, med, q75 = np.quantile(censored_steps(df), [0.25, 0.5, 0.75])
    ok = df.loc[df["success"], "steps"]
    return {
        "episodes": n,
        "successes": s,
        "success_rate": s / n,
        "ci_low": lo,
        "ci_high": hi,
        "steps_median": float(med),
        "steps_q25": float(q25),
        "steps_q75": float(q75),
        "steps_success_median": float(np.median(ok)) if len(ok) else float("nan"),
    }


def _task_number(name: str) -> int:
    return int(str(name).rsplit("task", 1)[-1])


def table2_table(episodes: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for dof, g in episodes.groupby("dof", sort=True):
        st = cell_stats(g)
        rows.append({"DOF": int(dof), "paper steps": TABLE2.get(int(dof), np.nan), "steps": st["steps_median"],
                     "q25": st["steps_q25"], "q75": st["steps_q75"], "success": st["success_rate"],
                     "CI95": f"[{st['ci_low']:.2f}, {st['ci_high']:.2f}]", "episodes": st["episodes"]})
    return pd.DataFrame(rows)


def table4_table(episodes: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (task, npts), g in episodes.groupby(["task", "n_points"], sort=True):
        st = cell_stats(g)
        t = _task_number(task)
        rows.append({"task": t, "points": int(npts), "paper steps": TABLE4.get((t, int(npts)), np.nan),
                     "steps": st["steps_median"], "q25": st["steps_q25"], "q75": st["steps_q75"],
                     "success": st["success_rate"], "CI95": f"[{st['ci_low']:.2f}, {st['ci_high']:.2f}]",
                     "episodes": st["episodes"]})
    return pd.DataFrame(rows).sort_values(["task", "points"]).reset_index(drop=True)


def points_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """The paper's multi-point claim, paired: per task, each pair of point counts (fewer, more).

    Episode ``i`` of every arrangement is the same task with the same controller key (seed ``i``),
    so the steps (failures counted at the budget) are compared seed by seed
    (``kmfjax.analysis.stats.paired_comparison``): ``diff`` is the median of ``steps(more) - steps(fewer)``
    (negative: more points are faster) with its bootstrap 95% interval, ``faster`` / ``slower`` the
    seeds where more points took fewer / more steps, and ``p`` the two-sided Wilcoxon signed-rank
    p-value. A task with one arrangement, or a pair without common seeds, gives no row.
    """
    rows = []
    for task, g in episodes.groupby("task", sort=True):
        counts = sorted(int(c) for c in g["n_points"].unique())
        steps = {c: g[g["n_points"] == c].assign(s=censored_steps).set_index("episode")["s"] for c in counts}
        for i, lo in enumerate(counts):
            for hi in counts[i + 1:]:
                both = pd.concat([steps[hi], steps[lo]], axis=1, join="inner").dropna()
                if len(both) < 2:
                    continue
                r = paired_comparison(both.iloc[:, 0].to_numpy(), both.iloc[:, 1].to_numpy())
                rows.append({"task": _task_number(task), "points": f"{hi} vs {lo}", "seeds": r["n"],
                             "steps (fewer)": r["median_b"], "steps (more)": r["median_a"], "diff": r["median_diff"],
                             "CI95": f"[{r['ci_low']:.1f}, {r['ci_high']:.1f}]", "faster": r["wins"],
                             "slower": r["losses"], "p": r["p_value"]})
    return pd.DataFrame(rows)


def robustness_table(episodes: pd.DataFrame) -> pd.DataFrame:
    ps, pn = ROBUSTNESS
    plo, phi = wilson_interval(ps, pn)
    rows = [{"source": "paper", "points": 3, "episodes": pn, "success": ps / pn, "CI95": f"[{plo:.2f}, {phi:.2f}]",
             "steps (successes)": np.nan}]
    for npts, g in episodes.groupby("n_points", sort=True):
        st = cell_stats(g)
        rows.append({"source": "kmfjax", "points": int(npts), "episodes": st["episodes"],
                     "success": st["success_rate"], "CI95": f"[{st['ci_low']:.3f}, {st['ci_high']:.3f}]",
                     "steps (successes)": st["steps_success_median"]})
    return pd.DataFrame(rows)


_TABLES = {"table2": table2_table, "table4": table4_table, "robustness": robustness_table}


def paper_table(which: str, episodes: pd.DataFrame) -> pd.DataFrame:
    """The comparison table ``which`` (``table2``, ``table4`` or ``robustness``)."""
    if which not in _TABLES:
        raise ValueError(f"paper: unknown result {which!r}; choose from {sorted(_TABLES)}")
    return _TABLES[which](episodes)


def format_table(df: pd.DataFrame) -> str:
    """Fixed-width text of a comparison table (floats to 3 significant places)."""

    def fmt(v):
        if isinstance(v, float):
            if np.isnan(v):
                return "-"
            return f"{v:.3f}" if abs(v) < 1 else f"{v:.1f}"
        return str(v)

    def fmt_p(v):
        return "-" if np.isnan(v) else f"{v:.2g}"

    return df.to_string(index=False, formatters={c: fmt_p if c == "p" else fmt for c in df.columns})
