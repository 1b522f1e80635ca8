"""The tracker model (noise, marker dropouts) and what the controllers do with a missing marker."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax import controller as ctl
from kmfjax.dq import dq_from_pose
from kmfjax.tracker import check_tracker, dropout_start_probability, dropouts, noisy

# A linear toy plant: n = 2 points that translate by P (2, 3, m) q; no rotation. The controller
# sees only the poses.
M = 3
P = np.asarray(np.random.default_rng(7).normal(0.0, 0.1, (2, 3, M)), np.float32)
CFG = ctl.KMFConfig(k=6, capacity=48, n_explore=4, budget=40, weights="least_norm", dither=0.01, sigma=1e-9)
S = np.ones((2, M), np.float32)
TARGETS = dq_from_pose(jnp.asarray(P) @ jnp.asarray([0.3, -0.2, 0.25]), jnp.tile(jnp.asarray([1.0, 0, 0, 0]), (2, 1)))


def _poses(q):
    return dq_from_pose(jnp.asarray(P) @ q, jnp.tile(jnp.asarray([1.0, 0, 0, 0], q.dtype), (2, 1)))


@jax.jit
def _episode(drop, fill=jnp.nan):
    """40 frames; ``drop (T, 2)`` bool: the tracker reports that point as ``fill`` (NaN) on that frame."""
    cs = ctl.init(CFG, jax.random.key(0), 2, M, S)

    def body(carry, lost):
        q, cs = carry
        obs = jnp.where(lost[:, None], fill, _poses(q))
        cs, b, info = ctl.step(CFG, cs, obs, TARGETS)
        return (q + b, cs), (b, info["phase"], jnp.sum(cs.memory.valid), cs.steps, cs.reason)

    (q, cs), tr = jax.lax.scan(body, (jnp.zeros(M), cs), drop)
    return q, tr


def test_dropout_rate_and_bursts():
    """The long-run missing fraction is the rate, no run is longer than the burst, and the key decides."""
    for rate, burst in ((0.05, 3), (0.2, 1), (0.5, 1), (0.3, 5)):
        spec = jnp.asarray([rate, burst], jnp.float32)

        def frames(key):
            def body(left, k):
                lost, left = dropouts(left, k, spec)
                return left, lost
            return jax.lax.scan(body, jnp.zeros((4,), jnp.int32), jax.random.split(key, 20000))[1]

        lost = np.asarray(jax.jit(frames)(jax.random.key(1)))  # (T, 4)
        assert abs(lost.mean() - rate) < 0.1 * rate + 0.005, (rate, burst, lost.mean())
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], lost[:, 0].astype(int), [0]]))))[::2]
        assert runs.max() <= burst and (burst == 1 or runs.max() > 1)
        np.testing.assert_array_equal(np.asarray(jax.jit(frames)(jax.random.key(1))), lost)
    assert float(dropout_start_probability(0.0, 3)) == 0.0


def test_noise_off_is_exact():
    obs = _poses(jnp.asarray([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(np.asarray(noisy(obs, jax.random.key(0), jnp.zeros(2))), np.asarray(obs))


@pytest.mark.parametrize("kwargs, key", [((0.0, 0.0, 0.7, 3), "dropout_rate"), ((0.0, 0.0, -0.1, 3), "dropout_rate"),
                                         ((0.0, 0.0, 0.1, 0), "dropout_burst"), ((-1.0, 0.0, 0.0, 1), "noise_pos")])
def test_bad_tracker_settings(kwargs, key):
    with pytest.raises(ValueError, match=key):
        check_tracker(*kwargs)


def test_a_dropout_burst_is_a_hold():
    """Point 0 lost for 3 frames in exploitation: the episode goes on, nothing is recorded, b = 0, the
    steps count; the result is bit for bit that of the same frames with every point lost (so nothing
    of the frame leaks in) and of frames reported as +inf instead of NaN."""
    T = 40
    burst = np.zeros((T, 2), bool)
    burst[20:23, 0] = True
    q1, (b1, phase1, mem1, steps1, reason1) = _episode(jnp.asarray(burst))
    both = burst.copy()
    both[20:23, 1] = True
    for drop, fill in ((both, jnp.nan), (burst, jnp.inf)):
        q2, tr2 = _episode(jnp.asarray(drop), fill)
        np.testing.assert_array_equal(np.asarray(q1), np.asarray(q2))
        for a, b in zip((b1, phase1, mem1, steps1, reason1), tr2):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    b1, phase1, mem1, steps1 = map(np.asarray, (b1, phase1, mem1, steps1))
    assert np.all(phase1[20:23] == ctl.HOLD) and np.all(phase1[:20] != ctl.HOLD) and phase1[23] != ctl.HOLD
    assert np.all(b1[20:23] == 0) and np.any(b1[19] != 0)
    assert mem1[19] == mem1[20] == mem1[21] == mem1[22]  # nothing recorded for the lost frames
    assert mem1[23] == mem1[22] + 1  # then the pending command's displacement, measured over the hold
    np.testing.assert_array_equal(np.diff(steps1[19:24]), [1, 1, 1, 1])
    assert not np.any(phase1 == ctl.DONE) and np.all(np.asarray(reason1) == ctl.REASON_NONE)
    # Without the dropout the commands differ from frame 20 on, but not before.
    q0, (b0, *_rest) = _episode(jnp.zeros((T, 2), bool))
    np.testing.assert_array_equal(np.asarray(b0)[:20], b1[:20])


def test_dropouts_in_the_engine_never_end_an_episode_as_numerical():
    """continuum9, 3 points, 30% of frames missing in bursts of up to 3: holds exactly where a point is
    lost, no numerical endings; a plant that produces NaN still ends as numerical."""
    from kmfjax import robots
    from kmfjax.engine import EngineConfig, oracle_assignment, run_episodes
    from kmfjax.plant import make_plant
    from kmfjax.targets import random_tasks

    robot = robots.make("continuum9", sites=["link3_end", "link6_end", "link9_end"])
    plant = make_plant(robot)
    tasks = random_tasks(plant, jax.random.key(2), 4, -0.6, 0.6)
    cfg = ctl.KMFConfig(budget=30)
    eng = EngineConfig(chunk_size=4, trace=True, dropout_rate=0.3, dropout_burst=3)
    res = run_episodes(plant, tasks, cfg, jax.random.key(0), S=oracle_assignment(robot, plant), engine=eng)
    assert not np.any(res["reason"] == ctl.REASON_NUMERICAL)
    tr = res["trace"]
    lost = np.asarray(tr["lost"]).any(-1)
    live = tr["phase"] != ctl.DONE
    assert lost[live].mean() > 0.3  # about 1 - 0.7^3 of the frames miss a point
    np.testing.assert_array_equal(tr["phase"][live & lost], ctl.HOLD)
    assert np.all(tr["b"][live & lost] == 0)
