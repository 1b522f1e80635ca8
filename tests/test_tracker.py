"""The tracker model: noise, and marker dropouts (what a controller does with one: tests/test_surprise.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.dq import dq_from_pose
from kmfjax.sim.tracker import check_tracker, dropout_start_probability, dropouts, noisy

def test_dropout_rate_and_bursts():
    """The long-run missing fraction is the rate, no run is longer than the burst, and the key decides."""
    for rate, burst in ((0.05, 3), (0.2, 1), (0.5, 1), (0.3, 5)):
        spec = jnp.asarray([rate, burst], jnp.float32)

        def frames(key):
            def body(left, k):
                lost, left = dropouts(left, k, spec)
                return left, lost
            return jax.lax.scan(body, jnp.zeros((4,), jnp.int32), jax.random.split(key, 20000))[1]

        lost = np.asarray(jax.jit(frames)(jax.random.key(1)))  # (T, 4)
        assert abs(lost.mean() - rate) < 0.1 * rate + 0.005, (rate, burst, lost.mean())
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], lost[:, 0].astype(int), [0]]))))[::2]
        assert runs.max() <= burst and (burst == 1 or runs.max() > 1)
        np.testing.assert_array_equal(np.asarray(jax.jit(frames)(jax.random.key(1))), lost)
    assert float(dropout_start_probability(0.0, 3)) == 0.0


def test_noise_off_is_exact():
    obs = dq_from_pose(jnp.asarray([[0.1, 0.2, 0.3]]), jnp.asarray([[0.6, 0.0, 0.8, 0.0]]))
    np.testing.assert_array_equal(np.asarray(noisy(obs, jax.random.key(0), jnp.zeros(2))), np.asarray(obs))


@pytest.mark.parametrize("kwargs, key", [((0.0, 0.0, 0.7, 3), "dropout_rate"), ((0.0, 0.0, -0.1, 3), "dropout_rate"),
                                         ((0.0, 0.0, 0.1, 0), "dropout_burst"), ((-1.0, 0.0, 0.0, 1), "noise_pos")])
def test_bad_tracker_settings(kwargs, key):
    with pytest.raises(ValueError, match=key):
        check_tracker(*kwargs)
