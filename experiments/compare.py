"""Print KMF, KMF in the paper's form, Broyden and DLS side by side per scenario from a ``compare`` multirun.

    kmfjax -m experiment=compare                           # 4 controllers x 10 scenarios, 1,000 targets each
    kmfjax -m experiment=compare scenario=nominal arrangement=robot_sites robot=planar2,arm3,panda7,snake
    python experiments/compare.py multirun/compare          # every compare multirun under it

Columns per controller: success within the budget with its Wilson 95%
interval, median steps of the successful episodes, and the median final
accuracy (largest dq_dist over the control points; sigma is the threshold).
"""

from __future__ import annotations

import argparse

import pandas as pd

from kmfjax.analysis.compare import comparison_table, wide_table
from kmfjax.app.store.results import load


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="multirun folders, run folders or globs")
    ap.add_argument("--long", action="store_true", help="one row per controller instead of side by side")
    args = ap.parse_args(argv)
    df = load(args.paths)
    long = comparison_table(df)
    table = long if args.long else wide_table(long)
    with pd.option_context("display.width", 250, "display.max_columns", 50):
        print(table.to_string(index=False))
    return table


if __name__ == "__main__":
    main()
