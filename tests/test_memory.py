"""The observation memory against a NumPy brute force."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dqref import dq_dist as np_dist
from dqref import random_pose
from kmfjax.control.memory import init_memory, nearest, nearest_fused, push


def _filled(rng, capacity, pushes, n=3, m=5):
    mem = init_memory(capacity, n, m)
    log = []
    for _ in range(pushes):
        pose = random_pose(rng, n).astype(np.float32)
        disp = random_pose(rng, n).astype(np.float32)
        act = rng.normal(size=m).astype(np.float32)
        mem = push(mem, pose, disp, act)
        log.append((pose, disp, act))
    return mem, log


def test_ring_buffer_overwrites_oldest(rng):
    mem, log = _filled(rng, 4, 6)
    assert np.asarray(mem.valid).all() and int(mem.head) == 2
    # Slots hold pushes 4, 5, 2, 3 (0-based): the two oldest were overwritten.
    for slot, i in zip(range(4), [4, 5, 2, 3]):
        np.testing.assert_array_equal(np.asarray(mem.act[slot]), log[i][2])
    skipped = push(mem, log[0][0], log[0][1], log[0][2], write=False)
    assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(jax.tree_util.tree_leaves(skipped), jax.tree_util.tree_leaves(mem)))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the reference divides by empty (zero) slots
@pytest.mark.parametrize("pushes", [2, 9, 20])
def test_nearest_matches_brute_force(rng, pushes):
    capacity, k = 12, 5
    mem, _ = _filled(rng, capacity, pushes)
    query = random_pose(rng, 3).astype(np.float32)
    valid = np.asarray(mem.valid)
    for point in range(3):
        idx, mask = nearest(mem, point, jnp.asarray(query[point]), k)
        d = np_dist(np.asarray(mem.pose[:, point], float), query[point][None].astype(float))
        d[~valid] = np.inf
        want = np.argsort(d, kind="stable")[:k]
        got = np.asarray(idx)[np.asarray(mask)]
        assert set(got) == set(want[np.isfinite(d[want])])
        assert int(np.asarray(mask).sum()) == min(k, valid.sum())
    idx, mask = nearest_fused(mem, jnp.asarray(query), k)
    d = sum(np_dist(np.asarray(mem.pose[:, i], float), query[i][None].astype(float)) for i in range(3))
    d[~valid] = np.inf
    want = np.argsort(d)[: min(k, valid.sum())]
    assert set(np.asarray(idx)[np.asarray(mask)]) == set(want)


def test_bad_capacity():
    with pytest.raises(ValueError, match="capacity must be >= 1"):
        init_memory(0, 1, 1)
