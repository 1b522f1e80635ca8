"""The batched episode engine: ``lax.scan`` over steps, ``vmap`` over episodes.

``run_episodes`` runs one controller configuration on a batch of tasks:

- each episode is ``reset`` -> ``scan`` of ``[observe -> controller.step ->
  actuate]`` for a fixed number of iterations (``budget`` + discovery steps
  + 1, so the last command's result is still judged); a finished episode is
  frozen (its plant state is not advanced and its controller state no longer
  changes);
- episodes are ``vmap``-ed and the whole chunk is ``jit``-compiled once per
  (configuration, plant, chunk size): large batches run in chunks of
  ``chunk_size`` (the last one padded), so memory stays bounded and nothing
  recompiles between chunks;
- episode ``i`` uses the key ``fold_in(key, i)``, so its result does not
  depend on the batch or chunk it runs in.

The controller sees only ``plant.observe`` (poses); joint positions are read
by the engine for traces only.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import controller as ctl
from .dq import dq_dist
from .plant import Plant, actuate, joint_positions, observe, reset
from .targets import Task

__all__ = ["EngineConfig", "run_episodes", "episode_fn", "oracle_assignment", "stack_plants"]


@dataclasses.dataclass(frozen=True)
class EngineConfig:
    """``chunk_size``: episodes per compiled call; ``trace``: keep per-step arrays."""

    chunk_size: int = 256
    trace: bool = False

    def __post_init__(self):
        if int(self.chunk_size) < 1:
            raise ValueError(f"engine.chunk_size must be >= 1, got {self.chunk_size}")


def oracle_assignment(robot, plant: Plant) -> np.ndarray:
    """``S (n, m)`` read from the simulator: point ``i`` is moved by enabled joint ``j``.

    This is what the paper did in simulation instead of the discovery phase.
    """
    S = robot.assignment()
    return S * np.asarray(plant.enabled)[None, :]


def n_iterations(config: ctl.KMFConfig, m: int) -> int:
    """Scan length: the budget, the discovery probes (2 per actuator) and a final judgement."""
    return int(config.budget) + (2 * m if config.discovery == "probe" else 0) + 1


def episode_fn(config: ctl.KMFConfig, trace: bool):
    """``(plant, task, key, S) -> results`` for one episode (pure; vmap it)."""

    def run(plant: Plant, task: Task, key: jax.Array, S: jax.Array):
        n, m = plant.n_points, plant.n_joints
        ps = reset(plant, task.start_q)
        cs = ctl.init(config, key, n, m, S if config.discovery == "oracle" else None)

        def body(carry, _):
            ps, cs = carry
            obs = observe(plant, ps)
            cs_new, b, info = ctl.step(config, cs, obs, task.targets)
            moving = cs_new.phase != ctl.DONE
            ps_next = actuate(plant, ps, b)
            ps = jax.tree_util.tree_map(lambda a, c: jnp.where(moving, c, a), ps, ps_next)
            out = {}
            if trace:
                out = {"dist": info["dist"], "phase": cs_new.phase, "q": joint_positions(plant, ps), "b": b}
            return (ps, cs_new), out

        (ps, cs), tr = jax.lax.scan(body, (ps, cs), None, length=n_iterations(config, m))
        # The controller's own distance (dq_dist of every point to its target), without
        # tracing a second controller step.
        final = dq_dist(observe(plant, ps).astype(task.targets.dtype), task.targets)
        res = {
            "success": cs.success,
            "steps": cs.steps,
            "explore_steps": cs.explore_steps,
            "discovery_steps": cs.discovery_steps,
            "reason": jnp.where(cs.phase == ctl.DONE, cs.reason, ctl.REASON_BUDGET),
            "final_dist": final,
            "final_q": joint_positions(plant, ps),
            "S": cs.S,
        }
        if trace:
            res["trace"] = tr
        return res

    return run


@functools.lru_cache(maxsize=32)
def _compiled_chunk(config: ctl.KMFConfig, trace: bool, plant_batched: bool = False):
    ep = episode_fn(config, trace)
    return jax.jit(jax.vmap(ep, in_axes=(0 if plant_batched else None, 0, 0, None)))


def stack_plants(plants) -> Plant:
    """One ``Plant`` whose arrays carry a leading episode axis: per-episode robot variants.

    The plants must share structure (same robot topology, sites and mode),
    e.g. the same DH table with different link lengths.
    """
    plants = list(plants)
    if not plants:
        raise ValueError("stack_plants needs at least one plant")
    leaves0, treedef = jax.tree_util.tree_flatten(plants[0])
    stacked = []
    all_leaves = [jax.tree_util.tree_leaves(p) for p in plants]
    if any(len(lv) != len(leaves0) for lv in all_leaves):
        raise ValueError("stack_plants needs plants of the same structure (robot topology, sites, mode)")
    for i, x0 in enumerate(leaves0):
        xs = [lv[i] for lv in all_leaves]
        if any(np.shape(x) != np.shape(x0) for x in xs):
            raise ValueError("stack_plants needs plants of the same structure: array shapes differ")
        stacked.append(jnp.stack(xs))
    # MJX keeps a few collision-only bounds as static NumPy metadata (e.g. height-field
    # radii); those are taken from the first plant.
    return jax.tree_util.tree_unflatten(treedef, stacked)


def run_episodes(
    plant: Plant,
    tasks: Task,
    config: ctl.KMFConfig,
    key: jax.Array,
    S=None,
    engine: EngineConfig = EngineConfig(),
    first_index: int = 0,
    progress=None,
    plant_batched: bool = False,
) -> dict[str, np.ndarray]:
    """Run ``len(tasks)`` episodes; returns NumPy arrays with a leading episode axis.

    Args:
      plant: the plant (shared by all episodes).
      tasks: a batch of tasks, arrays ``(B, ...)``.
      config: the controller settings.
      key: the run's key; episode ``i`` uses ``fold_in(key, first_index + i)``.
      S: ``(n, m)`` oracle assignment (``discovery="oracle"``).
      engine: chunk size and tracing.
      progress: optional callable ``(episodes_done, total)`` after each chunk.
      plant_batched: ``plant`` carries one robot variant per episode
        (``stack_plants``); its arrays have the leading axis ``B``.

    Returns:
      ``success (B,)``, ``steps (B,)``, ``explore_steps``, ``discovery_steps``,
      ``reason (B,)`` (index into ``controller.REASONS``), ``final_dist (B, n)``,
      ``final_q (B, m)`` (joint positions at the end, for plots only),
      ``S (B, n, m)``, ``wall_s (B,)`` (the chunk's wall time shared out), and
      with tracing ``trace`` arrays ``(B, T, ...)``.
    """
    B = int(tasks.start_q.shape[0])
    if B < 1:
        raise ValueError("run_episodes needs at least one task")
    n, m = plant.n_points, plant.n_joints
    if tasks.targets.shape[1:] != (n, 8) or tasks.start_q.shape[1:] != (m,):
        raise ValueError(
            f"tasks must have targets (B, {n}, 8) and start_q (B, {m}) for this plant, "
            f"got {tasks.targets.shape} and {tasks.start_q.shape}"
        )
    if config.discovery == "oracle":
        if S is None:
            raise ValueError("controller.discovery='oracle' needs S: use engine.oracle_assignment(robot, plant)")
        S = jnp.asarray(S, jnp.float32)
    else:
        S = jnp.zeros((n, m), jnp.float32)
    chunk = min(int(engine.chunk_size), B)
    if plant_batched:
        sizes = {x.shape[0] for x in jax.tree_util.tree_leaves(plant)}
        if sizes != {B}:
            raise ValueError(f"a batched plant must have one variant per task ({B}), got leading sizes {sorted(sizes)}")
    fn = _compiled_chunk(config, bool(engine.trace), bool(plant_batched))
    outs = []
    done = 0
    for start in range(0, B, chunk):
        stop = min(start + chunk, B)
        idx = np.arange(start, start + chunk)
        idx_clamped = np.minimum(idx, B - 1)  # pad the last chunk by repeating its last task
        # Slices go through host memory: inputs that are all uncommitted arrays give one
        # compiled function whether the tasks came from a jit (committed) or not.
        sub = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx_clamped], tasks)
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.asarray(first_index + idx))
        pl = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx_clamped], plant) if plant_batched else plant
        t0 = time.perf_counter()
        res = jax.device_get(fn(pl, sub, keys, S))
        wall = time.perf_counter() - t0
        keep = stop - start
        res = jax.tree_util.tree_map(lambda x: np.asarray(x)[:keep], res)
        res["wall_s"] = np.full(keep, wall / chunk)
        outs.append(res)
        done += keep
        if progress is not None:
            progress(done, B)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *outs)
