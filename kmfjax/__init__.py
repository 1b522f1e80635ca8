"""kmfjax: a JAX batch experiment engine for the kinematic-model-free controller.

The public surface is re-exported here; see ``kmfjax.dq`` for the
dual-quaternion kernels (quaternions ``[w, x, y, z]``, DQs ``[real, dual]``).
The experiment layer (``compose``, ``run_experiment``, ``load``, ``jobs``,
``ensure_run``) and the modules that import MuJoCo and Hydra are loaded on
first use, so ``import kmfjax`` stays quick.
"""

import importlib

from . import _xla_flags  # noqa: F401  (must run before JAX starts a backend)
from . import dq, regression
from .dq import *  # noqa: F401,F403  (curated by kmfjax.dq.__all__)
from .dq import __all__ as _dq_all
from .regression import RegressionConfig, dqreg, dqreg_fused

__version__ = "0.1.0"

# name -> (module, attribute or None for the module itself)
_LAZY = {
    "compose": ("kmfjax.cli", "compose"),
    "ensure_run": ("kmfjax.cli", "ensure_run"),
    "run_experiment": ("kmfjax.experiment", "run"),
    "load": ("kmfjax.results", "load"),
    "jobs": ("kmfjax.job_status", "jobs"),
    "ConfigError": ("kmfjax.schema", "ConfigError"),
    "robots": ("kmfjax.robots", None),
    "plant": ("kmfjax.plant", None),
    "targets": ("kmfjax.targets", None),
    "controller": ("kmfjax.controller", None),
    "engine": ("kmfjax.engine", None),
    "experiment": ("kmfjax.experiment", None),
    "results": ("kmfjax.results", None),
    "paper": ("kmfjax.paper", None),
    "stats": ("kmfjax.stats", None),
    "baselines": ("kmfjax.baselines", None),
    "reference": ("kmfjax.reference", None),
    "online": ("kmfjax.online", None),
}


def __getattr__(name):
    if name in _LAZY:
        module, attr = _LAZY[name]
        mod = importlib.import_module(module)
        return mod if attr is None else getattr(mod, attr)
    raise AttributeError(f"module 'kmfjax' has no attribute {name!r}")


__all__ = ["dq", "regression", "RegressionConfig", "dqreg", "dqreg_fused", "__version__", *_dq_all, *_LAZY]
