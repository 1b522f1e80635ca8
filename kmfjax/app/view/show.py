"""``kmfjax-show RUN_DIR|SWEEP_DIR ...``: a finished run's or sweep's tables, and its figures as PNG.

Prints, for the episodes of every complete run under the paths (``kmfjax.app.store.results.load``):

- the jobs that are not complete, if any (``kmfjax.app.store.job_status``);
- for reaching episodes, one row per group: success with its Wilson 95% interval, steps (median and
  quartiles, failures counted at the budget; and the median of the successes), failures by reason, the
  median final distance. Groups are the settings that differ between the episodes (controller, scenario,
  robot, arrangement, joint count, task, and each swept override such as ``controller.k``);
- for tracking episodes (a moving target), their own table instead (``kmfjax.app.view.show_tracking``:
  lock-on, RMSE after it, time within ``sigma``): success and steps mean nothing for a path;
- each run's comparison with the paper, where the run made one (``summary.json``);
- a single run's times (``summary.json``: compiling, loading compiled programs and running, which sum to
  the whole).

``--figures DIR`` writes, for reaching episodes, ``success.png`` (success per group with its interval),
``steps.png`` (the fraction of episodes at the target against the step), ``final_dist.png`` (final distances
against ``sigma``, drawn as a line and a bin edge, so no bin mixes hits and misses) and, for traced runs
(``engine.trace=true``), ``distance.png`` (median distance to the target against the step); for tracking
episodes their own figures instead (``tracking_error.png`` and, traced, ``tracking_paths.png``); each figure
is titled with the paths shown (the run's or the sweep's directory).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from kmfjax.app.store.job_status import run_overrides
from kmfjax.analysis.paper import cell_stats, format_table
from kmfjax.app.store.results import load
from kmfjax.app.store.report import times_line
from kmfjax.app.view.show_tracking import TRACKING_NOTE, tracking_rows, tracking_table, write_tracking_figures

__all__ = ["group_keys", "group_table", "write_figures", "dist_bins", "figure_title", "main", "FIGURES"]

#: The figures ``--figures`` writes for reaching episodes (``distance.png`` only for traced runs).
FIGURES = ("success.png", "steps.png", "final_dist.png", "distance.png")

#: Columns of the episodes table that can tell groups apart, in the order they are shown.
_SETTINGS = ("experiment", "controller", "scenario", "robot", "arrangement", "n_points", "dof", "task", "seed",
             "sigma", "budget", "noise_pos", "noise_rot", "dropout_rate", "latency", "wait")


def group_keys(ep: pd.DataFrame) -> list[str]:
    """The settings that differ between the episodes of ``ep``: the built-in columns of ``_SETTINGS`` and the
    runs' command-line overrides (``controller.k``, ``tracker``, ...), each where it takes several values."""
    overrides: list[str] = []
    for run_dir in ep["run_dir"].unique() if "run_dir" in ep else ():
        overrides += [k for k in run_overrides(run_dir) if k not in overrides and k not in _SETTINGS]
    keys = [k for k in (*_SETTINGS, *overrides) if k in ep.columns]
    keys = [k for k in keys if ep[k].astype(str).nunique() > 1]
    if "arrangement" in keys and "n_points" in keys:  # one tells the other
        keys.remove("n_points")
    return keys


def group_table(ep: pd.DataFrame, keys=None) -> pd.DataFrame:
    """One row per group of ``ep`` (``keys``, default ``group_keys(ep)``): episodes, success and its Wilson 95%
    interval, steps (median, quartiles; failures at the budget), steps of the successes, failures by reason
    and the median final distance."""
    keys = group_keys(ep) if keys is None else list(keys)
    rows = []
    for values, g in _groups(ep, keys):
        s = cell_stats(g)
        reasons = g.loc[~g["success"], "failure_reason"].astype(str).value_counts()
        rows.append({**dict(zip(keys, values)), "episodes": s["episodes"],
                     "success": f"{s['successes']}/{s['episodes']} = {s['success_rate']:.3f}",
                     "CI95": f"[{s['ci_low']:.3f}, {s['ci_high']:.3f}]",
                     "steps": f"{s['steps_median']:.0f} ({s['steps_q25']:.0f}-{s['steps_q75']:.0f})",
                     "steps (successes)": s["steps_success_median"],
                     "failures": ", ".join(f"{k} {v}" for k, v in reasons.items() if v) or "-",
                     "final dist": float(g["final_dist_max"].median())})
    return pd.DataFrame(rows)


def _groups(ep: pd.DataFrame, keys: list[str]):
    """``(values, episodes)`` per group of ``ep`` by ``keys`` (values as strings, in order of appearance)."""
    if not keys:
        yield (), ep
        return
    for values, g in ep.groupby([ep[k].astype(str) for k in keys], sort=False):
        yield (values if isinstance(values, tuple) else (values,)), g


def _labelled(ep: pd.DataFrame, keys: list[str]):
    """``(label, episodes)`` per group: ``"controller=kmf, sigma=0.03"`` (``"all episodes"`` without keys)."""
    for values, g in _groups(ep, keys):
        yield ", ".join(f"{k}={v}" for k, v in zip(keys, values)) or "all episodes", g


def figure_title(ep: pd.DataFrame) -> str:
    """The run directory of ``ep``'s episodes, or the folder that holds all their runs (a sweep's directory)."""
    import os

    dirs = sorted({str(d) for d in ep["run_dir"].unique()}) if "run_dir" in ep else []
    if not dirs:
        return "kmfjax"
    return dirs[0] if len(dirs) == 1 else os.path.commonpath(dirs)


def dist_bins(d, sigmas, n: int = 40) -> np.ndarray:
    """Log-spaced histogram edges over the final distances ``d`` (``sigma`` in the range too) with an edge exactly at
    every ``sigma``: a bin holds distances below a threshold or above it, never both (``[a, b)``, as
    ``numpy.histogram``; success is a distance below sigma)."""
    d = np.clip(np.asarray(d, dtype=float), 1e-6, None)
    sig = sorted({float(s) for s in sigmas if float(s) > 0})
    lo, hi = min(d.min(), *sig), max(d.max(), *sig)
    hi = max(hi, lo * 10)
    width = (np.log10(hi) - np.log10(lo)) / n
    anchor = sig[0] if sig else lo
    k = np.arange(np.floor(np.log10(lo / anchor) / width), np.ceil(np.log10(hi / anchor) / width) + 1)
    edges = anchor * 10.0 ** (width * k)  # k = 0: anchor itself, exactly
    edges = np.union1d(edges, sig)
    if edges[0] > d.min():  # rounding at the ends
        edges = np.concatenate([[d.min()], edges])
    if edges[-1] < d.max():
        edges = np.concatenate([edges, [d.max()]])
    return edges


def write_figures(ep: pd.DataFrame, out_dir, steps: pd.DataFrame | None = None, keys=None,
                  title: str | None = None) -> list[Path]:
    """Write the standard figures of ``ep`` (``FIGURES``) into ``out_dir``; returns their paths. Each figure's title
    (drawn, and the PNG's ``Title``) is ``title``, by default the run's or the sweep's directory (``figure_title``)."""
    import matplotlib

    matplotlib.use("Agg")

    keys = group_keys(ep) if keys is None else list(keys)
    title = figure_title(ep) if title is None else str(title)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    track = tracking_rows(ep)
    paths = _reaching_figures(ep[~track], out, steps, keys, title) if (~track).any() else []
    if track.any():
        tracked = ep[track]
        runs = set(tracked["run_dir"]) if "run_dir" in tracked else set()
        mine = None if steps is None or "run_dir" not in steps else steps[steps["run_dir"].isin(runs)]
        paths += write_tracking_figures(list(_labelled(tracked, keys)), out, steps if mine is None else mine,
                                        _save, title)
    return paths


def _reaching_figures(ep: pd.DataFrame, out: Path, steps: pd.DataFrame | None, keys: list[str],
                      title: str) -> list[Path]:
    """``FIGURES`` of reaching episodes ``ep`` (``steps``: traced runs' steps, any runs')."""
    import matplotlib.pyplot as plt

    from kmfjax.analysis.stats import wilson_interval

    groups = list(_labelled(ep, keys))
    paths = []

    fig, ax = plt.subplots(figsize=(7, 0.45 * len(groups) + 1.2))
    for i, (name, g) in enumerate(groups):
        n, s = len(g), int(g["success"].sum())
        lo, hi = wilson_interval(s, n)
        ax.barh(i, s / n, color="tab:blue", alpha=0.7)
        ax.errorbar(s / n, i, xerr=[[s / n - lo], [hi - s / n]], color="k", capsize=3)
    ax.set_yticks(range(len(groups)), [n for n, _ in groups])
    ax.set_xlim(0, 1)
    ax.invert_yaxis()
    ax.set_xlabel("success (Wilson 95% interval)")
    paths.append(_save(fig, out / "success.png", title))

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, g in groups:
        budget = int(g["budget"].max())
        t = np.arange(budget + 1)
        reached = np.sort(g.loc[g["success"], "steps"].to_numpy())
        ax.step(t, np.searchsorted(reached, t, side="right") / len(g), where="post", label=name)
    ax.set_xlabel("controller step")
    ax.set_ylabel("fraction of episodes at the target")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / "steps.png", title))

    fig, ax = plt.subplots(figsize=(7, 4))
    bins = dist_bins(ep["final_dist_max"], ep["sigma"])
    for name, g in groups:
        ax.hist(g["final_dist_max"].clip(lower=1e-6), bins=bins, histtype="step", label=name)
    for sigma in sorted(set(ep["sigma"])):
        ax.axvline(sigma, color="k", ls="--", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("final distance to the target (worst control point); dashed: sigma, a bin edge")
    ax.set_ylabel("episodes")
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / "final_dist.png", title))

    if steps is not None and "run_dir" in steps:
        steps = steps[steps["run_dir"].isin(set(ep["run_dir"]))]
    if steps is not None and len(steps):
        fig, ax = plt.subplots(figsize=(7, 4))
        worst = steps.groupby(["run_dir", "cell", "episode", "step"], sort=False)["distance"].max().reset_index()
        info = ep[["run_dir", "cell", "episode", *keys]].drop_duplicates()
        worst = worst.merge(info, on=["run_dir", "cell", "episode"], how="inner")
        for name, g in _labelled(worst, keys):
            med = g.groupby("step")["distance"].median()
            ax.plot(med.index, med.to_numpy(), label=name)
        ax.set_yscale("log")
        ax.set_xlabel("controller step")
        ax.set_ylabel("median distance to the target (worst point)")
        ax.legend(fontsize=7)
        paths.append(_save(fig, out / "distance.png", title))
    return paths


def _save(fig, path: Path, title: str) -> Path:
    import matplotlib.pyplot as plt

    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata={"Title": title})
    plt.close(fig)
    return path


def _summaries(ep: pd.DataFrame) -> list[tuple[str, dict]]:
    out = []
    for run_dir in ep["run_dir"].unique():
        f = Path(run_dir) / "summary.json"
        if f.is_file():
            out.append((str(run_dir), json.loads(f.read_text())))
    return out


def main(argv=None) -> int:
    """``kmfjax-show DIR...``: print the tables of finished runs or sweeps (and write their figures).

    Exit status 0, or 2 when no finished run is found under the paths.
    """
    ap = argparse.ArgumentParser(prog="kmfjax-show", description=main.__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="run or sweep directories, or globs")
    ap.add_argument("--figures", metavar="DIR", help="also write the standard figures there as PNG")
    ap.add_argument("--by", nargs="+", metavar="KEY", help="group by these columns instead of the ones that differ")
    args = ap.parse_args(argv)
    try:
        ep = load(args.paths, failed="ignore")
    except FileNotFoundError as e:
        print(f"kmfjax-show: {e}", file=sys.stderr)
        return 2
    keys = args.by if args.by else group_keys(ep)
    missing = [k for k in keys if k not in ep.columns]
    if missing:
        print(f"kmfjax-show: --by {missing}: no such column; the columns are {sorted(map(str, ep.columns))}",
              file=sys.stderr)
        return 2
    bad = ep.attrs.get("failed_jobs", [])
    runs = ep["run_dir"].nunique()
    print(f"{len(ep)} episodes from {runs} finished run(s) under {' '.join(args.paths)}")
    if bad:
        print(f"{len(bad)} job(s) not complete and not in the tables (kmfjax-jobs {' '.join(args.paths)}):")
        for b in bad:
            print(f"  {b['run_dir']}: {b['status']}{': ' + str(b['error']) if b.get('error') else ''}")
    track = tracking_rows(ep)
    by = f" by {', '.join(keys)}" if keys else ""
    with pd.option_context("display.max_rows", None, "display.max_columns", None, "display.width", 250):
        if track.any():  # tracking runs: lock-on, RMSE and time within sigma are their results
            print(f"\nTracking{by} ({TRACKING_NOTE}):")
            print(tracking_table((dict(zip(keys, v)), g) for v, g in _groups(ep[track], keys)).to_string(index=False))
        if (~track).any():
            print(f"\nSuccess and steps{by} (steps: median (q25-q75), failures counted at the budget):")
            print(group_table(ep[~track], keys).to_string(index=False))
        summaries = _summaries(ep)
        for run_dir, s in summaries:
            for name, title in (("paper_comparison", "beside the paper"),
                                ("points_comparison", "more control points against fewer, paired")):
                if s.get(name):
                    print(f"\n{s.get('paper') or s['experiment']} {title} ({run_dir}):")
                    print(format_table(pd.DataFrame(s[name])))
        if runs == 1 and summaries:
            print(f"\nTimes: {times_line(summaries[0][1])}")
    if args.figures:
        steps = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                steps = load(args.paths, table="steps", failed="ignore")
        except FileNotFoundError:
            pass  # not traced: no distance figure
        for path in write_figures(ep, args.figures, steps, keys, title=" ".join(args.paths)):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
