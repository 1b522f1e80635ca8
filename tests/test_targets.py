"""Tasks: the paper's tasks, random reachable targets, reproducibility."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kmfjax.dq as kd
from kmfjax.sim import robots
from kmfjax.sim.plant import PlantConfig, make_plant, poses_at
from kmfjax.sim.targets import TASK_JOINTS, named_task, random_tasks

SITES = ["link3_end", "link6_end", "link9_end"]


@pytest.fixture(scope="module")
def plant():
    return make_plant(robots.make("continuum9", sites=SITES))


def test_table4_tasks_grow_in_difficulty(plant):
    home = jax.jit(poses_at)(plant, jnp.zeros(9))
    ee = [float(kd.dq_dist(home[-1], named_task(plant, f"table4_task{i}").targets[-1])) for i in (1, 2, 3)]
    assert ee[0] < ee[2] and ee[1] < ee[2]
    t3 = named_task(plant, "table4_task3")
    assert float(kd.dq_translation(t3.targets[-1])[0]) < 0  # the back-arch ends behind the base


def test_random_tasks_are_reachable_and_reproducible(plant):
    key = jax.random.key(3)
    a = random_tasks(plant, key, 8, -0.6, 0.6)
    assert a.targets.shape == (8, 3, 8) and a.target_q.shape == (8, 9)
    assert np.all(np.abs(np.asarray(a.target_q)) <= 0.6)
    np.testing.assert_allclose(
        np.asarray(a.targets), np.asarray(jax.vmap(lambda q: poses_at(plant, q))(a.target_q)), atol=1e-6
    )
    # Task i is the same whatever batch it is drawn in.
    b = random_tasks(plant, key, 8, -0.6, 0.6, first_index=5)
    np.testing.assert_array_equal(np.asarray(a.target_q[5:8]), np.asarray(b.target_q[:3]))
    c = random_tasks(plant, jax.random.key(4), 8, -0.6, 0.6)
    assert not np.allclose(np.asarray(a.target_q), np.asarray(c.target_q))


def test_random_tasks_min_distance_and_enabled_joints():
    plant = make_plant(robots.make("continuum9", sites=SITES), PlantConfig(n_enabled=4))
    t = random_tasks(plant, jax.random.key(0), 8, -0.6, 0.6, min_dist=0.3)
    q = np.asarray(t.target_q)
    assert np.all(q[:, :5] == 0)
    start = jax.jit(poses_at)(plant, jnp.zeros(9))
    far = np.asarray(jnp.max(kd.dq_dist(start[None], t.targets), axis=-1))
    assert np.all(far >= 0.3)


def test_bad_task_inputs(plant):
    with pytest.raises(ValueError, match="unknown task 'table9'"):
        named_task(plant, "table9")
    with pytest.raises(ValueError, match=">= 1"):
        random_tasks(plant, jax.random.key(0), 0, -1, 1)
    with pytest.raises(ValueError, match="q_low must be <= q_high"):
        random_tasks(plant, jax.random.key(0), 2, 1.0, -1.0)
    small = make_plant(robots.make("planar2"))
    with pytest.raises(ValueError, match="9-joint robot"):
        named_task(small, "table2")
    assert set(TASK_JOINTS) == {"table2", "table4_task1", "table4_task2", "table4_task3"}
