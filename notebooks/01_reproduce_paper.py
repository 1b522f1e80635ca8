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
# # Reproducing the paper: Tables 2 and 4, the robustness rate, Figures 3, 6 and 7
#
# This notebook reads the parquet files written by the `kmfjax` command. Where a run
# is missing under `DATA`, it runs it first (`kmfjax experiment=... hydra.run.dir=...`),
# so a fresh checkout produces everything; at full size (32 seeds per cell, 1,000
# random targets) that takes a while on a CPU. `EPISODES` makes it small, also from the
# environment (`KMFJAX_NB_EPISODES=2`) or a parameters file (`KMFJAX_NB_PARAMS=file.yaml`).
# Every figure is also saved as a PNG under `DATA/figures/`.
#
# The paper reports single runs; we report medians and quartiles over seeds and
# success rates with Wilson 95% intervals (`kmfjax.analysis.paper` documents the columns).

# %% tags=["parameters"]
DATA = "outputs/notebooks"  # where the runs are (or will be) written
EPISODES = None  # None: each experiment's own size; an int: that many episodes per cell

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import kmfjax
from kmfjax.app.view.notebook import parameters, save_figure
from kmfjax.analysis.paper import censored_steps, format_table, paper_table, points_table

DATA, EPISODES = parameters(DATA=DATA, EPISODES=EPISODES).values()
size = [] if EPISODES is None else [f"episodes={int(EPISODES)}"]
runs = {
    "table2": kmfjax.ensure_run(Path(DATA) / "table2", ["experiment=table2", "engine.trace=true", *size]),
    "table4": kmfjax.ensure_run(Path(DATA) / "table4", ["experiment=table4", "engine.trace=true", *size]),
    "robustness": kmfjax.ensure_run(Path(DATA) / "robustness", ["experiment=robustness", *size]),
}
episodes = {name: kmfjax.load(path) for name, path in runs.items()}
{name: len(df) for name, df in episodes.items()}

# %% [markdown]
# ## Table 2: one control point, the last n joints enabled

# %%
t2 = paper_table("table2", episodes["table2"])
print(format_table(t2))

# %%
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(t2["DOF"], t2["paper steps"], "s--", label="paper (one run)")
ax.errorbar(t2["DOF"], t2["steps"], yerr=[t2["steps"] - t2["q25"], t2["q75"] - t2["steps"]], fmt="o-",
            capsize=3, label="kmfjax (median, quartiles)")
ax.set_xlabel("enabled joints (DOF)")
ax.set_ylabel("steps to reach the target")
ax.legend()
ax.set_title("Table 2")
save_figure(fig, DATA, "01_reproduce_paper_table2")
plt.show()

# %% [markdown]
# ## Table 4: three tasks x three control-point arrangements

# %%
t4 = paper_table("table4", episodes["table4"])
print(format_table(t4))

# %%
fig, axes = plt.subplots(1, 3, figsize=(10, 3.2), sharey=True)
for ax, (task, g) in zip(axes, t4.groupby("task")):
    ax.plot(g["points"], g["paper steps"], "s--", label="paper")
    ax.errorbar(g["points"], g["steps"], yerr=[g["steps"] - g["q25"], g["q75"] - g["steps"]], fmt="o-", capsize=3,
                label="kmfjax")
    ax.set_title(f"task {task}")
    ax.set_xlabel("control points")
    ax.set_xticks([1, 2, 3])
axes[0].set_ylabel("steps")
axes[0].legend()
save_figure(fig, DATA, "01_reproduce_paper_table4")
plt.show()

# %% [markdown]
# ### The multi-point claim, seed by seed
#
# The paper: more control points converge faster in every task. Episode `i` of every arrangement
# is the same task with the same controller key, so the arrangements are compared seed by seed:
# `diff` is the median of the paired step differences (more points minus fewer; failures at the
# budget) with a bootstrap 95% interval, `p` the Wilcoxon signed-rank test
# (`kmfjax.analysis.paper.points_table`). The boxes show the paired differences.

# %%
pts = points_table(episodes["table4"])
print(format_table(pts))

# %%
e4 = episodes["table4"].assign(s=censored_steps)
fig, axes = plt.subplots(1, 3, figsize=(10, 3.2), sharey=True)
for ax, (task, g) in zip(axes, e4.groupby("task")):
    by = {n: h.set_index("episode")["s"] for n, h in g.groupby("n_points")}
    pairs = [(hi, lo) for lo in sorted(by) for hi in sorted(by) if hi > lo]
    ax.boxplot([(by[hi] - by[lo]).dropna() for hi, lo in pairs])
    ax.set_xticks(range(1, len(pairs) + 1), [f"{hi} vs {lo}" for hi, lo in pairs])
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_title(task)
axes[0].set_ylabel("paired step difference (more - fewer points)")
save_figure(fig, DATA, "01_reproduce_paper_table4_paired_differences")
plt.show()

# %% [markdown]
# ## Robustness: random reachable targets, 3 control points

# %%
print(format_table(paper_table("robustness", episodes["robustness"])))

# %% [markdown]
# ## Figures 3 and 6 style: distance to the target against the step
#
# Median over episodes (line) and the 25-75% band; the dotted line is sigma.
# An episode that has finished keeps its last distance.

# %%
steps2 = kmfjax.load(runs["table2"], table="steps")
steps4 = kmfjax.load(runs["table4"], table="steps")
sigma = float(episodes["table2"]["sigma"].iloc[0])


def band(ax, df, label):
    g = df.groupby("step")["distance"]
    med, lo, hi = g.median(), g.quantile(0.25), g.quantile(0.75)
    ax.plot(med.index, med.values, label=label)
    ax.fill_between(med.index, lo.values, hi.values, alpha=0.2)


ep2 = episodes["table2"].set_index(["cell", "episode"])
fig, ax = plt.subplots(figsize=(6, 3.5))
for cell, g in steps2.groupby("cell"):
    dof = int(ep2.loc[(cell, 0), "dof"])
    if dof in (2, 5, 9):
        band(ax, g, f"{dof} DOF")
ax.axhline(sigma, ls=":", c="k")
ax.set_xlabel("step")
ax.set_ylabel("dq_dist to target (end effector)")
ax.set_title("Figure 3 style: Table 2 runs")
ax.legend()
save_figure(fig, DATA, "01_reproduce_paper_table2_distances")
plt.show()

# %%
ep4 = episodes["table4"].set_index(["cell", "episode"])
tasks = sorted(episodes["table4"]["task"].unique())
fig, axes = plt.subplots(1, len(tasks), figsize=(10, 3.2), sharey=True)
for ax, task in zip(np.atleast_1d(axes), tasks):
    three = episodes["table4"].query("task == @task and n_points == 3")["cell"].unique()
    for point, g in steps4[steps4["cell"].isin(three)].groupby("point"):
        band(ax, g, point)
    ax.axhline(sigma, ls=":", c="k")
    ax.set_title(f"{task}, 3 points")
    ax.set_xlabel("step")
np.atleast_1d(axes)[0].set_ylabel("dq_dist to target")
np.atleast_1d(axes)[0].legend(fontsize=8)
save_figure(fig, DATA, "01_reproduce_paper_table4_distances")
plt.show()

# %% [markdown]
# ## Figure 7 style: joint positions of one episode
#
# Shaded: exploration steps (random commands of amplitude tau), at the start and
# after every discrepancy between the predicted and the observed displacement.

# %%
cell = int(episodes["table4"].query("task == 'table4_task3' and n_points == 3")["cell"].iloc[0])
one = steps4[(steps4["cell"] == cell) & (steps4["episode"] == 0)]
one = one[one["point"] == one["point"].iloc[0]].sort_values("step")
qcols = [c for c in one.columns if c.startswith("q") and c[1:].isdigit()]
fig, ax = plt.subplots(figsize=(7, 3.5))
for c in qcols:
    ax.plot(one["step"], one[c], label=c)
explore = one["phase"].astype(str).to_numpy() == "exploration"
ax.fill_between(one["step"], 0, 1, where=explore, transform=ax.get_xaxis_transform(), color="grey", alpha=0.2,
                label="exploration")
ax.set_xlabel("step")
ax.set_ylabel("joint position (rad)")
ax.set_title("Figure 7 style: table4_task3, 3 control points, episode 0")
ax.legend(ncol=5, fontsize=7)
save_figure(fig, DATA, "01_reproduce_paper_joint_positions")
plt.show()
