"""kmfjax: a JAX batch experiment engine for the kinematic-model-free controller.

The package is laid out in layers, each importing only those below it (``docs/architecture.md``;
``tests/test_layers.py`` checks it):

- ``kmfjax.dq``: the dual-quaternion kernels (quaternions ``[w, x, y, z]``, DQs ``[real, dual]``);
- ``kmfjax.control``: the controller interface, the episode contract and the controllers;
- ``kmfjax.sim``: robots, the MJX plant, the tracker, tasks;
- ``kmfjax.engine``: the batched episode engine and its compiled programs;
- ``kmfjax.analysis``: statistics and tables of episodes;
- ``kmfjax.app``: configs, the run loop, run directories, the command-line tools;

beside them ``kmfjax.online`` (a controller in a real loop) and ``kmfjax.reference`` (the
sequential NumPy reference the engine is tested against). What a user needs is re-exported here;
the layers that import MuJoCo and Hydra load on first use, so ``import kmfjax`` stays quick.
"""

import importlib

from kmfjax import _xla_flags  # noqa: F401  (must run before JAX starts a backend)
from kmfjax import dq
from kmfjax.dq import *  # noqa: F401,F403  (curated by kmfjax.dq.__all__)
from kmfjax.dq import __all__ as _dq_all

__version__ = "0.2.0"

# name -> (module, attribute or None for the module itself)
_LAZY = {
    # the controller interface
    "Controller": ("kmfjax.control.registry", "Controller"),
    "register": ("kmfjax.control.registry", "register"),
    "EpisodeSettings": ("kmfjax.control.episode", "EpisodeSettings"),
    # the engine
    "EngineConfig": ("kmfjax.engine.rollout", "EngineConfig"),
    "run_episodes": ("kmfjax.engine.rollout", "run_episodes"),
    # runs from configs
    "compose": ("kmfjax.app.cli", "compose"),
    "run": ("kmfjax.app.experiment", "run"),
    "run_experiment": ("kmfjax.app.experiment", "run"),
    "ensure_run": ("kmfjax.app.cli", "ensure_run"),
    "load": ("kmfjax.app.store.results", "load"),
    "jobs": ("kmfjax.app.store.job_status", "jobs"),
    "ConfigError": ("kmfjax.app.config.schema", "ConfigError"),
    # the layers and the modules beside them
    "control": ("kmfjax.control", None),
    "sim": ("kmfjax.sim", None),
    "engine": ("kmfjax.engine", None),
    "analysis": ("kmfjax.analysis", None),
    "app": ("kmfjax.app", None),
    "online": ("kmfjax.online", None),
    "reference": ("kmfjax.reference", None),
}


def __getattr__(name):
    if name in _LAZY:
        module, attr = _LAZY[name]
        mod = importlib.import_module(module)
        return mod if attr is None else getattr(mod, attr)
    raise AttributeError(f"module 'kmfjax' has no attribute {name!r} (the modules moved into layers in 0.2.0: "
                         f"see CHANGELOG.md)")


__all__ = ["dq", "__version__", *_dq_all, *_LAZY]
