"""Layer 3, the simulated world a controller is run against: the robot (``robots``: DH tables and
MJCF), the plant on MJX (``plant``: ``reset``, ``observe``, ``actuate``), the tracker (``tracker``:
noise, dropouts) and the tasks (``targets``). Imports ``kmfjax.dq`` and ``kmfjax.control`` only.
"""
