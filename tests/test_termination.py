"""The shared termination (kmfjax.control.termination): success never on one noisy frame, means of held frames."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.dq import dq_dist, dq_from_pose, dq_translation
from kmfjax.control.termination import REST_Z, confirm, frames_to_confirm, init_confirmation, pose_noise, rest_slack
from kmfjax.sim.tracker import noisy

SIGMA = 0.03
TARGET = dq_from_pose(jnp.asarray([[0.1, 0.2, 0.3], [0.4, 0.0, 0.1]]), jnp.asarray([[1.0, 0, 0, 0], [0.0, 0, 0, 1]]))


def _at(offset):
    """The targets moved by ``offset`` m along x (dq_dist is about offset / 2)."""
    return dq_from_pose(dq_translation(TARGET) + jnp.asarray([offset, 0.0, 0.0]), TARGET[:, :4])


def _run(frames_seq, frames, seen=None, slack=jnp.inf):
    """Feed observations one by one; returns the list of (reached, holding)."""
    c = init_confirmation(2, jnp.float32, slack)
    out = []
    for i, obs in enumerate(frames_seq):
        s = True if seen is None else seen[i]
        c, reached, holding, _ = confirm(c, obs, TARGET, SIGMA, frames, jnp.asarray(s))
        out.append((bool(reached), bool(holding)))
    return out


def test_single_frame_rule_is_the_papers():
    inside, outside = _at(0.02), _at(0.2)  # dq_dist 0.01 and 0.1
    assert float(jnp.max(dq_dist(inside, TARGET))) < SIGMA < float(jnp.min(dq_dist(outside, TARGET)))
    assert _run([outside, inside], frames=1) == [(False, False), (True, False)]


@pytest.mark.parametrize("frames", [2, 3, 5])
def test_no_success_on_one_planted_frame(frames):
    """One frame within sigma among frames outside: never reached, and control resumes after the hold."""
    inside, outside = _at(0.02), _at(0.2)
    seq = [outside, outside, inside] + [outside] * (frames + 3)
    out = _run(seq, frames)
    assert not any(r for r, _ in out)
    # The planted frame arms a hold; `frames` later the mean of the held frames is outside: dropped.
    assert [h for _, h in out[2:2 + frames]] == [True] * frames
    assert out[2 + frames] == (False, False)


def test_held_frames_are_averaged():
    """Noise that puts every single frame outside sigma still confirms when the mean pose is inside."""
    inside = _at(0.0)
    key = jax.random.key(3)
    # Position noise of 4 cm per axis: one frame's distance is about 0.03; the mean of 64 is 8x smaller.
    seq = [inside] + [noisy(inside, jax.random.fold_in(key, i), jnp.asarray([0.04, 0.0])) for i in range(64)]
    single = [float(jnp.max(dq_dist(o, TARGET))) for o in seq[1:]]
    assert np.mean(np.asarray(single) > SIGMA) > 0.3
    out = _run(seq, frames=64)
    assert out[-1] == (True, False) and all(h for _, h in out[:-1])


def test_an_arm_swinging_through_the_target_is_not_at_rest():
    """On a settling plant the mean of the held frames can be inside while the arm swings through the
    target: with an exact tracker every held frame must be inside; with a noisy one, within
    REST_Z noise of it. A plant at rest between commands (slack inf) judges the mean alone."""
    a, b = _at(0.05), _at(-0.05)  # dq_dist 0.025 each: inside
    swing = [a, _at(0.075), _at(0.0), _at(-0.075)]  # the middle frames: 0.0375 out, 0, 0.0375 out
    mean_inside = [float(jnp.max(dq_dist(f, TARGET))) for f in swing[1:]]
    assert max(mean_inside) > SIGMA
    assert _run(swing, frames=3, slack=rest_slack(0.0, True))[-1] == (False, False)
    assert _run(swing, frames=3, slack=rest_slack(0.0, False))[-1] == (True, False)
    # Within the noise allowance of a noisy tracker: 0.0375 < 0.03 + 3 * 0.003 = 0.039.
    assert _run(swing, frames=3, slack=rest_slack(0.003, True))[-1] == (True, False)
    assert float(rest_slack(0.003, True)) == pytest.approx(REST_Z * 0.003)
    # At rest inside: reached.
    assert _run([a, b, a, b], frames=3, slack=rest_slack(0.0, True))[-1] == (True, False)


def test_missing_frames_change_nothing():
    inside, outside = _at(0.02), _at(0.2)
    nan = jnp.full_like(inside, jnp.nan)
    out = _run([inside, nan, inside, nan, inside], frames=2, seen=[True, False, True, False, True])
    assert out == [(False, True), (False, True), (False, True), (False, True), (True, False)]
    out = _run([inside, outside, nan], frames=1, seen=[True, True, False])
    assert out[0] == (True, False)


def test_frames_to_confirm_follows_the_tracker_and_the_plant():
    assert int(frames_to_confirm(3, 0.0, False)) == 1
    assert int(frames_to_confirm(3, 1e-3, False)) == 3
    assert int(frames_to_confirm(3, 0.0, True)) == 3


def test_pose_noise_matches_the_tracker():
    """The first-order RMS of dq_dist(noisy, true) against a sampled one."""
    pose = _at(0.0)[:1]
    spec = jnp.asarray([0.002, 0.01745])
    d = jax.vmap(lambda k: dq_dist(noisy(pose, k, spec), pose)[0])(jax.random.split(jax.random.key(0), 4000))
    rms = float(jnp.sqrt(jnp.mean(d**2)))
    assert abs(rms - float(pose_noise(spec))) < 0.03 * rms
