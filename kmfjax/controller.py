"""The kinematic-model-free multi-point controller (paper Section 4, DESIGN.md section 3).

Pure functions on an immutable state: ``init(config, key, n, m, S)`` and
``step(config, state, observation, targets) -> (state, b, info)``.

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
   target; failure when ``budget`` commands (discovery excluded) were sent.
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
from typing import Literal

import jax
import jax.numpy as jnp

from .dq import dq_dist, dq_rel, dqlc, sclerp
from .memory import Memory, init_memory, nearest, nearest_fused, push
from .regression import RegressionConfig, dqreg, dqreg_fused

__all__ = ["KMFConfig", "ControllerState", "init", "step", "PHASES", "DISCOVERY", "EXPLORE", "EXPLOIT", "DONE"]

DISCOVERY, EXPLORE, EXPLOIT, DONE = 0, 1, 2, 3
PHASES = ("discovery", "exploration", "exploitation", "done")
# Failure reasons (0 = none).
# "tracker": the controller stopped on "reached" by its (noisy) observations, but the
# true distance exceeds sigma (set by the engine).
REASON_NONE, REASON_BUDGET, REASON_NUMERICAL, REASON_TRACKER = 0, 1, 2, 3
REASONS = ("none", "budget", "numerical", "tracker")


def check_episode_settings(cfg) -> None:
    """Raise ``ValueError`` naming the key unless ``cfg.sigma > 0``, ``cfg.budget >= 1`` and ``cfg.step_size > 0``
    (the settings every controller shares)."""
    if not cfg.sigma > 0:
        raise ValueError(f"controller.sigma must be > 0, got {cfg.sigma}")
    if int(cfg.budget) < 1:
        raise ValueError(f"controller.budget must be >= 1, got {cfg.budget}")
    if not cfg.step_size > 0:
        raise ValueError(f"controller.step_size must be > 0, got {cfg.step_size}")


@dataclasses.dataclass(frozen=True)
class KMFConfig:
    """Controller settings (hashable: a static argument of the compiled episode).

    ``sigma`` and ``budget`` are the success criterion and the step budget
    (the paper: 0.03 and 150); the rest are the open choices of DESIGN.md
    section 3, with defaults chosen by measured sweeps
    (``experiments/sweep_defaults.py``: continuum9, 3 points at links 3, 6,
    9, random targets with joints uniform in +-0.6 rad, kinematic plant).
    Success within 150 steps, one setting changed at a time from the
    defaults (256 targets unless noted):

    - ``k`` (128 targets, tau 0.05): 8 -> 0.69, 10 -> 0.97, 12 -> 0.99,
      16 -> 0.99 (and slower); the paper's k = 4 cannot span 9 actuators;
    - ``combine`` (k 12, tau 0.05): fused 0.99-1.00, per_actuator 0.61,
      mean (Eq. 26, H of ones) 0.13, end_effector 0.02;
    - ``tau`` (k 12, step 0.08): 0.02 -> 0.992, 0.03 -> 1.000 (median 31
      steps), 0.1 -> 0.88;
    - ``step_size`` 0.05 / 0.12 and ``discrepancy`` 0.01 / 0.05 and
      ``n_explore`` 4 / 12 (k 12, tau 0.05): all 0.96-1.00, with the
      defaults 0.08, 0.02 and 6 giving the fewest steps among the settings
      at >= 0.99.
    """

    k: int = 12
    sigma: float = 0.03
    budget: int = 150
    step_size: float = 0.08
    tau: float = 0.03
    n_explore: int = 6
    discrepancy: float = 0.02
    capacity: int = 64
    combine: Literal["mean", "per_actuator", "end_effector", "fused"] = "fused"
    h_weights: tuple[float, ...] | None = None
    discovery: Literal["probe", "oracle"] = "oracle"
    probe: float = 0.05
    probe_threshold: float = 1e-4
    regression: RegressionConfig = RegressionConfig()

    def __post_init__(self):
        def bad(key, msg):
            raise ValueError(f"controller.{key} {msg}")

        if int(self.k) < 1:
            bad("k", f"must be >= 1, got {self.k}")
        if int(self.capacity) < 1:
            bad("capacity", f"must be >= 1, got {self.capacity}")
        if int(self.k) > int(self.capacity):
            bad("k", f"({self.k}) must not exceed controller.capacity ({self.capacity})")
        check_episode_settings(self)
        if not self.tau >= 0:
            bad("tau", f"(exploration amplitude) must be >= 0, got {self.tau}")
        if int(self.n_explore) < 0:
            bad("n_explore", f"must be >= 0, got {self.n_explore}")
        if self.combine not in ("mean", "per_actuator", "end_effector", "fused"):
            bad("combine", f"must be 'mean', 'per_actuator', 'end_effector' or 'fused', got {self.combine!r}")
        if self.discovery not in ("probe", "oracle"):
            bad("discovery", f"must be 'probe' or 'oracle', got {self.discovery!r}")
        if not self.probe > 0:
            bad("probe", f"must be > 0, got {self.probe}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ControllerState:
    """Everything the controller knows, as arrays (one episode).

    ``S (n, m)`` actuator assignment; ``memory``; ``phase`` (``PHASES``);
    ``steps`` (commands sent, discovery excluded), ``explore_steps``,
    ``discovery_steps``; ``explore_left``; ``probe_index`` (discovery
    progress, ``2 j`` or ``2 j + 1``); the last command ``last_b (m,)``, the
    poses before it ``last_pose (n, 8)``, whether one was sent
    (``has_last``), whether it was an exploitation step and its predicted
    displacements ``predicted (n, 8)``; ``success``, ``reason``; ``key``.
    """

    S: jax.Array
    memory: Memory
    phase: jax.Array
    steps: jax.Array
    explore_steps: jax.Array
    discovery_steps: jax.Array
    explore_left: jax.Array
    probe_index: jax.Array
    last_b: jax.Array
    last_pose: jax.Array
    has_last: jax.Array
    last_exploit: jax.Array
    predicted: jax.Array
    success: jax.Array
    reason: jax.Array
    key: jax.Array


def init(config: KMFConfig, key: jax.Array, n_points: int, n_actuators: int, S=None, dtype=jnp.float32) -> ControllerState:
    """Initial state. ``S (n, m)`` is required with ``discovery="oracle"`` and ignored with ``"probe"``."""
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
    return ControllerState(
        S=S,
        memory=init_memory(config.capacity, n, m, dtype),
        phase=i32(DISCOVERY if probe else EXPLORE),
        steps=i32(0),
        explore_steps=i32(0),
        discovery_steps=i32(0),
        explore_left=i32(config.n_explore),
        probe_index=i32(0),
        last_b=jnp.zeros((m,), dtype),
        last_pose=jnp.zeros((n, 8), dtype).at[:, 0].set(1.0),
        has_last=jnp.asarray(False),
        last_exploit=jnp.asarray(False),
        predicted=jnp.zeros((n, 8), dtype).at[:, 0].set(1.0),
        success=jnp.asarray(False),
        reason=i32(REASON_NONE),
        key=key,
    )


def _exploit(config: KMFConfig, state: ControllerState, obs: jax.Array, targets: jax.Array):
    """Proposal of an exploitation step: ``(b (m,), predicted (n, 8))``."""
    n = obs.shape[0]
    mem = state.memory
    dist = dq_dist(obs, targets)
    t = jnp.minimum(1.0, config.step_size / jnp.maximum(dist, 1e-12))
    inter = sclerp(obs, targets, t)
    desired = dq_rel(obs, inter)  # (n, 8)
    reg = config.regression
    S = state.S
    if config.combine == "fused":
        idx, mask = nearest_fused(mem, obs, config.k)
        psi = jnp.swapaxes(mem.disp[idx], 0, 1)  # (n, k, 8)
        w, _ = dqreg_fused(desired, psi, reg, mask=mask)
        A = mem.act[idx] * S[-1][None, :]  # (k, m), rows outside s_n zeroed
        b = A.T @ w
        predicted = dqlc(psi, jnp.broadcast_to(w, (n, w.shape[0])))
        return b, predicted

    def per_point(i):
        idx, mask = nearest(mem, i, obs[i], config.k)
        psi = mem.disp[idx, i]  # (k, 8)
        w, _ = dqreg(desired[i], psi, reg, mask=mask)
        A = mem.act[idx] * S[i][None, :]
        return A.T @ w, dqlc(psi, w)

    bs, predicted = jax.vmap(per_point)(jnp.arange(n))  # (n, m), (n, 8)
    if config.combine == "end_effector":
        b = bs[-1]
    elif config.combine == "per_actuator":
        b = jnp.sum(bs * S, axis=0) / jnp.maximum(jnp.sum(S, axis=0), 1.0)
    else:  # "mean": Eq. 26, last row of H
        eta = jnp.ones((n,), bs.dtype) if config.h_weights is None else jnp.asarray(config.h_weights, bs.dtype)
        if eta.shape != (n,):
            raise ValueError(f"controller.h_weights must have {n} entries (one per control point), got {eta.shape}")
        b = jnp.sum(eta[:, None] * bs, axis=0) / jnp.sum(eta)
    return b, predicted


def step(config: KMFConfig, state: ControllerState, observation: jax.Array, targets: jax.Array):
    """One controller step. ``observation, targets: (n, 8)`` -> ``(state, b (m,), info)``.

    ``info`` holds ``phase`` (of the command returned), ``dist (n,)`` (to the
    targets, before the command) and ``done``. A finished state returns
    ``b = 0`` and stays unchanged.
    """
    n, m = state.S.shape
    dtype = state.S.dtype
    obs = observation.astype(dtype)
    targets = targets.astype(dtype)
    finished = state.phase == DONE

    # 1. Record what the last command did.
    disp = dq_rel(state.last_pose, obs)
    memory = push(state.memory, state.last_pose, disp, state.last_b, write=state.has_last & ~finished)

    # Discovery bookkeeping: after a +probe on actuator j, see which points moved.
    in_discovery = state.phase == DISCOVERY
    j = state.probe_index // 2
    after_forward = in_discovery & state.has_last & (state.probe_index % 2 == 1)
    moved = (dq_dist(state.last_pose, obs) > config.probe_threshold).astype(dtype)  # (n,)
    col = jax.nn.one_hot(j, m, dtype=dtype)
    S = jnp.where(after_forward, jnp.maximum(state.S, moved[:, None] * col[None, :]), state.S)
    discovery_over = in_discovery & (state.probe_index >= 2 * m)

    # 2. Discrepancy after an exploitation step.
    err = dq_dist(disp, state.predicted)
    surprised = state.last_exploit & state.has_last & jnp.any(err > config.discrepancy)
    explore_left = jnp.where(surprised, config.n_explore, state.explore_left)

    # 3. Termination.
    dist = dq_dist(obs, targets)
    reached = jnp.all(dist < config.sigma)
    numerical = ~jnp.all(jnp.isfinite(obs))
    out_of_budget = state.steps >= config.budget
    stop = ~in_discovery & (reached | out_of_budget | numerical) | (in_discovery & numerical)

    # 4-6. The next command.
    key, k_explore = jax.random.split(state.key)
    active = (jnp.sum(S, axis=0) > 0).astype(dtype)  # discovered actuators
    b_explore = jax.random.uniform(k_explore, (m,), dtype, -config.tau, config.tau) * active
    probing = in_discovery & ~discovery_over
    sign = jnp.where(state.probe_index % 2 == 0, 1.0, -1.0).astype(dtype)
    b_probe = sign * config.probe * col
    st = dataclasses.replace(state, memory=memory, S=S)
    b_exploit, predicted = _exploit(config, st, obs, targets)
    explore_now = ~probing & (explore_left > 0)
    exploit_now = ~probing & ~explore_now
    b = jnp.where(probing, b_probe, jnp.where(explore_now, b_explore, b_exploit))
    numerical = numerical | ~jnp.all(jnp.isfinite(b))
    stop = stop | numerical
    b = jnp.where(stop, jnp.zeros_like(b), b)

    phase = jnp.where(probing, DISCOVERY, jnp.where(explore_now, EXPLORE, EXPLOIT))
    phase = jnp.where(stop, DONE, phase).astype(jnp.int32)
    sent = ~stop
    reason = jnp.where(
        stop & ~reached | numerical,
        jnp.where(numerical, REASON_NUMERICAL, REASON_BUDGET),
        REASON_NONE,
    ).astype(jnp.int32)
    new = ControllerState(
        S=S,
        memory=memory,
        phase=phase,
        steps=state.steps + (sent & ~probing).astype(jnp.int32),
        explore_steps=state.explore_steps + (sent & explore_now).astype(jnp.int32),
        discovery_steps=state.discovery_steps + (sent & probing).astype(jnp.int32),
        explore_left=jnp.where(sent & explore_now, explore_left - 1, explore_left).astype(jnp.int32),
        probe_index=state.probe_index + probing.astype(jnp.int32),
        last_b=b,
        last_pose=obs,
        has_last=sent,
        last_exploit=sent & exploit_now,
        predicted=predicted,
        success=reached & ~numerical & ~in_discovery,
        reason=reason,
        key=key,
    )
    # A finished episode never changes.
    new = jax.tree_util.tree_map(lambda old, nw: jnp.where(finished, old, nw), state, new)
    b = jnp.where(finished, jnp.zeros_like(b), b)
    info = {"phase": new.phase, "dist": dist, "done": new.phase == DONE}
    return new, b, info
