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
# # Sweeps: success rate and steps against the controller's settings
#
# Loads a multirun written by `kmfjax -m ...` (one job per point of the grid) with
# `kmfjax.load`, which adds every swept parameter as a column, and plots the success
# rate (Wilson 95% intervals) and the median steps against each swept parameter.
# Where the multirun is missing under `DATA`, it is run first:
#
#     kmfjax -m experiment=robustness episodes=200 controller.k=8,12,16 sigma=0.02,0.03 \
#         arrangement=end_effector,two,three hydra.sweep.dir=outputs/notebooks/sweep
#
# (`arrangement` sets the number of control points: 1, 2 or 3.)

# %% tags=["parameters"]
DATA = "outputs/notebooks"  # the multirun is DATA/sweep
EPISODES = None  # None: 200 random targets per job
SWEEP = ["controller.k=8,12,16", "sigma=0.02,0.03", "arrangement=end_effector,two,three"]

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

import kmfjax
from kmfjax.app.view.notebook import parameters, save_figure
from kmfjax.analysis.paper import cell_stats

DATA, EPISODES, SWEEP = parameters(DATA=DATA, EPISODES=EPISODES, SWEEP=SWEEP).values()
episodes = 200 if EPISODES is None else int(EPISODES)
sweep_dir = kmfjax.ensure_run(Path(DATA) / "sweep", ["experiment=robustness", f"episodes={episodes}", *SWEEP],
                              multirun=True)
df = kmfjax.load(sweep_dir)
# The swept parameters; an arrangement is shown as its number of control points.
swept = [s.split("=", 1)[0] for s in SWEEP]
params = ["n_points" if p == "arrangement" else p for p in swept]
print(f"{df['run_dir'].nunique()} runs, {len(df)} episodes; swept: {params}")

# %%
rows = []
for values, g in df.groupby(params):
    values = values if isinstance(values, tuple) else (values,)
    rows.append({**dict(zip(params, values)), **cell_stats(g)})
table = pd.DataFrame(rows)
table[[*params, "episodes", "success_rate", "ci_low", "ci_high", "steps_success_median"]]

# %%
fig, axes = plt.subplots(2, len(params), figsize=(4 * len(params), 6), squeeze=False)
for col, p in enumerate(params):
    others = [q for q in params if q != p]
    groups = table.groupby(others) if others else [((), table)]
    for key, g in groups:
        g = g.sort_values(p)
        key = key if isinstance(key, tuple) else (key,)
        label = ", ".join(f"{q}={v}" for q, v in zip(others, key)) or None
        err = [g["success_rate"] - g["ci_low"], g["ci_high"] - g["success_rate"]]
        axes[0, col].errorbar(g[p], g["success_rate"], yerr=err, fmt="o-", capsize=3, label=label)
        axes[1, col].plot(g[p], g["steps_success_median"], "o-", label=label)
    axes[0, col].set_title(f"success rate vs {p}")
    axes[1, col].set_xlabel(p)
    axes[1, col].set_title(f"median steps (successes) vs {p}")
axes[0, 0].set_ylabel("success within the budget")
axes[1, 0].set_ylabel("steps")
axes[0, -1].legend(fontsize=7)
fig.tight_layout()
save_figure(fig, DATA, "02_sweeps_success_and_steps")
plt.show()
