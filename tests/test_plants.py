"""The plant protocol: every built-in mode behind one interface, and a plant of one's own as one module and one
YAML (``kmfjax.sim.plants``)."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

import kmfjax
from kmfjax.sim.plant import PlantConfig, actuate, joint_positions, make_plant, reset
from kmfjax.sim.plants import PlantMode, plant_mode, plant_modes, register_plant
from kmfjax.sim import robots

#: A plant of one's own: the joints go half the way to the command at each step (a slow servo), and the mode
#: reports each episode's last lag. One module, which registers it.
HALFWAY_MODULE = textwrap.dedent('''
    import jax.numpy as jnp

    from kmfjax.sim.plants import register_plant
    from kmfjax.sim.plants.joints import JointMode
    from kmfjax.sim.plants.protocol import PlantState, kinematics


    class Halfway(JointMode):
        name = "halfway"
        settles = True  # the joints take time to reach a command
        result_columns = ("final_lag",)

        def actuate(self, plant, state, b, opening):
            command = jnp.clip(state.command + b, plant.joint_range[:, 0], plant.joint_range[:, 1])
            q = self.joint_positions(plant, state)
            return PlantState(data=kinematics(plant, state.data, q + 0.5 * (command - q)), command=command,
                              unsettled=state.unsettled)

        def results(self, plant, state):
            return {"final_lag": jnp.max(jnp.abs(state.command - self.joint_positions(plant, state)))}


    HALFWAY = register_plant(Halfway())
''')

#: ... and one YAML.
HALFWAY_YAML = "# joints that go half the way to the command at each step\nmode: halfway\nmodule: halfway_plant\n"


@pytest.fixture(scope="module")
def own_plant(tmp_path_factory):
    root = tmp_path_factory.mktemp("own_plant")
    (root / "halfway_plant.py").write_text(HALFWAY_MODULE)
    (root / "conf" / "plant").mkdir(parents=True)
    (root / "conf" / "plant" / "halfway.yaml").write_text(HALFWAY_YAML)
    sys.path.insert(0, str(root))
    try:
        yield root
    finally:
        sys.path.remove(str(root))


def test_every_built_in_mode_is_registered_under_its_name():
    for name in ("kinematic", "dynamic", "pulse", "quasistatic"):
        mode = plant_mode(name)
        assert isinstance(mode, PlantMode) and mode.name == name
    assert [plant_mode(n).settles for n in ("kinematic", "dynamic", "pulse", "quasistatic")] == [False, True, False, False]
    assert [plant_mode(n).command_is_pose for n in ("kinematic", "dynamic", "pulse", "quasistatic")] == [True, True, True, False]


def test_a_mode_name_is_registered_once():
    class Kinematic2(PlantMode):
        name = "kinematic"

    with pytest.raises(ValueError, match="'kinematic' is already registered"):
        register_plant(Kinematic2())
    with pytest.raises(ValueError, match="must be an identifier"):
        register_plant(type("Bad", (PlantMode,), {"name": "no good"})())
    register_plant(plant_mode("kinematic"))  # the same instance again is no change


def test_a_plant_of_ones_own_steps_as_its_module_says(own_plant):
    import halfway_plant  # noqa: F401  (registers "halfway")

    assert "halfway" in plant_modes()
    robot = robots.make("planar2")
    plant = make_plant(robot, PlantConfig(mode="halfway"))
    assert plant.settles and plant.command_is_pose
    s0 = reset(plant, np.zeros(2, np.float32))
    s1 = actuate(plant, s0, np.array([0.2, -0.4], np.float32))
    np.testing.assert_allclose(np.asarray(joint_positions(plant, s1)), [0.1, -0.2], atol=1e-6)
    s2 = actuate(plant, s1, np.zeros(2, np.float32))
    np.testing.assert_allclose(np.asarray(joint_positions(plant, s2)), [0.15, -0.3], atol=1e-6)
    with pytest.raises(ValueError, match=r"^plant\.mode: 'halfway' cannot serve robot 'tdcr2'"):
        PlantConfig(mode="halfway").check_robot(robots.make("tdcr2"))


def test_a_plant_of_ones_own_runs_from_its_yaml_with_its_own_column(own_plant, tmp_path):
    import pandas as pd

    cfg = kmfjax.compose(["plant=halfway", f"hydra.searchpath=[file://{own_plant / 'conf'}]", "robot=planar2",
                          "episodes=4", "budget=60", "progress=false", "engine.compilation_cache=null"])
    assert cfg.plant.mode == "halfway" and cfg.plant.module == "halfway_plant"
    summary = kmfjax.run(cfg, tmp_path / "out")
    ep = pd.read_parquet(tmp_path / "out" / "episodes.parquet")
    assert len(ep) == 4 and summary["episodes"] == 4
    assert "final_lag" in ep.columns and np.isfinite(ep["final_lag"]).all()
    # The servos settle after the stop (the episode runs on): a successful episode ends close to its command.
    assert ep["success"].any(), ep[["success", "steps", "failure_reason"]]
    assert (ep.loc[ep["success"], "final_lag"] < 1e-3).all(), ep["final_lag"]


def test_a_plant_module_that_does_not_import_is_named(own_plant):
    cfg = kmfjax.compose(["plant=halfway", f"hydra.searchpath=[file://{own_plant / 'conf'}]", "robot=planar2",
                          "plant.module=no_such_plant_module_xyz", "plant.mode=halfwayy"])
    with pytest.raises(kmfjax.ConfigError, match=r"^plant\.module: cannot import 'no_such_plant_module_xyz' \(the "
                                                 r"module that registers plant mode 'halfwayy'\)"):
        kmfjax.run(cfg, own_plant / "never")
