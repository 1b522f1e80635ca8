"""kmfjax: a JAX batch experiment engine for the kinematic-model-free controller.

The public surface is re-exported here; see ``kmfjax.dq`` for the
dual-quaternion kernels (quaternions ``[w, x, y, z]``, DQs ``[real, dual]``).
"""

from . import _xla_flags  # noqa: F401  (must run before JAX starts a backend)
from . import dq, regression
from .dq import *  # noqa: F401,F403  (curated by kmfjax.dq.__all__)
from .dq import __all__ as _dq_all
from .regression import RegressionConfig, dqreg, dqreg_fused

__version__ = "0.1.0"

__all__ = ["dq", "regression", "RegressionConfig", "dqreg", "dqreg_fused", "__version__", *_dq_all]
