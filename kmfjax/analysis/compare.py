"""Side-by-side tables of controllers over scenarios (the ``compare`` experiment).

``comparison_table(episodes)`` groups an episode table (``kmfjax.load`` of a
multirun) by scenario, robot and controller and reports, per group: the
success rate within the budget with its Wilson 95% interval, the median steps
of the successful episodes and the final accuracy (median over episodes of
the largest final ``dq_dist`` over the control points). ``wide_table`` puts
the controllers side by side, one row per scenario and robot. A swept target
setting (``task.q_range``, as in ``experiment=far``) that takes several values
in the table is a further key of both.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from kmfjax.analysis.stats import wilson_interval

__all__ = ["comparison_table", "wide_table", "CONTROLLER_ORDER"]

CONTROLLER_ORDER = ("kmf", "kmf_paper", "broyden", "dls")


#: Swept settings that split the rows where they vary (``experiment=far``: the joint range of the targets).
SPLIT_KEYS = ("task.q_range",)


def _keys(df: pd.DataFrame) -> list[str]:
    return ["scenario", "robot", *(k for k in SPLIT_KEYS if k in df.columns and df[k].nunique() > 1)]


def comparison_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Long table: one row per (scenario, robot[, task.q_range], controller)."""
    rows = []
    keys = _keys(episodes)
    for values, g in episodes.groupby([*keys, "controller"], sort=False):
        n, s = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(s, n)
        ok = g.loc[g["success"], "steps"]
        rows.append({
            **dict(zip(keys, values[:-1])), "controller": values[-1], "episodes": n,
            "success": s / n, "ci_low": lo, "ci_high": hi,
            "median_steps": float(np.median(ok)) if len(ok) else float("nan"),
            "final_dist": float(g["final_dist_max"].median()),
            "budget": int(g["budget"].iloc[0]),
        })
    df = pd.DataFrame(rows)
    order = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    df["_o"] = df["controller"].map(lambda c: order.get(c, len(order)))
    return df.sort_values([*keys, "_o"]).drop(columns="_o").reset_index(drop=True)


def wide_table(long: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, robot[, task.q_range]); per controller ``success [CI]``, ``steps``, ``final``."""
    out = []
    keys = _keys(long)
    for values, g in long.groupby(keys, sort=True):
        row = {**dict(zip(keys, values)), "episodes": int(g["episodes"].min())}
        for _, r in g.iterrows():
            c = r["controller"]
            row[f"{c} success"] = f"{r['success']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
            row[f"{c} steps"] = r["median_steps"]
            row[f"{c} final"] = round(r["final_dist"], 4)
        out.append(row)
    return pd.DataFrame(out)
