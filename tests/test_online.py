"""kmfjax.online: the engine's controller one step at a time, pose formats, errors, save/load."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kmfjax import online
from kmfjax.sim import robots
from kmfjax.control.baselines import DLSConfig
from kmfjax.control.episode import EXPLOIT
from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.engine.rollout import EngineConfig, oracle_assignment, run_episodes
from kmfjax.sim.plant import make_plant, poses_at
from kmfjax.reference.dq import translation
from kmfjax.sim.targets import random_tasks

CFG = KMFConfig()
EP = EpisodeSettings(budget=25)
#: The float64 replay's settings: other than CFG's, so that its programs are its own (the format test
#: counts CFG's compilations).
CFG64 = KMFConfig()
EP64 = EpisodeSettings(budget=30)


@pytest.fixture(scope="module")
def planar():
    robot = robots.make("planar2")
    plant = make_plant(robot)
    return plant, oracle_assignment(robot, plant)


def _as_formats(dq):
    """The same poses ``(n, 8)`` in every format: ``{name: (array, quat_order)}``."""
    dq = np.asarray(dq, np.float64)
    q = dq[:, :4]
    t = translation(dq)
    R = Rotation.from_quat(q, scalar_first=True).as_matrix()
    T = np.tile(np.eye(4), (len(dq), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, t
    return {"dq": (dq, None), "wxyz": (np.concatenate([t, q], 1), "wxyz"),
            "xyzw": (np.concatenate([t, q[:, 1:], q[:, :1]], 1), "xyzw"), "matrix": (T, None)}


def _step(ctrl, poses, targets, name):
    fmt = "pose" if name in ("wxyz", "xyzw") else name
    return ctrl.step(poses[name][0], targets[name][0], format=fmt, quat_order=poses[name][1])


def test_the_online_controller_gives_the_engines_commands():
    """The engine's traced episode, replayed: each frame's observation (the engine's trace keeps what
    the tracker gave the controller) goes into the online controller, which must send the engine's
    commands and stop at the same step.

    The two run the same ``init``/``step`` in different compiled programs (the engine's inside
    ``vmap(scan)``, the online one alone), whose last bits may differ. Before the first exploitation
    step there is no regression: the commands are the same bits. From there on the command
    regression amplifies a last-bit difference (measured on these 8 episodes: 1 ulp of the command
    at the first exploitation step, 2.1e-5 rad one step later in float32, against a command of
    0.11 rad; 4.3e-9 rad at most in float64). The test therefore runs in float64 and allows 1e-6
    rad: more than 200 times the largest difference measured, and far below what a wrong command
    gives (a tenth of a step, about 1e-2 rad). In float32 the same growth reached the old tolerance
    (2e-5) on another machine.
    """
    with jax.enable_x64(True):
        robot = robots.make("planar2")
        plant = make_plant(robot)
        S = oracle_assignment(robot, plant)
        tasks = random_tasks(plant, jax.random.key(3), 8, -0.6, 0.6)
        key = jax.random.key(0)
        res = run_episodes(plant, tasks, CFG64, key, S=S, engine=EngineConfig(chunk_size=8, trace=True, dtype="float64"),
                           episode=EP64)
        tr = res["trace"]
        exact = inexact = 0
        for e in range(8):
            ctrl = online.OnlineController(CFG64, plant.n_points, plant.n_joints, S=np.asarray(S),
                                     key=jax.random.fold_in(key, e), dtype=jnp.float64, episode=EP64)
            targets = np.asarray(tasks.targets[e])
            regressed = False
            for i in range(int(res["steps"][e]) + 1):
                b = ctrl.step(np.asarray(tr["obs"][e, i]), targets)
                assert int(ctrl.info["phase"]) == int(tr["phase"][e, i]), (e, i)
                regressed |= int(tr["phase"][e, i]) == EXPLOIT
                if regressed:
                    np.testing.assert_allclose(b, tr["b"][e, i], rtol=0, atol=1e-6, err_msg=f"episode {e} step {i}")
                    inexact += 1
                else:
                    np.testing.assert_array_equal(b, tr["b"][e, i], err_msg=f"episode {e} step {i}")
                    exact += 1
                if ctrl.done:
                    break
            assert ctrl.done and ctrl.success == bool(res["success"][e]) and ctrl.reason == "none"
            assert int(ctrl.state.status.steps) == int(res["steps"][e])
        assert exact > 20 and inexact > 20 and res["success"].all()


def test_every_pose_format_gives_the_same_command(planar):
    plant, S = planar
    tasks = random_tasks(plant, jax.random.key(4), 1, -0.6, 0.6)
    start = np.asarray(poses_at(plant, jnp.zeros(2)))
    poses, targets = _as_formats(start), _as_formats(np.asarray(tasks.targets[0]))
    out, ctrls = {}, []
    for name in poses:
        ctrl = online.OnlineController(CFG, plant.n_points, plant.n_joints, S=np.asarray(S), key=7, episode=EP)
        out[name] = [_step(ctrl, poses, targets, name) for _ in range(3)]
        ctrls.append(ctrl)
    # One compiled step for every instance with these settings.
    assert len({id(c._step) for c in ctrls}) == 1 and ctrls[0]._step._cache_size() == 1
    for name in out:
        np.testing.assert_allclose(np.stack(out[name]), np.stack(out["dq"]), atol=1e-5, err_msg=name)
    assert np.abs(np.stack(out["dq"])).max() > 0  # it moved


def test_a_lost_marker_is_a_row_of_nan_in_every_format(planar):
    plant, S = planar
    start = _as_formats(np.asarray(poses_at(plant, jnp.zeros(2))))
    targets = _as_formats(np.asarray(poses_at(plant, jnp.array([0.3, -0.2]))))
    for name in start:
        ctrl = online.OnlineController(CFG, plant.n_points, plant.n_joints, S=np.asarray(S), episode=EP)
        lost = {k: (np.full_like(v, np.nan), o) for k, (v, o) in start.items()}
        b = _step(ctrl, lost, targets, name)
        assert np.all(np.isfinite(b)) and ctrl.steps == 1 and not ctrl.done


@pytest.mark.parametrize("fmt, poses, order, message", [
    ("dq", np.zeros((2, 8)), None, r"needs shape \(1, 8\)"),
    ("pose", np.zeros((1, 7)), None, "needs quat_order='wxyz' or 'xyzw'"),
    ("pose", [[0, 0, 0, 2.0, 0, 0, 0]], "wxyz", r"poses\[0\]: the quaternion \(wxyz\) has norm 2"),
    ("pose", [[0, 0, 0, 0.0, 0, 0, 0]], "xyzw", r"the quaternion \(xyzw\) has norm 0,"),
    ("matrix", np.diag([1.0, 1.0, -1.0, 1.0])[None], None, "is not a rigid transform"),
    ("matrix", np.eye(4)[None] * 2, None, "is not a rigid transform"),
    ("dq", [[1.0, 0, 0, 0, np.nan, 0, 0, 0]], None, "partly non-finite"),
    ("dq", [[1.0, 0, 0, 0, 0.5, 0, 0, 0]], None, "not a unit DQ"),
    ("euler", np.zeros((1, 6)), None, "format must be one of"),
])
def test_bad_poses_fail_with_a_message_naming_the_row(fmt, poses, order, message):
    with pytest.raises(ValueError, match=message):
        online.to_dq(poses, fmt, order, n=1)


def test_bad_arguments(planar):
    plant, S = planar
    with pytest.raises(ValueError, match="needs S"):
        online.OnlineController(CFG, 1, 2, episode=EP)
    with pytest.raises(ValueError, match=r"S must have shape \(1, 2\)"):
        online.OnlineController(CFG, 1, 2, S=np.ones((2, 2)), episode=EP)
    with pytest.raises(ValueError, match="needs the robot's model"):
        online.OnlineController(DLSConfig(), 1, 2)
    ctrl = online.OnlineController(CFG, 1, 2, S=np.asarray(S), episode=EP)
    with pytest.raises(ValueError, match="targets must be finite"):
        ctrl.step(np.asarray(poses_at(plant, jnp.zeros(2))), np.full((1, 8), np.nan))
    probe = online.OnlineController(KMFConfig(discovery="probe"), 1, 2, episode=EpisodeSettings(budget=10))  # no S needed
    assert probe.phase == "discovery"


def test_saved_state_resumes_bit_for_bit_and_refuses_another_controller(planar, tmp_path):
    plant, S = planar
    targets = np.asarray(poses_at(plant, jnp.array([0.4, -0.3])))
    pose = jax.jit(poses_at)
    a = online.OnlineController(CFG, 1, 2, S=np.asarray(S), key=5, episode=EP)
    q = np.zeros(2)
    for _ in range(8):
        q = q + a.step(np.asarray(pose(plant, jnp.asarray(q, jnp.float32))), targets)
    path = a.save(tmp_path / "arm.npz")
    b = online.OnlineController(CFG, 1, 2, S=np.asarray(S), key=99, episode=EP)
    b.load(path)
    assert b.steps == 8 and int(b.state.memory.valid.sum()) == int(a.state.memory.valid.sum()) > 0
    obs = np.asarray(pose(plant, jnp.asarray(q, jnp.float32)))
    np.testing.assert_array_equal(b.step(obs, targets), a.step(obs, targets))
    # A new reach that keeps what the arm learned.
    b.reset(keep_memory=True)
    assert b.steps == 0 and int(b.state.memory.valid.sum()) == int(a.state.memory.valid.sum())
    with pytest.raises(ValueError, match="saved by a controller with config="):
        online.OnlineController(KMFConfig(k=15), 1, 2, S=np.asarray(S), episode=EP).load(path)
    with pytest.raises(ValueError, match="saved by a controller with episode="):
        online.OnlineController(CFG, 1, 2, S=np.asarray(S), episode=EpisodeSettings(budget=30)).load(path)
    with pytest.raises(ValueError, match="n_actuators"):
        online.OnlineController(CFG, 1, 3, S=np.ones((1, 3)), episode=EP).load(path)


@pytest.mark.parametrize("setting, traced", [("highest", "highest"), ("default", None)])
def test_the_online_controller_traces_at_its_matmul_precision(planar, monkeypatch, setting, traced):
    """``matmul_precision``: the step program is traced with float32 products in float32 (``highest``,
    default, as the engine's episode programs are), or at JAX's own choice (``default``: TF32 on recent
    NVIDIA GPUs, where a closed loop then ends elsewhere); only inside the call."""
    plant, S = planar
    seen = []

    class Traced(Exception):
        pass

    def spy(*args):
        seen.append(jax.config.jax_default_matmul_precision)
        raise Traced  # nothing needs compiling to know the setting

    monkeypatch.setattr(online, "episode_step", spy)
    # A configuration of its own: its step program is traced here, not taken from another test's.
    ctrl = online.OnlineController(CFG, plant.n_points, plant.n_joints, S=S, matmul_precision=setting,
                                   episode=EpisodeSettings(budget=24))
    poses = np.tile(np.eye(1, 8), (plant.n_points, 1))
    with pytest.raises(Traced):
        ctrl.step(poses, poses)
    assert seen == [traced]
    assert jax.config.jax_default_matmul_precision is None
    with pytest.raises(ValueError, match="matmul_precision must be 'highest' or 'default', got 'tf32'"):
        online.OnlineController(CFG, plant.n_points, plant.n_joints, S=S, matmul_precision="tf32", episode=EP)


def test_the_latency_benchmark_measures_full_work_steps():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    import bench_online

    row = bench_online.latency(1, steps=5)
    assert row["steps"] == 5 and row["compile_s"] > 0 and 0 < row["p50_ms"] <= row["p99_ms"] <= row["max_ms"]
    assert row["phase_at_end"] in ("exploration", "exploitation")  # still working: the targets are unreachable
    with pytest.raises(ValueError, match="--points"):
        bench_online.latency(2)


def test_the_c_mujoco_example_loop_reaches_through_a_noisy_tracker():
    """experiments/online_mujoco.py: KMF probes for S, then reaches a random target on C MuJoCo servos
    (mj_step, not MJX) through 1 mm / 0.3 degree tracker noise and 5% lost frames."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    import online_mujoco

    out = online_mujoco.run(seed=1, steps=200, noise=(0.001, 0.005), dropout=0.05, quiet=True)
    assert out["success"] and out["truly"] and out["reason"] == "none", out["steps"]
    assert out["steps"] > 18  # 2 x 9 discovery probes came first
    assert out["dist"][-1].max() < 0.03 < out["dist"][0].max()


@pytest.mark.slow  # the path's inverse-kinematics check compiles for about a minute on 2 cores
def test_the_online_controller_follows_a_circle_on_c_mujoco():
    """experiments/online_mujoco.py --path circle: tracking mode in a real loop (no stop on success), the tip
    within a few millimetres of a 10 cm circle after lock-on (one machine gave 0.43 mm for seed 0)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    import online_mujoco

    out = online_mujoco.run_path("circle", seed=0, steps=250, quiet=True)
    assert len(out["pos"]) == 251  # it ran every frame: no stop on success
    assert out["lock_on"] >= 0 and out["rmse_pos_mm"] <= 3.0, out["rmse_pos_mm"]
