"""The kinematic-model-free multi-point controller (paper Section 4, docs/design.md section 3).

Pure functions on an immutable state: ``init(config, key, n, m, S, episode=...)`` and
``step(config, state, observation, targets, episode=...) -> (state, b, info)``; ``episode`` is the
episode's settings (``kmfjax.control.episode.EpisodeSettings``: ``sigma``, ``budget``, ``confirm``).

What the controller can see is structural: ``step`` receives only the
tracked control-point poses (``observation (n, 8)``, DQs) and the targets
``(n, 8)``; it returns the increment ``b (m,)`` to send. It knows what it
commanded (stored in its memory) and never joint angles; this module does not
import the plant.

One call of ``step`` handles the observation that the previous command
produced, then decides the next command:

1. **Record.** If a command was sent, store ``(pose before, dq_rel(before,
   now), b)`` for every point in the memory (probe moves included).
2. **Discrepancy.** If that command was an exploitation step and, for any
   point, ``dq_dist(observed displacement, predicted displacement) >
   discrepancy``, the next ``n_explore`` steps explore.
3. **Termination.** Success when every point is within ``sigma`` of its
   target. The budget is the episode's, not the controller's: the episode
   (``kmfjax.control.bookkeeping.episode_step``) ends it when ``budget``
   commands (discovery excluded: ``status.steps`` does not count it) were sent.
4. **Discovery** (``discovery="probe"``): actuator ``j`` is moved by
   ``+probe`` and back by ``-probe``; point ``i`` is assigned actuator ``j``
   when its pose moved by more than ``probe_threshold`` (``S``, Eq. 17).
   These ``2 m`` steps are counted separately and not against the budget.
   ``discovery="oracle"`` takes ``S`` from the caller (read from the simulator).
5. **Exploration**: ``b`` uniform in ``[-tau, tau]`` on the discovered
   actuators, ``n_explore`` steps at the start and after a discrepancy.
6. **Exploitation**: for each point ``i``, the intermediate target
   ``d_t = sclerp(q_i, d_f, t)`` with ``t = min(1, step_size / dq_dist(q_i,
   d_f))`` (so one step asks for at most ``step_size`` of ``dq_dist``), the
   desired displacement ``dq_rel(q_i, d_t)``, the ``k`` memory entries whose
   recorded pose of point ``i`` is nearest to ``q_i`` (Eqs. 22-23; actuator
   rows outside ``s_i`` zeroed), weights ``w_i = dqreg(...)`` (Eq. 25) and the
   proposal ``b_i = A_i w_i`` (Eq. 24). The sent command combines the
   proposals (``combine``):

   - ``"mean"``: Eq. 26 with the last row of ``H`` (``h_weights``, default
     all ones): ``b = sum_r eta_r b_r / sum_r eta_r``, i.e. ``b'_n``, the
     averaged actuation of the end effector's row;
   - ``"per_actuator"``: actuator ``j`` gets the mean of ``b_r[j]`` over the
     points ``r`` that it moves (``S[r, j] = 1``);
   - ``"end_effector"``: the last point's proposal alone;
   - ``"fused"``: Eq. 29: one ``w`` for all points with a shared neighbour
     set (nearest by summed distance), ``b = A_n w``.

   The prediction used by step 2 is ``dqlc(psi_i, w_i)`` per point.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from kmfjax.dq import dq_dist, dq_rel
from kmfjax.control.episode import (DISCOVERY, DONE, EXPLOIT, EXPLORE, HOLD, PHASES, REASON_NONE,
                                    REASON_NUMERICAL, EpisodeSettings)
from kmfjax.control.bookkeeping import Status, held_status, init_status, pause
from kmfjax.control.kmf_config import EXPLORE_MARGIN, KMFConfig
from kmfjax.control import in_flight
from kmfjax.control.kmf_proposal import exploit_proposal
from kmfjax.control.memory import Memory, init_memory, push
from kmfjax.control.registry import Controller, register
from kmfjax.control.termination import Confirmation, confirm, fill_missing, init_termination, missing

__all__ = ["KMFConfig", "KMFState", "init", "step", "controller", "exploration_steps", "EXPLORE_MARGIN", "PHASES", "DISCOVERY", "EXPLORE", "EXPLOIT", "DONE", "HOLD"]

@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class KMFState:
    """Everything the controller knows, as arrays (one episode).

    ``status`` (the episode's bookkeeping, ``kmfjax.control.bookkeeping.Status``: its ``steps`` count
    the commands sent, discovery excluded); ``S (n, m)`` actuator assignment; ``memory``;
    ``explore_left``; ``probe_index`` (discovery progress, ``2 j`` or ``2 j + 1``); the last command
    ``last_b (m,)``, the poses before it ``last_pose (n, 8)``, whether one was sent (``has_last``),
    whether it was an exploitation step and its predicted displacements ``predicted (n, 8)``, the
    targets it aimed at ``last_aim (n, 8)`` (a tracking episode's trust region judges the step on them); ``key``.
    With ``config.latency = d > 0``: ``sent`` and ``pending`` (``kmfjax.control.in_flight``); ``None`` without.
    """

    status: Status
    S: jax.Array
    memory: Memory
    explore_left: jax.Array
    probe_index: jax.Array
    last_b: jax.Array
    last_pose: jax.Array
    has_last: jax.Array
    last_exploit: jax.Array
    last_phase: jax.Array
    predicted: jax.Array
    pred_gain: jax.Array
    errs: jax.Array
    errs_head: jax.Array
    confirmation: Confirmation
    radius: jax.Array
    last_total: jax.Array
    last_aim: jax.Array
    noise_floor: jax.Array
    confirm_frames: jax.Array
    key: jax.Array
    sent: jax.Array | None = None
    pending: jax.Array | None = None




def exploration_steps(config: KMFConfig, S: jax.Array, unknown: bool = False) -> jax.Array:
    """``()`` the exploration steps of a phase: ``config.n_explore``, or with ``None`` the number of
    actuators that move some control point (the columns of ``S (n, m)`` with an entry) plus
    ``EXPLORE_MARGIN``, so that the random commands span every joint that matters (nine joints: 12,
    two enabled joints: 5). ``unknown`` (probe discovery, ``S`` not found yet): all ``m`` actuators."""
    if config.n_explore is not None:
        return jnp.asarray(int(config.n_explore))
    active = S.shape[1] if unknown else jnp.sum(jnp.any(S > 0, axis=0))
    return jnp.asarray(active + EXPLORE_MARGIN)


def init(config: KMFConfig, key: jax.Array, n_points: int, n_actuators: int, S=None, dtype=jnp.float32,
         tracker_noise=(0.0, 0.0), settles=False, *, episode: EpisodeSettings) -> KMFState:
    """Initial state. ``S (n, m)`` is required with ``discovery="oracle"`` and ignored with ``"probe"``.

    ``tracker_noise``: the tracker's specification ``[position std (m), rotation std (rad)]`` (may be
    traced): the shared termination and the noise-aware mechanisms use it (``kmfjax.control.termination``).
    """
    n, m = int(n_points), int(n_actuators)
    if config.discovery == "oracle":
        if S is None:
            raise ValueError("controller.discovery='oracle' needs the assignment matrix S (n, m) from the simulator")
        S = jnp.asarray(S, dtype)
        if S.shape != (n, m):
            raise ValueError(f"S must have shape ({n}, {m}), got {S.shape}")
    else:
        S = jnp.zeros((n, m), dtype)
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    probe = config.discovery == "probe"
    confirmation, noise_floor, confirm_frames = init_termination(n, dtype, episode.confirm, tracker_noise, settles)
    return KMFState(
        status=init_status(DISCOVERY if probe else EXPLORE),
        S=S,
        memory=init_memory(config.capacity, n, m, dtype),
        explore_left=exploration_steps(config, S, probe).astype(jnp.int32),
        probe_index=i32(0),
        last_b=jnp.zeros((m,), dtype),
        last_pose=jnp.zeros((n, 8), dtype).at[:, 0].set(1.0),
        has_last=jnp.asarray(False),
        last_exploit=jnp.asarray(False),
        last_phase=i32(EXPLORE),
        predicted=jnp.zeros((n, 8), dtype).at[:, 0].set(1.0),
        pred_gain=jnp.ones((n,), dtype),
        errs=jnp.full((config.surprise_window if config.surprise == "median" else 0,), jnp.nan, dtype),
        errs_head=i32(0),
        confirmation=confirmation,
        radius=jnp.asarray(config.max_joint_step, dtype),
        noise_floor=noise_floor,
        confirm_frames=confirm_frames,
        last_total=jnp.asarray(jnp.inf, dtype),
        last_aim=jnp.zeros((n, 8), dtype).at[:, 0].set(1.0),
        key=key,
        **dict(zip(("sent", "pending"), in_flight.init(int(config.latency), m, dtype))),
    )


def _surprise_threshold(config: KMFConfig, state: KMFState) -> jax.Array:
    """Per-point threshold ``(n,)`` of the discrepancy test.

    An observed displacement carries the noise of two tracked poses (scale ``sqrt(2) s``, ``s`` the
    noise of one pose) and the prediction that of the ``k`` remembered ones, amplified by the
    weights (``s |w|``), so pure noise gives errors of about ``s sqrt(2 + |w|^2)``, which is
    ``pred_gain``-like. Rules (``surprise``):

    - ``"fixed"``: ``discrepancy`` (the paper's fixed threshold);
    - ``"spec"``: ``max(discrepancy, surprise_factor * s * sqrt(1 + gain^2))`` with ``s`` from the
      tracker's specification (``noise_floor``); with an exact tracker, ``discrepancy``;
    - ``"median"``: ``max(discrepancy, surprise_factor * r * gain)`` with ``r`` the median of the
      recent normalised errors ``err / gain`` (``errs``, NaN where empty): an online robust
      estimate; infinite until ``surprise_window // 4`` errors are known.
    """
    gain = state.pred_gain
    fixed = jnp.full(gain.shape, config.discrepancy, gain.dtype)
    if config.surprise == "fixed":
        return fixed
    if config.surprise == "spec":
        return jnp.maximum(fixed, config.surprise_factor * state.noise_floor * jnp.sqrt(1.0 + gain * gain))
    errs = state.errs
    known = jnp.sum(jnp.isfinite(errs))
    scale = jnp.nanmedian(jnp.where(jnp.isfinite(errs), errs, jnp.nan))
    scaled = jnp.maximum(fixed, config.surprise_factor * jnp.where(known > 0, scale, 0.0) * gain)
    return jnp.where(known >= max(config.surprise_window // 4, 1), scaled, jnp.inf)


def step(config: KMFConfig, state: KMFState, observation: jax.Array, targets: jax.Array, *, episode: EpisodeSettings):
    """One controller step. ``observation, targets: (n, 8)`` -> ``(state, b (m,), info)``.

    A point missing from ``observation`` (a NaN row: the tracker lost it) makes the frame a
    hold (``kmfjax.control.termination``): nothing is recorded, ``b = 0``, the step counts against the
    budget and the last command stays pending. ``info`` holds ``phase`` (of the command returned;
    ``HOLD`` on such a frame), ``dist (n,)`` (to the targets, before the command; the last complete
    observation for a missing point), and the diagnostics ``surprise (n,)`` (the
    discrepancy of the last exploitation step, 0 when none was judged), ``threshold (n,)`` (its
    threshold), ``residual`` (the regression's achieved distance of this exploitation step, else
    0), ``step_size``, ``radius``, ``memory`` (observations held) and the neighbours' ``neighbour_age``
    and ``neighbour_source``. What happens once the episode is finished is not this function's
    concern: the shared step (``kmfjax.control.bookkeeping.episode_step``) freezes a ``DONE`` state.
    """
    n, m = state.S.shape
    dtype = state.S.dtype
    lost = missing(observation.astype(dtype))
    seen = ~jnp.any(lost)
    obs = fill_missing(observation.astype(dtype), state.last_pose)
    targets = targets.astype(dtype)
    status = state.status

    # 1. Record what the last command did (with latency: the commands this frame is the first to show).
    disp = dq_rel(state.last_pose, obs)
    d = int(config.latency)
    made = in_flight.shown(state.sent, state.pending) if d else state.last_b
    write = seen & jnp.any(made != 0) if d else state.has_last & seen
    memory = push(state.memory, state.last_pose, disp, made, write=write, stamp=status.steps,
                  source=state.last_phase)

    # Discovery bookkeeping: after a +probe on actuator j, see which points moved.
    in_discovery = status.phase == DISCOVERY
    j = state.probe_index // 2
    after_forward = in_discovery & state.has_last & (state.probe_index % 2 == 1)
    moved = (dq_dist(state.last_pose, obs) > config.probe_threshold).astype(dtype)  # (n,)
    col = jax.nn.one_hot(j, m, dtype=dtype)
    S = jnp.where(after_forward, jnp.maximum(state.S, moved[:, None] * col[None, :]), state.S)
    discovery_over = in_discovery & (state.probe_index >= 2 * m)

    # 2. Discrepancy after an exploitation step.
    err = dq_dist(disp, state.predicted)
    judged = state.last_exploit & state.has_last
    if d:  # the frame shows an older command than the last: no step is judged on it
        judged = jnp.asarray(False)
    threshold = _surprise_threshold(config, state)
    surprised = judged & jnp.any(err > threshold)
    n_re = exploration_steps(config, state.S) if config.n_reexplore is None else config.n_reexplore
    n_re = jnp.where(status.tracking, config.track_reexplore, n_re)  # a moving target: the tracking setting
    explore_left = jnp.where(surprised, n_re, state.explore_left)
    errs = state.errs
    if errs.shape[0]:
        errs = jnp.where(judged, errs.at[state.errs_head].set(jnp.max(err / state.pred_gain)), errs)
    errs_head = jnp.where(judged, (state.errs_head + 1) % max(errs.shape[0], 1), state.errs_head)

    # 3. Termination.
    dist = dq_dist(obs, targets)
    total = jnp.sum(dist)
    # The distance to what the last command aimed at: the targets, unless they move (a tracking episode),
    # when the target has moved on since and only the last aim tells whether the command did its job.
    aimed = jnp.where(status.tracking, jnp.sum(dq_dist(obs, state.last_aim)), total)
    # Trust region (least-norm weights): shrink the joint-step bound after an exploitation step that
    # did not reduce the summed distance, grow it after one that did.
    radius = state.radius
    if config.trust == "adaptive":
        # "Worse" beyond what tracker noise explains: trust_margin times the noise of the summed distance.
        worse = aimed > state.last_total + config.trust_margin * jnp.sqrt(2.0 * n) * state.noise_floor
        factor = jnp.where(worse, config.trust_shrink, config.trust_grow)
        radius = jnp.where(judged, jnp.clip(radius * factor, config.trust_min, config.max_joint_step), radius)
    confirmation, reached, confirming, _ = confirm(state.confirmation, obs, targets, episode.sigma,
                                                   state.confirm_frames, seen & ~in_discovery, status.tracking)
    stop = ~in_discovery & reached  # the budget is the episode's (bookkeeping.episode_step)
    # Holding while success is being confirmed, or on a frame with a point missing.
    pause_now = ~seen | confirming

    # 4-6. The next command.
    key, k_explore, k_dither = jax.random.split(state.key, 3)
    active = (jnp.sum(S, axis=0) > 0).astype(dtype)  # discovered actuators
    b_explore = jax.random.uniform(k_explore, (m,), dtype, -config.tau, config.tau) * active
    probing = in_discovery & ~discovery_over
    sign = jnp.where(state.probe_index % 2 == 0, 1.0, -1.0).astype(dtype)
    b_probe = sign * config.probe * col
    st = dataclasses.replace(state, memory=memory, S=S, radius=radius)
    # A moving target asks for millimetres at every frame, not for sigma once: the tracking episode's own dither.
    amplitude = jnp.where(status.tracking, config.track_dither, config.dither)
    dither = jax.random.uniform(k_dither, (m,), dtype, -amplitude, amplitude) * active
    # With latency the step aims from where the commands in flight (sent, not yet seen) will take the robot.
    b_exploit, predicted, residual, gain, nb = exploit_proposal(config, st, obs, targets, dither,
                                                                in_flight.in_flight(state.sent) if d else None)
    explore_now = ~probing & (explore_left > 0)
    exploit_now = ~probing & ~explore_now
    b = jnp.where(probing, b_probe, jnp.where(explore_now, b_explore, b_exploit))
    numerical = seen & ~jnp.all(jnp.isfinite(b))
    stop = stop | numerical
    b = jnp.where(stop, jnp.zeros_like(b), b)

    phase = jnp.where(probing, DISCOVERY, jnp.where(explore_now, EXPLORE, EXPLOIT))
    phase = jnp.where(stop, DONE, phase).astype(jnp.int32)
    sent = ~stop
    reason = jnp.where(numerical, REASON_NUMERICAL, REASON_NONE).astype(jnp.int32)
    new = KMFState(
        status=Status(
            phase=phase,
            steps=status.steps + (sent & ~probing).astype(jnp.int32),
            explore_steps=status.explore_steps + (sent & explore_now).astype(jnp.int32),
            discovery_steps=status.discovery_steps + (sent & probing).astype(jnp.int32),
            success=reached & ~numerical & ~in_discovery,
            reason=reason,
            tracking=status.tracking,
        ),
        S=S,
        memory=memory,
        explore_left=jnp.where(sent & explore_now, explore_left - 1, explore_left).astype(jnp.int32),
        probe_index=state.probe_index + probing.astype(jnp.int32),
        last_b=b,
        last_pose=obs,
        has_last=sent,
        last_exploit=sent & exploit_now,
        last_phase=phase,
        predicted=predicted,
        pred_gain=gain.astype(dtype),
        errs=errs,
        errs_head=errs_head.astype(jnp.int32),
        confirmation=confirmation,
        radius=radius.astype(dtype),
        last_total=jnp.where(sent & exploit_now, total, jnp.inf).astype(dtype),
        last_aim=targets,
        noise_floor=state.noise_floor,
        confirm_frames=state.confirm_frames,
        key=key,
        sent=state.sent,
        pending=state.pending,
    )
    # A hold (a point missing, or confirming success): b = 0, record nothing, count the step
    # (discovery steps apart), keep the last command pending.
    held = held_status(status, in_discovery=in_discovery)
    held = dataclasses.replace(state, status=held, confirmation=confirmation, key=key)
    new, b, shown = pause(pause_now, held, new, b)
    if d:  # time passes on a held frame too
        new = dataclasses.replace(new, **dict(zip(("sent", "pending"),
                                                  in_flight.advance(state.sent, state.pending, b, seen & ~pause_now))))
    zeros = jnp.zeros((n,), dtype)
    live = ~pause_now
    info = {"phase": shown, "dist": dist,
            "surprise": jnp.where(judged & live, err, zeros),
            "threshold": jnp.where(judged & live, jnp.minimum(threshold, 1e3), zeros),
            "residual": jnp.where(live & exploit_now & ~stop, residual, 0.0).astype(dtype),
            "step_size": jnp.asarray(config.step_size, dtype),
            "radius": new.radius,
            "memory": jnp.sum(new.memory.valid.astype(jnp.int32)),
            # Where this exploitation step's neighbours came from: steps since they were recorded
            # (-1 where not an exploitation step or a slot is empty) and the kind of command.
            "neighbour_age": jnp.where(live & exploit_now & ~stop & memory.valid[nb], status.steps - memory.stamp[nb], -1),
            "neighbour_source": jnp.where(live & exploit_now & ~stop & memory.valid[nb], memory.source[nb], -1)}
    return new, b, info


def controller(config: KMFConfig, episode: EpisodeSettings) -> Controller:
    """The KMF controller as a ``kmfjax.control.registry.Controller`` (registered as ``"kmf"``).

    It sees the poses only (``needs_model`` is false); with ``discovery="probe"`` it takes ``2 m``
    discovery steps beyond the budget and ignores ``S``; at a mid-episode change with a reset it empties
    its memory; it reports ``memory_size``, the observations in its memory at the end, and ``S``, the
    assignment it used (the oracle's) or found (probe discovery).
    """
    oracle = config.discovery == "oracle"

    def init_fn(key, n, m, S, tracker_noise, settles):
        return init(config, key, n, m, S if oracle else None, dtype=S.dtype, tracker_noise=tracker_noise,
                    settles=settles, episode=episode)

    def step_fn(state, observation, targets, aux):
        return step(config, state, observation, targets, episode=episode)

    def on_change(state, reset):
        n, m = state.S.shape
        fresh = init_memory(config.capacity, n, m, state.memory.disp.dtype)
        return dataclasses.replace(state, memory=jax.tree_util.tree_map(lambda a, b: jnp.where(reset, b, a),
                                                                         state.memory, fresh))

    def report(state):
        return {"memory_size": jnp.sum(state.memory.valid.astype(jnp.int32)), "S": state.S}

    return Controller(init=init_fn, step=step_fn, on_change=on_change, report=report, idle_info=idle_info)


def idle_info(info: dict) -> dict:
    """KMF's trace row after the episode finished: its state readings (``dist``, ``step_size``, ``radius``,
    ``memory``) as computed, no discrepancy test, no regression, no neighbours (``-1``)."""
    zeros = {k: jnp.zeros_like(info[k]) for k in ("surprise", "threshold", "residual")}
    none = {k: jnp.full_like(info[k], -1) for k in ("neighbour_age", "neighbour_source")}
    return {**info, **zeros, **none}


def _uses_oracle(config: KMFConfig) -> bool:
    return config.discovery == "oracle"


def _discovery_steps(config: KMFConfig, m: int) -> int:
    return 0 if config.discovery == "oracle" else 2 * int(m)


register("kmf", KMFConfig, controller, groups=("regression",), needs_S=_uses_oracle, extra_steps=_discovery_steps)
