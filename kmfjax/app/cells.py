"""One cell's episodes: its plants and tasks (``cell_inputs``) and a chunk of its results (``run_chunk``).

Random target ``i`` of a cell comes from ``fold_in(fold_in(key, 0), i)`` and the controller of episode
``i`` from ``fold_in(fold_in(key, 1), i)`` (``key = jax.random.key(plan.seed)``), in every cell: the
arrangements and DOF settings of one run see the same target joint vectors and the same exploration
noise (paired comparisons), and no result depends on the batch or chunk an episode ran in.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import numpy as np

from kmfjax.engine import result_store
from kmfjax.engine.rollout import oracle_assignment, run_episodes
from kmfjax.app.config.plan import Cell, Plan
from kmfjax.sim.plant import Plant, make_plant
from kmfjax.control.registry import needs_model
from kmfjax.app.store.results import episodes_frame, steps_frame, tracking_columns
from kmfjax.sim.robots import Robot
from kmfjax.app.store.run_store import Chunk
from kmfjax.sim.targets import Task, named_task, random_tasks, stack_tasks
from kmfjax.sim.path_tasks import trajectory_tasks

__all__ = ["CellInputs", "cell_inputs", "cell_tasks", "run_chunk", "EPISODE_COLUMNS"]

#: The leading columns of ``episodes.parquet`` (then ``final_dist_<i>``, ``final_q<j>``, ``target_q<j>``).
EPISODE_COLUMNS = (
    "experiment", "scenario", "robot", "controller", "seed", "cell", "arrangement", "points", "n_points", "dof", "task",
    "target_id", "episode", "success", "steps", "explore_steps", "discovery_steps", "failure_reason",
    "final_dist_max", "chunk_wall_s", "sigma", "budget", "noise_pos", "noise_rot", "dropout_rate", "latency", "wait",
)


@dataclasses.dataclass(frozen=True)
class CellInputs:
    """Everything one cell's episodes need: the plants, the tasks and the oracle assignment ``S (n, m)``.

    ``plant_after``: the robot after a mid-episode change (or ``None``);
    ``model``: the plant a model-based controller believes in (DLS only).
    """

    robot: Robot
    plant: Plant
    plant_after: Plant | None
    model: Plant | None
    tasks: Task
    target_id: np.ndarray
    S: np.ndarray
    columns: dict = dataclasses.field(default_factory=dict)


#: How the target draws are called: their kept results, or their stored program (``kmfjax.engine.result_store``).
_DRAW = functools.partial(result_store.call, "targets")


def cell_tasks(p: Plan, cell: Cell, robot: Robot, final_plant: Plant, key, start: int, count: int):
    """``(tasks, target_id, columns)`` of episodes ``start .. start + count - 1`` of ``cell``; ``final_plant``:
    the robot at the end of an episode (the targets are reachable by it); ``columns``: per-episode columns of
    the task for the episode table (a tracking task: ``path_reach_mm`` and ``path_reach_deg``, the model's
    inverse kinematics' largest miss along the path, ``kmfjax.sim.path_reach``)."""
    home = np.asarray(robot.home, np.float32)
    q = p.task.q_range
    jr = np.asarray(final_plant.joint_range)
    lo, hi = np.maximum(home - q, jr[:, 0]), np.minimum(home + q, jr[:, 1])
    if p.task.kind == "trajectory":
        t = p.task
        tasks, reach = trajectory_tasks(final_plant, jax.random.fold_in(key, 0), count, shape=t.shape,
                                 frames=int(p.episode.budget) + 1, speed=[t.speed_mm * 1e-3, np.radians(t.speed_deg)],
                                 size=[v * 1e-3 for v in t.size_mm], plane=t.plane, turn=float(np.radians(t.turn_deg)),
                                 q_low=lo, q_high=hi, start_q=home, min_dist=t.min_dist, candidates=t.candidates,
                                 waypoints=t.waypoints, waypoint_range=t.waypoint_range,
                                 path_candidates=t.path_candidates, reach=[t.reach_mm * 1e-3, np.radians(t.reach_deg)],
                                 start=t.start,
                                 first_index=start, call=_DRAW)
        reach = np.asarray(reach, np.float64)
        return tasks, start + np.arange(count), {"path_reach_mm": 1e3 * reach[:, 0], "path_reach_deg": np.degrees(reach[:, 1])}
    if cell.task == "random":
        tasks = random_tasks(final_plant, jax.random.fold_in(key, 0), count, lo, hi, start_q=home,
                             min_dist=p.task.min_dist, candidates=p.task.candidates,
                             first_index=start, call=_DRAW)
        return tasks, start + np.arange(count), {}
    return stack_tasks(named_task(final_plant, cell.task, start_q=home), count), np.zeros(count, int), {}


def cell_inputs(p: Plan, cell: Cell, key, start: int = 0, count: int | None = None) -> CellInputs:
    """Build one cell's plants and the tasks of episodes ``start .. start + count - 1`` (default: all
    ``p.episodes``), as ``kmfjax.app.experiment.run`` does. Random target ``i`` comes from ``fold_in(fold_in(key, 0), i)``,
    so a range gives the same tasks as the whole cell would."""
    robot = p.robots[cell.arrangement]
    pcfg = dataclasses.replace(p.plant, n_enabled=cell.dof)  # the plan checked the plant against every robot
    plant = make_plant(robot, pcfg)
    plant_after = make_plant(p.after[cell.arrangement], pcfg) if p.after else None
    final_plant = plant if plant_after is None else plant_after  # targets: reachable by the robot at the end
    E = p.episodes - int(start) if count is None else int(count)
    tasks, target_id, columns = cell_tasks(p, cell, robot, final_plant, key, int(start), E)
    model = None
    if needs_model(p.controller):
        model = make_plant(p.models[cell.arrangement], pcfg)
    return CellInputs(robot, plant, plant_after, model, tasks, target_id, oracle_assignment(robot, plant), columns)


def run_chunk(p: Plan, cell: Cell, c: CellInputs, key, chunk: Chunk):
    """Episodes ``chunk.start .. chunk.stop - 1`` of ``cell``: ``(episodes, steps or None, wall_s)``.

    ``c`` holds the tasks of ``size`` episodes from ``chunk.start`` (the chunk padded to the run's
    chunk size, so every chunk runs the one compiled program); the rows past ``chunk.stop`` are dropped.
    """
    robot, keep = c.robot, chunk.stop - chunk.start
    t0 = time.perf_counter()
    res = run_episodes(c.plant, c.tasks, p.controller, jax.random.fold_in(key, 1), S=c.S, engine=p.engine,
                       first_index=chunk.start, model=c.model, plant_after=c.plant_after, episode=p.episode)
    wall = time.perf_counter() - t0
    res = jax.tree_util.tree_map(lambda x: np.asarray(x)[:keep], res)
    res.pop("wall_s", None)  # the engine's share per episode; a row holds the chunk's own time instead
    meta = {"experiment": p.experiment, "scenario": p.scenario, "robot": robot.name, "controller": p.label,
            "noise_pos": float(p.engine.noise_pos), "noise_rot": float(p.engine.noise_rot),
            "dropout_rate": float(p.engine.dropout_rate), "latency": int(p.engine.latency), "wait": int(p.engine.wait),
            "seed": p.seed, "cell": cell.index,
            "arrangement": cell.arrangement, "points": ",".join(cell.sites), "n_points": len(cell.sites),
            "dof": cell.dof, "task": cell.task, "sigma": float(p.episode.sigma), "budget": int(p.episode.budget)}
    ep = episodes_frame(res, meta, first_index=chunk.start)
    ep["target_id"] = c.target_id[:keep]
    for k, v in c.columns.items():
        ep[k] = np.asarray(v)[:keep]
    # One vmapped call runs the whole chunk, so an episode has no time of its own: every row holds its chunk's.
    ep["chunk_wall_s"] = wall
    if "track" in res:  # a tracking run: lock-on, RMSEs, and the tip's error at every frame
        for k, v in tracking_columns(res["track"], p.episode.sigma, p.task.lock_mm, p.task.lock_deg).items():
            ep[k] = v
    tq = np.asarray(c.tasks.target_q)[:keep]
    for j in range(tq.shape[1]):
        ep[f"target_q{j}"] = tq[:, j]
    front = [k for k in EPISODE_COLUMNS if k in ep.columns]
    ep = ep[front + [k for k in ep.columns if k not in front]]
    steps = None
    if p.engine.trace:
        steps = steps_frame(res, first_index=chunk.start, point_names=list(cell.sites))
        steps.insert(0, "cell", cell.index)
    return ep, steps, wall


