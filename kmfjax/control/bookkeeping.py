"""The episode contract: the ``Status`` every controller state carries, and the one shared step.

A controller decides; the episode's bookkeeping around it is written once, here, and used by the
engine (``kmfjax.engine.rollout``) and by the online loop (``kmfjax.online``):

- ``Status`` (a pytree of scalars): ``phase`` (``kmfjax.control.episode.PHASES``; ``DONE`` ends the
  episode), ``steps`` (commands counted against the budget), ``explore_steps`` and
  ``discovery_steps`` (of which, or beyond the budget, as the controller counts them), ``success``
  (the controller stopped on "reached") and ``reason`` (``kmfjax.control.episode.REASONS``). A
  controller sets them in its ``step``; the engine reads them, judges success on the true poses and
  writes the episode's row from them. ``tracking`` is the engine's, never a controller's: it is true in
  a tracking episode (the targets move along a path, ``kmfjax.sim.trajectories``), which runs a fixed
  number of steps and never ends on success: the shared termination then never arms
  (``kmfjax.control.termination.confirm``'s ``tracking``), and ``episode_step`` undoes a ``DONE`` on
  success from a controller of one's own that stops anyway (that step's command is lost; the
  episode goes on).
- ``held_status`` and ``pause``: the rule of a held frame (a point missing, or success being confirmed),
  the same for every controller: no command, nothing learnt, the step counted against the budget (the
  episode's budget stop, in ``episode_step``, ends it there). A controller says when it holds; these
  write what holding means.
- ``episode_step(controller, state, observation, targets, aux)``: the controller's ``step``, then the
  bookkeeping: the step that says ``DONE`` sends no command, and from then on the state never changes
  and every command is zero (the plant holds its last command; a dynamic plant's servos go on settling), and the step's trace row is
  the controller's ``idle_info`` with phase ``DONE``. So a controller of one's own that forgets about
  finished episodes still stops when it says ``DONE``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from kmfjax.control.episode import DONE, HOLD, REASON_BUDGET, REASON_NONE
from kmfjax.control.interface import Controller

__all__ = ["Status", "init_status", "start_tracking", "held_status", "pause", "with_status", "episode_step",
           "default_idle_info"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Status:
    """The episode's bookkeeping, every entry a scalar array: ``phase``, ``steps``, ``explore_steps``,
    ``discovery_steps``, ``reason`` (int32), ``success`` and ``tracking`` (bool; set by the engine,
    ``start_tracking``)."""

    phase: jax.Array
    steps: jax.Array
    explore_steps: jax.Array
    discovery_steps: jax.Array
    success: jax.Array
    reason: jax.Array
    tracking: jax.Array = dataclasses.field(default_factory=lambda: jnp.asarray(False))


def init_status(phase: int) -> Status:
    """The status before the first frame: in ``phase``, no step taken, no success, no failure."""
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    return Status(phase=i32(phase), steps=i32(0), explore_steps=i32(0), discovery_steps=i32(0),
                  success=jnp.asarray(False), reason=i32(REASON_NONE), tracking=jnp.asarray(False))


def start_tracking(state):
    """``state`` (a controller's state: a dataclass or a named tuple with a ``status``) in a tracking
    episode: ``status.tracking`` true. The engine and ``kmfjax.online`` call it after ``init``."""
    status = dataclasses.replace(state.status, tracking=jnp.asarray(True))
    if dataclasses.is_dataclass(state):
        return dataclasses.replace(state, status=status)
    return state._replace(status=status)


def held_status(status: Status, in_discovery=None) -> Status:
    """The status after a held frame: the step is counted against the budget (a discovery step, with
    ``in_discovery``, is counted as one instead). A hold never ends the episode: the budget is the
    episode's (``episode_step``)."""
    counted = jnp.asarray(True) if in_discovery is None else ~in_discovery
    return dataclasses.replace(
        status,
        steps=status.steps + counted.astype(jnp.int32),
        discovery_steps=(status.discovery_steps if in_discovery is None
                         else status.discovery_steps + in_discovery.astype(jnp.int32)),
    )


def _out_of_budget(status: Status) -> Status:
    """The status of a frame the episode ends at its budget: ``DONE`` for ``REASON_BUDGET``, nothing counted."""
    return dataclasses.replace(status, phase=jnp.asarray(DONE, jnp.int32), reason=jnp.asarray(REASON_BUDGET, jnp.int32))


def pause(paused, held, new, b):
    """``(state, b, phase)``: where ``paused``, the ``held`` state (``held_status``'s) and no command, else ``new``
    and ``b``; ``phase`` is what the trace shows: ``HOLD`` on a held frame."""
    state = jax.tree_util.tree_map(lambda h, nw: jnp.where(paused, h, nw), held, new)
    b = jnp.where(paused, jnp.zeros_like(b), b)
    return state, b, jnp.where(paused, HOLD, state.status.phase).astype(jnp.int32)


def default_idle_info(info: dict) -> dict:
    """A finished step's trace row by default: the observed ``dist`` as computed, every other entry zero."""
    return {k: (v if k == "dist" else jnp.zeros_like(v)) for k, v in info.items()}


def with_status(state, status):
    """``state`` (a controller's state: a dataclass or a named tuple) with ``status``."""
    return dataclasses.replace(state, status=status) if dataclasses.is_dataclass(state) else state._replace(status=status)


def episode_step(controller: Controller, state, observation, targets, aux=None, budget=None):
    """One frame of an episode: ``controller.step`` and the shared bookkeeping. Returns ``(state, b, info)``.

    A step whose returned state is ``DONE`` sends ``b = 0``; a state already ``DONE`` stays as it is, ``b`` is
    zero, and ``info`` is the
    controller's ``idle_info`` (``default_idle_info`` when it has none) with ``phase`` ``DONE``;
    ``info["done"]`` says whether the returned state is finished.

    ``budget`` (the episode's): a frame that starts with ``status.steps >= budget`` and whose step does not say
    ``DONE`` ends the episode there for ``REASON_BUDGET``: the state is the one before the step with that
    status (``DONE`` for ``REASON_BUDGET``), no command is sent, and the trace row is the controller's idle row with phase ``DONE``.
    So no controller counts its budget (none of the built-in ones does); a step that says ``DONE`` on such a frame
    (reached at the last step, a numerical failure) keeps its own.
    """
    done = state.status.phase == DONE
    new, b, info = controller.step(state, observation, targets, aux)
    # A tracking episode never ends on success (a controller of one's own may not know): undone.
    early = state.status.tracking & (new.status.phase == DONE) & new.status.success
    status = dataclasses.replace(new.status, phase=jnp.where(early, state.status.phase, new.status.phase).astype(jnp.int32),
                                 success=new.status.success & ~early, tracking=state.status.tracking)
    new = with_status(new, status)
    info = {k: v for k, v in info.items() if k != "done"}
    idle = (controller.idle_info or default_idle_info)(info)
    if budget is not None:  # out of budget, and the step did not stop: the episode stops it
        over = (state.status.steps >= budget) & (new.status.phase != DONE)
        spent = with_status(state, _out_of_budget(state.status))
        new = jax.tree_util.tree_map(lambda s, nw: jnp.where(over, s, nw), spent, new)
        # The step's command is not sent: its row is an idle one (no decision's diagnostics), phase done.
        info = {k: jnp.where(over, jnp.asarray(idle[k], v.dtype), v) for k, v in info.items()}
        info["phase"] = jnp.where(over, DONE, info["phase"]).astype(jnp.int32)
    new = jax.tree_util.tree_map(lambda old, nw: jnp.where(done, old, nw), state, new)
    b = jnp.where(done | (new.status.phase == DONE), jnp.zeros_like(b), b)
    info = {k: jnp.where(done, jnp.asarray(idle[k], v.dtype), v) for k, v in info.items()}
    info["phase"] = jnp.where(done, DONE, info["phase"]).astype(jnp.int32)
    info["done"] = new.status.phase == DONE
    return new, b, info
