"""Layer 3 (beside ``control``, over ``dq``), the simulated world a controller is run against: the
robot (``robots``: DH tables and MJCF), the plant on MJX (``plant``: ``reset``, ``observe``,
``actuate``; its modes, one module each behind one protocol: ``plants``), the tracker (``tracker``: noise, dropouts) and the tasks (``targets``). Imports ``kmfjax.dq`` only: ``kmfjax.control`` is its
sibling, and neither imports the other.
"""
