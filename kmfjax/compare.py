"""Side-by-side tables of controllers over scenarios (the ``compare`` experiment).

``comparison_table(episodes)`` groups an episode table (``kmfjax.load`` of a
multirun) by scenario, robot and controller and reports, per group: the
success rate within the budget with its Wilson 95% interval, the median steps
of the successful episodes and the final accuracy (median over episodes of
the largest final ``dq_dist`` over the control points). ``wide_table`` puts
the controllers side by side, one row per scenario and robot.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .stats import wilson_interval

__all__ = ["comparison_table", "wide_table", "CONTROLLER_ORDER"]

CONTROLLER_ORDER = ("kmf", "kmf_paper", "broyden", "dls")


def comparison_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Long table: one row per (scenario, robot, controller)."""
    rows = []
    for (scenario, robot, controller), g in episodes.groupby(["scenario", "robot", "controller"], sort=False):
        n, s = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(s, n)
        ok = g.loc[g["success"], "steps"]
        rows.append({
            "scenario": scenario, "robot": robot, "controller": controller, "episodes": n,
            "success": s / n, "ci_low": lo, "ci_high": hi,
            "median_steps": float(np.median(ok)) if len(ok) else float("nan"),
            "final_dist": float(g["final_dist_max"].median()),
            "budget": int(g["budget"].iloc[0]),
        })
    df = pd.DataFrame(rows)
    order = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    df["_o"] = df["controller"].map(lambda c: order.get(c, len(order)))
    return df.sort_values(["scenario", "robot", "_o"]).drop(columns="_o").reset_index(drop=True)


def wide_table(long: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, robot); per controller ``success [CI]``, ``steps``, ``final``."""
    out = []
    for (scenario, robot), g in long.groupby(["scenario", "robot"], sort=True):
        row = {"scenario": scenario, "robot": robot, "episodes": int(g["episodes"].min())}
        for _, r in g.iterrows():
            c = r["controller"]
            row[f"{c} success"] = f"{r['success']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
            row[f"{c} steps"] = r["median_steps"]
            row[f"{c} final"] = round(r["final_dist"], 4)
        out.append(row)
    return pd.DataFrame(out)
