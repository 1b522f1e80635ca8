"""The inputs of a batch of episodes: the oracle assignment, per-episode robot variants, target checks, what
a model-based controller is given at each step (``model_aux``), and the devices a batch is spread over."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from kmfjax.control.registry import Aux
from kmfjax.sim.plant import Plant

__all__ = ["oracle_assignment", "stack_plants", "check_targets", "model_aux", "episode_devices", "check_latency"]


def oracle_assignment(robot, plant: Plant) -> np.ndarray:
    """``S (n, m)`` read from the simulator: point ``i`` is moved by enabled joint ``j``.

    This is what the paper did in simulation instead of the discovery phase.
    """
    S = robot.assignment()
    return S * np.asarray(plant.enabled)[None, :]


def stack_plants(plants) -> Plant:
    """One ``Plant`` whose arrays carry a leading episode axis: per-episode robot variants.

    The plants must share structure (same robot topology, sites and mode),
    e.g. the same DH table with different link lengths.
    """
    plants = list(plants)
    if not plants:
        raise ValueError("stack_plants needs at least one plant")
    leaves0, treedef = jax.tree_util.tree_flatten(plants[0])
    stacked = []
    all_leaves = [jax.tree_util.tree_leaves(p) for p in plants]
    if any(len(lv) != len(leaves0) for lv in all_leaves):
        raise ValueError("stack_plants needs plants of the same structure (robot topology, sites, mode)")
    for i, x0 in enumerate(leaves0):
        xs = [lv[i] for lv in all_leaves]
        if any(np.shape(x) != np.shape(x0) for x in xs):
            raise ValueError("stack_plants needs plants of the same structure: array shapes differ")
        stacked.append(jnp.stack(xs))
    # MJX keeps a few collision-only bounds as static NumPy metadata (e.g. height-field
    # radii); those are taken from the first plant.
    return jax.tree_util.tree_unflatten(treedef, stacked)


def check_targets(targets, atol: float = 1e-3) -> None:
    """Raise ``ValueError`` unless every target ``(B, n, 8)`` is a finite unit DQ.

    Unit: ``|real| = 1`` and ``real . dual = 0`` within ``atol``. The message
    names the first bad episode and point.
    """
    t = np.asarray(targets, dtype=np.float64)
    real, dual = t[..., :4], t[..., 4:]
    finite = np.all(np.isfinite(t), axis=-1)
    with np.errstate(invalid="ignore", over="ignore"):
        norm_err = np.abs(np.linalg.norm(real, axis=-1) - 1.0)
        orth_err = np.abs(np.sum(real * dual, axis=-1))
    bad = ~finite | ~(norm_err <= atol) | ~(orth_err <= atol)
    if np.any(bad):
        i, j = (int(x) for x in np.argwhere(bad)[0])
        what = ("is not finite" if not finite[i, j] else
                f"is not a unit dual quaternion (|real| - 1 = {norm_err[i, j]:.2e}, real . dual = {orth_err[i, j]:.2e}, "
                f"allowed {atol:g})")
        raise ValueError(f"tasks.targets: the target of episode {i}, control point {j} {what}: {t[i, j].tolist()} "
                         f"({int(bad.sum())} bad target(s) in all)")


def model_aux(plant: Plant, model: Plant, ps) -> Aux:
    """What a model-based controller is given: the plant mode's ``model_input`` (the joints; on a quasi-static
    plant the actuator command) and the model's Jacobian there, zero for the joints it does not enable (the
    mode's ``model_jacobian``; on a quasi-static plant that of the settled poses from the true state, by finite
    differences through the model's settle)."""
    kind = plant.kind

    def jac(u):
        return kind.model_jacobian(model, ps, u) * model.enabled.astype(u.dtype)[None, :]

    return Aux(kind.model_input(plant, ps), model, jac)


def episode_devices(devices: int) -> list:
    """The local devices a chunk's episodes are spread over: the first ``devices`` (0: all)."""
    local = jax.local_devices()
    D = len(local) if int(devices) == 0 else int(devices)
    if D > len(local):
        raise ValueError(f"engine.devices={devices}: only {len(local)} local device(s) ({local[0].platform})")
    return local[:D]


def check_latency(latency: int, confirm: int) -> None:
    """Refuse a ``confirm`` (``EpisodeSettings``) below the tracker's ``latency`` (``EngineConfig``), in one line:
    success is confirmed on held frames, and the last of them must show the robot after its last command."""
    if int(latency) > int(confirm):
        raise ValueError(f"confirm ({confirm}) must be at least engine.latency ({latency}): success is confirmed on "
                         "held frames, and the last of them must show the robot after its last command")
