"""The controller interface and the controllers by name.

Every controller the engine runs is one ``Controller``: pure functions over
its own state, in the manner of optax's ``GradientTransformation``. The
engine (``kmfjax.engine.rollout``) knows only this interface; it imports no
controller and branches on none. A controller is registered by name with
its settings' dataclass (``register``), the way mujoco_playground registers
environments; the built-in ones (``kmf``, ``broyden``, ``dls``) register
themselves in ``kmfjax.control.kmf`` and ``kmfjax.control.baselines``, which are
imported on the first lookup.

**The interface** (one episode; the engine ``vmap``s it):

- ``init(key, n, m, S, tracker_noise, settles) -> state``: ``n`` control
  points, ``m`` actuators, ``S (n, m)`` the oracle assignment (zeros when
  ``needs_S`` is false; its dtype is the controller's arithmetic),
  ``tracker_noise (2,)`` the tracker's noise specification (position m,
  rotation rad) and ``settles`` whether the servos take time to settle (the
  shared termination uses both, ``kmfjax.control.termination``).
- ``step(state, observation, targets, aux) -> (state, b, info)``:
  ``observation (n, 8)`` the tracked poses as DQs (a missing point is NaN),
  ``targets (n, 8)``, ``b (m,)`` the joint increment to send; ``info`` a dict
  of per-step arrays for traces (``phase`` and ``dist (n,)`` at least).
  ``aux`` is ``None`` unless ``needs_model``; then it is an ``Aux`` with the
  joint positions, the plant the controller believes in and that plant's
  task Jacobian (``jacobian(q)``; the model-based oracle reads them; a
  model-free controller structurally cannot).
- ``on_change(state, reset) -> state`` or ``None``: what it does at a
  mid-episode change of the robot (``scenario.change_step``) when the run
  asks for a reset (``reset``: a boolean array; KMF empties its memory).
- ``report(state) -> dict`` or ``None``: extra per-episode results (KMF:
  ``memory_size`` and the assignment ``S``).
- ``idle_info(info) -> dict`` or ``None``: the trace row of a step after the
  episode finished (default: ``dist`` as computed, every other entry zero).

The types (``Controller``, ``Aux``, ``ControllerConfig``, ``Init``, ``Step``,
``State``) are in ``kmfjax.control.interface``; the first three are
re-exported here.

**Its static properties** are its spec's (``ControllerSpec``, given to ``register``), so that the
engine reads them without building it: ``needs_model`` (it is given an ``Aux``), ``needs_S(config)``
(it takes the oracle assignment) and ``extra_steps(config, m) -> int``, scan steps it may take beyond
the budget, steps that do not count against it (KMF with ``discovery="probe"``: its ``2 m`` discovery
steps; Broyden: up to ``m``, the probe turns of the inactive actuators, which send no command; its
probes of active actuators count against the budget).

**The state** is any pytree with a ``status`` field, a
``kmfjax.control.bookkeeping.Status`` (``phase``: ``kmfjax.control.episode.PHASES``,
``DONE`` ends the episode; ``steps``, ``explore_steps``, ``discovery_steps``,
``success``, ``reason``: ``kmfjax.control.episode.REASONS``), which the engine
reads. The engine calls ``step`` through the shared
``kmfjax.control.bookkeeping.episode_step``: once a state's phase is ``DONE``,
the engine freezes the controller state and sends zero commands (the step that
says ``DONE`` sends none either); a kinematic plant then stays where it is, a
dynamic plant still settles to the end of the scan.

**A controller of one's own**::

    @dataclasses.dataclass(frozen=True)
    class GainConfig:            # hashable: the compiled episode is cached on it
        gain: float = 0.5

    def make(config: GainConfig, episode: kmfjax.EpisodeSettings) -> kmfjax.control.registry.Controller:
        ...  # episode.sigma, episode.confirm: the episode's settings (top-level keys of a run)

    kmfjax.control.registry.register("gain", GainConfig, make, needs_S=False)

From the command line, a controller YAML names the module that registers it
(``module``), which the plan imports: ``{name: gain, module: mypkg.gain,
gain: 0.7}`` (docs/architecture.md).
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable

from kmfjax.control.interface import Aux, Controller, ControllerConfig  # noqa: F401  (the interface, re-exported)
from kmfjax.control.episode import EpisodeSettings

__all__ = ["Controller", "ControllerConfig", "Aux", "ControllerSpec", "register", "get", "names", "build", "spec_of",
           "needs_model", "needs_S", "extra_steps", "SHARED"]

#: The episode's settings, top-level keys of a run and never a controller's: the fields of
#: ``kmfjax.control.episode.EpisodeSettings`` (``sigma``, ``budget``, ``confirm``), their one definition.
SHARED = tuple(f.name for f in dataclasses.fields(EpisodeSettings))

#: Modules that register the built-in controllers (imported on the first lookup).
_BUILTIN_MODULES = ("kmfjax.control.kmf", "kmfjax.control.baselines")


def _always(config) -> bool:
    return True


def _no_extra_steps(config, m: int) -> int:
    return 0


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: ``name``, its settings' dataclass ``config`` and ``make(config, episode) -> Controller``
    (``episode``: the episode's settings, ``kmfjax.control.episode.EpisodeSettings``).

    ``groups``: fields of ``config`` that are built from top-level config groups of the same name
    (KMF's ``regression``), each a dataclass made from that group's keys.

    Its static properties, which the engine reads before it builds anything (``needs_model``,
    ``needs_S``, ``extra_steps``; also the module functions of those names, given a config):

    - ``needs_model``: it is given an ``Aux`` (the joints, its model and that model's Jacobian: DLS);
    - ``needs_S(config) -> bool``: it takes the oracle assignment ``S`` (else ``init`` gets zeros);
    - ``extra_steps(config, m) -> int``: scan steps beyond the budget it may take, steps that do not count
      against it (KMF's probe discovery: ``2 m``; Broyden: up to ``m`` skipped probes of actuators that
      move no point).
    """

    name: str
    config: type
    make: Callable[[Any, EpisodeSettings], Controller]
    groups: tuple[str, ...] = ()
    needs_model: bool = False
    needs_S: Callable[[Any], bool] = _always
    extra_steps: Callable[[Any, int], int] = _no_extra_steps

    def settings(self) -> tuple[str, ...]:
        """The keys of ``controller.*`` this controller has (its config's fields less the group ones)."""
        return tuple(f.name for f in dataclasses.fields(self.config) if f.name not in self.groups)


_REGISTRY: dict[str, ControllerSpec] = {}
_loaded = False


def register(name: str, config: type, make: Callable[[Any, EpisodeSettings], Controller], groups=(), *,
             needs_model: bool = False,
             needs_S: bool | Callable[[Any], bool] = True,
             extra_steps: Callable[[Any, int], int] | None = None) -> ControllerSpec:
    """Register ``make`` under ``name`` for configs of the frozen dataclass ``config``, with its static
    properties (``ControllerSpec``): ``needs_model``, ``needs_S`` (a bool, or a function of the config) and
    ``extra_steps(config, m)`` (default: none).

    Registering a name again with the same config class replaces it (a reloaded module); a name or a config
    class already registered for another controller is an error.
    """
    if not dataclasses.is_dataclass(config) or not config.__dataclass_params__.frozen:
        raise TypeError(f"controller {name!r}: config must be a frozen dataclass (it is a static, hashable "
                        f"argument of the compiled episode), got {config!r}")
    episodes = [k for k in SHARED if k in {f.name for f in dataclasses.fields(config)}]
    if episodes:
        raise TypeError(f"controller {name!r}: config {config.__name__} has the episode's settings {episodes}: they "
                        f"are the episode's (kmfjax.EpisodeSettings), given to make(config, episode)")
    old = _REGISTRY.get(name)
    if old is not None and old.config.__qualname__ != config.__qualname__:
        raise ValueError(f"controller {name!r} is already registered (config {old.config.__name__})")
    for other in _REGISTRY.values():
        if other.config is config and other.name != name:
            raise ValueError(f"config {config.__name__} is already registered as controller {other.name!r}")
    takes_S = needs_S if callable(needs_S) else (_always if needs_S else _never)
    spec = ControllerSpec(str(name), config, make, tuple(groups), bool(needs_model), takes_S,
                          _no_extra_steps if extra_steps is None else extra_steps)
    _REGISTRY[spec.name] = spec
    return spec


def _never(config) -> bool:
    return False


def _load_builtins() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for module in _BUILTIN_MODULES:
            importlib.import_module(module)


def names() -> list[str]:
    """The registered controllers' names."""
    _load_builtins()
    return sorted(_REGISTRY)


def get(name: str) -> ControllerSpec:
    """The controller registered as ``name``; ``KeyError`` naming the registered ones."""
    _load_builtins()
    if name not in _REGISTRY:
        raise KeyError(f"unknown controller {name!r}; registered: {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def spec_of(config) -> ControllerSpec:
    """The registered controller whose config class ``config`` is an instance of."""
    _load_builtins()
    for spec in _REGISTRY.values():
        if type(config) is spec.config:
            return spec
    raise TypeError(f"no controller is registered for config {type(config).__name__} "
                    f"(kmfjax.control.registry.register); registered: {sorted(_REGISTRY)}")


def build(config, episode: EpisodeSettings = EpisodeSettings()) -> Controller:
    """The ``Controller`` for ``config`` (an instance of a registered config class) in episodes of ``episode``."""
    return spec_of(config).make(config, episode)


def needs_model(config) -> bool:
    """Whether the controller of ``config`` is given an ``Aux`` (its spec's ``needs_model``)."""
    return spec_of(config).needs_model


def needs_S(config) -> bool:
    """Whether the controller of ``config`` takes the oracle assignment (its spec's ``needs_S``)."""
    return bool(spec_of(config).needs_S(config))


def extra_steps(config, m: int) -> int:
    """Scan steps beyond the budget the controller of ``config`` may take with ``m`` actuators (its spec's)."""
    return int(spec_of(config).extra_steps(config, int(m)))
