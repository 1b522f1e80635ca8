"""The tracking study's tables from finished runs (``experiment=tracking`` / ``tracking_points`` multiruns).

    python experiments/tracking_report.py multirun/tracking/<date_time> [more dirs] [--against broyden]

One row per group of episodes (the settings that differ: controller, task, scenario, tracker, ...):
locked on with its Wilson 95% interval, then over the episodes that locked on the tip's position and
orientation RMSE after lock-on (median [q25, q75]), the worst point's position RMSE, the share of
episodes whose tip RMSE is above 2 mm; and, for every other controller, the paired comparison of the
tip's RMSE with ``--against``'s on the same paths (``target_id``): the median of the differences with a
bootstrap 95% interval, wins/losses, the Wilcoxon p-value. An episode that never locked on counts with an
infinite RMSE in the pairs (a loss for it), never as a good one.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from kmfjax.analysis.stats import paired_comparison, wilson_interval
from kmfjax.app.store.results import load
from kmfjax.app.view.show import group_keys


def _q(x) -> str:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not x.size:
        return "-"
    lo, med, hi = np.quantile(x, [0.25, 0.5, 0.75])
    return f"{med:.2f} [{lo:.2f}, {hi:.2f}]"


def table(ep: pd.DataFrame, against: str = "broyden") -> pd.DataFrame:
    """The rows described in the module docstring, for the tracking episodes ``ep``."""
    keys = [k for k in group_keys(ep) if k not in ("noise_pos", "noise_rot")]
    others = [k for k in keys if k != "controller"]
    rows = []
    for values, g in ep.groupby([ep[k].astype(str) for k in keys], sort=False) if keys else [((), ep)]:
        values = values if isinstance(values, tuple) else (values,)
        locked = g["lock_on_step"] >= 0
        k, n = int(locked.sum()), len(g)
        lo, hi = wilson_interval(k, n)
        tip = g.loc[locked, "rmse_pos_mm"]
        row = {**dict(zip(keys, values)), "paths": n, "locked on": f"{k}/{n} [{lo:.3f}, {hi:.3f}]",
               "tip RMSE mm": _q(tip), "tip RMSE deg": _q(g.loc[locked, "rmse_rot_deg"]),
               "worst point mm": _q(g.loc[locked, "rmse_pos_mm_max"]),
               "tip > 2 mm": f"{float(np.mean(tip > 2.0)) if len(tip) else float('nan'):.3f}"}
        ctrl = dict(zip(keys, values)).get("controller")
        if ctrl is not None and ctrl != against:
            mask = np.ones(len(ep), bool)
            for key, v in zip(keys, values):
                if key in others:
                    mask &= ep[key].astype(str).to_numpy() == v
            ref = ep[mask & (ep["controller"].astype(str) == against).to_numpy()]
            if len(ref):
                a = g.set_index("target_id")["rmse_pos_mm"].where(g.set_index("target_id")["lock_on_step"] >= 0, np.inf)
                b = ref.set_index("target_id")["rmse_pos_mm"].where(ref.set_index("target_id")["lock_on_step"] >= 0, np.inf)
                both = a.index.intersection(b.index)
                a, b = a[both].to_numpy(), b[both].to_numpy()
                finite = np.isfinite(a) & np.isfinite(b)
                c = paired_comparison(a[finite], b[finite])
                row[f"paired vs {against} (mm)"] = (f"{c['median_diff']:+.3f} [{c['ci_low']:+.3f}, {c['ci_high']:+.3f}], "
                                                    f"{c['wins']}/{c['losses']} of {c['n']}, p={c['p_value']:.2g}"
                                                    + (f"; {int((~finite).sum())} pairs with a no-lock" if (~finite).any() else ""))
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--against", default="broyden", help="the controller the others are paired with")
    args = ap.parse_args(argv)
    ep = load(args.paths, failed="warn")
    with pd.option_context("display.max_rows", None, "display.max_columns", None, "display.width", 300,
                           "display.max_colwidth", 80):
        print(table(ep, args.against).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
