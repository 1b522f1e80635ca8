"""Layer 2, the controllers: the controller interface, the episode contract, and the algorithms.

What a controller is (``Controller``: pure ``init``/``step`` over its own state) and what every
controller shares (``episode``: the ``Status`` an episode's state carries, phases and failure
reasons; ``termination``: what one tracker frame means; ``memory``; ``regression``), then the
controllers themselves: ``kmf`` (the KMF multi-point controller), ``baselines`` (Broyden, DLS).
Registered by name in ``registry``. Imports only ``kmfjax.dq`` (and JAX).
"""

from kmfjax.control.episode import DONE, PHASES, REASONS  # noqa: F401
from kmfjax.control.registry import (  # noqa: F401
    SHARED,
    Aux,
    Controller,
    ControllerConfig,
    ControllerSpec,
    build,
    get,
    names,
    register,
    spec_of,
)

__all__ = ["Controller", "ControllerConfig", "ControllerSpec", "Aux", "register", "get", "names", "build", "spec_of",
           "SHARED", "PHASES", "REASONS", "DONE"]
