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
# # Why an episode fails: the controller's own traces
#
# A traced run (`engine.trace=true`) writes, per episode, step and control point, what the
# controller saw and decided (`steps.parquet`, see `kmfjax.app.store.results.steps_frame`): the observed
# and the true distance to the target, the phase (exploration, exploitation, hold), the
# discrepancy ("surprise") of the last exploitation step against its threshold, the regression's
# residual, the joint-step bound in use (the trust region), the memory's occupancy and where the
# neighbours of each exploitation step came from. This notebook puts a failing and a succeeding
# episode of one run side by side. Default: the robustness task under a 2 mm / 1 degree tracker,
# 64 episodes (`RUN`, `OVERRIDES`).

# %% tags=["parameters"]
DATA = "outputs/notebooks"  # the run is DATA/RUN
RUN = "diagnostics"
OVERRIDES = ["experiment=robustness", "scenario=tracker_noise_2mm", "engine.trace=true"]
EPISODES = 64

# %%
from pathlib import Path

import matplotlib.pyplot as plt

import kmfjax
from kmfjax.app.view.notebook import parameters, save_figure

DATA, RUN, OVERRIDES, EPISODES = parameters(DATA=DATA, RUN=RUN, OVERRIDES=OVERRIDES, EPISODES=EPISODES).values()
run_dir = kmfjax.ensure_run(Path(DATA) / RUN, [*OVERRIDES, f"episodes={int(EPISODES)}"])
episodes = kmfjax.load(run_dir)
steps = kmfjax.load(run_dir, table="steps")
print(f"{run_dir}: {len(episodes)} episodes, success {episodes['success'].mean():.3f}; failures by reason:",
      episodes.loc[~episodes["success"], "failure_reason"].value_counts().to_dict())

# %% [markdown]
# The episodes to look at: the failure that ended farthest from its target (or, if none
# failed, the slowest success) and the fastest success.

# %%
ok = episodes[episodes["success"]]
bad = episodes[~episodes["success"]]
worst = (bad.sort_values("final_dist_max").iloc[-1] if len(bad) else episodes.sort_values("steps").iloc[-1])
best = ok.sort_values("steps").iloc[0] if len(ok) else episodes.sort_values("final_dist_max").iloc[0]
picked = {"failing" if len(bad) else "slowest": worst, "succeeding": best}
for name, row in picked.items():
    print(f"{name}: episode {int(row['episode'])} (cell {int(row['cell'])}), {row['failure_reason']}, "
          f"{int(row['steps'])} steps, final max distance {row['final_dist_max']:.4f}")


def trace(row):
    s = steps[(steps["episode"] == row["episode"]) & (steps["cell"] == row["cell"])]
    return s[s["phase"] != "done"]


SHADE = {"exploration": "tab:orange", "hold": "tab:gray", "discovery": "tab:purple"}


def shade(ax, s):
    per_step = s.groupby("step")["phase"].first()
    for phase, colour in SHADE.items():
        for t in per_step.index[per_step == phase]:
            ax.axvspan(t - 0.5, t + 0.5, color=colour, alpha=0.15, lw=0)


# %% [markdown]
# Distance of every control point to its target against the step, as observed (solid) and
# true (dotted); exploration steps shaded orange, holds (a marker lost, or success being
# confirmed) grey; sigma dashed.

# %%
sigma = float(episodes["sigma"].iloc[0])
fig, axes = plt.subplots(1, len(picked), figsize=(12, 3.6), sharey=True, squeeze=False)
for ax, (name, row) in zip(axes[0], picked.items()):
    s = trace(row)
    shade(ax, s)
    for i, (point, g) in enumerate(s.groupby("point", sort=False)):
        line, = ax.plot(g["step"], g["distance"], label=str(point))
        if "true_distance" in g:
            ax.plot(g["step"], g["true_distance"], ":", color=line.get_color())
    ax.axhline(sigma, ls="--", c="k", lw=0.8)
    ax.set_yscale("log")
    ax.set_title(f"{name}: episode {int(row['episode'])} ({row['failure_reason']})")
    ax.set_xlabel("step")
axes[0, 0].set_ylabel("dq_dist to target")
axes[0, 0].legend(fontsize=8)
fig.tight_layout()
save_figure(fig, DATA, "05_diagnostics_distances")
plt.show()

# %% [markdown]
# The discrepancy test after each exploitation step: the surprise (the largest over the points
# of `dq_dist(observed displacement, predicted)`) against its threshold (noise-aware: it grows
# with the tracker's noise and with the weights that amplify it), and the joint-step bound of
# the trust region.

# %%
fig, axes = plt.subplots(2, len(picked), figsize=(12, 5), sharex="col", squeeze=False)
for k, (name, row) in enumerate(picked.items()):
    s = trace(row)
    per = s.groupby("step").agg(surprise=("surprise", "max"), threshold=("threshold", "max"),
                                radius=("radius", "first"), residual=("residual", "first"))
    judged = per[per["threshold"] > 0]
    ax = axes[0, k]
    shade(ax, s)
    ax.plot(judged.index, judged["surprise"], ".-", label="surprise")
    ax.plot(judged.index, judged["threshold"], "-", c="r", label="threshold")
    ax.set_yscale("log")
    ax.set_title(f"{name}: surprise vs threshold")
    ax.legend(fontsize=8)
    ax = axes[1, k]
    shade(ax, s)
    ax.plot(per.index, per["radius"], label="joint-step bound (rad)")
    ax.plot(per.index, per["residual"], label="regression residual")
    ax.set_xlabel("step")
    ax.legend(fontsize=8)
fig.tight_layout()
save_figure(fig, DATA, "05_diagnostics_discrepancy")
plt.show()

# %% [markdown]
# Where each exploitation step's `k` neighbours came from: how many were recorded after an
# exploration command and how many after an exploitation command, and their median age in
# steps; the memory's occupancy for scale.

# %%
fig, axes = plt.subplots(1, len(picked), figsize=(12, 3.4), squeeze=False)
for ax, (name, row) in zip(axes[0], picked.items()):
    s = trace(row)
    per = s.groupby("step").first()
    used = per[per["neighbour_age"] >= 0]
    ax.bar(used.index, used["neighbours_explore"], width=1.0, label="from exploration", color="tab:orange")
    ax.bar(used.index, used["neighbours_exploit"], width=1.0, bottom=used["neighbours_explore"],
           label="from exploitation", color="tab:blue")
    ax2 = ax.twinx()
    ax2.plot(used.index, used["neighbour_age"], "k.", ms=3, label="median age (steps)")
    ax2.plot(per.index, per["memory"], "g-", lw=1, label="memory size")
    ax.set_title(f"{name}: the neighbours")
    ax.set_xlabel("step")
    ax.set_ylabel("neighbours")
    ax2.set_ylabel("steps / observations")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
fig.tight_layout()
save_figure(fig, DATA, "05_diagnostics_neighbours")
plt.show()

# %% [markdown]
# Over the whole run: the share of steps spent exploring, holding and exploiting, for the
# failures and the successes.

# %%
per_ep = steps.drop_duplicates(["cell", "episode", "step"]).merge(
    episodes[["cell", "episode", "success"]], on=["cell", "episode"])
per_ep = per_ep[per_ep["phase"] != "done"]
share = per_ep.groupby("success")["phase"].value_counts(normalize=True).unstack(fill_value=0.0)
share.index = ["failures" if not s else "successes" for s in share.index]
share
