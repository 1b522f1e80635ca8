"""Results as pandas tables: one row per episode, optional per-step traces, and loading runs."""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from kmfjax.control.episode import PHASES, REASONS
from kmfjax.analysis.tracking import METRICS, tracking_metrics
from kmfjax.app.store.job_status import expand
from kmfjax.app.store.job_status import jobs as _jobs
from kmfjax.app.store.job_status import run_overrides

__all__ = ["episodes_frame", "tracking_columns", "steps_frame", "load", "run_overrides", "FailedJobsWarning"]


def episodes_frame(results: Mapping[str, np.ndarray], meta: Mapping | None = None, first_index: int = 0) -> pd.DataFrame:
    """One row per episode from ``run_episodes`` output.

    Columns: ``episode``, ``success``, ``steps``, ``explore_steps``,
    ``discovery_steps``, ``failure_reason`` (``episode.REASONS``: none, budget, numerical,
    tracker, unsettled),
    ``final_dist_<i>`` per control point, ``final_dist_max``, ``final_q<j>`` (joint
    positions at the end, for plots), the plant mode's own (``PlantMode.result_columns``: a quasi-static
    plant's ``unsettled_steps``), ``wall_s``, plus
    one constant column per ``meta`` item (experiment, robot, seed, ...).
    """
    B = len(results["success"])
    df = pd.DataFrame(
        {
            "episode": np.arange(first_index, first_index + B),
            "success": np.asarray(results["success"], bool),
            "steps": np.asarray(results["steps"], int),
            "explore_steps": np.asarray(results["explore_steps"], int),
            "discovery_steps": np.asarray(results["discovery_steps"], int),
            "failure_reason": pd.Categorical([REASONS[int(r)] for r in results["reason"]], categories=list(REASONS)),
        }
    )
    fd = np.asarray(results["final_dist"])
    for i in range(fd.shape[1]):
        df[f"final_dist_{i}"] = fd[:, i]
    df["final_dist_max"] = fd.max(axis=1)
    if "final_q" in results:
        fq = np.asarray(results["final_q"])
        for j in range(fq.shape[1]):
            df[f"final_q{j}"] = fq[:, j]
    from kmfjax.sim.plants import result_columns  # here: reading results needs no MJX

    for key in result_columns():  # the plant modes' own (a quasi-static plant's unsettled_steps)
        if key in results:
            v = np.asarray(results[key])
            df[key] = v.astype(int) if np.issubdtype(v.dtype, np.integer) else v
    if "wall_s" in results:
        df["wall_s"] = np.asarray(results["wall_s"])
    for k, v in (meta or {}).items():
        df[k] = v
    return df


def tracking_columns(track: Mapping[str, np.ndarray], sigma: float, lock_mm: float, lock_deg: float) -> dict:
    """The episode table's tracking columns from a tracking run's ``track`` errors (``pos``, ``rot``, ``dist``,
    each ``(B, T, n)``; ``kmfjax.engine.tracking``), by ``kmfjax.analysis.tracking.tracking_metrics``:
    ``lock_on_step`` (-1: never), ``within_sigma``, the tip's (the last point's) ``rmse_pos_mm``,
    ``rmse_rot_deg``, ``max_pos_mm``, ``max_rot_deg``, the same per point ``<metric>_<i>``, the worst
    point's ``rmse_pos_mm_max`` and ``rmse_rot_deg_max``, and the tip's error at every frame as arrays,
    ``tip_pos_mm`` and ``tip_rot_deg`` (float32, for the error against time)."""
    met = tracking_metrics(track["pos"], track["rot"], track["dist"], sigma, lock_mm, lock_deg)
    cols = {"lock_on_step": met["lock_on"].astype(int), "within_sigma": met["within_sigma"]}
    for k in METRICS:
        cols[k] = met[k][:, -1]
    for k in METRICS:
        for i in range(met[k].shape[1]):
            cols[f"{k}_{i}"] = met[k][:, i]
    for k in ("rmse_pos_mm", "rmse_rot_deg"):
        cols[f"{k}_max"] = met[k].max(axis=1)
    cols["tip_pos_mm"] = list((np.asarray(track["pos"])[:, :, -1] * 1e3).astype(np.float32))
    cols["tip_rot_deg"] = list(np.degrees(np.asarray(track["rot"])[:, :, -1]).astype(np.float32))
    return cols


#: Per-point trace arrays ``(B, T, n)`` and the columns they become.
_POINT_COLUMNS = {"dist": "distance", "true_dist": "true_distance", "lost": "lost", "surprise": "surprise",
                  "threshold": "threshold"}
#: Per-step trace arrays ``(B, T)`` (repeated on every point's row).
_STEP_COLUMNS = ("residual", "step_size", "radius", "memory")


def steps_frame(results: Mapping[str, np.ndarray], first_index: int = 0, point_names=None) -> pd.DataFrame:
    """Long table of traces: one row per (episode, step, point).

    Columns: ``episode``, ``step``, ``point``, ``distance`` (as the controller observed it, before
    the step's command), ``phase`` (``episode.PHASES``, ``hold`` on a frame where the controller
    held), the joint positions ``q0..q{m-1}`` at the end of the step (for plots) and, where the
    trace has them: ``true_distance`` (without tracker noise), ``lost`` (the tracker lost the
    point), KMF's diagnostics ``surprise`` and ``threshold`` (the discrepancy test of the last
    exploitation step, 0 where none was judged), ``residual``, ``step_size``, ``radius``
    (the joint-step bound in use), ``memory`` (observations held), and ``neighbours_explore``,
    ``neighbours_exploit`` and ``neighbour_age`` (how many of the exploitation step's neighbours
    were recorded after an exploration or an exploitation command, and their median age in
    steps; -1 on other steps).
    """
    tr = results["trace"]
    dist = np.asarray(tr["dist"])  # (B, T, n)
    B, T, n = dist.shape
    q = np.asarray(tr["q"])  # (B, T, m)
    phase = np.asarray(tr["phase"])  # (B, T)
    names = list(point_names) if point_names is not None else list(range(n))
    ep = np.repeat(np.arange(first_index, first_index + B), T * n)
    stp = np.tile(np.repeat(np.arange(T), n), B)
    pt = np.tile(np.asarray(names, dtype=object), B * T)
    df = pd.DataFrame({"episode": ep, "step": stp, "point": pt})
    for key, col in _POINT_COLUMNS.items():
        if key in tr:
            df[col] = np.asarray(tr[key]).reshape(-1)
    df["phase"] = pd.Categorical.from_codes(np.repeat(phase.reshape(-1), n), categories=list(PHASES))
    for key in _STEP_COLUMNS:
        if key in tr:
            df[key] = np.repeat(np.asarray(tr[key]).reshape(-1), n)
    if "neighbour_source" in tr:
        src = np.asarray(tr["neighbour_source"])  # (B, T, k), -1 where none
        age = np.asarray(tr["neighbour_age"]).astype(float)
        used = src >= 0
        df["neighbours_explore"] = np.repeat(np.sum(src == PHASES.index("exploration"), axis=-1).reshape(-1), n)
        df["neighbours_exploit"] = np.repeat(np.sum(src == PHASES.index("exploitation"), axis=-1).reshape(-1), n)
        with warnings.catch_warnings():  # all-NaN rows (no neighbours used) are set to -1 below
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.where(used.any(-1), np.nanmedian(np.where(used, age, np.nan), axis=-1), -1.0)
        df["neighbour_age"] = np.repeat(np.nan_to_num(med, nan=-1.0).reshape(-1), n)
    qrep = np.repeat(q.reshape(B * T, -1), n, axis=0)
    for j in range(q.shape[-1]):
        df[f"q{j}"] = qrep[:, j]
    if "target" in tr:  # a tracking run: where each point should be, where it is, and its errors
        for name, key in (("target", "target"), ("true", "pose")):
            t = _translation(np.asarray(tr[key], np.float64)).reshape(-1, 3)
            for a, axis in enumerate("xyz"):
                df[f"{name}_{axis}"] = t[:, a]
        df["pos_err_mm"] = 1e3 * np.asarray(results["track"]["pos"]).reshape(-1)
        df["rot_err_deg"] = np.degrees(np.asarray(results["track"]["rot"])).reshape(-1)
    if "qpos" in tr:  # a quasi-static plant's backbone (MuJoCo qpos), for pictures
        qp = np.repeat(np.asarray(tr["qpos"]).reshape(B * T, -1), n, axis=0)
        for j in range(qp.shape[-1]):
            df[f"qpos{j}"] = qp[:, j]
    return df


def _translation(dq: np.ndarray) -> np.ndarray:
    """``(..., 3)`` the translation of DQs ``(..., 8)``: ``2 d r*`` (float64 NumPy)."""
    r, d = dq[..., :4], dq[..., 4:]
    w1, v1 = d[..., :1], d[..., 1:]
    w2, v2 = r[..., :1], -r[..., 1:]
    return 2.0 * (w1 * v2 + w2 * v1 + np.cross(v1, v2))


def _parquet_files(paths: Iterable, table: str) -> list[Path]:
    files = []
    for m in expand(paths):
        if m.is_dir():
            files += sorted(m.rglob(f"{table}.parquet"))
        elif m.is_file() and m.suffix == ".parquet":
            files.append(m)
    return sorted(set(files))


class FailedJobsWarning(UserWarning):
    """Raised as a warning by :func:`load` when some jobs of what it loads are not complete."""


def _describe(bad: pd.DataFrame) -> str:
    lines = []
    for r in bad.itertuples(index=False):
        what = r.error if r.status == "failed" else (
            f"{r.episodes_done} of {r.episodes_total} episodes stored" if r.status == "unfinished" else "no run directory")
        lines.append(f"  {r.run_dir}: {r.status} ({what})")
    return "\n".join(lines)


def load(path_or_glob, table: str = "episodes", failed: str = "warn") -> pd.DataFrame:
    """One DataFrame of every complete run under ``path_or_glob`` (a run directory, a multirun directory, a glob or a list).

    ``table`` is ``"episodes"`` (``episodes.parquet``) or ``"steps"``. Each
    run's rows get ``run_dir`` and one column per command-line override of
    that run (``.hydra/overrides.yaml``), such as ``controller.k``, unless
    the table already has a column of that name (``seed``, ``sigma``, ...).

    Jobs that are not complete (failed, unfinished or never started; see
    ``kmfjax.app.store.job_status.jobs``) are not dropped silently: they are listed in
    ``df.attrs["failed_jobs"]`` (dicts with ``run_dir``, ``job``, ``status``,
    ``error`` and the job's overrides) and, with ``failed="warn"`` (default),
    in a :class:`FailedJobsWarning`; ``failed="raise"`` raises ``RuntimeError``
    instead, ``failed="ignore"`` only fills the attribute. Parquet files given
    by path are read as they are.
    """
    if table not in ("episodes", "steps"):
        raise ValueError(f"table must be 'episodes' or 'steps', got {table!r}")
    if failed not in ("warn", "raise", "ignore"):
        raise ValueError(f"failed must be 'warn', 'raise' or 'ignore', got {failed!r}")
    paths = [path_or_glob] if isinstance(path_or_glob, (str, Path)) else list(path_or_glob)
    status = _jobs(paths)
    bad = status[status["status"] != "complete"]
    if len(bad) and failed == "raise":
        raise RuntimeError(f"{len(bad)} of {len(status)} jobs are not complete:\n{_describe(bad)}")
    skip = set(map(Path, bad["run_dir"]))  # complete runs (and parquet files named by path) are read
    files = [f for f in _parquet_files(paths, table) if f.parent not in skip]
    if not files:
        listing = f"; {len(bad)} job(s) not complete:\n{_describe(bad)}" if len(bad) else ""
        raise FileNotFoundError(f"no {table}.parquet under {[str(p) for p in paths]}{listing}")
    if len(bad) and failed == "warn":
        warnings.warn(f"{len(bad)} of {len(status)} jobs are not complete and are not in the table "
                      f"(df.attrs['failed_jobs']):\n{_describe(bad)}", FailedJobsWarning, stacklevel=2)
    frames = []
    for f in files:
        df = pd.read_parquet(f)
        run_dir = f.parent
        for k, v in run_overrides(run_dir).items():
            if k not in df.columns:
                df[k] = v
        df["run_dir"] = str(run_dir)
        frames.append(df)
    out = pd.concat(frames, ignore_index=True)
    keep = [c for c in bad.columns if c not in ("episodes_done", "episodes_total", "chunks_done", "chunks_total")]
    out.attrs["failed_jobs"] = [{k: (None if pd.isna(v) else v) for k, v in r.items()}
                                for r in bad[keep].astype(object).to_dict("records")]
    return out
