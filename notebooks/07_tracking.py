# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---


# %% [markdown]
# # Tracking: following a moving target
#
# Reads a tracking run (`kmfjax experiment=tracking controller=kmf task=circle`: the tip of continuum9
# follows a 10 cm circle at 2 mm per frame, its orientation held, `budget` frames with no stop on
# success), or the whole `tracking` multirun (`MULTIRUN = True`: controllers x paths x scenarios), and
# shows per group the tracking table (`kmfjax.app.view.show_tracking.tracking_table`, as `kmfjax-show` prints
# it: lock-on, then the tip's RMSE after lock-on), the tip's position error against the frame (median
# and quartiles), and for traced runs the desired and followed paths of the tip in 3D, and the
# per-episode tip RMSE. Where the run is missing under `DATA` it is run first (1,000 paths at full size;
# `kmfjax-render RUN --episode N` draws one episode frame by frame, the moving target with its paths).

# %% tags=["parameters"]
DATA = "outputs/notebooks"  # the run (or multirun) is DATA/tracking
EPISODES = None  # None: the experiment's 1,000 paths per job
SWEEP = []  # extra overrides, e.g. ["task=waypoints", "arrangement=three"] or, with MULTIRUN, ["controller=kmf,dls"]
MULTIRUN = False  # True: DATA/tracking is a multirun (kmfjax -m experiment=tracking ...)
PATHS = 3  # episodes drawn in 3D

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

import kmfjax
from kmfjax.app.view.notebook import parameters, save_figure
from kmfjax.app.view.show import group_keys
from kmfjax.app.view.show_tracking import tracking_table

DATA, EPISODES, SWEEP, MULTIRUN, PATHS = parameters(DATA=DATA, EPISODES=EPISODES, SWEEP=SWEEP, MULTIRUN=MULTIRUN,
                                                    PATHS=PATHS).values()
size = [] if EPISODES is None else [f"episodes={int(EPISODES)}"]
one = [] if MULTIRUN else ["controller=kmf", "task=circle"]  # one cell; the multirun sweeps the experiment's own
run_dir = kmfjax.ensure_run(Path(DATA) / "tracking", ["experiment=tracking", *one, "engine.trace=true", *size, *SWEEP],
                            multirun=bool(MULTIRUN))
df = kmfjax.load(run_dir)
keys = list(dict.fromkeys(k for k in ("controller", "task", "scenario", *group_keys(df)) if k in df))
groups = [(dict(zip(keys, v if isinstance(v, tuple) else (v,))), g)
          for v, g in df.groupby([df[k].astype(str) for k in keys], sort=False)]
table = tracking_table(groups)
table

# %% [markdown]
# The tip's position error against the frame (the true pose, no tracker noise): the median over the
# episodes of each group and its quartile band; the dotted line is the group's median lock-on frame
# (every control point within 5 mm and 5 degrees), from which the table's RMSEs are taken.

# %%
def label(values: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items())


def frames_of(column) -> np.ndarray:
    """``(episodes, frames)`` of a list column, padded with NaN where the episodes' lengths differ."""
    rows = [np.asarray(v, float) for v in column]
    out = np.full((len(rows), max(len(r) for r in rows)), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


fig, ax = plt.subplots(figsize=(8, 4))
for values, g in groups:
    err = frames_of(g["tip_pos_mm"])
    q25, med, q75 = np.nanquantile(err, [0.25, 0.5, 0.75], axis=0)
    t = np.arange(err.shape[1])
    line, = ax.plot(t, med, label=f"{label(values)} ({len(g)} episodes)")
    ax.fill_between(t, q25, q75, color=line.get_color(), alpha=0.2)
    locked = g.loc[g["lock_on_step"] >= 0, "lock_on_step"]
    if len(locked):
        ax.axvline(float(locked.median()), color=line.get_color(), ls=":", lw=1)
ax.set_yscale("log")
ax.set_xlabel("frame (controller step)")
ax.set_ylabel("tip position error (mm)")
ax.legend(fontsize=7)
fig.tight_layout()
save_figure(fig, DATA, "07_tracking_error")
plt.show()

# %% [markdown]
# The desired (dashed) and followed (solid) paths of the tip for the first episodes of the first traced
# run, with the lock-on frame marked (a dot) where the episode locked on. The followed path is the true
# position (`true_x..z` of `steps.parquet`), the desired one the target's at that frame (`target_x..z`).

# %%
steps_files = sorted(Path(run_dir).rglob("steps.parquet"))
if steps_files:
    first = steps_files[0]
    eps = pd.read_parquet(first.parent / "episodes.parquet").sort_values(["cell", "episode"])
    picked = eps.head(int(PATHS))
    steps = pd.read_parquet(first, filters=[("episode", "in", [int(e) for e in picked["episode"]])])
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for _, ep in picked.iterrows():
        tip = str(ep["points"]).split(",")[-1]  # the last control point
        r = steps[(steps["episode"] == ep["episode"]) & (steps["cell"] == ep["cell"]) & (steps["point"] == tip)]
        r = r.sort_values("step")
        want, = ax.plot(r["target_x"], r["target_y"], r["target_z"], "--", lw=1)
        ax.plot(r["true_x"], r["true_y"], r["true_z"], "-", lw=1, color=want.get_color(),
                label=f"episode {int(ep['episode'])}: tip RMSE {ep['rmse_pos_mm']:.1f} mm")
        if ep["lock_on_step"] >= 0:
            at = r[r["step"] == ep["lock_on_step"]]
            ax.scatter(at["true_x"], at["true_y"], at["true_z"], color=want.get_color(), s=20)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{first.parent.name}: {eps['controller'].iloc[0]}, {eps['task'].iloc[0]}", fontsize=9)
    ax.legend(fontsize=7, title="dashed: desired, solid: followed (tip)", title_fontsize=7)
    save_figure(fig, DATA, "07_tracking_paths")
    plt.show()

# %% [markdown]
# The tip's position RMSE after lock-on, one value per episode, per group (log bins); the episodes that
# never locked on have none and are counted in the legend.

# %%
rmse = df["rmse_pos_mm"].to_numpy(float)
finite = rmse[np.isfinite(rmse) & (rmse > 0)]
bins = np.geomspace(finite.min() / 1.1, finite.max() * 1.1, 25) if finite.size else 10
fig, ax = plt.subplots(figsize=(7, 3.8))
for values, g in groups:
    v = g["rmse_pos_mm"].to_numpy(float)
    never = int((g["lock_on_step"] < 0).sum())
    ax.hist(v[np.isfinite(v)], bins=bins, histtype="step", lw=1.5,
            label=f"{label(values)} ({never} of {len(g)} never locked on)")
if finite.size:
    ax.set_xscale("log")
ax.set_xlabel("tip position RMSE after lock-on (mm)")
ax.set_ylabel("episodes")
ax.yaxis.set_major_locator(MaxNLocator(integer=True))
ax.legend(fontsize=7)
fig.tight_layout()
save_figure(fig, DATA, "07_tracking_rmse")
plt.show()
