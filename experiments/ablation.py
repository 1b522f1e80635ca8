"""Each controller mechanism on and off, on every scenario, on the same targets (paired).

    python experiments/ablation.py run --out multirun/ablation --seeds 1000 --jobs 13
    python experiments/ablation.py table multirun/ablation            # or the combined episodes.parquet
    python experiments/ablation.py combine multirun/ablation          # after an interrupted run

``run`` starts one ``kmfjax -m experiment=compare`` multirun per variant (the default
``controller=kmf``, the default with one mechanism switched off or changed, the paper's KMF
and the baselines), each over every scenario and seed, as parallel processes (one GPU can
hold them all: JAX's preallocation is switched off), then combines every episode into
``<out>/episodes.parquet`` with a ``variant`` column. ``table`` prints, per scenario, each
variant's success with its Wilson 95% interval, the paired difference in success against the
default on the same targets (with a 95% interval from the paired normal approximation) and
the median steps with quartiles (failures counted at the budget).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

SCENARIOS = ("nominal", "tracker_noise", "tracker_noise_2mm", "tracker_dropout", "gravity", "soft_servo", "friction",
             "joint_limits", "link_change", "link_change_mid")

#: label -> overrides; "kmf" is the default the others are compared with.
VARIANTS = {
    "kmf": [],
    "free_weights": ["controller.weights=free"],
    "no_dither": ["controller.dither=0"],
    "explore_6": ["controller.n_explore=6"],
    "fixed_trust": ["controller.trust=fixed"],
    "k12_mem64": ["controller.k=12", "controller.capacity=64"],
    "k24_mem96": ["controller.k=24", "controller.capacity=96"],
    "confirm_1": ["confirm=1"],
    "reexplore_spec": ["controller.n_reexplore=12"],
    "reexplore_fixed": ["controller.n_reexplore=12", "controller.surprise=fixed"],
    "huber": ["controller.robust=huber"],
    "kmf_paper": ["controller=kmf_paper"],
    "broyden": ["controller=broyden"],
    "dls": ["controller=dls"],
}


def run(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false", "KMFJAX_GPUS_PER_JOB": "0"}
    labels = list(args.variants or VARIANTS)
    pending, running = list(labels), {}
    t0 = time.time()
    while pending or running:
        while pending and len(running) < args.jobs:
            label = pending.pop(0)
            over = VARIANTS[label]
            if not any(o.startswith("controller=") for o in over):
                over = ["controller=kmf", *over]  # the compare experiment would sweep every controller
            cmd = [sys.executable, "-m", "kmfjax.app.cli", "-m", "experiment=compare", *over,
                   f"scenario={','.join(args.scenarios)}", f"seed={args.seeds}", f"episodes={args.episodes}",
                   "progress=false", f"engine.chunk_size={args.episodes}", f"hydra.sweep.dir={out / label}"]
            log = open(out / f"{label}.log", "w")
            running[label] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log)
        for label, (proc, log) in list(running.items()):
            if proc.poll() is not None:
                log.close()
                del running[label]
                print(f"{time.time() - t0:7.0f} s  {label}: exit {proc.returncode}", flush=True)
        time.sleep(1.0)
    combine(out, labels).to_parquet(out / "episodes.parquet", index=False)


def combine(out: Path, labels) -> pd.DataFrame:
    from kmfjax.app.store.results import load

    frames = []
    for label in labels:
        if not (out / label).is_dir():
            continue
        df = load(out / label, failed="warn")
        keep = ["scenario", "controller", "seed", "target_id", "success", "steps", "explore_steps",
                "failure_reason", "final_dist_max", "budget"]
        df = df[keep].copy()
        df["failure_reason"] = df["failure_reason"].astype(str)
        df.insert(0, "variant", label)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def wilson(s: int, n: int, z: float = 1.96):
    from kmfjax.analysis.stats import wilson_interval

    return wilson_interval(s, n, z)


def paired_difference(a: np.ndarray, b: np.ndarray, z: float = 1.96):
    """Mean of ``a - b`` (paired 0/1 outcomes) and its 95% normal interval."""
    d = a.astype(float) - b.astype(float)
    m = d.mean()
    se = d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else float("nan")
    return m, m - z * se, m + z * se


def table(df: pd.DataFrame, reference: str = "kmf") -> pd.DataFrame:
    rows = []
    for (scenario, seed), g in df.groupby(["scenario", "seed"], sort=False):
        ref = g[g["variant"] == reference].set_index("target_id")
        for variant, h in g.groupby("variant", sort=False):
            h = h.set_index("target_id")
            n, s = len(h), int(h["success"].sum())
            lo, hi = wilson(s, n)
            steps = np.where(h["success"], h["steps"], h["budget"])
            q1, med, q3 = np.percentile(steps, [25, 50, 75])
            row = {"scenario": scenario, "seed": seed, "variant": variant, "episodes": n, "success": s / n,
                   "ci": f"[{lo:.3f}, {hi:.3f}]", "steps": f"{med:.0f} ({q1:.0f}-{q3:.0f})"}
            if variant != reference and len(ref):
                common = h.index.intersection(ref.index)
                dm, dlo, dhi = paired_difference(h.loc[common, "success"].to_numpy(),
                                                 ref.loc[common, "success"].to_numpy())
                row["vs kmf"] = f"{dm:+.3f} [{dlo:+.3f}, {dhi:+.3f}]"
            reasons = h["failure_reason"].value_counts()
            row["failures"] = ", ".join(f"{k} {v}" for k, v in reasons.items() if k != "none" and v)
            rows.append(row)
    order = {v: i for i, v in enumerate(VARIANTS)}
    out = pd.DataFrame(rows)
    out["_o"] = out["variant"].map(lambda v: order.get(v, len(order)))
    sc = {s: i for i, s in enumerate(SCENARIOS)}
    out["_s"] = out["scenario"].map(lambda s: sc.get(s, len(sc)))
    return out.sort_values(["seed", "_s", "_o"]).drop(columns=["_o", "_s"]).reset_index(drop=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", required=True)
    r.add_argument("--seeds", default="1000", help="comma-separated seeds (0: the training targets)")
    r.add_argument("--episodes", type=int, default=1000)
    r.add_argument("--jobs", type=int, default=len(VARIANTS), help="variants at once")
    r.add_argument("--variants", nargs="*", help=f"labels (default: all of {list(VARIANTS)})")
    r.add_argument("--scenarios", nargs="*", default=list(SCENARIOS))
    c = sub.add_parser("combine", help="(re)write <out>/episodes.parquet from the variants' complete jobs")
    c.add_argument("out")
    t = sub.add_parser("table")
    t.add_argument("path", help="the --out folder of run, or its episodes.parquet")
    t.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args)
        return
    if args.cmd == "combine":
        out = Path(args.out)
        combine(out, [p.name for p in sorted(out.iterdir()) if p.is_dir()]).to_parquet(out / "episodes.parquet", index=False)
        return
    path = Path(args.path)
    df = pd.read_parquet(path / "episodes.parquet" if path.is_dir() else path)
    tab = table(df)
    with pd.option_context("display.width", 250, "display.max_rows", 1000, "display.max_columns", 20):
        print(tab.to_markdown(index=False) if args.markdown else tab.to_string(index=False))
    return tab


if __name__ == "__main__":
    main()
