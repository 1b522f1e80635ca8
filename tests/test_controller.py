"""Controller unit tests on a tiny pure-JAX plant (no MJX: each compiles in seconds).

The plant is a planar arm of ``M`` revolute joints about z with link lengths ``L``; control point ``i``
is the end of link ``SITES[i]``, its pose the DQ of the rotation ``sum(q[:SITES[i]])`` about z and the
position of that link's end. The controllers are run through the ``kmfjax.control.registry`` interface, in a
``lax.scan`` like the engine's (kinematic plant, exact tracker), so the same loop serves KMF and Broyden.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.control import registry
from kmfjax.control.bookkeeping import episode_step
from kmfjax.control.baselines import BroydenConfig
from kmfjax.control.kmf import EXPLORE_MARGIN, KMFConfig
from kmfjax.dq import dq_dist, dq_from_pose
from kmfjax.control.episode import DISCOVERY, DONE, EXPLOIT, EXPLORE, HOLD, REASON_BUDGET, REASON_NONE, EpisodeSettings

M = 3
L = np.asarray([0.35, 0.3, 0.25])
SITES = (2, 3)  # the ends of links 2 and 3
N = len(SITES)
#: Point i is moved by the joints up to its link.
S_TRUE = np.asarray([[1.0 if j < s else 0.0 for j in range(M)] for s in SITES], np.float32)

KMF = KMFConfig()
BROYDEN = BroydenConfig()
#: The episode's settings of every run here.
EPISODE = EpisodeSettings(budget=120)


def poses(q: jax.Array) -> jax.Array:
    """``(N, 8)`` control-point DQs of the planar arm at joints ``q (M,)``."""
    theta = jnp.cumsum(q)
    lengths = jnp.asarray(L, q.dtype)
    ends = jnp.cumsum(jnp.stack([lengths * jnp.cos(theta), lengths * jnp.sin(theta), jnp.zeros(M, q.dtype)], -1),
                      axis=0)
    idx = np.asarray(SITES) - 1
    half = theta[idx] / 2
    quat = jnp.stack([jnp.cos(half), jnp.zeros_like(half), jnp.zeros_like(half), jnp.sin(half)], -1)
    return dq_from_pose(ends[idx], quat)


#: Scan steps past the controller's own (the engine's budget + extra steps + 1): a finished episode must stay so.
EXTRA = 20
#: Every run is padded to this many episodes, so that each configuration compiles once.
BATCH = 8


@functools.lru_cache(maxsize=None)
def _rollout(config, dtype: str = "float32"):
    """``(T, jit(vmap(episode)))``: ``(keys (B,), targets (B, N, 8), lost (B, T, N)) -> (final q, state, trace)``."""
    ctrl = registry.build(config, EPISODE)
    T = EPISODE.budget + registry.extra_steps(config, M) + 1 + EXTRA

    def episode(key, targets, lost):
        dt = jnp.dtype(dtype)
        targets = targets.astype(dt)
        S = jnp.asarray(S_TRUE, dt) if registry.needs_S(config) else jnp.zeros((N, M), dt)
        cs = ctrl.init(key, N, M, S, jnp.zeros(2, dt), False)

        def body(carry, x):
            q, cs = carry
            miss = x
            obs = jnp.where(miss[:, None], jnp.nan, poses(q))
            new, b, info = episode_step(ctrl, cs, obs, targets, None, EPISODE.budget)  # the budget is the episode's
            q = jnp.where(cs.status.phase == DONE, q, q + b)
            return (q, new), {"b": b, "phase": info["phase"], "done": new.status.phase == DONE, "steps": new.status.steps,
                              "memory": jnp.sum(new.memory.valid) if hasattr(new, "memory") else jnp.int32(0)}

        (q, cs), tr = jax.lax.scan(body, (jnp.zeros(M, dt), cs), lost)
        return q, cs, tr

    return T, jax.jit(jax.vmap(episode))


def _run(config, target_q, dtype="float32", lost=None, shift=0.0):
    """Episodes towards the poses at ``target_q (B, M)``, moved by ``shift`` m along x (out of reach)."""
    T, fn = _rollout(config, dtype)
    B = len(target_q)
    assert B <= BATCH
    target_q = np.concatenate([target_q, np.repeat(target_q[-1:], BATCH - B, 0)])  # one compiled batch size
    lost = np.zeros((B, T, N), bool) if lost is None else lost
    lost = np.concatenate([lost, np.zeros((BATCH - B, T, N), bool)])
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(0), i))(jnp.arange(BATCH))
    dt = jnp.dtype(dtype)
    targets = jax.vmap(poses)(jnp.asarray(target_q, dt))
    if shift:
        from kmfjax.dq import dq_mul

        targets = dq_mul(dq_from_pose(jnp.asarray([shift, 0.0, 0.0], dt), jnp.asarray([1.0, 0, 0, 0], dt)), targets)
    return jax.tree_util.tree_map(lambda x: x[:B], fn(keys[:BATCH], targets, jnp.asarray(lost)))


def _targets(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.6, 0.6, (n, M)).astype(np.float32)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_kmf_reaches_random_targets(dtype):
    tq = _targets(8)
    with jax.enable_x64(dtype == "float64"):
        q, cs, tr = _run(KMF, tq, dtype)
        final = jax.vmap(lambda a, b: dq_dist(poses(a), poses(b)))(q, jnp.asarray(tq, q.dtype))
    assert q.dtype == jnp.dtype(dtype)
    ok = np.asarray(cs.status.success)
    assert ok.sum() >= 7, (ok, np.asarray(cs.status.steps))
    assert np.all(np.asarray(final)[ok] < EPISODE.sigma)
    assert np.all(np.asarray(cs.status.reason)[ok] == REASON_NONE)
    # The start explores the actuators that move a point (all three here) plus the margin, then exploits.
    np.testing.assert_array_equal(np.asarray(cs.status.explore_steps)[ok], M + EXPLORE_MARGIN)
    phases = np.asarray(tr["phase"])
    assert np.all(phases[:, :M + EXPLORE_MARGIN] == EXPLORE) and np.all(phases[ok, M + EXPLORE_MARGIN] == EXPLOIT)


def test_broyden_reaches_the_same_targets_through_the_same_interface():
    q, cs, _ = _run(BROYDEN, _targets(8))
    assert np.asarray(cs.status.success).sum() >= 7
    np.testing.assert_array_equal(np.asarray(cs.status.explore_steps), M)  # one probe per actuator


def test_a_finished_episode_is_frozen_and_sends_nothing():
    _, cs, tr = _run(KMF, _targets(4))
    done = np.asarray(tr["done"])
    b = np.asarray(tr["b"])
    steps = np.asarray(tr["steps"])
    for e in range(4):
        first = int(np.argmax(done[e]))
        assert done[e, first:].all()
        assert np.all(b[e, first:] == 0) and np.all(steps[e, first:] == steps[e, first])


def test_out_of_budget_stops_with_reason_budget():
    _, cs, tr = _run(KMF, _targets(2), shift=2.0)  # 2 m beyond an arm of 0.9 m
    np.testing.assert_array_equal(np.asarray(cs.status.steps), EPISODE.budget)
    assert not np.asarray(cs.status.success).any() and np.all(np.asarray(cs.status.reason) == REASON_BUDGET)
    assert np.all(np.asarray(cs.status.phase) == DONE)


def test_the_budget_is_the_episodes_kmf_alone_never_stops_for_it():
    """KMF's step counts its steps but never ends on them: past the budget, and far from the target, it sends a
    command; the episode's bookkeeping (``episode_step`` with the budget) ends that frame, with no command."""
    import dataclasses

    ctrl = registry.build(KMF, EPISODE)
    cs = ctrl.init(jax.random.key(0), N, M, jnp.asarray(S_TRUE), jnp.zeros(2), False)
    spent = dataclasses.replace(cs, status=dataclasses.replace(cs.status, steps=jnp.int32(EPISODE.budget + 5)))
    far = poses(jnp.asarray([1.0, -1.0, 1.0]))
    new, b, info = ctrl.step(spent, poses(jnp.zeros(M)), far, None)
    assert int(new.status.phase) != DONE and int(new.status.reason) == REASON_NONE and np.abs(np.asarray(b)).max() > 0
    new, b, info = episode_step(ctrl, spent, poses(jnp.zeros(M)), far, None, EPISODE.budget)
    assert int(new.status.phase) == DONE and int(new.status.reason) == REASON_BUDGET and not np.asarray(b).any()
    assert int(new.status.steps) == EPISODE.budget + 5 and int(info["phase"]) == DONE


def test_a_missing_marker_is_a_hold_that_counts_against_the_budget():
    T, _ = _rollout(KMF)
    lost = np.zeros((2, T, N), bool)
    lost[:, 8:11, 1] = True  # the second point is lost for three frames, after the exploration
    _, _, tr = _run(KMF, _targets(2), lost=lost, shift=2.0)  # out of reach: still moving at frame 8
    b, phase, mem, steps = (np.asarray(tr[k]) for k in ("b", "phase", "memory", "steps"))
    assert np.all(phase[:, 7] == EXPLOIT)
    assert np.all(phase[:, 8:11] == HOLD) and np.all(b[:, 8:11] == 0)
    # Nothing recorded while held; the pending command is recorded at the next complete frame.
    assert np.all(mem[:, 8:11] == mem[:, 7:8]) and np.all(mem[:, 11] == mem[:, 7] + 1)
    np.testing.assert_array_equal(steps[:, 10] - steps[:, 7], 3)


def test_probe_discovery_finds_the_assignment():
    cfg = KMFConfig(discovery="probe")
    _, cs, tr = _run(cfg, _targets(4))
    np.testing.assert_array_equal(np.asarray(cs.S), np.broadcast_to(S_TRUE, (4, N, M)))
    np.testing.assert_array_equal(np.asarray(cs.status.discovery_steps), 2 * M)
    assert np.all(np.asarray(tr["phase"])[:, : 2 * M] == DISCOVERY)
    assert np.asarray(cs.status.success).sum() >= 3
