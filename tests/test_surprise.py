"""The noise-aware discrepancy test on a plant whose response is exactly linear, with tracker noise.

Two control points translate by ``P (2, 3, m) q`` (no rotation: displacements are exactly linear in
the command); the tracker adds 2 mm and 1 degree of noise. The
controller never reaches its target (``sigma`` is tiny), so it exploits for the whole episode.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax import controller as ctl
from kmfjax.dq import dq_from_pose
from kmfjax.tracker import noisy

M, T, CHANGE = 3, 160, 100
NOISE = jnp.asarray([0.002, 0.01745])
P = np.asarray(np.random.default_rng(3).normal(0.0, 1.0, (2, 3, M)), np.float32)
# The "link change": the plant's response from step CHANGE on (the actuators' effects mixed and scaled).
P_AFTER = np.einsum("ijk,kl->ijl", P, np.asarray([[0.0, 1.5, 0.0], [1.5, 0.0, 0.0], [0.0, 0.0, -1.0]], np.float32))
S = np.ones((2, M), np.float32)


def _poses(P, q):
    return dq_from_pose(jnp.asarray(P) @ q, jnp.tile(jnp.asarray([1.0, 0, 0, 0]), (2, 1)))


@functools.lru_cache(maxsize=None)
def _episode(rule: str):
    cfg = ctl.KMFConfig(k=8, capacity=32, budget=T, sigma=1e-9, surprise=rule, n_reexplore=3)

    @jax.jit
    def run(key, change):
        cs = ctl.init(cfg, jax.random.fold_in(key, 0), 2, M, S, tracker_noise=NOISE)
        targets = _poses(P, jnp.asarray([2.0, -1.5, 1.0]))  # far: the controller keeps moving

        def body(carry, i):
            q, cs = carry
            plant = jnp.where(change & (i >= CHANGE), jnp.asarray(P_AFTER), jnp.asarray(P))
            obs = noisy(_poses(plant, q), jax.random.fold_in(key, i + 1), NOISE)
            cs, b, info = ctl.step(cfg, cs, obs, targets)
            judged = info["threshold"][0] > 0
            fired = judged & jnp.any(info["surprise"] > info["threshold"])
            return (q + b, cs), (judged, fired)

        return jax.lax.scan(body, (jnp.zeros(M), cs), jnp.arange(T))[1]

    return run


@pytest.mark.parametrize("rule", ["spec", "median"])
def test_noise_alone_rarely_fires_and_a_change_fires_within_five_steps(rule):
    run = _episode(rule)
    fires, judged, delays = 0, 0, []
    for seed in range(8):
        key = jax.random.key(seed)
        j, f = map(np.asarray, run(key, False))
        judged, fires = judged + j.sum(), fires + f.sum()
        j, f = map(np.asarray, run(key, True))
        after = np.flatnonzero(f[CHANGE:])
        delays.append(after[0] if len(after) else T)
    assert judged > 8 * 60  # mostly exploitation
    assert fires / judged <= 0.05, (rule, fires, judged)
    assert max(delays) < 5, (rule, delays)


def test_the_fixed_threshold_fires_on_noise():
    """The control: the paper's fixed 0.02 threshold fires on much more than 5% of the same steps."""
    run = _episode("fixed")
    j, f = map(np.asarray, run(jax.random.key(0), False))
    assert f.sum() / j.sum() > 0.2
