"""A run's report: ``summary.json`` (the whole run and every cell) and the lines printed at its end."""

from __future__ import annotations

import json
import logging

import jax
import pandas as pd

from kmfjax.analysis.paper import cell_stats, format_table, paper_table, points_table
from kmfjax.analysis.tracking import summarise
from kmfjax.app.config.plan import Plan

__all__ = ["summary", "paragraph", "paper_comparisons"]

log = logging.getLogger("kmfjax")


def summary(p: Plan, ep: pd.DataFrame, cells_wall: list[float], run_s: float, compile_s: float) -> dict:
    """The summary of a run's episodes ``ep``: the whole run (success with a Wilson 95% interval, step
    quantiles, failure reasons, throughput) and each cell (with its wall time ``cells_wall``).

    Times (seconds): ``wall_s`` is the run in this process, from the plan to the summary (``run_s``; what
    the progress bar shows, give or take the plan's second); ``chunks_wall_s`` is the time inside the
    episode programs (every chunk, compiling the first one included, earlier attempts of a resumed run
    included: ``manifest.json``), which ``episodes_per_s`` and ``controller_steps_per_s`` divide by;
    ``compile_s`` is the part of ``wall_s`` spent tracing, compiling or loading programs from the
    compilation cache (``kmfjax.engine.compile_time``). A cell's ``wall_s`` is its chunks'.
    """
    total = cell_stats(ep)
    wall = float(sum(cells_wall))
    cells = []
    for cell, w in zip(p.cells, cells_wall):
        g = ep[ep["cell"] == cell.index]
        cells.append({"cell": cell.index, "arrangement": cell.arrangement, "points": list(cell.sites),
                      "dof": cell.dof, "task": cell.task, "wall_s": w, **cell_stats(g),
                      **({"tracking": summarise(g)} if "lock_on_step" in g else {})})
    out = {
        "experiment": p.experiment,
        "scenario": p.scenario,
        "robot": str(ep["robot"].iloc[0]),
        "controller": p.label,
        "seed": p.seed,
        "sigma": float(p.episode.sigma),
        "budget": int(p.episode.budget),
        **total,
        "failure_reasons": {str(k): int(v) for k, v in ep["failure_reason"].value_counts().items() if v and k != "none"},
        "final_dist_max_median": float(ep["final_dist_max"].median()),
        "wall_s": float(run_s),
        "chunks_wall_s": wall,
        "compile_s": float(compile_s),
        "episodes_per_s": len(ep) / wall if wall > 0 else float("nan"),
        "controller_steps_per_s": float(ep["steps"].sum()) / wall if wall > 0 else float("nan"),
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
        "cells": cells,
    }
    if "lock_on_step" in ep:  # a tracking run (kmfjax.analysis.tracking)
        out["tracking"] = summarise(ep)
    return out


def paragraph(s: dict) -> str:
    """The run's summary ``s`` in one paragraph (printed at the end of a run)."""
    return (f"{s['experiment']}: {s['robot']}, controller {s['controller']}, {len(s['cells'])} cell(s), "
            f"{s['episodes']} episodes: success {s['successes']}/{s['episodes']} = {s['success_rate']:.3f} "
            f"[Wilson 95% {s['ci_low']:.3f}, {s['ci_high']:.3f}] within {s['budget']} steps at sigma {s['sigma']}; "
            f"steps median {s['steps_median']:.0f} (q25 {s['steps_q25']:.0f}, q75 {s['steps_q75']:.0f}, failures "
            f"counted at the budget); failures by reason {s['failure_reasons'] or {}}; "
            f"{s['wall_s']:.1f} s on {s['backend']} in all{_compiling(s)}; in the episode programs "
            f"{s.get('chunks_wall_s', s['wall_s']):.1f} s = {s['episodes_per_s']:.1f} episodes/s, "
            f"{s['controller_steps_per_s']:.0f} controller steps/s.{_tracking(s)}")


def _tracking(s: dict) -> str:
    t = s.get("tracking")
    if not t:
        return ""
    q = lambda v, u: f"{v[1]:.2f} {u} (q25 {v[0]:.2f}, q75 {v[2]:.2f})"  # noqa: E731
    return (f" Tracking: {t['locked_on']}/{t['episodes']} locked on (every point within lock_mm and lock_deg "
            f"for 10 frames; median frame {t['lock_on_step_median']:.0f}); after lock-on the tip's RMSE "
            f"{q(t['rmse_pos_mm'], 'mm')} and {q(t['rmse_rot_deg'], 'deg')}.")


def _compiling(s: dict) -> str:
    c = s.get("compile_s")
    return "" if c is None else f" ({c:.1f} s of it tracing, compiling or loading programs)"




def paper_comparisons(paper: str, ep: pd.DataFrame) -> dict:
    """The comparison with the paper's result ``paper`` (and, for Table 4, the paired multi-point table),
    logged and returned as the summary's ``paper_comparison`` / ``points_comparison``."""
    table = paper_table(paper, ep)
    out = {"paper_comparison": json.loads(table.to_json(orient="records"))}
    log.info("%s beside the paper (steps: median over episodes, failures at the budget):\n%s", paper,
             format_table(table))
    if paper == "table4":
        pts = points_table(ep)
        out["points_comparison"] = json.loads(pts.to_json(orient="records"))
        if len(pts):
            log.info("more control points against fewer, seed by seed (diff: median of the paired step "
                     "differences, bootstrap 95%% interval; p: Wilcoxon signed-rank):\n%s", format_table(pts))
    return out
