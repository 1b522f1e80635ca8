"""Layer 2, the controllers: the controller interface, the episode contract, and the algorithms.

What a controller is (``interface``: ``Controller``, pure ``init``/``step`` over its own state), the
episode contract (``bookkeeping``: the ``Status`` every state carries and ``episode_step``, the one
shared step), what every controller shares (``episode``: phases, failure reasons;
``stepping``: the intermediate target; ``termination``: what one tracker frame means; ``memory``; ``regression``), then the
controllers themselves: ``kmf`` (the KMF multi-point controller), ``baselines`` (Broyden, DLS).
Registered by name in ``registry``. Imports only ``kmfjax.dq`` (and JAX).
"""

from kmfjax.control.bookkeeping import Status, episode_step, init_status  # noqa: F401
from kmfjax.control.episode import DONE, PHASES, REASONS, EpisodeSettings  # noqa: F401
from kmfjax.control.interface import Init, Step  # noqa: F401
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

__all__ = ["Controller", "ControllerConfig", "ControllerSpec", "Aux", "Init", "Step", "Status", "init_status",
           "episode_step", "register", "get", "names", "build", "spec_of", "SHARED", "EpisodeSettings", "PHASES", "REASONS",
           "DONE"]
