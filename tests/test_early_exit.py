"""The episode loop ends when every episode of the batch has finished (``kmfjax.engine.loop``), with the
scan's results: the same steps, so the same bits on the CPU."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.control.baselines import BroydenConfig, DLSConfig
from kmfjax.control.episode import REASONS
from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.engine.loop import episode_loop
from kmfjax.engine.rollout import EngineConfig, oracle_assignment, run_episodes
from kmfjax.sim import robots
from kmfjax.sim.plant import make_plant
from kmfjax.sim.targets import random_tasks

from conftest import assert_same_bits


def test_the_loop_ends_at_the_first_finished_step_and_vmap_holds_each_lane():
    count = lambda c, i: (c + 1, c)  # noqa: E731  one per step: the carry counts the steps run
    stop_at = lambda c, i: c >= 5  # noqa: E731
    carry, outs = episode_loop(count, jnp.int32(0), 0, 100, stop_at)
    assert int(carry) == 5 and outs == {}  # not 100: the loop ended
    carry, outs = episode_loop(count, jnp.int32(0), -1, 100)  # no finish: the scan, from -1, with its outputs
    assert int(carry) == 101 and outs.shape == (101,)
    # Under vmap each episode stops at its own step (the batch runs until the last one has).
    lanes = jax.vmap(lambda c0, k: episode_loop(count, c0, 0, 100, lambda c, i: c >= k)[0])
    np.testing.assert_array_equal(lanes(jnp.zeros(3, jnp.int32), jnp.array([3, 7, 200])), [3, 7, 100])
    # Given the vmap axis's name, the loop asks once for the whole axis: it ends when every lane has finished,
    # and a lane that finished goes on taking the body's steps (the engine's body holds such an episode).
    axis = jax.vmap(lambda c0, k: episode_loop(count, c0, 0, 100, lambda c, i: c >= k, axis_name="e")[0],
                    axis_name="e")
    np.testing.assert_array_equal(axis(jnp.zeros(3, jnp.int32), jnp.array([3, 7, 9])), [9, 9, 9])
    np.testing.assert_array_equal(axis(jnp.zeros(2, jnp.int32), jnp.array([3, 200])), [100, 100])
    # The loop itself is not batched: its condition is one bool (a batched one would be lowered as a select
    # between old and new carries on every trip).
    def condition(fn):
        eqn, = (e for e in jax.make_jaxpr(fn)(jnp.zeros(3, jnp.int32), jnp.array([3, 7, 9])).eqns
                if e.primitive.name == "while")
        return eqn.params["cond_jaxpr"].out_avals[0].shape
    assert condition(axis) == () and condition(lanes) == (3,)


@pytest.fixture(scope="module")
def arm():
    robot = robots.make("planar2")
    plant = make_plant(robot)
    return plant, oracle_assignment(robot, plant), random_tasks(plant, jax.random.key(5), 6, -0.6, 0.6)


# Budgets a little below the steps each controller needs here, so that some episodes stop on success and
# others at the budget (asserted below); each runs in the program of the bucket of 10.
@pytest.mark.parametrize("config, budget", [(KMFConfig(), 9), (BroydenConfig(), 7), (DLSConfig(), 5)],
                         ids=["kmf", "broyden", "dls"])
def test_episodes_that_end_the_loop_early_are_the_scans_episodes(arm, config, budget):
    """An episode finishes by its stop or by its budget (below its bucket's scan); both kinds are in the
    batch. ``engine.early_exit=False`` runs the whole scan."""
    plant, S, tasks = arm
    engine = EngineConfig(chunk_size=8)
    episode = EpisodeSettings(budget=budget)
    loop = run_episodes(plant, tasks, config, jax.random.key(2), S=S, engine=engine, episode=episode)
    scan = run_episodes(plant, tasks, config, jax.random.key(2), S=S, engine=EngineConfig(chunk_size=8, early_exit=False),
                        episode=episode)
    reasons = {REASONS[r] for r in loop["reason"]}
    assert loop["success"].any() and not loop["success"].all(), (reasons, loop["steps"])
    for k in ("success", "steps", "explore_steps", "reason"):
        np.testing.assert_array_equal(loop[k], scan[k], err_msg=k)
    for k in ("final_dist", "final_q"):
        assert_same_bits(loop[k], scan[k], gpu_atol=1e-4, err_msg=k)
