"""The controller interface: what a controller is, typed.

A controller is a ``Controller``: pure functions over its own state (a pytree), in the manner of
optax's ``GradientTransformation``. For one episode (the engine ``vmap``s it):

- ``init(key, n, m, S, tracker_noise, settles) -> state`` (``Init``): ``n`` control points, ``m``
  actuators, ``S (n, m)`` the oracle assignment (zeros when ``needs_S`` is false; its dtype is the
  controller's arithmetic), ``tracker_noise (2,)`` the tracker's noise specification (position m,
  rotation rad) and ``settles`` whether the servos take time to settle (the shared termination uses
  both, ``kmfjax.control.termination``).
- ``step(state, observation, targets, aux) -> (state, b, info)`` (``Step``): ``observation (n, 8)``
  the tracked poses as DQs (a missing point is NaN), ``targets (n, 8)``; ``b (m,)`` the actuator
  increment to send; ``info`` a dict of per-step arrays for traces (``phase`` and ``dist (n,)`` at
  least). ``aux`` is ``None`` unless ``needs_model``; then it is an ``Aux``.

The state is any pytree with a ``status`` field, a ``kmfjax.control.bookkeeping.Status`` (phase, step
counts, success, failure reason): the episode's bookkeeping, which the engine reads and owns. A
``step`` is the controller's algorithm alone: it is never called on a finished episode's behalf in
any way that matters, because the shared step (``kmfjax.control.bookkeeping.episode_step``, used by the
engine and by ``kmfjax.online``) freezes a state whose phase is ``DONE`` and sends zero commands, and
ends the episode at its budget (a frame that starts with ``status.steps >= budget`` and does not stop).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple, Protocol

import jax

__all__ = ["Controller", "ControllerConfig", "Aux", "Init", "Step", "State"]


class ControllerConfig(Protocol):
    """A registered controller's config: a frozen dataclass (hashable, a static argument of the compiled
    episode) of the controller's own settings. The episode's settings (``sigma``, ``budget``, ``confirm``)
    are not in it: they are ``kmfjax.control.episode.EpisodeSettings``, given to the controller's ``make``."""


class State(Protocol):
    """A controller's state: any pytree with the episode's ``status`` (``kmfjax.control.bookkeeping.Status``)."""

    status: Any


class Init(Protocol):
    def __call__(self, key: jax.Array, n: int, m: int, S: jax.Array, tracker_noise: jax.Array,
                 settles: bool) -> State: ...


class Step(Protocol):
    def __call__(self, state: State, observation: jax.Array, targets: jax.Array,
                 aux: "Aux | None") -> tuple[State, jax.Array, dict]: ...


class Aux(NamedTuple):
    """What a model-based controller is given beside the poses: ``joints (m,)``, the ``model`` it believes in
    (a ``kmfjax.sim.plant.Plant``) and ``jacobian(q) -> (6 n, m)``, that model's task Jacobian at joints
    ``q (m,)`` (rows per point: position, then world-frame angular velocity; zero columns for joints that
    are not enabled)."""

    joints: Any
    model: Any
    jacobian: Callable[[Any], Any]


@dataclasses.dataclass(frozen=True)
class Controller:
    """One controller's pure functions.

    - ``init`` (``Init``) and ``step`` (``Step``): see the module docstring.
    - Its static properties (``needs_model``, ``needs_S``, ``extra_steps``) are not here but on its
      registered spec (``kmfjax.control.registry.ControllerSpec``): the engine reads them before it builds it.
    - ``on_change(state, reset) -> state`` or ``None``: what it does at a mid-episode change of the robot
      when the run asks for a reset (``reset``: a boolean array; KMF empties its memory).
    - ``report(state) -> dict`` or ``None``: extra per-episode results (KMF: ``memory_size`` and the
      assignment ``S`` it used or found).
    - ``idle_info(info) -> dict`` or ``None``: the trace row of a step after the episode finished, from
      that step's ``info`` (the engine then sets ``phase`` to ``DONE``). Default: ``dist`` as computed,
      every other entry zero. KMF keeps its state readings (memory size, trust radius) and marks its
      per-decision diagnostics as none (``-1`` for the neighbours).
    """

    init: Init
    step: Step
    on_change: Callable[[Any, Any], Any] | None = None
    report: Callable[[Any], dict] | None = None
    idle_info: Callable[[dict], dict] | None = None
