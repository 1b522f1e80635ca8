"""What every controller does with one tracker frame: missing points, holds and the shared termination.

These rules are shared by KMF and the baselines, so that a comparison
between them is fair:

- **Missing points.** A tracker that loses a marker reports that control
  point's pose as NaN (``missing``). A frame with any point missing tells a
  controller nothing it can use: it records nothing, sends no new command
  (``b = 0``: the plant holds its last command), and the frame counts against
  the budget. The command sent before the dropout stays *pending*: its
  displacement is measured from the pose before it to the next complete
  frame (under a hold the plant adds no motion of its own), so nothing is
  lost.
- **Success on several frames, when one frame can mislead.** Every controller
  is told the tracker's noise specification (position and rotation standard
  deviations, as on a tracker's data sheet; in simulation, the engine's
  tracker model) and whether the plant's servos take time to settle (a real
  robot's do; the simulated dynamic plant's do, the kinematic plant's do
  not). With a noisy tracker or a settling plant, a complete frame with
  every point within ``sigma`` of its target arms a confirmation: the
  controller then holds (``b = 0``, the last command stays pending, each
  frame counts against the budget) for the next ``confirm`` complete frames,
  and success is declared when their *mean* pose has every point within
  ``sigma`` (the arming frame, chosen for being inside, is left out of the
  mean) and, on a plant that settles, no held frame was farther than
  ``sigma + REST_Z * noise`` (the arm has come to rest inside, not swinging
  through); otherwise control resumes. So success is never declared on one
  noisy frame, nor on an arm still moving. With an
  exact tracker on a kinematic plant one frame is enough (the paper's rule,
  which costs no step). A missing frame is not gathered and does not break
  a confirmation.

``pose_noise(noise)`` turns the specification into the scale of the noise in
``dq_dist`` units: for a pose with position noise ``sp`` (m, per axis) and a
rotation vector with noise ``sr`` (rad, per axis), the root mean square of
``dq_dist(noisy, true)`` is ``sqrt(3) / 2 * sqrt(sp^2 + sr^2)`` to first order
(the rotation enters as the quaternion's vector part ``rv / 2``, the position
as the dual part ``t / 2``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from kmfjax.dq import dq_dist, dq_from_pose, dq_translation, qnormalize

__all__ = ["missing", "fill_missing", "Confirmation", "init_confirmation", "confirm", "frames_to_confirm", "pose_noise",
           "rest_slack", "REST_Z", "init_termination", "check_confirm"]


def missing(observation: jax.Array) -> jax.Array:
    """``(n,)`` bool: the points whose pose ``(n, 8)`` has a non-finite entry (the tracker lost them)."""
    return ~jnp.all(jnp.isfinite(observation), axis=-1)


def fill_missing(observation: jax.Array, fallback: jax.Array) -> jax.Array:
    """``observation (n, 8)`` with missing rows replaced by ``fallback (n, 8)`` (so no NaN reaches any arithmetic)."""
    return jnp.where(missing(observation)[:, None], fallback, observation)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Confirmation:
    """The frames gathered while success is being confirmed: ``count ()`` int32, the sums of the
    points' positions ``sum_t (n, 3)`` and of their (sign-aligned) rotations ``sum_r (n, 4)``, the
    largest distance to a target in a gathered frame ``worst ()``, and the settings ``slack ()``
    (how far outside ``sigma`` a gathered frame may be: ``rest_slack``)."""

    count: jax.Array
    sum_t: jax.Array
    sum_r: jax.Array
    worst: jax.Array
    slack: jax.Array


#: A held frame of a settling plant may lie this many times the pose noise outside ``sigma``.
REST_Z = 3.0


def rest_slack(noise_floor, settles) -> jax.Array:
    """``()``: how far outside ``sigma`` a gathered frame may lie, ``REST_Z * noise_floor`` on a plant
    that settles (0 with an exact tracker: every held frame must be inside), else ``inf`` (a plant
    at rest between commands: the frames differ by tracker noise alone, and only their mean counts)."""
    return jnp.where(jnp.asarray(settles), REST_Z * jnp.asarray(noise_floor), jnp.inf)


def init_confirmation(n_points: int, dtype, slack=jnp.inf) -> Confirmation:
    """Nothing gathered; ``slack``: ``rest_slack(noise_floor, settles)``."""
    return Confirmation(jnp.zeros((), jnp.int32), jnp.zeros((n_points, 3), dtype), jnp.zeros((n_points, 4), dtype),
                        jnp.zeros((), dtype), jnp.asarray(slack, dtype))


def confirm(c: Confirmation, observation: jax.Array, targets: jax.Array, sigma: float, frames, seen, tracking=False):
    """One frame of the shared termination: ``(c, reached, holding, dist)``.

    ``tracking`` (the episode's ``Status.tracking``): the targets move and the episode never ends on
    success, so no confirmation is ever armed (``reached`` and ``holding`` are false on every frame).

    A complete frame (``seen``) with every observed point within ``sigma`` arms a confirmation
    (``count = 1``). With ``frames = 1`` that frame is success (the single-frame rule). Otherwise the
    controller holds, and the next ``frames`` complete frames are gathered (with a kinematic plant
    at rest they show one pose and differ only by tracker noise; a dynamic plant settles meanwhile);
    the arming frame is not among them, since it was chosen for being inside (its noise is biased
    toward ``sigma``). Then the mean pose (positions averaged, rotations sign-aligned, averaged and
    normalised) decides: ``reached`` if every point of it is within ``sigma`` and no gathered frame
    had a point farther than ``sigma + c.slack`` (on a settling plant, a mean inside can hide an arm
    still swinging through the target); else the confirmation is dropped and this frame is a normal
    control frame. ``holding``: the controller
    must hold on this frame. ``dist (n,)``: the distances of the mean pose gathered so far (of this
    frame when none is). A missing frame (``seen`` False) changes nothing.
    """
    t = dq_translation(observation)
    r = observation[..., :4]
    here = dq_dist(observation, targets)
    inside = jnp.all(here < sigma)
    start = seen & (c.count == 0) & inside & ~jnp.asarray(tracking)
    add = seen & (c.count > 0)
    ref = jnp.where(c.count > 1, c.sum_r, r)  # align each rotation's sign with what was gathered
    r = jnp.where(jnp.sum(ref * r, axis=-1, keepdims=True) < 0, -r, r)
    count = jnp.where(start, 1, jnp.where(add, c.count + 1, c.count)).astype(jnp.int32)
    zeros_t, zeros_r = jnp.zeros_like(c.sum_t), jnp.zeros_like(c.sum_r)
    sum_t = jnp.where(start, zeros_t, jnp.where(add, c.sum_t + t, c.sum_t))
    sum_r = jnp.where(start, zeros_r, jnp.where(add, c.sum_r + r, c.sum_r))
    worst = jnp.where(start, 0.0, jnp.where(add, jnp.maximum(c.worst, jnp.max(here)), c.worst)).astype(c.worst.dtype)
    gathered = count - 1
    mean = dq_from_pose(sum_t / jnp.maximum(gathered, 1), qnormalize(jnp.where(gathered > 0, sum_r, r)))
    dist = jnp.where(gathered > 0, dq_dist(mean, targets), here)
    single = jnp.asarray(frames) <= 1
    complete = jnp.where(single, count > 0, gathered >= frames)
    reached = complete & jnp.where(single, inside, jnp.all(dist < sigma) & (worst < sigma + c.slack))
    dropped = complete & ~reached
    out = Confirmation(jnp.where(dropped, 0, count).astype(jnp.int32), sum_t, sum_r, worst, c.slack)
    holding = (count > 0) & ~complete
    return out, reached, holding, dist


def pose_noise(noise) -> jax.Array:
    """RMS ``dq_dist`` of one tracked pose from its truth, ``()``, for ``noise = [position std, rotation std]``."""
    noise = jnp.asarray(noise)
    return 0.5 * jnp.sqrt(3.0) * jnp.sqrt(noise[0] ** 2 + noise[1] ** 2)


def frames_to_confirm(confirm: int, noise_floor, settles) -> jax.Array:
    """Held frames averaged for success, ``()`` int32 (1: the single-frame rule): ``confirm`` with a noisy
    tracker (``noise_floor > 0``) or a plant that takes time to settle (``settles``), else 1."""
    return jnp.where((jnp.asarray(noise_floor) > 0) | jnp.asarray(settles), int(confirm), 1).astype(jnp.int32)


def init_termination(n_points: int, dtype, confirm: int, tracker_noise, settles):
    """What a controller's ``init`` keeps for the shared termination: ``(confirmation, noise_floor (),
    frames ())``, from the tracker's specification ``tracker_noise = [position std, rotation std]`` and
    whether the plant ``settles``."""
    noise_floor = pose_noise(jnp.asarray(tracker_noise, dtype)).astype(dtype)
    return (init_confirmation(n_points, dtype, rest_slack(noise_floor, settles)), noise_floor,
            frames_to_confirm(confirm, noise_floor, settles))


def check_confirm(confirm) -> None:
    """Raise ``ValueError`` unless ``confirm >= 1``."""
    if int(confirm) < 1:
        raise ValueError(f"confirm: (held frames averaged before success) must be >= 1, got {confirm}")
