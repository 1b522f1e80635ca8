"""Are two trees' (or two settings') results statistically the same? The proof for a change that alters rounding.

A change that fuses, unrolls or reorders arithmetic changes the last bits, and the closed loop then makes
other episodes; what must hold is the distribution. This script runs three jobs on the *test* targets
(``seed=1000``) and compares two such folders paired, target by target:

- ``robustness``: the README's main job (continuum9, 3 points, random targets);
- ``tdcr2``: ``experiment=continuum robot=tdcr2 scenario=nominal`` (a tendon-driven continuum robot);
- ``circle``: ``experiment=tracking task=circle`` (a 10 cm circle at continuum9's tip)::

    python experiments/same_statistics.py run OUT_A [--episodes 1000] [--only robustness] [-- OVERRIDE ...]
    python experiments/same_statistics.py run OUT_B ... (the other tree, or other overrides)
    python experiments/same_statistics.py compare OUT_A OUT_B

``compare`` prints, per job: success of each with its Wilson 95% interval, the discordant pairs (targets
reached by one only), median steps with quartiles (failures counted at the budget), and for the tracking
job the tip's RMSE after lock-on (median over episodes). The verdict is the cost issue's: each success
rate inside the other's Wilson interval, median steps within 1, the tip RMSE within 2%. Exit status 1
when a job fails it. It uses only the command line (``python -m kmfjax.app.cli``), so it runs on any tree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

#: name -> the job's overrides (seed and size are added)
JOBS = {
    "robustness": ["experiment=robustness"],
    "tdcr2": ["experiment=continuum", "controller=kmf", "robot=tdcr2", "scenario=nominal"],
    "circle": ["experiment=tracking", "controller=kmf", "task=circle", "scenario=nominal"],
}
TEST_SEED = 1000


def run(out: Path, episodes: int, only, overrides) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name in only or JOBS:
        cmd = [sys.executable, "-m", "kmfjax.app.cli", *JOBS[name], f"seed={TEST_SEED}", f"episodes={episodes}",
               "progress=false", *overrides, f"hydra.run.dir={out / name}"]
        print("$", " ".join(cmd[1:]), flush=True)
        proc = subprocess.run(cmd, env=os.environ.copy())
        if proc.returncode:
            raise SystemExit(f"{name}: the run failed (exit {proc.returncode})")


def wilson(s: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    p = s / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # At 0 or n successes the bound is exactly 0 or 1 (c - h, c + h round a few ulps inside it).
    return (0.0 if s == 0 else max(0.0, c - h), 1.0 if s == n else min(1.0, c + h))


def _steps(ep: pd.DataFrame, budget: int) -> np.ndarray:
    return np.where(ep["success"], ep["steps"], budget).astype(float)


def compare_job(a_dir: Path, b_dir: Path) -> tuple[bool, list[str]]:
    a, b = pd.read_parquet(a_dir / "episodes.parquet"), pd.read_parquet(b_dir / "episodes.parquet")
    budget = int(json.loads((a_dir / "summary.json").read_text())["budget"])
    key = [c for c in ("cell", "episode") if c in a.columns]
    a, b = a.sort_values(key).reset_index(drop=True), b.sort_values(key).reset_index(drop=True)
    if len(a) != len(b) or not (a[key].to_numpy() == b[key].to_numpy()).all():
        return False, [f"the runs hold other episodes ({len(a)} against {len(b)})"]
    tracking = "rmse_pos_mm" in a.columns
    lines, ok = [], True
    sa, sb, n = int(a["success"].sum()), int(b["success"].sum()), len(a)
    wa, wb = wilson(sa, n), wilson(sb, n)
    inside = wa[0] <= sb / n <= wa[1] and wb[0] <= sa / n <= wb[1]
    ok &= inside
    only_a = int((a["success"] & ~b["success"]).sum())
    only_b = int((~a["success"] & b["success"]).sum())
    lines.append(f"success {sa}/{n} [{wa[0]:.3f}, {wa[1]:.3f}] against {sb}/{n} [{wb[0]:.3f}, {wb[1]:.3f}]; "
                 f"reached by one only: {only_a} and {only_b}; {'each inside the other' if inside else 'OUTSIDE'}")
    if not tracking:
        qa, qb = (np.quantile(_steps(x, budget), [0.25, 0.5, 0.75]) for x in (a, b))
        close = abs(qa[1] - qb[1]) <= 1
        ok &= close
        same = float(np.mean(a["steps"].to_numpy() == b["steps"].to_numpy()))
        lines.append(f"steps median {qa[1]:.0f} (q25 {qa[0]:.0f}, q75 {qa[2]:.0f}) against {qb[1]:.0f} "
                     f"(q25 {qb[0]:.0f}, q75 {qb[2]:.0f}); {same:.1%} of episodes the same steps; "
                     f"{'within 1' if close else 'NOT within 1'}")
    else:
        locked = (a["lock_on_step"] >= 0) & (b["lock_on_step"] >= 0)
        ra, rb = (float(np.median(x.loc[locked, "rmse_pos_mm"])) for x in (a, b))
        close = abs(ra - rb) <= 0.02 * max(ra, rb)
        ok &= close
        lines.append(f"tip RMSE after lock-on, median of {int(locked.sum())} paired episodes: {ra:.3f} mm against "
                     f"{rb:.3f} mm ({(rb - ra) / ra:+.1%}); {'within 2%' if close else 'NOT within 2%'}")
    return ok, lines


def compare(a_root: Path, b_root: Path) -> int:
    failed = 0
    for name in JOBS:
        a, b = a_root / name, b_root / name
        if not (a / "episodes.parquet").is_file() or not (b / "episodes.parquet").is_file():
            print(f"{name}: not run in both")
            continue
        ok, lines = compare_job(a, b)
        failed += not ok
        print(f"{name}: {'statistically the same' if ok else 'DIFFERENT'}")
        for line in lines:
            print(f"  {line}")
    return 1 if failed else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the three jobs on the test targets into OUT")
    r.add_argument("out", type=Path)
    r.add_argument("--episodes", type=int, default=1000)
    r.add_argument("--only", default="", help=f"comma-separated jobs (default: all of {', '.join(JOBS)})")
    c = sub.add_parser("compare", help="compare two folders written by `run`, paired on the targets")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    argv = list(sys.argv[1:] if argv is None else argv)
    # The overrides after "--" (argparse's subcommands do not take them through a positional).
    overrides = argv[argv.index("--") + 1:] if "--" in argv else []
    a = p.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    a.overrides = overrides
    if a.cmd == "run":
        only = [s for s in a.only.split(",") if s]
        unknown = sorted(set(only) - set(JOBS))
        if unknown:
            p.error(f"unknown job(s) {unknown}; known: {', '.join(JOBS)}")
        run(a.out, a.episodes, only, a.overrides)
        return 0
    return compare(a.a, a.b)


if __name__ == "__main__":
    sys.exit(main())
