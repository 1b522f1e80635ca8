"""The controller interface and registry: a user's own controller through the engine, the plan and the CLI.

``Ramp`` is a controller defined here, outside the package: it commands ``gain`` rad on every joint
until every control point is within ``sigma`` of its target. The engine must run it with no change,
and ``kmfjax`` must run it from a controller YAML in a config folder of one's own.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.control import registry
from kmfjax.control.bookkeeping import Status, init_status
from kmfjax.dq import dq_dist
from kmfjax.control.episode import DONE, EXPLOIT, REASON_BUDGET, REASON_NONE, EpisodeSettings


@dataclasses.dataclass(frozen=True)
class RampConfig:
    gain: float = 0.02


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RampState:
    status: Status
    S: jax.Array


def make_ramp(config: RampConfig, episode) -> registry.Controller:
    """The controller's algorithm alone: no word of finished episodes nor of its budget (the episode's
    bookkeeping stops it, ``kmfjax.control.bookkeeping.episode_step``); ``episode.sigma`` is the episode's."""

    def init(key, n, m, S, tracker_noise, settles):
        return RampState(status=init_status(EXPLOIT), S=S)

    def step(state, observation, targets, aux):
        assert aux is None  # a model-free controller is given poses only
        dist = dq_dist(observation, targets)
        reached = jnp.all(dist < episode.sigma)
        b = jnp.where(reached, 0.0, config.gain) * jnp.ones(state.S.shape[1], state.S.dtype)
        status = dataclasses.replace(state.status, phase=jnp.where(reached, DONE, EXPLOIT).astype(jnp.int32),
                                     success=reached, steps=state.status.steps + (~reached).astype(jnp.int32),
                                     reason=jnp.asarray(REASON_NONE, jnp.int32))
        return dataclasses.replace(state, status=status), b, {"phase": status.phase, "dist": dist}

    return registry.Controller(init=init, step=step,
                               report=lambda state: {"ramp_steps": state.status.steps})


registry.register("ramp", RampConfig, make_ramp, needs_S=False)


@pytest.fixture(scope="module")
def planar():
    from kmfjax.sim import robots
    from kmfjax.sim.plant import make_plant

    robot = robots.make("planar2")
    return robot, make_plant(robot)


def test_engine_runs_a_controller_of_ones_own(planar):
    from kmfjax.engine.rollout import run_episodes
    from kmfjax.sim.targets import joint_task, stack_tasks

    robot, plant = planar
    task = stack_tasks(joint_task(plant, [0.2, 0.2]), 2)
    res = run_episodes(plant, task, RampConfig(gain=0.02), jax.random.key(0), episode=EpisodeSettings(budget=40))
    assert res["success"].all(), res
    # 0.2 rad in steps of 0.02: the point is within sigma a few steps before the end of the ramp.
    assert np.all((res["steps"] >= 5) & (res["steps"] <= 10)), res["steps"]
    np.testing.assert_allclose(res["final_q"], 0.02 * res["steps"][:, None] * np.ones((1, 2)), atol=1e-6)
    np.testing.assert_array_equal(res["ramp_steps"], res["steps"])  # the controller's own report
    assert set(res["reason"]) == {REASON_NONE}


def test_engine_stops_a_controller_at_its_budget(planar):
    from kmfjax.engine.rollout import run_episodes
    from kmfjax.sim.targets import joint_task, stack_tasks

    robot, plant = planar
    task = stack_tasks(joint_task(plant, [0.2, 0.2]), 2)
    res = run_episodes(plant, task, RampConfig(gain=-0.02), jax.random.key(0), episode=EpisodeSettings(budget=6))
    assert not res["success"].any()
    np.testing.assert_array_equal(res["steps"], [6, 6])
    assert set(res["reason"]) == {REASON_BUDGET}


@dataclasses.dataclass(frozen=True)
class StubbornConfig:
    after: int = 3


def make_stubborn(config: StubbornConfig, episode) -> registry.Controller:
    """Says DONE after ``after`` commands, yet would go on commanding and counting for ever."""

    def init(key, n, m, S, tracker_noise, settles):
        return RampState(status=init_status(EXPLOIT), S=S)

    def step(state, observation, targets, aux):
        steps = state.status.steps + 1
        status = dataclasses.replace(state.status, steps=steps,
                                     phase=jnp.where(steps >= config.after, DONE, EXPLOIT).astype(jnp.int32))
        return dataclasses.replace(state, status=status), jnp.full(state.S.shape[1], 0.01, state.S.dtype), {
            "phase": status.phase, "dist": dq_dist(observation, targets), "gain": jnp.float32(1.0)}

    return registry.Controller(init=init, step=step)


registry.register("stubborn", StubbornConfig, make_stubborn, needs_S=False)


def test_a_controller_that_forgets_it_stopped_is_stopped_by_the_engine(planar):
    """The episode contract: once a controller says DONE, its state is frozen, its commands are zero and its
    trace rows are idle (phase done, its own diagnostics zero), whatever its ``step`` would do."""
    from kmfjax.engine.rollout import EngineConfig, run_episodes
    from kmfjax.sim.targets import joint_task, stack_tasks

    robot, plant = planar
    task = stack_tasks(joint_task(plant, [0.5, 0.5]), 2)
    res = run_episodes(plant, task, StubbornConfig(after=3), jax.random.key(0), engine=EngineConfig(trace=True),
                       episode=EpisodeSettings(budget=20))
    np.testing.assert_array_equal(res["steps"], [3, 3])
    # two commands of 0.01 rad; the step that says DONE and every later one send nothing
    np.testing.assert_allclose(res["final_q"], 0.02, atol=1e-6)
    tr = res["trace"]
    assert tr["b"].shape[1] == 21  # the budget and a final judgement
    assert np.all(tr["b"][:, :2] == 0.01) and np.all(tr["b"][:, 2:] == 0)
    assert np.all(tr["phase"][:, 2:] == DONE) and np.all(tr["gain"][:, 3:] == 0) and np.all(tr["gain"][:, :3] == 1)


def test_registry_lists_and_refuses():
    assert {"kmf", "broyden", "dls", "ramp"} <= set(registry.names())
    assert registry.get("ramp").settings() == ("gain",)
    assert registry.spec_of(RampConfig()).name == "ramp"
    with pytest.raises(KeyError, match="unknown controller 'nope'"):
        registry.get("nope")

    @dataclasses.dataclass
    class Loose:
        gain: float = 0.5

    with pytest.raises(TypeError, match="frozen dataclass"):
        registry.register("loose", Loose, make_ramp)

    @dataclasses.dataclass(frozen=True)
    class OwnBudget:  # the episode's settings are never a controller's
        budget: int = 150
        sigma: float = 0.03

    with pytest.raises(TypeError, match=r"has the episode's settings \['sigma', 'budget'\]: they are the episode's"):
        registry.register("ownbudget", OwnBudget, make_ramp)

    @dataclasses.dataclass(frozen=True)
    class Other(RampConfig):
        pass

    with pytest.raises(ValueError, match="'kmf' is already registered"):
        registry.register("kmf", Other, make_ramp)
    with pytest.raises(ValueError, match="already registered as controller 'ramp'"):
        registry.register("ramp2", RampConfig, make_ramp)
    with pytest.raises(TypeError, match="no controller is registered for config Other"):
        registry.build(Other())


def test_static_properties_are_the_specs_read_without_building():
    """``needs_model``, ``needs_S`` and ``extra_steps`` come from the registered spec and the config alone."""
    from kmfjax.control.baselines import BroydenConfig, DLSConfig
    from kmfjax.control.kmf_config import KMFConfig

    probe, oracle = KMFConfig(discovery="probe"), KMFConfig(discovery="oracle")
    assert (registry.needs_S(probe), registry.needs_S(oracle)) == (False, True)
    assert (registry.extra_steps(probe, 5), registry.extra_steps(oracle, 5)) == (10, 0)
    assert (registry.extra_steps(BroydenConfig(), 5), registry.extra_steps(DLSConfig(), 5)) == (5, 0)
    assert [registry.needs_model(c) for c in (probe, BroydenConfig(), DLSConfig(), RampConfig())] == [False, False, True, False]
    assert (registry.needs_S(RampConfig()), registry.extra_steps(RampConfig(), 5)) == (False, 0)

    @dataclasses.dataclass(frozen=True)
    class Unbuildable:
        reach: int = 7

    def make(config, episode):
        raise AssertionError("the static properties must not build the controller")

    from kmfjax.engine.config import n_iterations

    registry.register("unbuildable", Unbuildable, make, needs_model=True, extra_steps=lambda c, m: m + c.reach)
    try:
        assert registry.needs_model(Unbuildable()) and registry.needs_S(Unbuildable())
        assert n_iterations(Unbuildable(), EpisodeSettings(budget=5), 3) == 5 + (3 + 7) + 1
    finally:  # the other tests list the registered controllers
        registry._REGISTRY.pop("unbuildable")


RAMP_YAML = """\
# a controller of one's own: the module registers it
name: ramp
module: test_registry
gain: 0.02
"""


@pytest.fixture
def own_conf(tmp_path):
    (tmp_path / "controller").mkdir()
    (tmp_path / "controller" / "ramp.yaml").write_text(RAMP_YAML)
    return tmp_path


def test_cli_runs_a_controller_from_ones_own_config_folder(own_conf, tmp_path):
    import pandas as pd

    from kmfjax.app import experiment
    from kmfjax.app.cli import compose

    cfg = compose(["controller=ramp", f"hydra.searchpath=[file://{own_conf}]", "robot=planar2", "episodes=2", "budget=12", "progress=false", "engine.compilation_cache=null"])
    assert cfg.controller.name == "ramp" and cfg.controller.gain == 0.02
    summary = experiment.run(cfg, tmp_path / "out")
    ep = pd.read_parquet(tmp_path / "out" / "episodes.parquet")
    assert summary["controller"] == "ramp" and set(ep["controller"]) == {"ramp"}
    assert len(ep) == 2 and (ep["steps"] <= 12).all()


@pytest.mark.parametrize("override,key", [("+controller.gainn=1", "controller.gainn"),
                                          ("controller.module=no_such_module_xyz", "controller.module"),
                                          ("controller.name=rampp", "controller.name")])
def test_own_controller_bad_keys_name_the_key(own_conf, tmp_path, override, key):
    from kmfjax.app import experiment
    from kmfjax.app.cli import compose
    from kmfjax.app.config.schema import ConfigError

    cfg = compose(["controller=ramp", f"hydra.searchpath=[file://{own_conf}]", "robot=planar2", override])
    with pytest.raises(ConfigError) as e:
        experiment.plan(cfg)
    assert str(e.value).startswith(key), str(e.value)
