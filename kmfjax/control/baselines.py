"""Baseline controllers, run by the same engine on the same episodes as the KMF controller.

Both command a damped least-squares step toward the same intermediate target
as KMF (``sclerp(q_i, d_f, t)`` with ``t = min(1, step_size / dq_dist)``, the
shared per-step motion bound in task space), on the stacked control-point
twists ``e (6 n,)``: for point ``i``, ``[t_target - t_now (3), rotvec(r_target
r_now^*) (3)]``, both in the world frame. The joint step is

    b = J^T (J J^T + damping^2 I)^-1 e,  clipped to +-max_joint_step,

and the episode ends as KMF's does (every point within ``sigma``, or
``budget`` commands, or a non-finite value).

- ``broyden`` (``BroydenConfig``): model-less. It sees what KMF sees (poses
  and its own commands) and the same actuator mask (the oracle ``S``). It
  estimates ``J (6 n, m)`` by one finite-difference probe per active
  actuator at the start (``probe`` rad; counted as exploration steps, against
  the budget) and then updates it after every step with Broyden's rank-one
  secant update ``J += (y - J s) s^T / (s^T s)`` (``s``: the command, ``y``:
  the observed twist).
- ``dls`` (``DLSConfig``): the model-based oracle. It knows the robot's
  model (a ``Plant``, the nominal one: with a changed robot it keeps the
  original model) and reads the joint positions; ``J`` is the true Jacobian
  of the model's forward kinematics at those joints (``mjx.jac``),
  restricted to the enabled joints.

The state is a ``BaselineState``: the episode's ``status`` (``kmfjax.control.bookkeeping``) and the
baselines' own arrays.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from kmfjax.control.episode import DONE, EXPLOIT, EXPLORE, REASON_NONE, REASON_NUMERICAL, EpisodeSettings, check_step_size
from kmfjax.dq import dq_dist, dq_twist
from kmfjax.control import in_flight
from kmfjax.control.bookkeeping import Status, held_status, init_status, pause
from kmfjax.control.registry import Controller, register
from kmfjax.control.stepping import intermediate_target
from kmfjax.control.termination import Confirmation, confirm, fill_missing, init_termination, missing
from kmfjax.control.episode import check_choices  # _StepConfig: its choices

__all__ = ["BroydenConfig", "DLSConfig", "BaselineState", "init", "step", "broyden_step", "dls_step", "broyden", "dls",
           "twist"]


@dataclasses.dataclass(frozen=True)
class _StepConfig:
    """Settings both baselines share: the step."""

    step_size: float = 0.08
    damping: float = 0.02
    max_joint_step: float = 0.1

    def __post_init__(self):
        def bad(key, msg):
            raise ValueError(f"controller.{key} {msg}")

        check_step_size(self)
        check_choices(self, "controller")
        if not self.damping >= 0:
            bad("damping", f"must be >= 0, got {self.damping}")
        if not self.max_joint_step > 0:
            bad("max_joint_step", f"must be > 0, got {self.max_joint_step}")


@dataclasses.dataclass(frozen=True)
class BroydenConfig(_StepConfig):
    """Broyden's method on the task Jacobian (hashable: a static argument).

    ``probe``: finite-difference step per actuator (rad); ``damping``: the
    damped pseudo-inverse's lambda; ``max_joint_step``: the clip on each joint
    increment (rad). ``latency``: the tracker's latency Broyden compensates, in
    control steps, as KMF's ``controller.latency`` does (0: none; static): each
    secant update pairs the frames' twist with the commands that made it (the
    probes too: their columns are the secant update of a zero column), and a
    step aims from the pose seen less what ``J`` predicts of the commands
    still in flight.
    """

    probe: float = 0.05
    latency: int = 0

    def __post_init__(self):
        super().__post_init__()
        if not self.probe > 0:
            raise ValueError(f"controller.probe must be > 0, got {self.probe}")
        if int(self.latency) < 0:
            raise ValueError(f"controller.latency (the tracker latency compensated, control steps) must be >= 0, "
                             f"got {self.latency}")


@dataclasses.dataclass(frozen=True)
class DLSConfig(_StepConfig):
    """Damped least squares with the model's true Jacobian (the oracle)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BaselineState:
    """``status`` (the episode's bookkeeping, ``kmfjax.control.bookkeeping.Status``), ``J (6 n, m)``
    (Broyden's estimate; unused by DLS), ``S (n, m)``, ``probe_index``, the last command and poses."""

    status: Status
    S: jax.Array
    J: jax.Array
    probe_index: jax.Array
    last_b: jax.Array
    last_pose: jax.Array
    has_last: jax.Array
    confirmation: Confirmation
    noise_floor: jax.Array
    confirm_frames: jax.Array
    key: jax.Array
    sent: jax.Array | None = None  # Broyden with latency d: the last d + 1 commands, newest first (as KMF's)
    pending: jax.Array | None = None  # and the commands shown since the last frame it learnt from


#: The world-frame twist from one pose to another (``kmfjax.dq.dq_twist``): the baselines' task error.
twist = dq_twist


def init(config, key, n_points: int, n_actuators: int, S, dtype=jnp.float32, tracker_noise=(0.0, 0.0), settles=False, *,
         episode: EpisodeSettings) -> BaselineState:
    """Initial state; ``tracker_noise`` as for KMF (``kmfjax.control.kmf.init``): the shared termination uses it
    and ``episode.confirm``."""
    n, m = int(n_points), int(n_actuators)
    if S is None:
        raise ValueError("the baselines need the actuator mask S (n, m) (the oracle assignment)")
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    probing = isinstance(config, BroydenConfig)
    confirmation, noise_floor, confirm_frames = init_termination(n, dtype, episode.confirm, tracker_noise, settles)
    return BaselineState(
        status=init_status(EXPLORE if probing else EXPLOIT),
        S=jnp.asarray(S, dtype),
        J=jnp.zeros((6 * n, m), dtype),
        probe_index=i32(0 if probing else m),
        last_b=jnp.zeros((m,), dtype),
        last_pose=jnp.zeros((n, 8), dtype).at[:, 0].set(1.0),
        has_last=jnp.asarray(False),
        confirmation=confirmation,
        noise_floor=noise_floor,
        confirm_frames=confirm_frames,
        key=key,
        **dict(zip(("sent", "pending"), in_flight.init(_latency(config), m, dtype))),
    )


def _latency(config) -> int:
    return int(getattr(config, "latency", 0))


def _dls_step(J, e, damping, max_step):
    JJ = J @ J.T + (damping**2) * jnp.eye(J.shape[0], dtype=J.dtype)
    b = J.T @ jnp.linalg.solve(JJ, e)
    return jnp.clip(b, -max_step, max_step)


def _broyden_learn(config: BroydenConfig, state: BaselineState, obs, active):
    """Broyden's estimate after the last command, and the probe plan: ``(J, probing, b_probe, probe_index)``.

    The first ``m`` steps probe one active actuator each (an inactive one is skipped without a step); a
    probe's response sets its column of ``J``, every later command updates ``J`` by the secant rule.
    """
    m = state.S.shape[1]
    dtype = state.S.dtype
    J = state.J
    y = twist(state.last_pose, obs).reshape(-1)
    d = _latency(config)
    if d:  # the commands this frame is the first to show; every one of them a secant update
        s = in_flight.shown(state.sent, state.pending)
        ss = jnp.dot(s, s)
        J = jnp.where(ss > 1e-12, J + jnp.outer(y - J @ s, s) / jnp.maximum(ss, 1e-12), J)
    else:
        s = state.last_b
        was_probe = state.has_last & (state.probe_index > 0) & (state.probe_index <= m) & (state.status.phase == EXPLORE)
        j_last = jnp.clip(state.probe_index - 1, 0, m - 1)
        # times the reciprocal: what XLA makes of a division by a constant, so that the probe as data
        # (kmfjax.engine.traced) gives the same bits as the probe compiled in
        J_probe = J.at[:, j_last].set(y * (1.0 / config.probe))
        ss = jnp.dot(s, s)
        J_secant = J + jnp.outer(y - J @ s, s) / jnp.maximum(ss, 1e-12)
        J = jnp.where(was_probe, J_probe, jnp.where(state.has_last & (ss > 1e-12), J_secant, J))
    j = jnp.clip(state.probe_index, 0, m - 1)
    probing = state.probe_index < m
    b_probe = config.probe * jax.nn.one_hot(j, m, dtype=dtype) * active[j]
    return J, probing, b_probe, state.probe_index + probing.astype(jnp.int32)


def _step(config, state: BaselineState, observation, targets, learn, jacobian, sigma):
    """The step both baselines share: ``learn(state, obs, active) -> (J, probing, b_probe, probe_index)`` (the
    state's own estimate and probe plan) and ``jacobian(J) -> (6 n, m)``, the Jacobian the damped
    least-squares command uses; ``sigma`` the episode's success threshold. Returns ``(state, b (m,), info)``.

    A frame with a control point missing (NaN) is a hold, as for KMF (``kmfjax.control.termination``).
    """
    dtype = state.S.dtype
    seen = ~jnp.any(missing(observation.astype(dtype)))
    obs = fill_missing(observation.astype(dtype), state.last_pose)
    targets = targets.astype(dtype)
    status = state.status
    active = (jnp.sum(state.S, axis=0) > 0).astype(dtype)
    J, probing, b_probe, probe_index = learn(state, obs, active)

    dist = dq_dist(obs, targets)
    confirmation, reached, confirming, _ = confirm(state.confirmation, obs, targets, sigma,
                                                   state.confirm_frames, seen & ~probing, status.tracking)
    numerical = ~jnp.all(jnp.isfinite(J))

    d = _latency(config)
    # With latency: aim d + 1 steps' worth from the pose seen, of which the commands in flight (sent, not yet
    # seen) will make what J predicts for them (a Smith predictor on the twist); the clip bounds the new command.
    inter = intermediate_target(obs, targets, config.step_size * (d + 1) if d else config.step_size, dist)
    e = twist(obs, inter).reshape(-1)
    if d:
        e = e - jacobian(J) @ in_flight.in_flight(state.sent)
    b_move = _dls_step(jacobian(J), e, config.damping, config.max_joint_step) * active
    b = jnp.where(probing, b_probe, b_move)
    numerical = numerical | ~jnp.all(jnp.isfinite(b))
    stop = (reached & ~probing) | numerical  # out of budget, the episode stops it (bookkeeping.episode_step)
    b = jnp.where(stop, jnp.zeros_like(b), b)
    sent = ~stop & jnp.any(b != 0)
    counted = ~stop & (~probing | (jnp.sum(jnp.abs(b)) > 0))
    phase = jnp.where(stop, DONE, jnp.where(probing, EXPLORE, EXPLOIT)).astype(jnp.int32)
    reason = jnp.where(numerical, REASON_NUMERICAL, REASON_NONE)
    new = BaselineState(
        status=Status(
            phase=phase,
            steps=status.steps + counted.astype(jnp.int32),
            explore_steps=status.explore_steps + (counted & probing).astype(jnp.int32),
            discovery_steps=status.discovery_steps,
            success=reached & ~numerical & ~probing,
            reason=reason.astype(jnp.int32),
            tracking=status.tracking,
        ),
        S=state.S,
        J=J,
        probe_index=probe_index,
        last_b=b,
        last_pose=obs,
        has_last=sent,
        confirmation=confirmation,
        noise_floor=state.noise_floor,
        confirm_frames=state.confirm_frames,
        key=state.key,
        sent=state.sent,
        pending=state.pending,
    )
    # A hold (a point missing, or confirming success): learn nothing, count the step.
    held = held_status(status)  # the budget is the episode's (episode_step): a hold never stops here
    held = dataclasses.replace(state, status=held, confirmation=confirmation)
    paused = ~seen | confirming
    new, b, shown = pause(paused, held, new, b)
    if d:  # time passes on a held frame too
        new = dataclasses.replace(new, **dict(zip(("sent", "pending"), in_flight.advance(state.sent, state.pending, b,
                                                                                          ~paused))))
    return new, b, {"phase": shown, "dist": dist}


def _no_learning(state: BaselineState, obs, active):
    """DLS learns nothing and never probes."""
    return state.J, jnp.asarray(False), jnp.zeros_like(state.last_b), state.probe_index


def broyden_step(config: BroydenConfig, state: BaselineState, observation, targets, *, episode: EpisodeSettings):
    """One Broyden step (poses only): ``(state, b (m,), info)``."""
    return _step(config, state, observation, targets, lambda st, obs, active: _broyden_learn(config, st, obs, active),
                 lambda J: J, episode.sigma)


def dls_step(config: DLSConfig, state: BaselineState, observation, targets, joints, model, *, episode: EpisodeSettings):
    """One DLS step with the model's true Jacobian at ``joints (m,)``: ``(state, b (m,), info)``.

    ``model``: ``kmfjax.control.registry.Aux``-like, with ``jacobian(q) -> (6 n, m)`` (the model's task
    Jacobian, zero in the columns of joints that are not enabled)."""
    dtype = state.S.dtype

    def jacobian(J):
        return model.jacobian(joints.astype(dtype)).astype(dtype)

    return _step(config, state, observation, targets, _no_learning, jacobian, episode.sigma)


def step(config, state: BaselineState, observation, targets, joints=None, model=None, *, episode: EpisodeSettings):
    """One step of either baseline: ``(state, b (m,), info)``; ``joints`` and ``model`` (an ``Aux``) are used by DLS only."""
    if isinstance(config, DLSConfig):
        return dls_step(config, state, observation, targets, joints, model, episode=episode)
    return broyden_step(config, state, observation, targets, episode=episode)


def broyden(config: BroydenConfig, episode: EpisodeSettings) -> Controller:
    """Broyden's method as a ``kmfjax.control.registry.Controller`` (registered as ``"broyden"``): poses only, up to
    ``m`` probe steps beyond the budget (skipped inactive actuators)."""
    return Controller(
        init=lambda key, n, m, S, noise, settles: init(config, key, n, m, S, dtype=S.dtype, tracker_noise=noise,
                                                       settles=settles, episode=episode),
        step=lambda state, observation, targets, aux: broyden_step(config, state, observation, targets, episode=episode))


def dls(config: DLSConfig, episode: EpisodeSettings) -> Controller:
    """The model-based oracle as a ``kmfjax.control.registry.Controller`` (registered as ``"dls"``): it is given the
    joint positions and its model (``needs_model``)."""
    return Controller(
        init=lambda key, n, m, S, noise, settles: init(config, key, n, m, S, dtype=S.dtype, tracker_noise=noise,
                                                       settles=settles, episode=episode),
        step=lambda state, observation, targets, aux: dls_step(config, state, observation, targets, aux.joints, aux,
                                                               episode=episode))


def _broyden_extra_steps(config: BroydenConfig, m: int) -> int:
    return int(m)


register("broyden", BroydenConfig, broyden, extra_steps=_broyden_extra_steps)
register("dls", DLSConfig, dls, needs_model=True)
