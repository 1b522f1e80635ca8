"""The sequential reference (NumPy + SciPy + C MuJoCo) against independent oracles and the engine."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from pytransform3d import rotations as pr
from pytransform3d.batch_rotations import matrices_from_quaternions
from pytransform3d.transformations import dual_quaternion_sclerp
from scipy.stats import fisher_exact

import kmfjax
from kmfjax import dq as kdq
from kmfjax import reference
from kmfjax.engine.rollout import run_episodes
from kmfjax.app.experiment import cell_inputs, plan
from kmfjax.reference import dq as rdq

from dqref import random_pose, same_up_to_sign


def test_sclerp_matches_pytransform3d_and_the_engine(rng):
    p, q = random_pose(rng, 16), random_pose(rng, 16)
    t = rng.uniform(0, 1, 16)
    ours = rdq.sclerp(p, q, t)
    for i in range(16):
        # pytransform3d interpolates along the shorter screw after fixing the sign of q.
        qq = q[i] if np.dot(p[i, :4], q[i, :4]) >= 0 else -q[i]
        want = dual_quaternion_sclerp(p[i], qq, t[i])
        err = min(np.abs(ours[i] - want).max(), np.abs(ours[i] + want).max())
        assert err < 1e-9, (i, err)
    engine = np.asarray(kdq.sclerp(p.astype(np.float32), q.astype(np.float32), t.astype(np.float32)))
    assert np.abs(rdq.dq_dist(engine.astype(float), ours)).max() < 1e-4


def test_screw_power_endpoints_and_pure_translation(rng):
    q = random_pose(rng, 8)
    ok, err = same_up_to_sign(rdq.dq_pow(q, np.ones(8)), q, atol=1e-12)
    assert ok, err
    ident = np.zeros((8, 8))
    ident[:, 0] = 1.0
    np.testing.assert_allclose(rdq.dq_pow(q, np.zeros(8)), ident, atol=1e-12)
    shift = rdq.pose_dq(np.array([[0.1, -0.2, 0.3]]), np.array([[1.0, 0, 0, 0]]))
    np.testing.assert_allclose(rdq.translation(rdq.dq_pow(shift, np.array([0.25]))), [[0.025, -0.05, 0.075]], atol=1e-15)


def test_mujoco_site_poses_become_dqs(rng):
    q = pr.random_quaternion(rng)
    R = matrices_from_quaternions(q[None])[0]
    t = rng.normal(size=3)
    dq = rdq.dq_from_mujoco(t[None], R.reshape(1, 9))[0]
    assert np.allclose(dq[:4], q) or np.allclose(dq[:4], -q)
    np.testing.assert_allclose(rdq.translation(dq[None])[0], t, atol=1e-12)


@pytest.fixture(scope="module")
def workload():
    # A budget at which about half of the episodes arrive, so the comparison can fail. The paper's
    # controller, which the reference implements; chunks of 2, traced (tests/conftest.py SMALL).
    cfg = kmfjax.compose(["experiment=robustness", "episodes=10", "budget=30", "engine.chunk_size=2",
                          "engine.trace=true", "progress=false", "controller=kmf_paper"])
    p = plan(cfg)
    key = jax.random.key(int(cfg.seed))
    return cfg, p, cell_inputs(p, p.cells[0], key), jax.random.fold_in(key, 1)


def test_reference_plant_matches_the_mjx_plant(workload):
    cfg, p, c, _ = workload
    arm = reference.KinematicArm(c.robot)
    target_q = np.asarray(c.tasks.target_q, dtype=float)
    for i in range(3):
        arm.reset(target_q[i])
        err = rdq.dq_dist(arm.observe(), np.asarray(c.tasks.targets[i], dtype=float))
        assert err.max() < 1e-5


@pytest.mark.slow  # a heavy accuracy test: 75 s of sequential NumPy/SciPy/MuJoCo episodes
def test_reference_reproduces_the_engine_success_rate(workload):
    cfg, p, c, key = workload
    ref = reference.run_episodes(c.robot, c.tasks, c.S, p.controller, seed=int(cfg.seed), episode=p.episode)
    eng = run_episodes(c.plant, c.tasks, p.controller, key, S=c.S, engine=p.engine, episode=p.episode)
    n = len(ref["success"])
    a, b = int(ref["success"].sum()), int(np.sum(eng["success"]))
    assert 0 < b < n, "the budget should make some episodes fail, or the comparison proves little"
    _, pvalue = fisher_exact([[a, n - a], [b, n - b]])
    assert pvalue > 0.01, (a, b, n)
    # Bookkeeping of the reference: within the budget, success means arrived.
    assert np.all(ref["steps"] <= int(cfg.budget))
    ok = ref["success"]
    assert np.all(ref["final_dist"][ok].max(axis=1) < float(cfg.sigma))
    assert np.all(ref["reason"][~ok] == "budget")
    assert np.all(ref["explore_steps"] >= int(p.controller.n_explore))


def test_reference_rejects_what_it_does_not_implement(workload):
    import dataclasses

    cfg, p, c, _ = workload
    with pytest.raises(ValueError, match="combine='fused' with discovery='oracle'"):
        reference.run_episode(reference.KinematicArm(c.robot), c.tasks.start_q[0], c.tasks.targets[0], c.S,
                              dataclasses.replace(p.controller, combine="mean"), np.random.default_rng(0), p.episode)
    with pytest.raises(ValueError, match="the paper's controller"):
        reference.run_episode(reference.KinematicArm(c.robot), c.tasks.start_q[0], c.tasks.targets[0], c.S,
                              dataclasses.replace(p.controller, weights="least_norm"), np.random.default_rng(0), p.episode)
