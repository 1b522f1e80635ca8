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
# # Robot gallery: final configurations in 3D
#
# Draws the chain (the ends of every link, from the base) at the final joint
# positions of some episodes, with the targets' chain at the target joints, from
# `episodes.parquet` (`final_q*` and `target_q*` columns) and the robot's MuJoCo
# model (`mj_kinematics`, C MuJoCo: no JAX needed here). Table 4's task 3 is the
# back-arch of the paper's Figure 8.

# %% tags=["parameters"]
DATA = "outputs/notebooks"  # reads DATA/table4 and DATA/robustness (runs them if missing)
EPISODES = None  # None: each experiment's own size
SHOW = 3  # episodes drawn per panel

# %%
from pathlib import Path

import matplotlib.pyplot as plt
import mujoco
import numpy as np

import kmfjax
from kmfjax.sim import robots
from kmfjax.app.view.notebook import parameters, save_figure

DATA, EPISODES, SHOW = parameters(DATA=DATA, EPISODES=EPISODES, SHOW=SHOW).values()
size = [] if EPISODES is None else [f"episodes={int(EPISODES)}"]
t4 = kmfjax.load(kmfjax.ensure_run(Path(DATA) / "table4", ["experiment=table4", "engine.trace=true", *size]))
rb = kmfjax.load(kmfjax.ensure_run(Path(DATA) / "robustness", ["experiment=robustness", *size]))


def chain_points(robot, q):
    """(m + 1, 3): the base and the end of every link at joint positions q."""
    model = robot.model
    data = mujoco.MjData(model)
    data.qpos[np.asarray(robot.qpos_adr)] = q
    mujoco.mj_kinematics(model, data)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"link{i + 1}_end") for i in range(robot.n_joints)]
    return np.vstack([np.zeros(3), data.site_xpos[ids]])


def joints(df, prefix):
    cols = sorted((c for c in df.columns if c.startswith(prefix) and c[len(prefix):].isdigit()),
                  key=lambda c: int(c[len(prefix):]))
    return df[cols].to_numpy()


def draw(ax, robot, df, title):
    for i, (qf, qt, ok) in enumerate(zip(joints(df, "final_q"), joints(df, "target_q"), df["success"])):
        p = chain_points(robot, qf)
        t = chain_points(robot, qt)
        ax.plot(*t.T, "k:", lw=1, label="target" if i == 0 else None)
        ax.plot(*p.T, "o-", ms=3, label=f"episode {i} ({'reached' if ok else 'failed'})")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(fontsize=6)


robot = robots.make(str(t4["robot"].iloc[0]), sites=["link9_end"])
fig = plt.figure(figsize=(12, 4))
panels = [
    (t4.query("task == 'table4_task3' and n_points == 3").head(SHOW), "table4 task 3 (back-arch), 3 points"),
    (t4.query("task == 'table4_task2' and n_points == 3").head(SHOW), "table4 task 2 (S-bend), 3 points"),
    (rb.head(SHOW), "random targets (robustness)"),
]
for k, (df, title) in enumerate(panels):
    draw(fig.add_subplot(1, 3, k + 1, projection="3d"), robot, df, title)
fig.tight_layout()
save_figure(fig, DATA, "03_robot_gallery_final_configurations")
plt.show()

# %% [markdown]
# ## One episode as a filmstrip
#
# The Table 4 run is traced (`engine.trace=true`), so `kmfjax.app.view.render` can draw any of its
# episodes frame by frame (`kmfjax-render RUN_DIR --episode N --cell C` writes the GIF): here
# six frames of the first episode of task 3 with three points, from the start to the stop.

# %%
from kmfjax.app.view import render

ep = t4.query("task == 'table4_task3' and n_points == 3").iloc[0]
frames = render.frames(Path(DATA) / "table4", episode=int(ep["episode"]), cell=int(ep["cell"]), size=(240, 200))
pick = np.unique(np.linspace(0, len(frames) - 1, 6).round().astype(int))
fig, axes = plt.subplots(1, len(pick), figsize=(2.4 * len(pick), 2.2))
for ax, i in zip(np.atleast_1d(axes), pick):
    ax.imshow(frames[i])
    ax.set_axis_off()
fig.suptitle(f"table4 task 3, 3 points, episode {int(ep['episode'])}: "
             f"{'reached' if ep['success'] else 'failed'} in {int(ep['steps'])} steps", fontsize=9)
fig.tight_layout()
save_figure(fig, DATA, "03_robot_gallery_filmstrip")
plt.show()
