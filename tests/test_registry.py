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
from kmfjax.dq import dq_dist
from kmfjax.control.episode import DONE, EXPLOIT, REASON_BUDGET, REASON_NONE


@dataclasses.dataclass(frozen=True)
class RampConfig:
    sigma: float = 0.03
    budget: int = 150
    confirm: int = 3
    gain: float = 0.02


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RampState:
    S: jax.Array
    phase: jax.Array
    steps: jax.Array
    explore_steps: jax.Array
    discovery_steps: jax.Array
    success: jax.Array
    reason: jax.Array


def make_ramp(config: RampConfig) -> registry.Controller:
    def init(key, n, m, S, tracker_noise, settles):
        i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
        return RampState(S=S, phase=i32(EXPLOIT), steps=i32(0), explore_steps=i32(0), discovery_steps=i32(0),
                         success=jnp.asarray(False), reason=i32(REASON_NONE))

    def step(state, observation, targets, aux):
        assert aux is None  # a model-free controller is given poses only
        dist = dq_dist(observation, targets)
        reached = jnp.all(dist < config.sigma)
        out = state.steps >= config.budget
        stop = reached | out
        b = jnp.where(stop | (state.phase == DONE), 0.0, config.gain) * jnp.ones(state.S.shape[1], state.S.dtype)
        new = dataclasses.replace(
            state, phase=jnp.where(stop, DONE, EXPLOIT).astype(jnp.int32), success=reached,
            steps=state.steps + (~stop).astype(jnp.int32),
            reason=jnp.where(stop & ~reached, REASON_BUDGET, REASON_NONE).astype(jnp.int32))
        new = jax.tree_util.tree_map(lambda a, c: jnp.where(state.phase == DONE, a, c), state, new)
        return new, b, {"phase": new.phase, "dist": dist}

    return registry.Controller(init=init, step=step, needs_S=False,
                               report=lambda state: {"ramp_steps": state.steps})


registry.register("ramp", RampConfig, make_ramp)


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
    res = run_episodes(plant, task, RampConfig(gain=0.02, budget=40), jax.random.key(0))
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
    res = run_episodes(plant, task, RampConfig(gain=-0.02, budget=6), jax.random.key(0))
    assert not res["success"].any()
    np.testing.assert_array_equal(res["steps"], [6, 6])
    assert set(res["reason"]) == {REASON_BUDGET}


def test_registry_lists_and_refuses():
    assert {"kmf", "broyden", "dls", "ramp"} <= set(registry.names())
    assert registry.get("ramp").settings() == ("gain",)
    assert registry.spec_of(RampConfig()).name == "ramp"
    with pytest.raises(KeyError, match="unknown controller 'nope'"):
        registry.get("nope")

    @dataclasses.dataclass
    class Loose:
        sigma: float = 0.03
        budget: int = 150
        confirm: int = 3

    with pytest.raises(TypeError, match="frozen dataclass"):
        registry.register("loose", Loose, make_ramp)

    @dataclasses.dataclass(frozen=True)
    class NoBudget:
        sigma: float = 0.03

    with pytest.raises(TypeError, match=r"shared fields \['budget', 'confirm'\]"):
        registry.register("nobudget", NoBudget, make_ramp)

    @dataclasses.dataclass(frozen=True)
    class Other(RampConfig):
        pass

    with pytest.raises(ValueError, match="'kmf' is already registered"):
        registry.register("kmf", Other, make_ramp)
    with pytest.raises(ValueError, match="already registered as controller 'ramp'"):
        registry.register("ramp2", RampConfig, make_ramp)
    with pytest.raises(TypeError, match="no controller is registered for config Other"):
        registry.build(Other())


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
    from kmfjax.app.schema import ConfigError

    cfg = compose(["controller=ramp", f"hydra.searchpath=[file://{own_conf}]", "robot=planar2", override])
    with pytest.raises(ConfigError) as e:
        experiment.plan(cfg)
    assert str(e.value).startswith(key), str(e.value)
