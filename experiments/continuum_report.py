"""The continuum-robot study's tables (issue 33) from run folders of ``experiment=continuum`` and
``experiment=continuum_points``.

    python experiments/continuum_report.py multirun/continuum/<date_time> [more runs ...]

Tables (markdown):

1. per (robot, scenario, engine.wait, the latency the controller was told (``told``: its
   ``controller.latency`` override), sigma, budget, controller): success within the budget with its Wilson 95%
   interval, steps (failures counted at the budget) as median [q25, q75], the median final error
   (largest dq_dist over the points), and the episodes with quasi-static steps that did not settle;
2. paired against Broyden on the same targets (``target_id``), per robot, scenario, sigma and budget:
   episodes only KMF reached / only Broyden reached, and the median step difference (KMF - Broyden,
   failures at the budget) with its bootstrap 95% interval and Wilcoxon p (``kmfjax.analysis.stats``);
3. the multi-point study (``continuum_points``): per pair of point counts, paired by target: the
   median step difference (more points - fewer) with its interval, wins/losses and p, and success.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from kmfjax.analysis.paper import cell_stats, censored_steps
from kmfjax.analysis.stats import paired_comparison
from kmfjax.app.store.job_status import run_overrides
from kmfjax.app.store.results import load

KEYS = ["robot", "scenario", "wait", "told", "sigma", "budget"]


def summary(df: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for values, g in df.groupby([*KEYS, "n_points", "controller"], sort=True):
        st = cell_stats(g)
        unsettled = int((g["unsettled_steps"] > 0).sum()) if "unsettled_steps" in g else 0
        rows.append({**dict(zip([*KEYS, "points", "controller"], values)), "episodes": st["episodes"],
                     "success": f"{st['success_rate']:.3f} [{st['ci_low']:.3f}, {st['ci_high']:.3f}]",
                     "steps": f"{st['steps_median']:.0f} [{st['steps_q25']:.0f}, {st['steps_q75']:.0f}]",
                     "final": round(float(g["final_dist_max"].median()), 4),
                     "unsettled episodes": unsettled})
    return pd.DataFrame(rows)


def _paired(a: pd.DataFrame, b: pd.DataFrame) -> dict | None:
    sa = a.assign(s=censored_steps(a)).set_index("target_id")
    sb = b.assign(s=censored_steps(b)).set_index("target_id")
    both = sa[["s", "success"]].merge(sb[["s", "success"]], left_index=True, right_index=True, suffixes=("_a", "_b"))
    if len(both) < 2:
        return None
    r = paired_comparison(both["s_a"].to_numpy(), both["s_b"].to_numpy())
    return {"pairs": r["n"], "only a": int((both["success_a"] & ~both["success_b"]).sum()),
            "only b": int((~both["success_a"] & both["success_b"]).sum()), "diff": r["median_diff"],
            "CI95": f"[{r['ci_low']:.1f}, {r['ci_high']:.1f}]", "a faster": r["wins"], "b faster": r["losses"],
            "p": r["p_value"]}


def versus(df: pd.DataFrame, base: str = "broyden") -> pd.DataFrame:
    rows = []
    for values, g in df.groupby(KEYS, sort=True):
        g = g[g["n_points"] == g["n_points"].max()]  # the robot's every section end (a points study: all three)
        if base not in set(g["controller"]):
            continue
        for c in sorted(set(g["controller"]) - {base}):
            r = _paired(g[g["controller"] == c], g[g["controller"] == base])
            if r is not None:
                rows.append({**dict(zip(KEYS, values)), "controller": c, "vs": base, **r})
    return pd.DataFrame(rows)


def points(df: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for values, g in df.groupby([*KEYS, "controller"], sort=True):
        counts = sorted(int(c) for c in g["n_points"].unique())
        for i, lo in enumerate(counts):
            for hi in counts[i + 1:]:
                r = _paired(g[g["n_points"] == hi], g[g["n_points"] == lo])
                if r is not None:
                    rows.append({**dict(zip([*KEYS, "controller"], values)), "points": f"{hi} vs {lo}",
                                 **{k.replace(" a", " (more)").replace(" b", " (fewer)"): v for k, v in r.items()}})
    return pd.DataFrame(rows)


def _md(df: pd.DataFrame) -> str:
    """A markdown table (numbers to 3 significant digits)."""
    def cell(v):
        return f"{v:.3g}" if isinstance(v, (float, np.floating)) else str(v)
    lines = ["| " + " | ".join(map(str, df.columns)) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="run or multirun folders")
    a = ap.parse_args(argv)
    df = load(a.paths)
    if "target_id" not in df:
        df["target_id"] = df["episode"]
    if "wait" not in df:  # runs from before engine.wait
        df["wait"] = 0
    # the latency the controller was told (controller.latency, a command-line override; 0 when not given)
    told = {d: int(run_overrides(d).get("controller.latency", 0)) for d in df["run_dir"].unique()} if "run_dir" in df else {}
    df["told"] = df["run_dir"].map(told).fillna(0).astype(int) if told else 0
    print("## Success and steps\n")
    print(_md(summary(df)))
    vs = versus(df)
    if len(vs):
        print("\n## Paired against Broyden (same targets)\n")
        print(_md(vs))
    pts = points(df)
    if len(pts):
        print("\n## Multi-point (paired by target)\n")
        print(_md(pts))
    return df


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
