"""The controller on a plant whose response is exactly linear: the noise-aware discrepancy test, and
what a marker dropout does.

Two control points translate by ``P (2, 3, m) q`` (no rotation: displacements are exactly linear in
the command); the tracker adds 2 mm and 1 degree of noise. The controller never reaches its target
(``sigma`` is tiny), so it exploits for the whole episode. One compiled episode per rule serves
every test here.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.control import kmf as ctl
from kmfjax.control.episode import EpisodeSettings
from kmfjax.dq import dq_from_pose
from kmfjax.sim.tracker import noisy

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
    cfg = ctl.KMFConfig(k=8, capacity=32, surprise=rule, n_reexplore=3)
    episode = EpisodeSettings(budget=T, sigma=1e-9)

    @jax.jit
    def run(key, change, drop=jnp.zeros((T, 2), bool), fill=jnp.nan):
        """``drop (T, 2)``: the tracker reports that point as ``fill`` on that frame."""
        cs = ctl.init(cfg, jax.random.fold_in(key, 0), 2, M, S, tracker_noise=NOISE, episode=episode)
        targets = _poses(P, jnp.asarray([2.0, -1.5, 1.0]))  # far: the controller keeps moving

        def body(carry, x):
            i, lost = x
            q, cs = carry
            plant = jnp.where(change & (i >= CHANGE), jnp.asarray(P_AFTER), jnp.asarray(P))
            obs = noisy(_poses(plant, q), jax.random.fold_in(key, i + 1), NOISE)
            obs = jnp.where(lost[:, None], fill, obs)
            cs, b, info = ctl.step(cfg, cs, obs, targets, episode=episode)
            judged = info["threshold"][0] > 0
            fired = judged & jnp.any(info["surprise"] > info["threshold"])
            return (q + b, cs), (judged, fired, b, info["phase"], jnp.sum(cs.memory.valid), cs.status.steps, cs.status.reason)

        (q, _), out = jax.lax.scan(body, (jnp.zeros(M), cs), (jnp.arange(T), drop))
        return q, out

    return run


@pytest.mark.parametrize("rule", ["spec", "median"])
def test_noise_alone_rarely_fires_and_a_change_fires_within_five_steps(rule):
    run = _episode(rule)
    fires, judged, delays = 0, 0, []
    for seed in range(8):
        key = jax.random.key(seed)
        j, f = map(np.asarray, run(key, False)[1][:2])
        judged, fires = judged + j.sum(), fires + f.sum()
        j, f = map(np.asarray, run(key, True)[1][:2])
        after = np.flatnonzero(f[CHANGE:])
        delays.append(after[0] if len(after) else T)
    assert judged > 8 * 60  # mostly exploitation
    assert fires / judged <= 0.05, (rule, fires, judged)
    assert max(delays) < 5, (rule, delays)


def test_the_fixed_threshold_fires_on_noise():
    """The control: the paper's fixed 0.02 threshold fires on much more than 5% of the same steps."""
    run = _episode("fixed")
    j, f = map(np.asarray, run(jax.random.key(0), False)[1][:2])
    assert f.sum() / j.sum() > 0.2


def test_a_dropout_burst_is_a_hold():
    """Point 0 lost for 3 frames in exploitation: the episode goes on, nothing is recorded, b = 0, the
    steps count; the result is bit for bit that of the same frames with every point lost (so nothing
    of the frame leaks in) and of the frames reported as +inf instead of NaN."""
    run = _episode("spec")
    key = jax.random.key(4)
    burst = np.zeros((T, 2), bool)
    burst[20:23, 0] = True
    q1, (_, _, b1, phase1, mem1, steps1, reason1) = run(key, False, jnp.asarray(burst))
    both = burst.copy()
    both[20:23, 1] = True
    for drop, fill in ((both, jnp.nan), (burst, jnp.inf)):
        q2, tr2 = run(key, False, jnp.asarray(drop), fill)
        np.testing.assert_array_equal(np.asarray(q1), np.asarray(q2))
        for a, b in zip((b1, phase1, mem1, steps1, reason1), tr2[2:]):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    b1, phase1, mem1, steps1 = map(np.asarray, (b1, phase1, mem1, steps1))
    assert np.all(phase1[20:23] == ctl.HOLD) and np.all(phase1[:20] != ctl.HOLD) and phase1[23] != ctl.HOLD
    assert np.all(b1[20:23] == 0) and np.any(b1[19] != 0) and phase1[19] == ctl.EXPLOIT
    assert mem1[19] == mem1[20] == mem1[21] == mem1[22]  # nothing recorded for the lost frames
    assert mem1[23] == mem1[22] + 1  # then the pending command's displacement, measured over the hold
    np.testing.assert_array_equal(np.diff(steps1[19:24]), [1, 1, 1, 1])
    assert not np.any(phase1 == ctl.DONE) and np.all(np.asarray(reason1) == ctl.REASON_NONE)
    # Without the dropout the commands differ from frame 20 on, but not before.
    _, (_, _, b0, *_rest) = run(key, False)
    np.testing.assert_array_equal(np.asarray(b0)[:20], b1[:20])
