"""KMF's exploitation step (paper Eqs. 21-29): the intermediate target, the nearest remembered
displacements, the regression of their weights and the command they combine into (``combine``).
Called by ``kmfjax.control.kmf.step``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.control.kmf_config import KMFConfig
from kmfjax.control.memory import nearest, nearest_fused
from kmfjax.control.regression import command_lift, displacement_features, dqreg, dqreg_command, dqreg_fused, robust_weights
from kmfjax.control.stepping import intermediate_target
from kmfjax.dq import dq_dist, dq_from_pose, dq_rel, dq_translation, dqlc, qmul, sclerp, sclerp_decoupled

__all__ = ["exploit_proposal"]


def _moved(p: jax.Array, disp: jax.Array) -> jax.Array:
    """The poses ``(n, 8)`` that ``p`` reaches by the displacements ``disp`` (``dq_rel``'s: the relative rotation and
    the world-frame translation), so that ``dq_rel(p, _moved(p, disp))`` is ``disp``."""
    r = qmul(p[..., :4], disp[..., :4])
    return dq_from_pose(dq_translation(p) + dq_translation(disp), r)


def exploit_proposal(config: KMFConfig, state, obs: jax.Array, targets: jax.Array, dither: jax.Array,
                     inflight=None):
    """Proposal of an exploitation step from ``state`` (a ``kmfjax.control.kmf.KMFState``, its memory and
    assignment as updated by this frame): ``(b (m,), predicted (n, 8), residual, gain (n,), idx (k,))``
    (``idx``: the memory slots of the neighbours, of the last point where each point has its own).

    ``gain = sqrt(1 + |w|^2)`` per point: how much the prediction amplifies noise in the remembered
    displacements (independent noise of scale ``s`` in each gives a prediction error of about ``s |w|``,
    and the observation adds ``s``).

    ``dither (m,)`` is added to the command (fused: with its least-norm weights, so that the prediction is
    that of the command sent).

    ``inflight (m,)`` (the least-norm regression only): the commands sent that ``obs`` does not show yet (a late
    tracker, ``config.latency``). The step then aims from where they will take the robot, as the neighbours
    predict it (``dqlc`` of their least-norm weights for ``inflight``: a Smith predictor), not from ``obs``."""
    n = obs.shape[0]
    mem = state.memory
    # The intermediate target: along the screw (kmfjax's sclerp), or DQ Robotics' decoupled reading
    # of the paper's ScLERP (rotation slerped, position on the straight line).
    interpolate = sclerp_decoupled if config.interpolation == "decoupled" else sclerp
    inter = intermediate_target(obs, targets, config.step_size, dq_dist(obs, targets), interpolate)
    desired = dq_rel(obs, inter)  # (n, 8)
    reg = config.regression
    S = state.S
    if config.combine == "fused":
        idx, mask = nearest_fused(mem, obs, config.k)
        psi = jnp.swapaxes(mem.disp[idx], 0, 1)  # (n, k, 8)
        A = mem.act[idx] * S[-1][None, :]  # (k, m), rows outside s_n zeroed
        omega = None
        if config.robust == "huber":
            F = jnp.swapaxes(displacement_features(psi), 0, 1).reshape(psi.shape[1], -1)  # (k, 6 n)
            omega = robust_weights(F, A, mask.astype(A.dtype), config.lift_ridge)
        W = command_lift(A, mask, config.lift_ridge, omega) * S[-1][None, :]
        if inflight is not None:  # aim from the pose the commands in flight will reach
            now = _moved(obs, dqlc(psi, jnp.broadcast_to(W @ inflight, (n, W.shape[0]))))
            inter = intermediate_target(now, targets, config.step_size, dq_dist(now, targets), interpolate)
            desired = dq_rel(now, inter)
        if config.weights == "least_norm":
            b, w, res = dqreg_command(desired, psi, A, reg, bound=state.radius, ridge=config.lift_ridge,
                                      mask=mask, act_mask=S[-1], neighbour_weights=omega)
        else:
            w, res = dqreg_fused(desired, psi, reg, mask=mask)
        w = w + W @ dither
        b = A.T @ w
        predicted = dqlc(psi, jnp.broadcast_to(w, (n, w.shape[0])))
        gain = jnp.broadcast_to(jnp.sqrt(1.0 + jnp.sum(w * w)), (n,))
        return b, predicted, res, gain, idx

    def per_point(i):
        idx, mask = nearest(mem, i, obs[i], config.k)
        psi = mem.disp[idx, i]  # (k, 8)
        w, res = dqreg(desired[i], psi, reg, mask=mask)
        A = mem.act[idx] * S[i][None, :]
        return A.T @ w, dqlc(psi, w), res, jnp.sqrt(1.0 + jnp.sum(w * w)), idx

    bs, predicted, res, gain, idxs = jax.vmap(per_point)(jnp.arange(n))  # (n, m), (n, 8), (n,), (n,), (n, k)
    idx = idxs[-1]
    bs = bs + dither[None, :]
    res = jnp.sum(res)
    if config.combine == "end_effector":
        b = bs[-1]
    elif config.combine == "per_actuator":
        b = jnp.sum(bs * S, axis=0) / jnp.maximum(jnp.sum(S, axis=0), 1.0)
    else:  # "mean": Eq. 26, last row of H
        eta = jnp.ones((n,), bs.dtype) if config.h_weights is None else jnp.asarray(config.h_weights, bs.dtype)
        if eta.shape != (n,):
            raise ValueError(f"controller.h_weights must have {n} entries (one per control point), got {eta.shape}")
        b = jnp.sum(eta[:, None] * bs, axis=0) / jnp.sum(eta)
    return b, predicted, res, gain, idx
