"""A sequential NumPy + SciPy + C MuJoCo implementation of the KMF controller.

The baseline of the speed comparison (``experiments/bench.py``): what one would
write without the engine. ``dq`` holds float64 NumPy dual quaternions (also
the test suite's oracles), ``kmf`` the controller and the kinematic plant.
"""

from . import dq
from .kmf import KinematicArm, fused_regression, run_episode, run_episodes

__all__ = ["dq", "KinematicArm", "fused_regression", "run_episode", "run_episodes"]
