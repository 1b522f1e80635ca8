"""Structured-config schemas of a run (Hydra ConfigStore), and their validation.

``conf/config.yaml`` starts from ``run_schema`` (``RunSchema``), so a key
that is not declared here or a value of the wrong type fails when Hydra
composes the config, with Hydra's own message. Values that have the right
type but are wrong for the controller, the robot or the plant (``k < 1``,
``sigma <= 0``, an unknown control-point site, ...) fail in ``kmfjax.app.experiment.plan``
before any compilation, with a ``ConfigError`` that names the key.

Layout of a composed config (``cfg``)::

    experiment: str          name written into every result row
    episodes: int            episodes per cell (a cell = arrangement x DOF x task)
    seed: int                the run's seed: targets and exploration keys
    sigma: float             success threshold (dq_dist): the episode's, every controller alike
    budget: int              step budget: the episode's
    confirm: int             held frames whose mean pose must be within sigma for success: the episode's
    dofs: [int]              enabled-joint counts, one cell each ([] = plant.n_enabled)
    arrangements: {name: [site]}   control points, one cell each ({} = robot.sites)
    robot: RobotSchema       a robot spec (kmfjax.sim.robots.make)
    plant: PlantSchema       kmfjax.sim.plant.PlantConfig
    controller: <name>_schema  the registered controller's config (kmfjax.control.registry), less sigma, budget, confirm
    regression: RegressionSchema   kmfjax.control.regression.RegressionConfig
    task: TaskSchema         random targets or named tasks
    engine: EngineSchema     chunk size, traces
    paper: str | None        which paper result to print ours beside

Every schema is derived from the dataclass it mirrors (``_schema_of``: its fields, types and defaults),
so a default is written once: ``PlantSchema`` (``kmfjax.sim.plant.PlantConfig``), ``RegressionSchema``
(``kmfjax.control.regression.RegressionConfig``), ``EngineSchema`` (``kmfjax.engine.rollout.EngineConfig``),
the controllers' (``controller_schema``), and the three that are the app's own: ``TaskSchema``
(``TaskSettings``), ``ScenarioSchema`` (``ScenarioSettings``) and the top-level keys of ``RunSchema``
(``RunSettings``, and ``sigma``, ``budget``, ``confirm`` from ``kmfjax.control.episode.EpisodeSettings``).
``Literal`` choices become ``str`` keys for Hydra; the dataclasses check them (``check_choices``).
``RobotSchema`` too: from ``kmfjax.sim.robots.registry.RobotSpec``, the keys ``kmfjax.sim.robots.make`` reads.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import types
import typing
from dataclasses import field
from typing import Any, Dict, List, Literal, Mapping, Optional

from omegaconf import MISSING

from kmfjax.control.episode import EpisodeSettings, literal_choices
from kmfjax.engine.rollout import EngineConfig
from kmfjax.sim.plant import PlantConfig
from kmfjax.sim.robots.registry import RobotSpec
from kmfjax.control.regression import RegressionConfig
from kmfjax.app.config.config_error import ConfigError, check_config_choices
from kmfjax.app.config.task_settings import TaskSettings

__all__ = ["ConfigError", "TaskSettings", "ScenarioSettings", "RunSettings", "settings_of", "SCHEMA_SUFFIX", "hide_schemas",
           "RobotSchema", "PlantSchema", "controller_schema", "CONTROLLER_KEYS", "RegressionSchema", "TaskSchema",
           "EngineSchema", "ScenarioSchema", "RunSchema", "register", "unknown_key", "PAPER_RESULTS"]


_choices = check_config_choices


@dataclasses.dataclass(frozen=True)
class ScenarioSettings:
    """``name`` (written into the results); ``link_factor != 1`` scales DH row ``link``'s lengths
    (``a`` and ``d``, 1-based) of the true robot, and ``robot`` changes its spec (keys of the robot
    spec; a mapping value is merged into the spec's own: ``{tdcr: {payload: 0.02}}`` adds a tip
    payload to a TDCR), while a model-based controller keeps the original:
    from the start (``change_step = 0``, a robot changed between episodes) or from step
    ``change_step`` on (mid-episode; ``reset_memory`` then empties KMF's memory at the change).
    ``change_step`` and ``reset_memory`` are ``kmfjax.engine.rollout.EngineConfig``'s, which checks them;
    ``link`` is checked against the robot's DH rows by the plan."""

    name: str = "nominal"
    link: int = 5
    link_factor: float = 1.0
    robot: Mapping[str, Any] = field(default_factory=dict)
    change_step: int = 0
    reset_memory: bool = False

    def __post_init__(self):
        if not float(self.link_factor) > 0:
            raise ConfigError(f"scenario.link_factor: must be > 0, got {self.link_factor}")
        if int(self.change_step) > 0 and float(self.link_factor) == 1.0 and not self.robot:
            raise ConfigError("scenario.change_step: a mid-episode change needs scenario.link_factor != 1 or "
                              "scenario.robot (the changed robot's spec)")


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """The run's own top-level keys (``RunSchema`` adds the episode's settings and the groups): ``experiment`` (the
    name in every result row), ``episodes`` per cell, ``seed``, ``dofs`` (enabled-joint counts, one cell
    each; empty: ``plant.n_enabled``), ``arrangements`` (name -> control-point sites, one cell each; empty:
    ``robot.sites``), ``progress`` (the bar) and ``paper`` (which paper result to print ours beside)."""

    experiment: str = "custom"
    episodes: int = 100
    seed: int = 0
    dofs: tuple[int, ...] = ()
    arrangements: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    progress: bool = True
    paper: Literal["table2", "table4", "robustness"] | None = None

    def __post_init__(self):
        if int(self.episodes) < 1:
            raise ConfigError(f"episodes: must be >= 1, got {self.episodes}")
        _choices(self, "")


#: The paper results ``paper`` may name (``RunSettings.paper``'s choices).
PAPER_RESULTS = tuple(c for c in literal_choices(RunSettings)["paper"] if c is not None)


def _frozen(value):
    """A config value as a frozen dataclass field holds it: lists as tuples, mappings as dicts of those."""
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, collections.abc.Mapping):
        return {k: _frozen(v) for k, v in value.items()}
    return value


def settings_of(cls, node: Mapping):
    """``cls`` (one of this module's settings dataclasses) from a plain mapping of the config (lists as tuples);
    keys of ``node`` that ``cls`` has not are left out (``RunSettings`` from the whole run config)."""
    return cls(**{f.name: _frozen(node[f.name]) for f in dataclasses.fields(cls) if f.name in node})


def _omegaconf_type(tp):
    """A type OmegaConf accepts for ``tp`` (``Literal`` -> ``str``, ``X | None`` -> ``Optional[X]``, tuples -> lists,
    mappings -> dicts)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Literal:
        return type(args[0])
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return Optional[_omegaconf_type(inner[0])] if len(inner) == 1 else Any
    if origin in (tuple, list):
        return List[_omegaconf_type(args[0]) if args else Any]
    if origin in (dict, collections.abc.Mapping):
        return Dict[_omegaconf_type(args[0]), _omegaconf_type(args[1])] if args else Dict[str, Any]
    return tp


def _plain(value):
    """A dataclass default as YAML holds it: tuples as lists, mappings as dicts."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, collections.abc.Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _fields_of(cls, drop=()) -> list:
    """``make_dataclass`` entries for ``cls``'s fields less ``drop``: OmegaConf's types and ``cls``'s defaults."""
    hints = typing.get_type_hints(cls)
    instance = cls()
    out = []
    for f in dataclasses.fields(cls):
        if f.name in drop:
            continue
        value = _plain(getattr(instance, f.name))
        default = (field(default_factory=lambda v=value: _plain(v)) if isinstance(value, (list, dict))
                   else field(default=value))
        out.append((f.name, _omegaconf_type(hints[f.name]), default))
    return out


def _make_schema(name: str, fields: list, doc: str | None = None) -> type:
    schema = dataclasses.make_dataclass(name, fields)
    schema.__module__, schema.__doc__ = __name__, doc  # pickled by reference where it is a module attribute
    return schema


def _schema_of(cls, name: str, drop=(), extra=()):
    """A structured-config dataclass with ``cls``'s fields, types and defaults (one source of truth);
    ``extra`` entries first."""
    return _make_schema(name, [*extra, *_fields_of(cls, drop)], cls.__doc__)


#: ``kmfjax.sim.plant.PlantConfig``; ``None`` keeps the robot's MJCF value. ``module``: a Python module to import
#: before the plan, which registers a plant mode of one's own (``kmfjax.sim.plants.register_plant``).
PlantSchema = _schema_of(PlantConfig, "PlantSchema", extra=[("module", Optional[str], field(default=None))])
#: ``kmfjax.sim.robots.registry.RobotSpec``: a robot spec, one of ``dh``, ``snake``, ``tdcr`` or ``mjcf``.
RobotSchema = _schema_of(RobotSpec, "RobotSchema")
#: Keys every controller node has beside its settings: ``name`` (the registered controller), ``label``
#: (its name in the results, e.g. ``kmf_paper``; default: ``name``) and ``module`` (a Python module to
#: import before the plan, which registers a controller of one's own; ``kmfjax.control.registry``).
CONTROLLER_KEYS = ("name", "label", "module")


def controller_schema(spec) -> type:
    """The structured config of one registered controller (``kmfjax.control.registry.ControllerSpec``): its config
    dataclass's fields less the config groups (KMF's ``regression``), plus ``name``, ``label`` and ``module``. ``conf/controller/*.yaml``
    start from it (``defaults: [<name>_schema, _self_]``), so a key that controller does not have fails
    when Hydra composes the config."""
    title = "".join(part.capitalize() for part in spec.name.split("_"))
    # ``name`` is left MISSING: every controller YAML sets it, so ``controller=<name>_schema`` (the schema chosen
    # as if it were a controller) is refused by the plan (``kmfjax.app.config.plan``) instead of running.
    return _schema_of(spec.config, f"{title}ControllerSchema", drop=tuple(spec.groups),
                      extra=[("name", str, field(default=MISSING)), ("label", Optional[str], field(default=None)),
                             ("module", Optional[str], field(default=None))])


#: The ConfigStore names of the controllers' schemas end with this (``controller/kmf_schema``).
SCHEMA_SUFFIX = "_schema"


def hide_schemas(config_groups: str) -> str:
    """Hydra's list of config groups (the help's ``$APP_CONFIG_GROUPS``: lines ``group: a, b, c``) without the
    controllers' schemas (``kmf_schema``, ...): they are what a controller YAML starts from, not controllers."""
    lines = []
    for line in config_groups.split("\n"):
        group, sep, options = line.partition(": ")
        if sep and group == "controller":
            line = group + sep + ", ".join(o for o in options.split(", ") if not o.endswith(SCHEMA_SUFFIX))
        lines.append(line)
    return "\n".join(lines)


#: ``kmfjax.control.regression.RegressionConfig``.
RegressionSchema = _schema_of(RegressionConfig, "RegressionSchema")


#: ``TaskSettings``: random targets or named tasks.
TaskSchema = _schema_of(TaskSettings, "TaskSchema")


#: ``kmfjax.engine.rollout.EngineConfig`` (less ``change_step`` and ``reset_memory``, which come from the
#: scenario) plus ``compilation_cache`` and ``programs``.
EngineSchema = _schema_of(EngineConfig, "EngineSchema", drop=("change_step", "reset_memory", "chunk_size"),
                          extra=[("chunk_size", Optional[int], field(default=None)),
                                 ("compilation_cache", Optional[str], field(default="~/.cache/kmfjax/xla")),
                                 ("programs", bool, field(default=True))])
EngineSchema.__doc__ = """``chunk_size`` episodes per compiled call (null: ``kmfjax.app.config.plan.default_chunk_size``, 64 on a
    CPU, where a chunk takes seconds and the progress bar moves per chunk, 256 on an accelerator); ``trace`` writes ``steps.parquet``; the tracker's
    noise and marker dropouts (``kmfjax.sim.tracker``);
    ``devices``: local devices to shard each chunk's episodes over (1: one device, 0: all);
    ``dtype``: float32 (default) or float64 arithmetic (JAX's x64 mode, plant included);
    ``traced_numbers``: the controller's float settings as data, one program for every value (default;
    ``false``: one program per value);
    ``matmul_precision``: float32 matrix products in float32 on every platform (``highest``, default) or at
    JAX's choice (``default``: TensorFloat-32 on recent NVIDIA GPUs);
    ``compilation_cache``: a folder where JAX keeps compiled programs between processes (null: off;
    ``JAX_COMPILATION_CACHE_DIR``, where set, wins), so only a machine's first run compiles;
    ``programs``: also keep the episode programs themselves in its ``programs/`` folder
    (``kmfjax.engine.program_store``), so that a warm start does not trace them either, and the drawn
    targets (``kmfjax.engine.result_store``), so that it does not load the target program (``false``: off);
    ``early_exit``: the loop over steps ends when every episode of the chunk has finished (``false``: the
    whole scan always; the same results)."""


#: ``ScenarioSettings``.
ScenarioSchema = _schema_of(ScenarioSettings, "ScenarioSchema")


def _run_fields() -> list:
    """``RunSchema``'s fields: ``RunSettings``'s with the episode's settings (``EpisodeSettings``) after ``seed``, then
    the groups. Each controller option brings its own schema (``controller_schema``); a controller of one's
    own may come without one (its keys are checked by ``kmfjax.app.config.plan`` against its config)."""
    own = _fields_of(RunSettings)
    at = [f[0] for f in own].index("seed") + 1
    groups = [("robot", RobotSchema, field(default_factory=RobotSchema)),
              ("plant", PlantSchema, field(default_factory=PlantSchema)),
              ("controller", Any, field(default=None)),
              ("regression", RegressionSchema, field(default_factory=RegressionSchema)),
              ("task", TaskSchema, field(default_factory=TaskSchema)),
              ("engine", EngineSchema, field(default_factory=EngineSchema)),
              ("scenario", ScenarioSchema, field(default_factory=ScenarioSchema))]
    return [*own[:at], *_fields_of(EpisodeSettings), *own[at:], *groups]


RunSchema = _make_schema("RunSchema", _run_fields(), "The composed config of a run (this module's docstring).")


def _known_fields(node) -> list[str] | None:
    """The keys a schema node accepts (``None``: any key, e.g. a dict or a list)."""
    if node == "controller":  # every registered controller's keys (the chosen one is checked by the plan)
        from kmfjax.control import registry

        return sorted({f.name for n in registry.names() for f in dataclasses.fields(controller_schema(registry.get(n)))})
    if dataclasses.is_dataclass(node):
        return [f.name for f in dataclasses.fields(node)]
    return None


def unknown_key(path: str, extra=()) -> str | None:
    """What is wrong with the dotted key ``path`` of a run config (``RunSchema``), or ``None`` if it is known.

    The message names the first unknown part and suggests the closest known key (``difflib``), e.g.
    ``unknown_key("controler.k")`` -> ``"unknown key; did you mean controller.k?"``. ``extra``: more names
    accepted at the top level (the config groups). Keys below a node of free form (``arrangements``,
    ``robot.snake``, a list) are not checked.
    """
    import difflib

    parts = path.split(".")
    node = RunSchema
    for i, part in enumerate(parts):
        fields = _known_fields(node)
        if fields is None:
            return None
        choices = list(fields) + (list(extra) if i == 0 else [])
        if part not in choices:
            close = difflib.get_close_matches(part, choices, n=1, cutoff=0.6)
            where = ".".join(parts[:i])
            if close:
                return f"unknown key; did you mean {'.'.join([*parts[:i], close[0], *parts[i + 1:]])}?"
            return f"unknown key; the keys{' of ' + where if where else ''} are {sorted(choices)}"
        if node is RunSchema and part == "controller":
            node = "controller"
        elif dataclasses.is_dataclass(node):
            node = typing.get_type_hints(node).get(part)
        else:
            node = None
    return None


_registered = False


def register() -> None:
    """Store ``RunSchema`` as ``run_schema`` and every registered controller's schema as
    ``controller/<name>_schema`` in Hydra's ConfigStore (idempotent): the controller YAMLs start from them
    (``defaults: [<name>_schema, _self_]``); chosen as a controller, one is refused by the plan, and
    ``hide_schemas`` leaves them out of the help's list."""
    global _registered
    if _registered:
        return
    from hydra.core.config_store import ConfigStore

    from kmfjax.control import registry

    store = ConfigStore.instance()
    store.store(name="run_schema", node=RunSchema)
    for name in registry.names():
        store.store(group="controller", name=f"{name}{SCHEMA_SUFFIX}", node=controller_schema(registry.get(name)))
    _registered = True
