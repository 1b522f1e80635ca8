"""The plant modes, one module each behind one protocol (``protocol.PlantMode``), registered by name.

- ``kinematic``: joint positions follow the commands exactly (the paper's setting);
- ``dynamic``: MJX position servos track the commands for ``substeps`` physics steps;
- ``pulse``: the paper's Eq. 18 in torque mode;
- ``quasistatic``: a tendon robot settles under each command (``settle``: its physics).

A plant of one's own is one module that subclasses ``PlantMode`` and calls ``register_plant``, and one YAML
(``conf/plant/<name>.yaml`` with ``mode: <name>`` and ``module: <the module>``, which the plan imports first).
"""

from kmfjax.sim.plants.protocol import (Plant, PlantMode, PlantState, plant_mode, plant_modes, register_plant,
                                        result_columns)
from kmfjax.sim.plants import kinematic, dynamic, pulse, quasistatic  # noqa: F401  (register the built-in modes)

__all__ = ["Plant", "PlantState", "PlantMode", "register_plant", "plant_mode", "plant_modes", "result_columns"]
