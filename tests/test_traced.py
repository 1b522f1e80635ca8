"""Float settings as data (kmfjax.engine.traced): one compiled episode program per structure, whatever the numbers."""

from __future__ import annotations

import dataclasses
import pickle

import jax
import numpy as np
import pytest

from kmfjax.sim import robots
from kmfjax.control.baselines import BroydenConfig
from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.engine.rollout import (SETTLE_STEPS, EngineConfig, compiled_chunk, episode_fn, n_iterations, oracle_assignment,
                                   program_config, run_episodes)
from kmfjax.sim.plant import PlantConfig, make_plant
from kmfjax.control.regression import RegressionConfig
from kmfjax.sim.targets import random_tasks
from kmfjax.engine import program_store
from kmfjax.engine.traced import TRACED, numbers, structure, with_numbers
from conftest import assert_same_bits

CFG = KMFConfig()
EPISODE = EpisodeSettings(budget=25)


def test_structure_keeps_the_shape_and_drops_the_numbers():
    a, b = KMFConfig(step_size=0.07, tau=0.05), KMFConfig(step_size=0.09, regression=RegressionConfig(ridge=0.5))
    assert structure(a) == structure(b) and hash(structure(a)) == hash(structure(b))
    assert structure(KMFConfig(k=12)) != structure(a)  # an int changes the program
    assert structure(KMFConfig(combine="mean", weights="free")) != structure(a)
    nums = numbers(b)
    assert nums["step_size"] == 0.09 and nums["regression.ridge"] == 0.5 and "k" not in nums
    assert structure(a).step_size is TRACED and structure(a).regression.learning_rate is TRACED
    assert structure(a).k == a.k and structure(a).regression.iterations == a.regression.iterations
    back = with_numbers(structure(b), nums)
    assert back == b
    assert set(numbers(BroydenConfig())) == {"step_size", "damping", "max_joint_step", "probe"}
    # The episode's settings: sigma is a number, the budget and confirm are not.
    assert numbers(EpisodeSettings(sigma=0.02)) == {"sigma": 0.02}
    assert structure(EpisodeSettings(sigma=0.02)) == structure(EpisodeSettings(sigma=0.04))
    assert pickle.loads(pickle.dumps(structure(a))) == structure(a)  # launchers pickle configs


def test_a_static_field_can_be_declared():
    @dataclasses.dataclass(frozen=True)
    class Own:
        __static_fields__ = ("width",)
        gain: float = 0.03
        budget: int = 10
        width: float = 2.0

    assert set(numbers(Own())) == {"gain"} and structure(Own()).width == 2.0


@pytest.fixture(scope="module")
def planar():
    robot = robots.make("planar2")
    plant = make_plant(robot)
    tasks = random_tasks(plant, jax.random.key(3), 4, -0.6, 0.6)
    return plant, tasks, oracle_assignment(robot, plant)


def test_a_sweep_of_sigma_and_one_of_tau_compile_once(planar):
    plant, tasks, S = planar
    engine = EngineConfig(chunk_size=4)
    fn = compiled_chunk(*program_config(CFG, EPISODE, engine), False, False, False)
    misses, before = compiled_chunk.cache_info().misses, fn._cache_size()
    out = {}
    with program_store.using(None):  # the engine's own jitted program (the suite's store would serve it)
        for sigma in (0.01, 0.02, 0.03, 0.04):
            out[("sigma", sigma)] = run_episodes(plant, tasks, CFG, jax.random.key(0), S=S, engine=engine,
                                                 episode=dataclasses.replace(EPISODE, sigma=sigma))
        for tau in (0.01, 0.02, 0.03, 0.05):
            out[("tau", tau)] = run_episodes(plant, tasks, dataclasses.replace(CFG, tau=tau), jax.random.key(0),
                                             S=S, engine=engine, episode=EPISODE)
    assert compiled_chunk.cache_info().misses == misses  # the one structure's program, from the cache
    assert fn._cache_size() - before <= 1  # traced once (0 where an earlier test of this worker did)
    # The numbers do act: a looser sigma stops sooner, another tau explores differently.
    steps = {k: v["steps"] for k, v in out.items()}
    assert steps[("sigma", 0.04)].sum() <= steps[("sigma", 0.01)].sum()
    assert not np.array_equal(out[("tau", 0.01)]["final_q"], out[("tau", 0.05)]["final_q"])


@pytest.mark.parametrize("cfg", [dataclasses.replace(CFG, tau=0.04), BroydenConfig(probe=0.04)], ids=["kmf", "broyden"])
def test_traced_numbers_give_the_episodes_of_a_program_compiled_for_the_value(planar, cfg):
    """The same episodes as the program with the numbers as compile-time constants, bit for bit (measured on
    the smoke sets of every controller too: docs/architecture.md)."""
    plant, tasks, S = planar
    episode = EpisodeSettings(budget=25, sigma=0.025)
    traced = run_episodes(plant, tasks, cfg, jax.random.key(1), S=S, engine=EngineConfig(chunk_size=4), episode=episode)
    const = jax.jit(jax.vmap(episode_fn(cfg, episode, False), in_axes=(None, 0, 0, None, None, None)))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(1), i))(np.arange(4))
    extra = {"noise": np.zeros(2, np.float32), "dropout": np.zeros(2, np.float32)}
    ref = jax.device_get(const(plant, tasks, keys, np.asarray(S, np.float32), None, extra))
    for k in ("success", "steps", "explore_steps", "reason"):
        np.testing.assert_array_equal(traced[k], ref[k], err_msg=k)
    # 1e-4 on a GPU: 0.4% of sigma (an H100 gave 1.5e-5 after 25 steps of the closed loop).
    assert_same_bits(traced["final_dist"], ref["final_dist"], gpu_atol=1e-4)
    assert_same_bits(traced["final_q"], ref["final_q"], gpu_atol=1e-3)


def _programs_asked(planar, monkeypatch, episodes, traced: bool) -> list:
    """The static episode settings of the programs that ``run_episodes`` asks for, one per ``EpisodeSettings`` in
    ``episodes`` (recorded, nothing compiled)."""
    from kmfjax.engine import rollout as eng

    plant, tasks, S = planar
    asked = []

    class Asked(Exception):
        pass

    def record(static, static_episode, *args):
        asked.append(static_episode)
        raise Asked

    monkeypatch.setattr(eng, "compiled_chunk", record)
    for episode in episodes:
        with pytest.raises(Asked):
            run_episodes(plant, tasks, CFG, jax.random.key(0), S=S,
                         engine=EngineConfig(chunk_size=4, traced_numbers=traced), episode=episode)
    return asked


def test_numbers_compiled_in_as_constants_compile_once_per_value(planar, monkeypatch):
    """``engine.traced_numbers=false``: the earlier behaviour, one program per value (kept to measure against).
    Two sigmas ask for two programs as constants, for one as data."""
    cfgs = [dataclasses.replace(EPISODE, sigma=sigma) for sigma in (0.011, 0.012)]
    const = _programs_asked(planar, monkeypatch, cfgs, traced=False)
    data = _programs_asked(planar, monkeypatch, cfgs, traced=True)
    assert const[0] != const[1] and const[0].sigma == 0.011  # a program per value, sigma compiled in
    assert data[0] == data[1] and data[0].sigma is TRACED


def test_budgets_of_one_bucket_ask_for_one_program(planar, monkeypatch):
    """The budget is data too: 21, 25 and 30 (bucket 30) ask for one program, compiled for 30; 31 for another
    (bucket 40); with ``traced_numbers=False`` each budget is its own program, as before."""
    cfgs = [dataclasses.replace(EPISODE, budget=budget) for budget in (21, 25, 30, 31)]
    data = _programs_asked(planar, monkeypatch, cfgs, traced=True)
    const = _programs_asked(planar, monkeypatch, cfgs, traced=False)
    assert data[0] == data[1] == data[2] and data[0].budget == 30 and data[3].budget == 40
    assert [c.budget for c in const] == [21, 25, 30, 31]


def test_a_budget_below_its_bucket_gives_the_episodes_of_its_own_scan():
    """Budget 12 runs in the scan of its bucket (20) and gives, bit for bit, the episodes of a program
    compiled for 12: on a dynamic plant (its servos settle after the scan, so the iterations past the budget's
    own scan must not move it), traces cut to the budget's own length; and a batch of 3 runs as its bucket."""
    robot = robots.make("planar2")
    plant = make_plant(robot, PlantConfig(mode="dynamic"))
    tasks = random_tasks(plant, jax.random.key(5), 3, -0.6, 0.6)
    S = oracle_assignment(robot, plant)
    episode = dataclasses.replace(EPISODE, budget=12)
    runs = [run_episodes(plant, tasks, CFG, jax.random.key(2), S=S, episode=episode,
                         engine=EngineConfig(chunk_size=4, trace=True, traced_numbers=traced)) for traced in (True, False)]
    flat = [dict(zip(*zip(*jax.tree_util.tree_flatten_with_path(r)[0]))) for r in runs]
    assert flat[0].keys() == flat[1].keys()
    for k in flat[1]:
        if "wall_s" not in jax.tree_util.keystr(k):
            np.testing.assert_array_equal(flat[0][k], flat[1][k], err_msg=jax.tree_util.keystr(k))
    assert runs[0]["trace"]["b"].shape[:2] == (3, n_iterations(CFG, episode, plant.n_joints) + SETTLE_STEPS)
    assert (runs[0]["steps"] <= 12).all()
