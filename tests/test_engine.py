"""The controller and the batched engine on continuum9 (kinematic plant), small sizes."""

from __future__ import annotations

import ast
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.sim import robots
from kmfjax.control.episode import DONE, REASONS, EpisodeSettings
from kmfjax.control.kmf import EXPLORE_MARGIN, KMFConfig, exploration_steps
from kmfjax.engine import program_store
from kmfjax.engine.rollout import EngineConfig, compiled_chunk, oracle_assignment, program_config, run_episodes
from kmfjax.sim.plant import PlantConfig, make_plant
from kmfjax.app.store.results import episodes_frame, steps_frame
from kmfjax.sim.targets import named_task, random_tasks, stack_tasks

ARRANGEMENTS = {1: ["link9_end"], 2: ["link5_end", "link9_end"], 3: ["link3_end", "link6_end", "link9_end"]}
CFG = KMFConfig()
EPISODE = EpisodeSettings()


@pytest.fixture(scope="module")
def three():
    robot = robots.make("continuum9", sites=ARRANGEMENTS[3])
    plant = make_plant(robot)
    return robot, plant, oracle_assignment(robot, plant)


def test_controller_never_sees_the_plant():
    """Structural: the KMF modules do not import the plant (no module of kmfjax.control imports kmfjax.sim at
    all: tests/test_layers.py), and step takes only poses."""
    for name in ("kmf.py", "kmf_proposal.py", "kmf_config.py"):
        src = Path(__file__).resolve().parents[1] / "kmfjax" / "control" / name
        tree = ast.parse(src.read_text())
        imported = {a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) for a in node.names}
        modules = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert "plant" not in modules and not any("plant" in (m or "") or "sim" in (m or "") for m in modules), name
        assert not {"joint_positions", "Plant", "PlantState"} & imported, name
    import inspect

    from kmfjax.control import kmf as controller

    # the episode's settings (sigma, budget, confirm) and the poses, never the plant
    assert list(inspect.signature(controller.step).parameters) == ["config", "state", "observation", "targets", "episode"]


@pytest.mark.slow  # the MJX form of test_controller's reach tests (the table2 run of test_experiment covers the engine)
def test_table2_two_dof_succeeds_fast():
    robot = robots.make("continuum9", sites=ARRANGEMENTS[1])
    plant = make_plant(robot, PlantConfig(n_enabled=2))
    tasks = stack_tasks(named_task(plant, "table2"), 16)
    res = run_episodes(plant, tasks, CFG, jax.random.key(0), S=oracle_assignment(robot, plant), engine=EngineConfig(chunk_size=16))
    ok = res["success"] & (res["steps"] <= 60)
    assert ok.mean() >= 0.9, res["steps"]
    assert np.all(res["final_dist"][res["success"]] < EPISODE.sigma)
    # Two enabled joints: n_explore=None explores 2 + EXPLORE_MARGIN steps, not the nine joints' 12.
    assert CFG.n_explore is None and np.all(res["explore_steps"] == 2 + EXPLORE_MARGIN), res["explore_steps"]


def test_exploration_steps_follow_the_actuators_that_move_a_point():
    S = jnp.zeros((3, 9)).at[:, 7:].set(1.0).at[0, 6].set(1.0)  # joints 7, 8, 9 move a point
    assert int(exploration_steps(KMFConfig(), S)) == 3 + EXPLORE_MARGIN
    assert int(exploration_steps(KMFConfig(), jnp.zeros((3, 9)), unknown=True)) == 9 + EXPLORE_MARGIN
    assert int(exploration_steps(KMFConfig(n_explore=6), S)) == 6
    with pytest.raises(ValueError, match="controller.n_explore"):
        KMFConfig(n_explore=-1)


def test_three_point_random_targets_and_engine_properties(three):
    robot, plant, S = three
    tasks = random_tasks(plant, jax.random.key(11), 32, -0.6, 0.6)
    key = jax.random.key(5)
    engine = EngineConfig(chunk_size=8, trace=True)
    fn = compiled_chunk(*program_config(CFG, EPISODE, engine), True)
    before = fn._cache_size()
    with program_store.using(None):  # the engine's own jitted program (the suite's store would serve it)
        res = run_episodes(plant, tasks, CFG, key, S=S, engine=engine)
    assert fn._cache_size() - before <= 1  # four chunks, one compilation
    assert res["success"].mean() >= 0.8, res["success"].mean()
    assert np.all(res["steps"] <= EPISODE.budget)
    assert np.all(res["final_dist"][res["success"]] < EPISODE.sigma)
    # A finished episode never changes afterwards.
    tr = res["trace"]
    for e in range(32):
        done = np.flatnonzero(tr["phase"][e] == DONE)
        if len(done):
            first = done[0]
            assert np.all(tr["phase"][e, first:] == DONE)
            np.testing.assert_array_equal(tr["q"][e, first:], np.broadcast_to(tr["q"][e, first], tr["q"][e, first:].shape))
            assert np.all(tr["b"][e, first:] == 0)
    # Same key, same result, whatever the batch: episodes 8..15 run alone in one chunk.
    sub = jax.tree_util.tree_map(lambda x: x[8:16], tasks)
    with program_store.using(None):  # the program above, from this process's cache (the store would compile its own)
        again = run_episodes(plant, sub, CFG, key, S=S, engine=EngineConfig(chunk_size=8, trace=True), first_index=8)
    assert fn._cache_size() - before <= 1
    for name in ("success", "steps", "explore_steps", "reason"):
        np.testing.assert_array_equal(again[name], res[name][8:16])
    np.testing.assert_allclose(again["final_dist"], res["final_dist"][8:16], atol=1e-6)
    # Tables.
    df = episodes_frame(res, {"experiment": "test", "robot": "continuum9"})
    assert len(df) == 32 and df["success"].mean() == res["success"].mean()
    assert set(df["failure_reason"].unique()) <= {"none", "budget", "numerical"}
    steps = steps_frame(res, point_names=ARRANGEMENTS[3])
    assert len(steps) == 32 * res["trace"]["dist"].shape[1] * 3


@pytest.mark.slow  # the MJX form of test_controller.test_probe_discovery_finds_the_assignment
def test_probe_discovery_finds_the_true_assignment():
    """Discovery is per point, so one run with every site of the paper's arrangements covers them all."""
    sites = sorted({s for a in ARRANGEMENTS.values() for s in a}, key=lambda s: int(s[4:-4]))
    robot = robots.make("continuum9", sites=sites)
    plant = make_plant(robot)
    cfg = KMFConfig(discovery="probe")
    tasks = stack_tasks(named_task(plant, "table4_task1"), 2)
    res = run_episodes(plant, tasks, cfg, jax.random.key(0), engine=EngineConfig(chunk_size=2),
                       episode=EpisodeSettings(budget=1))
    S_true = oracle_assignment(robot, plant)
    for S in res["S"]:
        np.testing.assert_array_equal(S, S_true)
    for arrangement in ARRANGEMENTS.values():
        rows = [sites.index(s) for s in arrangement]
        last = int(arrangement[-1][4:-4])
        np.testing.assert_array_equal(S_true[rows[-1]], np.ones(9))  # the end effector is moved by all
        for r, s in zip(rows, arrangement):
            np.testing.assert_array_equal(S_true[r], (np.arange(1, 10) <= int(s[4:-4])).astype(float))
        assert last == 9
    assert np.all(res["discovery_steps"] == 2 * robot.n_joints)
    assert np.all(res["steps"] <= 1)


@pytest.mark.parametrize(
    "kwargs, key",
    [({"k": 0}, "controller.k"), ({"sigma": 0.0}, "^sigma: "), ({"budget": 0}, "^budget: "),
     ({"k": 80, "capacity": 64}, "must not exceed controller.capacity"), ({"tau": -0.1}, "controller.tau"),
     ({"combine": "median"}, "controller.combine"), ({"discovery": "guess"}, "controller.discovery"),
     ({"interpolation": "linear"}, "controller.interpolation")],
)
def test_bad_controller_config(kwargs, key):
    episode = set(kwargs) <= {"sigma", "budget", "confirm"}  # the episode's settings, not the controller's
    with pytest.raises(ValueError, match=key):
        (EpisodeSettings if episode else KMFConfig)(**kwargs)


def test_engine_input_errors(three):
    robot, plant, S = three
    tasks = random_tasks(plant, jax.random.key(0), 32, -0.6, 0.6)
    with pytest.raises(ValueError, match="needs S"):
        run_episodes(plant, tasks, CFG, jax.random.key(0))
    with pytest.raises(ValueError, match="chunk_size must be >= 1"):
        EngineConfig(chunk_size=0)
    bad = jax.tree_util.tree_map(lambda x: x[:, :2] if x.ndim == 3 else x, tasks)
    with pytest.raises(ValueError, match="tasks must have targets"):
        run_episodes(plant, bad, CFG, jax.random.key(0), S=S)


def test_per_episode_robot_variants_and_a_numerical_fault():
    """A batch of robot variants (different link lengths) equals running each variant alone; a
    variant whose simulation turns NaN fails as ``numerical`` and leaves the others untouched."""
    from kmfjax.engine.rollout import stack_plants
    from kmfjax.sim.targets import joint_task

    cfg, episode = KMFConfig(), EpisodeSettings(budget=40)
    variants, tasks = [], []
    for scale in (1.0, 1.5, 1.0):
        spec = robots.builtin_spec("planar2")
        spec["dh"] = [{**row, "a": row["a"] * scale} for row in spec["dh"]]
        robot = robots.make(spec)
        plant = make_plant(robot)
        variants.append(plant)
        tasks.append(joint_task(plant, [0.4, -0.3]))
    S = oracle_assignment(robot, variants[0])
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *tasks)
    stacked = stack_plants(variants)
    both = run_episodes(stacked, batch, cfg, jax.random.key(1), S=S, plant_batched=True, episode=episode)
    # The targets differ because the links differ, and each episode is judged on its own robot.
    assert not np.allclose(np.asarray(tasks[0].targets), np.asarray(tasks[1].targets))
    assert both["success"].all()
    # The fault: episode 2's plant multiplies its first joint's commands by NaN, so every pose
    # after its first command is NaN.
    import dataclasses

    faulty = dataclasses.replace(stacked, enabled=stacked.enabled.at[2, 0].set(jnp.nan))
    hit = run_episodes(faulty, batch, cfg, jax.random.key(1), S=S, plant_batched=True, episode=episode)
    assert not hit["success"][2] and REASONS[int(hit["reason"][2])] == "numerical"
    assert hit["steps"][2] <= 2  # frozen at the first non-finite observation
    for name in ("success", "steps", "explore_steps", "reason", "final_dist", "final_q"):
        np.testing.assert_array_equal(hit[name][:2], both[name][:2], err_msg=name)
    row = episodes_frame(hit).iloc[2]
    assert row["failure_reason"] == "numerical" and not row["success"]
    alone = run_episodes(variants[1], jax.tree_util.tree_map(lambda x: x[1:2], batch), cfg, jax.random.key(1), S=S,
                         first_index=1, episode=episode)
    for name in ("success", "steps", "explore_steps"):
        np.testing.assert_array_equal(alone[name], both[name][1:2])
    # Batched and unbatched plants compile to different float32 programs: the closed loop
    # amplifies rounding differences a little, so final distances agree only to ~1e-3.
    np.testing.assert_allclose(alone["final_dist"], both["final_dist"][1:2], atol=1e-3)
    with pytest.raises(ValueError, match="one variant per task"):
        run_episodes(stack_plants(variants), jax.tree_util.tree_map(lambda x: x[:1], batch), cfg, jax.random.key(1), S=S,
                     plant_batched=True, episode=episode)


def test_float64_engine_runs_in_float64_and_arrives():
    import dataclasses

    cfg, episode = CFG, EpisodeSettings(budget=60)
    with pytest.raises(ValueError, match="engine.dtype='float64' needs JAX's x64 mode"):
        robot = robots.make("continuum9", sites=ARRANGEMENTS[3])
        plant = make_plant(robot)
        run_episodes(plant, stack_tasks(named_task(plant, "table4_task1"), 2), cfg, jax.random.key(0),
                     S=oracle_assignment(robot, plant), engine=EngineConfig(chunk_size=2, dtype="float64"), episode=episode)
    # (float32 at these settings is every other engine test; only float64 is compiled here.)
    with jax.enable_x64(True):
        plant = make_plant(robot)
        tasks = random_tasks(plant, jax.random.key(3), 4, -0.3, 0.3)
        out = run_episodes(plant, tasks, cfg, jax.random.key(1), S=oracle_assignment(robot, plant),
                           engine=EngineConfig(chunk_size=4, dtype="float64"), episode=episode)
    assert out["final_dist"].dtype == np.float64 and out["final_q"].dtype == np.float64
    # Near targets (+-0.3 rad): the controller arrives.
    assert out["success"].sum() >= 3, out["steps"]
    assert np.all(out["final_dist"][out["success"]] < episode.sigma)


@pytest.mark.parametrize("setting, traced", [("highest", "highest"), ("default", None)])
def test_episode_programs_are_traced_at_the_engines_matmul_precision(three, monkeypatch, setting, traced):
    """``engine.matmul_precision``: the episode program is traced (so stored and compiled) with float32
    products in float32 (``highest``, default), or at JAX's own choice (``default``: TF32 on recent GPUs)."""
    from kmfjax.engine import program_store

    robot, plant, S = three
    seen = []

    class Traced(Exception):
        pass

    def spy(name, static, fn, args):
        seen.append(jax.config.jax_default_matmul_precision)
        raise Traced  # nothing needs compiling to know the setting

    monkeypatch.setattr(program_store, "call", spy)
    tasks = stack_tasks(named_task(plant, "table4_task1"), 2)
    with pytest.raises(Traced):
        run_episodes(plant, tasks, CFG, jax.random.key(0), S=S,
                     engine=EngineConfig(chunk_size=2, matmul_precision=setting))
    assert seen == [traced]
    assert jax.config.jax_default_matmul_precision is None  # only inside the call
    with pytest.raises(ValueError, match=r"engine.matmul_precision must be one of \['highest', 'default'\]"):
        EngineConfig(matmul_precision="tf32")
