"""The stages of an episode's step, each a pure function testable alone (``kmfjax.engine.rollout`` composes
them; brax's wrappers are the model).

- ``scenario_plant``: the robot at step ``i`` (a mid-episode change swaps every array leaf at ``change_step``);
- ``goal``: the targets a step aims at and those it is judged on (a tracking task: ``lookahead`` steps ahead);
- ``tracker_frame``: what the tracker shows (noise, then dropouts: a lost point's row is NaN);
- ``delayed``: what the controller sees of it, ``latency`` steps late (``EngineConfig.latency``);
- ``look``, ``rested`` and ``wait_hold``: the look-then-move tracker model (``EngineConfig.wait``): after each
  command the episode holds for ``wait`` steps, and the controller decides on the mean of the frames taken
  after the command (those the latency has let through), not on a stale or single noisy one;
- ``hold``: a step that must not act (the plant failed, the opening iteration, past the budget's own scan)
  keeps the controller's state and sends nothing;
- ``advance``: the plant moves while the episode is live (or its servos settle after the stop);
- ``judge``: the episode's success and its reason, on the true poses at the end.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.control.bookkeeping import held_status, pause, with_status
from kmfjax.control.episode import DONE, HOLD, REASON_BUDGET, REASON_NONE, REASON_NUMERICAL, REASON_TRACKER, REASON_UNSETTLED
from kmfjax.control.termination import missing
from kmfjax.dq import dq_normalize
from kmfjax.sim.tracker import dropouts, noisy

__all__ = ["scenario_plant", "goal", "tracker_frame", "delayed", "look", "rested", "init_wait", "wait_frame",
           "after_command", "wait_hold", "hold", "advance", "judge"]


def scenario_plant(plant, i, after=None, change_step=None):
    """The plant at step ``i``: ``plant``, or with ``after`` (a plant of the same structure) from step
    ``change_step`` on, leaf by leaf (the static metadata, collision-only bounds, stays that of ``plant``)."""
    if after is None:
        return plant
    later = i >= change_step
    leaves, treedef = jax.tree_util.tree_flatten(plant)
    return jax.tree_util.tree_unflatten(treedef, [jnp.where(later, b, a)
                                                  for a, b in zip(leaves, jax.tree_util.tree_leaves(after))])


def goal(targets, path, i, lookahead):
    """``(aim, want)`` ``(n, 8)`` each at step ``i``: the targets the controller is given and those the step is
    judged on. Without a ``path`` ``(T, n, 8)`` both are ``targets``; along one, the path's pose ``lookahead``
    steps ahead and the one of step ``i`` (both held at the path's end)."""
    if path is None:
        return targets, targets
    last = path.shape[0] - 1
    return path[jnp.minimum(i + lookahead, last)], path[jnp.minimum(i, last)]


def tracker_frame(true_obs, i, left, nkey, dkey, noise, dropout, first=None):
    """``(obs, lost, left)``: the tracker's frame at step ``i`` from the true poses ``(n, 8)``: Gaussian noise
    (``noise (2,)``, key ``fold_in(nkey, i)``), then dropouts (``dropout (2,)``, key ``fold_in(dkey, i)``; a lost
    point's row is NaN), ``lost (n,)`` and the dropouts' state ``left (n,)`` for the next step (kept as it was on
    an opening iteration, ``first``)."""
    obs = noisy(true_obs, jax.random.fold_in(nkey, i), noise)
    lost, left_new = dropouts(left, jax.random.fold_in(dkey, i), dropout)
    left = left_new if first is None else jnp.where(first, left, left_new)
    return jnp.where(lost[:, None], jnp.nan, obs), lost, left


def delayed(frames, obs, latency, fill):
    """``(seen, frames)``: the frame the controller sees at this step, ``latency`` steps old (a traced int below
    the buffer's length), and the buffer ``frames (slots, n, 8)`` with ``obs`` (this step's frame) in front;
    where ``fill`` (the episode's first frame), every slot is ``obs``: before the first frames arrive the
    controller sees the start pose."""
    frames = jnp.where(fill, jnp.broadcast_to(obs, frames.shape), jnp.concatenate([obs[None], frames[:-1]]))
    return frames[latency], frames


def look(acc, count, obs, fresh):
    """``(acc, count)``: the sums ``(n, 8)`` and counts ``(n,)`` of the frames at rest since the last command,
    with this step's ``obs (n, 8)`` added where ``fresh`` (a frame taken after the command) and not lost (a NaN
    row). Each row is summed with the sign that agrees with what is summed so far (``q`` and ``-q`` are one
    pose)."""
    add = fresh & ~missing(obs)
    ref = jnp.where((count > 0)[:, None], acc, obs)
    sign = jnp.where(jnp.sum(ref[:, :4] * obs[:, :4], axis=-1) < 0, -1.0, 1.0).astype(obs.dtype)
    acc = acc + jnp.where(add[:, None], sign[:, None] * jnp.nan_to_num(obs), 0.0)
    return acc, count + add.astype(count.dtype)


def rested(acc, count, obs):
    """``(n, 8)``: the pose a controller decides on after a wait: the mean of the frames at rest (``look``'s sums,
    normalised: for the small spread of tracker noise, the mean pose), and ``obs`` for a point with none."""
    mean = dq_normalize(acc / jnp.maximum(count, 1).astype(acc.dtype)[:, None])
    return jnp.where((count > 0)[:, None], mean, obs)


def init_wait(n: int, dtype):
    """The wait stage's carry before the first command: ``(since, acc, count)``: steps since the last command
    (large: the first decision does not wait) and ``look``'s sums and counts."""
    return jnp.asarray(1 << 30, jnp.int32), jnp.zeros((n, 8), dtype), jnp.zeros((n,), jnp.int32)


def wait_frame(waited, obs, latency, wait, may_wait):
    """``(obs, waiting, waited)`` of a step: this step's frame ``obs (n, 8)`` (as the controller sees it, ``latency``
    steps late) joins the frames at rest where it was taken after the last command; the episode waits while fewer
    than ``wait`` steps have passed since the command (and ``may_wait``: not past the budget, not the opening
    iteration); a decision after a wait sees the mean of the frames at rest (``rested``), a wait of 0 the frame."""
    since, acc, count = waited
    acc, count = look(acc, count, obs, since > latency)
    waiting = (since <= wait) & may_wait
    obs = jnp.where((wait > 0) & ~waiting, rested(acc, count, obs), obs)
    return obs, waiting, (since, acc, count)


def after_command(waited, sent):
    """The wait stage's carry for the next step: where a command was ``sent``, the next step is the first after it,
    with no frame at rest yet."""
    since, acc, count = waited
    return jnp.where(sent, 1, since + 1), jnp.where(sent, 0.0, acc), jnp.where(sent, 0, count)


def wait_hold(waiting, state, new, b, info, idle_info):
    """``(state, b, info)`` of a step the episode waits on (``waiting``): the controller's ``state`` as it was,
    the step counted against the budget (``held_status``), no command, and the controller's idle trace row
    (``idle_info(info)``) with phase ``HOLD``; else ``new``, ``b`` and ``info`` as the controller gave them."""
    state, b, _ = pause(waiting, with_status(state, held_status(state.status)), new, b)  # the shared hold rule
    idle = idle_info(info)
    info = {k: jnp.where(waiting, jnp.asarray(idle[k], v.dtype), v) for k, v in info.items()}
    info["phase"] = jnp.where(waiting, HOLD, info["phase"]).astype(jnp.int32)  # the controller's own row otherwise
    return state, b, info


def hold(stop, old, new, b):
    """``(state, b)``: where ``stop``, the controller's state stays ``old`` and the command is zero."""
    new = jax.tree_util.tree_map(lambda a, c: jnp.where(stop, a, c), old, new)
    return new, jnp.where(stop, jnp.zeros_like(b), b)


def advance(ps, ps_next, moving):
    """The plant's next state: ``ps_next`` where ``moving``, else ``ps`` as it is."""
    return jax.tree_util.tree_map(lambda a, c: jnp.where(moving, c, a), ps, ps_next)


def judge(status, final, at_stop, sigma, fault, tracking: bool):
    """``(success, reason)`` of an episode from its controller's final ``status``, the true distances ``final
    (n,)`` of every point at the end and ``at_stop (n,)`` at the controller's stop.

    Success needs the controller to stop on "reached" *and* every true distance to be within ``sigma``. A stop
    on "reached" that was wrong already at the stop is ``tracker`` (the tracker misled it), one that was right
    there but not after the servos settled is ``unsettled``; no stop is ``budget``. A tracking task (no stop on
    success) succeeds on the path at the end, and is ``budget`` only off it. A plant that failed (``fault``) is
    ``numerical`` and no success."""
    truly = jnp.all(final < sigma)
    reason = jnp.where(status.phase == DONE, status.reason, REASON_BUDGET)
    truly_at_stop = jnp.all(at_stop < sigma)
    reason = jnp.where(status.success & ~truly, jnp.where(truly_at_stop, REASON_UNSETTLED, REASON_TRACKER), reason)
    if tracking:
        reason = jnp.where(truly, REASON_NONE, REASON_BUDGET)
    reason = jnp.where(fault, REASON_NUMERICAL, reason)
    return (truly if tracking else status.success & truly) & ~fault, reason
