"""Tracker latency (``engine.latency``): the controller sees the tracker's frame of ``latency`` steps ago; and the
look-then-move tracker model that sees through it (``engine.wait``).

The stages alone (``kmfjax.engine.stages.delayed``, ``look``, ``rested``, ``wait_hold``), then the engine on arm3
(kinematic plant, small sizes): the frames the controller saw are the tracker's, shifted; a buffer with no latency
changes nothing; latencies that share a buffer share one compiled program; with a wait, every decision is made on
the mean of the frames taken after the last command, by a rule written again here in NumPy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import assert_same_bits
from kmfjax.control.episode import DONE, HOLD, REASONS, EpisodeSettings
from kmfjax.control.baselines import BroydenConfig
from kmfjax.control.kmf import KMFConfig
from kmfjax.dq import dq_normalize
from kmfjax.engine import stages
from kmfjax.engine.config import LATENCY_SLOTS, latency_slots
from kmfjax.engine.rollout import EngineConfig, compiled_chunk, oracle_assignment, run_episodes
from kmfjax.sim import robots
from kmfjax.sim.plant import make_plant
from kmfjax.sim.targets import random_tasks

EPISODE = EpisodeSettings(budget=40)


def test_the_stage_shows_the_frame_of_latency_steps_ago_and_the_start_before_it():
    frames = jnp.zeros((4, 1, 8))
    seen = []
    for i in range(6):
        obs = jnp.full((1, 8), float(i + 1))
        s, frames = stages.delayed(frames, obs, jnp.int32(2), i == 0)
        seen.append(float(s[0, 0]))
    assert seen == [1.0, 1.0, 1.0, 2.0, 3.0, 4.0]  # the start pose until frame 0 has arrived two steps late
    s, _ = stages.delayed(frames, jnp.full((1, 8), 9.0), jnp.int32(0), False)
    assert float(s[0, 0]) == 9.0


def test_bad_latency_settings_fail_in_one_line_naming_the_key():
    with pytest.raises(ValueError, match=r"^engine\.latency must be >= 0"):
        EngineConfig(latency=-1)
    with pytest.raises(ValueError, match=r"^engine\.latency_slots must be 0 \(from the latency\) or more than"):
        EngineConfig(latency=4, latency_slots=4)
    assert latency_slots(EngineConfig()) == 0 and latency_slots(EngineConfig(latency=1)) == LATENCY_SLOTS[0]
    assert latency_slots(EngineConfig(latency=3)) == 4 and latency_slots(EngineConfig(latency=4)) == 8
    assert latency_slots(EngineConfig(latency=2, latency_slots=16)) == 16


def test_look_sums_fresh_frames_sign_aligned_and_rested_is_their_mean():
    from kmfjax.dq import dq_dist, dq_from_pose

    rng = np.random.default_rng(0)
    q = rng.normal(size=(2, 4))
    poses = [dq_from_pose(jnp.asarray(rng.normal(size=(2, 3)) * 1e-3 + [0.3, 0.0, 0.5]), jnp.asarray(q + 1e-3 * rng.normal(size=(2, 4))))
             for _ in range(3)]
    acc, count = jnp.zeros((2, 8)), jnp.zeros((2,), jnp.int32)
    acc, count = stages.look(acc, count, poses[0], jnp.asarray(False))  # a frame from before the command: left out
    assert int(count.sum()) == 0
    acc, count = stages.look(acc, count, poses[1], jnp.asarray(True))
    flipped = -poses[2]  # the same poses with the other sign
    lost = flipped.at[1].set(jnp.nan)  # point 1 lost on this frame
    acc, count = stages.look(acc, count, lost, jnp.asarray(True))
    assert count.tolist() == [2, 1]
    mean = stages.rested(acc, count, poses[0])
    np.testing.assert_allclose(np.asarray(mean[1]), np.asarray(poses[1][1]), atol=1e-6)  # one frame: itself
    # point 0: between its two frames (each within half their distance of the mean)
    d01 = float(dq_dist(poses[1][0], poses[2][0]))
    assert float(dq_dist(mean[0], poses[1][0])) < 0.6 * d01 and float(dq_dist(mean[0], poses[2][0])) < 0.6 * d01
    none = stages.rested(jnp.zeros((2, 8)), jnp.zeros((2,), jnp.int32), poses[0])
    np.testing.assert_array_equal(np.asarray(none), np.asarray(poses[0]))  # no frame at rest: the frame itself


def test_wait_hold_keeps_the_state_counts_the_step_and_shows_hold():
    from kmfjax.control.bookkeeping import default_idle_info, init_status

    @jax.tree_util.register_dataclass
    @__import__("dataclasses").dataclass(frozen=True)
    class S:
        status: object
        x: jax.Array

    old, new = S(init_status(2), jnp.asarray(1.0)), S(init_status(3), jnp.asarray(2.0))
    info = {"phase": jnp.asarray(3, jnp.int32), "dist": jnp.ones(2), "residual": jnp.asarray(0.5)}
    st, b, inf = stages.wait_hold(jnp.asarray(True), old, new, jnp.ones(3), info, default_idle_info)
    assert float(st.x) == 1.0 and int(st.status.steps) == 1 and int(st.status.phase) == 2
    assert float(jnp.abs(b).sum()) == 0 and int(inf["phase"]) == HOLD and float(inf["residual"]) == 0
    st, b, inf = stages.wait_hold(jnp.asarray(False), old, new, jnp.ones(3), info, default_idle_info)
    assert float(st.x) == 2.0 and int(st.status.steps) == 0 and float(b.sum()) == 3 and int(inf["phase"]) == 3
    with pytest.raises(ValueError, match=r"^engine\.wait must be >= 0"):
        EngineConfig(wait=-1)


@pytest.fixture(scope="module")
def arm3():
    robot = robots.make("arm3")
    plant = make_plant(robot)
    tasks = random_tasks(plant, jax.random.key(3), 4, -0.6, 0.6)
    return plant, oracle_assignment(robot, plant), tasks


def _run(arm3, cfg=KMFConfig(), noise_pos=0.001, **engine):
    plant, S, tasks = arm3
    return run_episodes(plant, tasks, cfg, jax.random.key(5), S=S, episode=EPISODE,
                        engine=EngineConfig(chunk_size=4, trace=True, noise_pos=noise_pos, **engine))


def _seen_by_the_rule(frame, b, d, w):
    """The frames a controller decides on under ``engine.latency = d`` and ``engine.wait = w``, from the tracker's
    ``frame (T, n, 8)`` and the commands ``b (T, m)`` of one episode, in NumPy: ``(seen (T, n, 8), since (T,))``,
    ``since`` the steps since the last command (large before the first)."""
    T = frame.shape[0]
    seen, sinces = np.empty_like(frame), np.zeros(T, int)
    since, acc = 1 << 30, []
    for i in range(T):
        late = frame[max(i - d, 0)]
        if since > d:
            acc.append(late)
        if w == 0 or since <= w or not acc:
            seen[i] = late
        else:
            ref = acc[0][:, :4]
            rows = [np.where((np.sum(a[:, :4] * ref, -1) < 0)[:, None], -a, a) for a in acc]
            seen[i] = np.asarray(dq_normalize(jnp.asarray(np.mean(rows, axis=0))))
        sinces[i] = since
        sent = np.any(b[i] != 0)
        since = 1 if sent else since + 1
        acc = [] if sent else acc
    return seen, sinces


def test_the_controller_sees_the_trackers_frames_late_and_a_sweep_over_latency_and_wait_compiles_once(arm3):
    """Through ``run_episodes`` (noisy frames, so no two are alike): at step ``i`` the controller's frame (the
    trace's ``obs``) is the tracker's frame of step ``i - d`` (``frame``), the first one before that. With
    ``engine.wait = w`` the episode holds ``w`` steps after every command (phase ``HOLD``, no command, the held
    steps counted against the budget), and the controller then decides on the mean of the ``w - d + 1`` frames
    taken after the command, as ``_seen_by_the_rule`` computes them from the trace. Every latency below 4 and every
    wait share the buffer of 4 frames, and so one program. A buffer with no latency and no wait is today's episode,
    bit for bit."""
    before = compiled_chunk.cache_info().misses
    runs = {(d, w): _run(arm3, latency=d, wait=w) for d, w in ((1, 0), (3, 0), (2, 2), (2, 4))}
    assert compiled_chunk.cache_info().misses - before == 1
    for (d, w), res in runs.items():
        seen, frame, tr = res["trace"]["obs"], res["trace"]["frame"], res["trace"]  # (B, T, n, 8)
        if w == 0:
            T = seen.shape[1]
            np.testing.assert_array_equal(seen[:, d:], frame[:, :T - d])
            np.testing.assert_array_equal(seen[:, :d], np.repeat(frame[:, :1], d, axis=1))
            continue
        for e in range(seen.shape[0]):
            phase, b = tr["phase"][e], tr["b"][e]
            live = phase != DONE
            want, since = _seen_by_the_rule(frame[e], b, d, w)
            held = live & (since <= w)
            assert np.all(phase[held] == HOLD) and np.all(b[held] == 0)
            np.testing.assert_array_equal(seen[e][held], want[held])  # a held step shows the late frame as it is
            decided = live & (since > w)
            assert decided.sum() >= 2
            np.testing.assert_allclose(seen[e][decided], want[decided], atol=2e-6)
            assert res["steps"][e] == int(np.sum(live & ((phase == HOLD) | np.any(b != 0, axis=-1))))
    plain, buffered = _run(arm3), _run(arm3, latency_slots=4)
    assert compiled_chunk.cache_info().misses - before == 2  # the buffered run is the sweep's program
    for k in ("success", "steps", "final_dist"):
        assert_same_bits(buffered[k], plain[k], gpu_atol=1e-4, err_msg=k)
    assert "frame" not in plain["trace"]


def test_a_controller_told_the_latency_reaches_through_it_and_none_stops_on_a_stale_frame(arm3):
    """``engine.latency = 2``, exact frames. KMF and Broyden told the latency (``controller.latency = 2``) learn from
    each displacement with the commands that made it and aim from where the commands still in flight will take the
    robot: they reach the targets that KMF not told it does not. For every controller success is confirmed on held
    frames (the shared termination treats a late tracker as a robot that settles), so no stop is made on a frame the
    robot has since left: a success is true on the true poses at the end."""
    told = {"kmf": _run(arm3, KMFConfig(latency=2), noise_pos=0.0, latency=2),
            "broyden": _run(arm3, BroydenConfig(latency=2), noise_pos=0.0, latency=2)}
    blind = _run(arm3, noise_pos=0.0, latency=2)  # the sweep's program (above)
    assert told["kmf"]["success"].sum() >= 3 and told["kmf"]["success"].sum() > blind["success"].sum()
    assert told["broyden"]["success"].sum() >= 3
    for res in (*told.values(), blind):
        assert np.all(res["final_dist"][res["success"]] < EPISODE.sigma)
        assert not np.any(res["reason"] == REASONS.index("tracker"))
    with pytest.raises(ValueError, match=r"^controller\.latency compensation needs controller\.discovery='oracle'"):
        KMFConfig(latency=2, discovery="probe")
    with pytest.raises(ValueError, match=r"^confirm \(1\) must be at least engine\.latency \(2\)"):
        plant, S, tasks = arm3
        run_episodes(plant, tasks, KMFConfig(), jax.random.key(5), S=S, episode=EpisodeSettings(confirm=1),
                     engine=EngineConfig(latency=2))


def test_moved_undoes_dq_rel():
    from kmfjax.control.kmf_proposal import _moved
    from kmfjax.dq import dq_dist, dq_from_pose, dq_rel

    rng = np.random.default_rng(0)
    p, q = (dq_from_pose(jnp.asarray(rng.normal(size=(5, 3))), jnp.asarray(rng.normal(size=(5, 4)))) for _ in range(2))
    assert float(jnp.max(dq_dist(_moved(p, dq_rel(p, q)), q))) < 1e-6


def test_the_tracker_latency_scenario_delays_the_frames_and_changes_nothing_else():
    import kmfjax
    from kmfjax.app.config.plan import plan

    base = ["experiment=continuum", "controller=kmf", "robot=tdcr2"]
    late, nominal = (plan(kmfjax.compose([*base, f"scenario={s}"])) for s in ("tracker_latency", "nominal"))
    assert late.engine.latency == 2 and latency_slots(late.engine) == 4 and late.scenario == "tracker_latency"
    assert late.engine == nominal.engine.__class__(**{**nominal.engine.__dict__, "latency": 2})
    assert late.plant == nominal.plant and late.task == nominal.task and late.episode == nominal.episode


def test_the_real_tdcr_is_its_parts_at_once():
    """``scenario=tdcr_real`` is ``tendon_friction``, ``backlash`` and ``tracker_latency`` together, with the
    noise of ``tracker_noise`` and the dropouts of ``tracker_dropout``: each value is its part's."""
    from omegaconf import OmegaConf

    from kmfjax._config_paths import conf_dir

    def node(name):
        return OmegaConf.to_container(OmegaConf.load(conf_dir() / "scenario" / f"{name}.yaml"))

    real = node("tdcr_real")
    parts = [node(n) for n in ("tendon_friction", "backlash", "tracker_latency", "tracker_noise", "tracker_dropout")]
    assert real["scenario"]["robot"]["tdcr"] == {k: v for p in parts for k, v in
                                                 p["scenario"].get("robot", {}).get("tdcr", {}).items()}
    assert real["engine"] == {k: v for p in parts for k, v in p.get("engine", {}).items()}
