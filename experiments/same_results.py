"""Do two trees give the same episodes, bit for bit? A refactor's proof.

Runs a fixed set of small runs (every experiment file, every built-in controller and controller
variant, the scenarios that take other code paths: tracker noise, dropouts, a dynamic plant, a
mid-episode change with a memory reset, float64, a tendon-driven continuum robot on the quasi-static
plant, a tracking episode), all traced, into ``OUT/<name>``; then compares
two such folders table by table (``episodes.parquet`` and ``steps.parquet``, every column but the
timings) and prints one row per run::

    python experiments/same_results.py run OUT_BEFORE        # on the tree before the change
    python experiments/same_results.py run OUT_AFTER         # on the tree after it
    python experiments/same_results.py compare OUT_BEFORE OUT_AFTER
    python experiments/same_results.py run OUT --set budget=25 episodes=5 engine.chunk_size=8   # other sizes

It uses only the top-level API (``kmfjax.compose``, ``kmfjax.run_experiment``), so the same script
runs on both trees. ``--only NAME,...`` runs a subset. Exit status 1 when a compared run differs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

SMALL = ["episodes=4", "budget=30", "engine.chunk_size=4", "engine.trace=true", "progress=false"]

#: name -> overrides (on top of SMALL)
RUNS = {
    "table2": ["experiment=table2"],
    "table4": ["experiment=table4"],
    "robustness": ["experiment=robustness"],
    "smoke": ["experiment=smoke"],
    "far": ["experiment=far"],
    "kmf_paper": ["experiment=robustness", "controller=kmf_paper"],
    "kmf_probe": ["experiment=robustness", "controller=kmf_probe"],
    "kmf_mean": ["experiment=robustness", "controller=kmf_mean"],
    "kmf_end_effector": ["experiment=robustness", "controller=kmf_end_effector"],
    "kmf_per_actuator": ["experiment=robustness", "controller=kmf_per_actuator"],
    "broyden": ["experiment=robustness", "controller=broyden"],
    "dls": ["experiment=robustness", "controller=dls"],
    "kmf_noise": ["experiment=compare", "controller=kmf", "scenario=tracker_noise"],
    "kmf_dropout": ["experiment=compare", "controller=kmf", "scenario=tracker_dropout"],
    "broyden_dropout": ["experiment=compare", "controller=broyden", "scenario=tracker_dropout"],
    "dls_noise": ["experiment=compare", "controller=dls", "scenario=tracker_noise"],
    "kmf_gravity": ["experiment=compare", "controller=kmf", "scenario=gravity"],
    "broyden_gravity": ["experiment=compare", "controller=broyden", "scenario=gravity"],
    "dls_gravity": ["experiment=compare", "controller=dls", "scenario=gravity"],
    "kmf_change_reset": ["experiment=compare", "controller=kmf", "scenario=link_change_mid", "scenario.change_step=10",
                         "scenario.reset_memory=true"],
    "broyden_change": ["experiment=compare", "controller=broyden", "scenario=link_change_mid", "scenario.change_step=10"],
    "kmf_float64": ["experiment=robustness", "engine.dtype=float64"],
    "kmf_tdcr2": ["experiment=continuum", "controller=kmf", "robot=tdcr2", "scenario=nominal"],
    "broyden_tdcr2": ["experiment=continuum", "controller=broyden", "robot=tdcr2", "scenario=nominal"],
    "kmf_circle": ["experiment=tracking", "controller=kmf", "task=circle", "scenario=nominal"],
    "dls_tdcr2": ["experiment=continuum", "controller=dls", "robot=tdcr2", "scenario=nominal"],
    "kmf_pulse": ["experiment=compare", "controller=kmf", "robot.actuator=motor", "plant.mode=pulse"],
}

#: Columns that hold times (they differ between any two runs).
TIMING = ("wall_s", "chunk_wall_s", "compile_s")


def run(out: Path, only=None, extra=()) -> None:
    import kmfjax

    out.mkdir(parents=True, exist_ok=True)
    names = [n for n in RUNS if not only or n in only]
    for i, name in enumerate(names, 1):
        t0 = time.perf_counter()
        cfg = kmfjax.compose([*RUNS[name], *SMALL, *extra])
        kmfjax.run_experiment(cfg, out / name)
        print(f"[{i}/{len(names)}] {name}: {time.perf_counter() - t0:.0f} s", flush=True)


def _table(path: Path) -> pd.DataFrame | None:
    if not path.exists():
        return None
    df = pd.read_parquet(path)
    return df.drop(columns=[c for c in df.columns if c in TIMING])


def _same(a: pd.DataFrame, b: pd.DataFrame) -> tuple[bool, str]:
    if list(a.columns) != list(b.columns):
        return False, f"columns differ: {sorted(set(a.columns) ^ set(b.columns))}"
    if len(a) != len(b):
        return False, f"{len(a)} vs {len(b)} rows"
    bad = []
    for c in a.columns:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if x.dtype.kind == "f" and y.dtype.kind == "f":
            # bit for bit: the same bytes (NaN where NaN)
            same = np.array_equal(x.view(np.uint8 if x.itemsize == 1 else f"u{x.itemsize}"),
                                  y.view(np.uint8 if y.itemsize == 1 else f"u{y.itemsize}")) and x.dtype == y.dtype
        else:
            same = bool((a[c].astype(str) == b[c].astype(str)).all())
        if not same:
            bad.append(c)
    return not bad, (f"differ in {bad[:6]}{' ...' if len(bad) > 6 else ''}" if bad else "")


def compare(before: Path, after: Path) -> int:
    rows, failed = [], 0
    for name in RUNS:
        for table in ("episodes", "steps"):
            a, b = _table(before / name / f"{table}.parquet"), _table(after / name / f"{table}.parquet")
            if a is None or b is None:
                rows.append((name, table, "-", "missing" if (a is None) != (b is None) else "not run"))
                failed += (a is None) != (b is None)
                continue
            same, why = _same(a, b)
            failed += not same
            rows.append((name, table, len(a), "identical" if same else why))
    width = max(len(r[0]) for r in rows)
    print(f"| {'run':{width}} | table | rows | result |")
    print(f"| {'-' * width} | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]:{width}} | {r[1]} | {r[2]} | {r[3]} |")
    eps = sum(r[2] for r in rows if r[1] == "episodes" and r[2] != "-")
    print(f"\n{eps} episodes in {sum(r[1] == 'episodes' and r[2] != '-' for r in rows)} runs; "
          f"{failed} table(s) differ")
    return 1 if failed else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the fixed set into OUT")
    r.add_argument("out", type=Path)
    r.add_argument("--only", default="", help="comma-separated run names (default: all)")
    r.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="overrides after the small size, e.g. budget=25 episodes=5 engine.chunk_size=8 (a budget "
                        "and a batch that run in a larger bucket)")
    c = sub.add_parser("compare", help="compare two folders written by `run`")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    a = p.parse_args(argv)
    if a.cmd == "run":
        only = [s for s in a.only.split(",") if s]
        unknown = sorted(set(only) - set(RUNS))
        if unknown:
            p.error(f"unknown run(s) {unknown}; known: {', '.join(RUNS)}")
        run(a.out, only, a.set)
        return 0
    return compare(a.before, a.after)


if __name__ == "__main__":
    sys.exit(main())
