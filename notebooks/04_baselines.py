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
# # Baselines side by side: KMF, Broyden and DLS per scenario
#
# Reads a `compare` multirun (`kmfjax -m experiment=compare`: every controller x every
# scenario on the same random targets) and plots the success rate within the budget
# (Wilson 95% intervals), the steps of the successful episodes and the final accuracy;
# then the `noise_sweep` multirun: success against the tracker's noise. Where a multirun is
# missing under `DATA`, it is run first (at full size that is 40 and 15 jobs of 1,000
# episodes: better on a GPU).

# %% tags=["parameters"]
DATA = "outputs/notebooks"  # the multirun is DATA/baselines
EPISODES = None  # None: 1,000 random targets per job
SWEEP = []  # extra sweep overrides, e.g. ["controller=kmf,dls", "scenario=nominal,gravity"]
NOISE_SWEEP = []  # extra overrides of the noise sweep (DATA/noise), e.g. ["controller=kmf", "tracker=exact,noise_2mm"]

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import kmfjax
from kmfjax.analysis.compare import comparison_table, wide_table
from kmfjax.app.view.notebook import parameters, save_figure

DATA, EPISODES, SWEEP, NOISE_SWEEP = parameters(DATA=DATA, EPISODES=EPISODES, SWEEP=SWEEP,
                                                NOISE_SWEEP=NOISE_SWEEP).values()
size = [] if EPISODES is None else [f"episodes={int(EPISODES)}"]
run_dir = kmfjax.ensure_run(Path(DATA) / "baselines", ["experiment=compare", *size, *SWEEP], multirun=True)
df = kmfjax.load(run_dir)
long = comparison_table(df)
wide_table(long)

# %%
scenarios = list(dict.fromkeys(long["scenario"]))
controllers = list(dict.fromkeys(long["controller"]))
x = np.arange(len(scenarios))
width = 0.8 / max(len(controllers), 1)
fig, axes = plt.subplots(1, 2, figsize=(12, 3.8))
for k, c in enumerate(controllers):
    g = long[long["controller"] == c].set_index("scenario").reindex(scenarios)
    err = [g["success"] - g["ci_low"], g["ci_high"] - g["success"]]
    axes[0].bar(x + k * width, g["success"], width, yerr=err, capsize=2, label=c)
    axes[1].bar(x + k * width, g["median_steps"], width, label=c)
for ax, title in zip(axes, ["success within the budget", "median steps (successes)"]):
    ax.set_xticks(x + width * (len(controllers) - 1) / 2)
    ax.set_xticklabels(scenarios, rotation=30, ha="right")
    ax.set_title(title)
axes[0].set_ylim(0, 1.05)
axes[0].legend()
fig.tight_layout()
save_figure(fig, DATA, "04_baselines_success_and_steps")
plt.show()

# %% [markdown]
# Final accuracy: the largest final `dq_dist` over the control points, per episode
# (sigma is the dotted line; failures sit above it).

# %%
fig, ax = plt.subplots(figsize=(10, 3.5))
positions, data, labels = [], [], []
for i, sc in enumerate(scenarios):
    for k, c in enumerate(controllers):
        v = df.query("scenario == @sc and controller == @c")["final_dist_max"].to_numpy()
        if len(v):
            positions.append(i + k * width)
            data.append(v)
            labels.append(f"{sc}\n{c}")
ax.boxplot(data, positions=positions, widths=width * 0.9, showfliers=False)
ax.axhline(float(df["sigma"].iloc[0]), ls=":", c="k")
ax.set_yscale("log")
ax.set_xticks(positions)
ax.set_xticklabels(labels, rotation=90, fontsize=7)
ax.set_ylabel("final dq_dist (max over points)")
fig.tight_layout()
save_figure(fig, DATA, "04_baselines_final_accuracy")
plt.show()

# %% [markdown]
# Success against tracker noise (`experiment=noise_sweep`): position noise per axis, with the
# rotation noise in lockstep (0.5 degrees per mm); bands are Wilson 95% intervals.

# %%
from kmfjax.analysis.stats import wilson_interval

noise_dir = kmfjax.ensure_run(Path(DATA) / "noise", ["experiment=noise_sweep", *size, *NOISE_SWEEP], multirun=True)
noise = kmfjax.load(noise_dir)
fig, ax = plt.subplots(figsize=(6, 3.8))
for c, g in noise.groupby("controller", sort=False):
    per = g.groupby("noise_pos")["success"].agg(["sum", "count"]).sort_index()
    ci = np.array([wilson_interval(int(a), int(b)) for a, b in zip(per["sum"], per["count"])])
    mm = per.index.to_numpy() * 1e3
    ax.plot(mm, per["sum"] / per["count"], "o-", label=c)
    ax.fill_between(mm, ci[:, 0], ci[:, 1], alpha=0.2)
ax.set_xlabel("tracker noise: position std per axis (mm); rotation 0.5 degrees per mm")
ax.set_ylabel("success within the budget")
ax.set_ylim(0, 1.02)
ax.legend()
fig.tight_layout()
save_figure(fig, DATA, "04_baselines_noise")
plt.show()
