"""The stages of an episode's step (``kmfjax.engine.stages``), each alone."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from kmfjax.control.bookkeeping import init_status
from kmfjax.control.episode import (DONE, EXPLOIT, REASON_BUDGET, REASON_NONE, REASON_NUMERICAL, REASON_TRACKER,
                                    REASON_UNSETTLED, REASONS)
from kmfjax.dq import dq_from_pose
from kmfjax.engine import stages

KEY = jax.random.PRNGKey(0)


def _poses(n=3, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return dq_from_pose(jnp.asarray(rng.normal(size=(n, 3)), jnp.float32), jnp.asarray(q, jnp.float32))


def test_the_tracker_frame_without_noise_or_dropouts_is_the_truth_bit_for_bit():
    true = _poses()
    obs, lost, left = stages.tracker_frame(true, 3, jnp.zeros(3, jnp.int32), KEY, KEY, jnp.zeros(2), jnp.zeros(2))
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(true))
    assert not np.asarray(lost).any() and not np.asarray(left).any()


def test_the_tracker_frame_blanks_lost_points_and_keeps_its_state_on_the_opening_iteration():
    true = _poses(50)
    obs, lost, left = stages.tracker_frame(true, 1, jnp.zeros(50, jnp.int32), KEY, KEY, jnp.zeros(2),
                                           jnp.asarray([0.3, 3.0]))
    lost = np.asarray(lost)
    assert 0 < lost.sum() < 50
    assert np.isnan(np.asarray(obs)[lost]).all() and np.isfinite(np.asarray(obs)[~lost]).all()
    kept = stages.tracker_frame(true, 1, jnp.full(50, 2, jnp.int32), KEY, KEY, jnp.zeros(2), jnp.asarray([0.3, 3.0]),
                                first=jnp.asarray(True))[2]
    np.testing.assert_array_equal(np.asarray(kept), 2)
    noisy = stages.tracker_frame(true, 1, jnp.zeros(50, jnp.int32), KEY, KEY, jnp.asarray([1e-3, 1e-3]),
                                 jnp.zeros(2))[0]
    gap = np.abs(np.asarray(noisy) - np.asarray(true)).max()
    assert 0 < gap < 0.02


def test_the_goal_is_the_targets_or_the_path_ahead_held_at_its_end():
    targets, path = _poses(2), jnp.stack([_poses(2, s) for s in range(5)])
    aim, want = stages.goal(targets, None, 7, None)
    assert aim is targets and want is targets
    aim, want = stages.goal(targets, path, 1, 2)
    np.testing.assert_array_equal(np.asarray(aim), np.asarray(path[3]))
    np.testing.assert_array_equal(np.asarray(want), np.asarray(path[1]))
    aim, want = stages.goal(targets, path, 4, 2)
    np.testing.assert_array_equal(np.asarray(aim), np.asarray(path[4]))


def test_the_scenario_plant_changes_every_leaf_at_the_change_step():
    before, after = {"a": jnp.zeros(3), "b": jnp.asarray(1.0)}, {"a": jnp.ones(3), "b": jnp.asarray(2.0)}
    assert stages.scenario_plant(before, 5) is before
    early = stages.scenario_plant(before, jnp.asarray(4), after, jnp.asarray(5))
    late = stages.scenario_plant(before, jnp.asarray(5), after, jnp.asarray(5))
    assert float(early["b"]) == 1.0 and not np.asarray(early["a"]).any()
    assert float(late["b"]) == 2.0 and np.asarray(late["a"]).all()


def test_hold_keeps_the_state_and_sends_nothing_and_advance_moves_only_when_told():
    old, new, b = {"x": jnp.asarray(1.0)}, {"x": jnp.asarray(2.0)}, jnp.ones(3)
    s, c = stages.hold(jnp.asarray(True), old, new, b)
    assert float(s["x"]) == 1.0 and not np.asarray(c).any()
    s, c = stages.hold(jnp.asarray(False), old, new, b)
    assert float(s["x"]) == 2.0 and np.asarray(c).all()
    assert float(stages.advance(old, new, jnp.asarray(False))["x"]) == 1.0
    assert float(stages.advance(old, new, jnp.asarray(True))["x"]) == 2.0


def _status(phase, success=False, reason=REASON_NONE):
    return dataclasses.replace(init_status(EXPLOIT), phase=jnp.asarray(phase, jnp.int32),
                               success=jnp.asarray(success), reason=jnp.asarray(reason, jnp.int32))


def _judge(status, final, at_stop, fault=False, tracking=False):
    success, reason = stages.judge(status, jnp.asarray(final), jnp.asarray(at_stop), 0.03, jnp.asarray(fault),
                                   tracking)
    return bool(success), REASONS[int(reason)]


def test_judge_gives_every_reason_on_the_true_poses():
    near, far = [0.01, 0.02], [0.01, 0.05]
    assert _judge(_status(DONE, True), near, near) == (True, "none")
    assert _judge(_status(DONE, True), far, far) == (False, REASONS[REASON_TRACKER])  # misled at the stop
    assert _judge(_status(DONE, True), far, near) == (False, REASONS[REASON_UNSETTLED])  # right, then it moved
    assert _judge(_status(EXPLOIT), near, near) == (False, REASONS[REASON_BUDGET])  # never stopped
    assert _judge(_status(DONE, True), near, near, fault=True) == (False, REASONS[REASON_NUMERICAL])
    # A tracking task never stops on success: on the path at the end, or out at the budget.
    assert _judge(_status(EXPLOIT), near, [np.inf, np.inf], tracking=True) == (True, "none")
    assert _judge(_status(EXPLOIT), far, [np.inf, np.inf], tracking=True) == (False, REASONS[REASON_BUDGET])


def _counter(reach_at=None):
    """A controller that commands 1 on every frame and counts it, reaching (``DONE``, success) at step
    ``reach_at``; it knows nothing of its budget."""
    from kmfjax.control.interface import Controller

    def step(state, observation, targets, aux):
        reached = jnp.asarray(False) if reach_at is None else state.status.steps >= reach_at
        status = dataclasses.replace(state.status, steps=state.status.steps + (~reached).astype(jnp.int32),
                                     phase=jnp.where(reached, DONE, EXPLOIT).astype(jnp.int32), success=reached)
        return dataclasses.replace(state, status=status), jnp.ones(2), {"phase": status.phase, "dist": jnp.zeros(1)}

    return Controller(init=None, step=step)


@dataclasses.dataclass(frozen=True)
class _State:
    status: object


jax.tree_util.register_dataclass(_State, data_fields=["status"], meta_fields=[])


def test_the_episode_stops_a_controller_that_does_not_count_its_budget():
    from kmfjax.control.bookkeeping import episode_step

    state = _State(init_status(EXPLOIT))
    ctrl = _counter()
    for _ in range(3):
        state, b, info = episode_step(ctrl, state, None, None, None, 3)
    assert int(state.status.steps) == 3 and int(state.status.phase) == EXPLOIT and np.asarray(b).all()
    state, b, info = episode_step(ctrl, state, None, None, None, 3)  # the frame that starts out of budget
    assert int(state.status.steps) == 3 and int(state.status.phase) == DONE
    assert int(state.status.reason) == REASON_BUDGET and not bool(state.status.success)
    assert not np.asarray(b).any() and int(info["phase"]) == DONE and bool(info["done"])
    # A step that stops by itself on that frame (reached at the last step) keeps its own stop.
    state = _State(dataclasses.replace(init_status(EXPLOIT), steps=jnp.asarray(3, jnp.int32)))
    state, b, _ = episode_step(_counter(reach_at=3), state, None, None, None, 3)
    assert bool(state.status.success) and int(state.status.reason) == REASON_NONE and not np.asarray(b).any()
    # Without a budget, the episode never stops it.
    state = _State(dataclasses.replace(init_status(EXPLOIT), steps=jnp.asarray(99, jnp.int32)))
    state, b, _ = episode_step(ctrl, state, None, None, None)
    assert int(state.status.phase) == EXPLOIT and int(state.status.steps) == 100
