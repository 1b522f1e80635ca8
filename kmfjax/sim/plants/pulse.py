"""``plant=pulse``: the paper's Eq. 18 in torque mode.

``b`` is a torque magnitude, applied as ``+b`` for the first half of the ``substeps`` physics steps and ``-b``
for the second half (then 0): the joint moves and stops. The command kept is the sum of the pulses. Needs a
robot with torque motors (``robot.actuator=motor``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.sim._mjx import mjx
from kmfjax.sim.plants.joints import JointMode
from kmfjax.sim.plants.protocol import PlantState, register_plant

__all__ = ["Pulse", "PULSE"]


class Pulse(JointMode):
    name = "pulse"
    actuator = "motor"
    needs_note = " (Eq. 18)"

    def actuate(self, plant, state, b, opening):
        half = jnp.maximum(plant.substeps // 2, 1)

        def pulse(i, d):
            s = jnp.where(i < half, 1.0, -1.0)
            return mjx.step(plant.model, d.replace(ctrl=(s * b).astype(d.ctrl.dtype)))

        data = jax.lax.fori_loop(0, plant.substeps, pulse, state.data)
        data = data.replace(ctrl=jnp.zeros_like(data.ctrl))
        return PlantState(data=data, command=state.command + b, unsettled=state.unsettled)


PULSE = register_plant(Pulse())
