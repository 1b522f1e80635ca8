"""One source for every setting: each structured-config schema is derived from its dataclass (every
default equal, every field present), ``Literal`` choices are read from the type hints by one helper, the
shared trio (``sigma``, ``budget``, ``confirm``) is defined once, and the plan refuses a plant that cannot
serve the robot and a schema chosen as a controller before anything is compiled or written."""

from __future__ import annotations

import dataclasses
import inspect
import re
import subprocess
import sys
import typing
from pathlib import Path
from typing import Literal, Optional

import pytest
from omegaconf import MISSING, OmegaConf

from kmfjax.app import experiment
from kmfjax.app.config import schema
from kmfjax.app.cli import compose
from kmfjax.app.config.schema import ConfigError, RunSettings, ScenarioSettings, TaskSettings
from kmfjax.control import registry
from kmfjax.control.baselines import BroydenConfig
from kmfjax.control.episode import EpisodeSettings, check_choices, literal_choices
from kmfjax.control.kmf import KMFConfig
from kmfjax.control.regression import RegressionConfig
from kmfjax.engine.rollout import EngineConfig, compiled_chunk
from kmfjax.sim import robots
from kmfjax.sim.plant import PlantConfig

BASE = ["experiment=smoke", "progress=false"]


def _plain(value):
    return [_plain(v) for v in value] if isinstance(value, (list, tuple)) else (
        {k: _plain(v) for k, v in value.items()} if isinstance(value, dict) else value)


def _defaults(cls) -> dict:
    """``{field: default}`` of a dataclass (schema or config), tuples as lists."""
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = _plain(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = _plain(f.default_factory())
        else:
            out[f.name] = MISSING
    return out


#: A group's node in ``RunSchema`` (its default is its own schema's, compared on its own line of ``PAIRS``).
GROUP = object()
#: (schema, the dataclasses it mirrors, the dataclasses' fields it leaves out, its own keys and their defaults)
PAIRS = {
    "plant": (schema.PlantSchema, [PlantConfig], (), {"module": None}),
    "regression": (schema.RegressionSchema, [RegressionConfig], (), {}),
    # change_step and reset_memory are the scenario's keys; chunk_size null: the backend's default
    "engine": (schema.EngineSchema, [EngineConfig], ("change_step", "reset_memory", "chunk_size"),
               {"chunk_size": None, "compilation_cache": "~/.cache/kmfjax/xla", "programs": True}),
    "task": (schema.TaskSchema, [TaskSettings], (), {}),
    "scenario": (schema.ScenarioSchema, [ScenarioSettings], (), {}),
    "run": (schema.RunSchema, [RunSettings, EpisodeSettings], (),
            {"controller": None, **{g: GROUP for g in ("robot", "plant", "regression", "task", "engine", "scenario")}}),
    **{f"controller={name}": (schema.controller_schema(registry.get(name)), [registry.get(name).config],
                              registry.get(name).groups,
                              {"name": MISSING, "label": None, "module": None}) for name in registry.names()},
}


@pytest.mark.parametrize("which", list(PAIRS))
def test_every_schema_default_is_its_dataclass_default(which):
    """Field by field: the schema has exactly the dataclasses' fields (less those it leaves out, plus its own
    keys), each with the dataclass's default; Literal fields are strings for OmegaConf; OmegaConf accepts it."""
    node, classes, left_out, own = PAIRS[which]
    want = {}
    for cls in classes:
        want.update({k: v for k, v in _defaults(cls).items() if k not in left_out})
    got = _defaults(node)
    assert set(got) == set(want) | set(own), (set(got) ^ (set(want) | set(own)))
    for key, value in want.items():
        assert got[key] == value and type(got[key]) is type(value), (which, key, got[key], value)
    for key, value in own.items():
        if value is GROUP:
            assert _defaults(type(got[key])) == _defaults(typing.get_type_hints(node)[key]), (which, key)
        else:
            assert got[key] == value, (which, key, got[key], value)
    hints = typing.get_type_hints(node)
    for cls in classes:
        for key in literal_choices(cls):
            if key not in left_out:
                assert hints[key] in (str, Optional[str]), (which, key, hints[key])
    OmegaConf.structured(node)  # a valid structured config


def test_the_composed_defaults_are_the_dataclasses():
    """With no override, the plan's settings equal the dataclasses' own defaults (the YAMLs set only what differs)."""
    p = experiment.plan(compose(["controller=kmf"]))
    assert p.task == TaskSettings()
    assert p.plant == PlantConfig()
    assert dataclasses.replace(p.engine, chunk_size=EngineConfig().chunk_size) == EngineConfig()
    assert p.controller == KMFConfig() and p.episode == EpisodeSettings()


def test_the_episode_settings_are_the_episodes_alone():
    """``EpisodeSettings`` holds their names, types and defaults; the run schema takes its top-level keys from it;
    no controller's config has them (they are given to the controller, ``make(config, episode)``)."""
    assert registry.SHARED == ("sigma", "budget", "confirm") == tuple(f.name for f in dataclasses.fields(EpisodeSettings))
    hints, defaults = typing.get_type_hints(schema.RunSchema), _defaults(schema.RunSchema)
    for name, tp in typing.get_type_hints(EpisodeSettings).items():
        assert hints[name] is tp and defaults[name] == getattr(EpisodeSettings(), name), name
    for name in registry.names():
        assert not set(registry.SHARED) & {f.name for f in dataclasses.fields(registry.get(name).config)}, name
        assert not set(registry.SHARED) & {f.name for f in dataclasses.fields(schema.controller_schema(registry.get(name)))}
    with pytest.raises(ValueError, match=r"^confirm: .* must be >= 1, got 0"):
        EpisodeSettings(confirm=0)
    with pytest.raises(ValueError, match=r"^sigma: "):
        EpisodeSettings(sigma=0)
    with pytest.raises(TypeError, match="sigma"):
        KMFConfig(sigma=0.03)
    p = experiment.plan(compose(["controller=broyden", "sigma=0.02", "budget=40", "confirm=2"]))
    assert p.episode == EpisodeSettings(sigma=0.02, budget=40, confirm=2) and p.controller == BroydenConfig()


@dataclasses.dataclass(frozen=True)
class _Choices:
    mode: Literal["a", "b"] = "a"
    maybe: Optional[Literal["x", "y"]] = None
    other: str = "free"


def test_the_literal_helper_reads_the_choices_from_the_hints():
    assert literal_choices(_Choices) == {"mode": ("a", "b"), "maybe": ("x", "y", None)}
    assert literal_choices(KMFConfig)["surprise"] == ("fixed", "median", "spec")
    check_choices(_Choices(), "thing")
    check_choices(_Choices(mode="b", maybe="y", other="anything"), "thing")
    with pytest.raises(ValueError) as e:
        check_choices(_Choices(mode="c"), "thing")
    assert str(e.value) == "thing.mode must be one of ['a', 'b'], got 'c'"
    with pytest.raises(ValueError) as e:
        check_choices(_Choices(maybe="z"), "")
    assert str(e.value) == "maybe must be one of ['x', 'y'] or null, got 'z'"


#: Every config with Literal fields and the prefix of its keys.
LITERAL_CONFIGS = [(KMFConfig, "controller"), (RegressionConfig, "regression"),
                   (EngineConfig, "engine"), (TaskSettings, "task"), (RunSettings, "")]


@pytest.mark.parametrize("cls, prefix", LITERAL_CONFIGS, ids=lambda x: getattr(x, "__name__", x))
def test_every_config_refuses_a_bad_choice_with_the_helpers_message(cls, prefix):
    choices = literal_choices(cls)
    assert choices, cls
    source = inspect.getsource(cls.__post_init__)
    for name, allowed in choices.items():
        assert f"self.{name} not in" not in source, f"{cls.__name__}.{name}: choices written by hand"
        with pytest.raises(ValueError) as e:
            cls(**{name: "no_such_choice"})
        key = f"{prefix}.{name}" if prefix else name
        shown = [c for c in allowed if c is not None]
        assert str(e.value).startswith(f"{key} must be one of {shown}"), str(e.value)
        assert "\n" not in str(e.value)


def test_the_plant_modes_are_the_registrys_and_a_bad_one_is_refused_in_one_line():
    """``plant.mode`` is not a ``Literal``: its choices are the registered plant modes (``kmfjax.sim.plants``)."""
    from kmfjax.sim.plants import plant_modes
    assert "mode" not in literal_choices(PlantConfig)
    assert set(plant_modes()) >= {"kinematic", "dynamic", "pulse", "quasistatic"}
    with pytest.raises(ValueError) as e:
        PlantConfig(mode="kinematc")
    assert str(e.value) == (f"plant.mode must be one of {list(plant_modes())}, got 'kinematc' "
                            "(did you mean 'kinematic'?)")
    with pytest.raises(ConfigError, match=r"^plant\.mode must be one of \['kinematic', 'dynamic', 'pulse', "
                                          r"'quasistatic'.*\], got 'warp'$"):
        experiment.plan(compose([*BASE, "plant.mode=warp"]))


def test_a_bad_choice_from_the_command_line_names_the_key_and_the_choices():
    with pytest.raises(ConfigError, match=r"^controller\.surprise must be one of \['fixed', 'median', 'spec'\], got 'x'$"):
        experiment.plan(compose([*BASE, "controller.surprise=x"]))
    with pytest.raises(ConfigError, match=r"^engine\.dtype must be one of \['float32', 'float64'\]"):
        experiment.plan(compose([*BASE, "engine.dtype=float16"]))


def test_change_step_is_checked_once_by_the_engine_config_and_named_as_the_scenarios_key():
    ScenarioSettings(link_factor=1.5, change_step=-1)  # not the scenario's rule: EngineConfig's
    with pytest.raises(ValueError, match=r"^engine\.change_step must be >= 0"):
        EngineConfig(change_step=-1)
    with pytest.raises(ConfigError, match=r"^scenario\.change_step must be >= 0"):
        experiment.plan(compose([*BASE, "scenario=link_change", "scenario.change_step=-1"]))
    with pytest.raises(ConfigError, match=r"^scenario\.change_step: a mid-episode change needs"):
        experiment.plan(compose([*BASE, "scenario.change_step=3"]))


@pytest.mark.parametrize("overrides, pattern", [
    (["plant.mode=pulse"], r"^plant\.mode: 'pulse' \(Eq\. 18\) needs torque motors; robot 'continuum9' has position servos"),
    (["plant.mode=dynamic", "robot.actuator=motor"], r"^plant\.mode: 'dynamic' needs position servos; robot 'continuum9' has torque motors"),
    (["plant.kp=1000", "robot.actuator=motor"], r"^plant\.kp: applies to position servos"),
], ids=["pulse without motors", "dynamic without servos", "kp without servos"])
def test_a_plant_that_cannot_serve_the_robot_is_refused_before_anything_is_written(overrides, pattern, tmp_path):
    compiled = compiled_chunk.cache_info().currsize
    cfg = compose([*BASE, *overrides])
    with pytest.raises(ConfigError, match=pattern) as e:
        experiment.run(cfg, tmp_path / "run")
    assert "\n" not in str(e.value)
    assert not (tmp_path / "run").exists()
    assert compiled_chunk.cache_info().currsize == compiled


def test_the_plant_robot_check_reads_the_actuators():
    servo = robots.make("planar2")
    motor = robots.make({**robots.registry.builtin_spec("planar2"), "actuator": "motor"})
    assert (servo.actuator, motor.actuator) == ("position", "motor")
    PlantConfig(mode="kinematic").check_robot(servo)
    PlantConfig(mode="kinematic").check_robot(motor)
    PlantConfig(mode="dynamic", kp=10.0).check_robot(servo)
    PlantConfig(mode="pulse").check_robot(motor)
    with pytest.raises(ValueError, match=r"^plant\.mode: 'pulse'"):
        PlantConfig(mode="pulse").check_robot(servo)
    with pytest.raises(ValueError, match=r"^plant\.mode: 'dynamic'"):
        PlantConfig(mode="dynamic").check_robot(motor)
    experiment.plan(compose([*BASE, "plant.mode=pulse", "robot.actuator=motor"]))  # a plant that can: planned


def test_the_cli_refuses_a_plant_that_cannot_serve_the_robot_without_compiling(tmp_path):
    """One line naming plant.mode, nothing compiled, and nothing written: the run directory is left empty or not made
    (``kmfjax.app.cli.app`` writes Hydra's snapshot only once the run has started)."""
    run = tmp_path / "run"
    cli = Path(sys.executable).with_name("kmfjax")
    done = subprocess.run([str(cli), *BASE, "plant.mode=pulse", f"hydra.run.dir={run}"], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("kmfjax: error: plant.mode: 'pulse'"), done.stderr
    assert "compiling" not in done.stdout + done.stderr
    assert not run.exists() or not any(run.iterdir()), sorted(map(str, run.rglob("*")))


def test_a_schema_chosen_as_the_controller_is_refused():
    for name in registry.names():
        with pytest.raises(ConfigError, match=r"^controller: controller=<name>_schema is a schema .*; choose one of "
                                              r"conf/controller: .*\bkmf\b") as e:
            experiment.plan(compose([*BASE, f"controller={name}_schema"]))
        assert "\n" not in str(e.value) and "kmf_schema" not in str(e.value).split("choose one of")[1]
    for name in ("kmf", "kmf_paper", "broyden", "dls"):  # the YAMLs, which start from the schemas, still plan
        experiment.plan(compose([*BASE, f"controller={name}"]))


def test_hide_schemas_leaves_the_schemas_out_of_the_help_list():
    groups = ("arrangement: end_effector, robot_sites\n"
              "controller: broyden, broyden_schema, dls, dls_schema, kmf, kmf_paper, kmf_schema\n"
              "experiment: smoke, table2_schema\n")
    assert schema.hide_schemas(groups) == ("arrangement: end_effector, robot_sites\n"
                                           "controller: broyden, dls, kmf, kmf_paper\n"
                                           "experiment: smoke, table2_schema\n")
    assert not re.search(r"_schema\b", schema.hide_schemas(groups).splitlines()[1])
