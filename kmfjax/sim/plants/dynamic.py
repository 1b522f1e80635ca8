"""``plant=dynamic``: MJX position servos track the commanded positions.

Each command runs ``substeps`` physics steps (a ``lax.fori_loop`` over ``mjx.step``); gravity, damping,
friction loss, armature and the servo gain are configurable (``kmfjax.sim.plant.PlantConfig``). The servos take
time to settle: the controller waits for settled frames before it stops, and the episode runs on after its stop
until the pose has settled, where it is judged. Needs a robot with position servos.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from kmfjax.sim._mjx import mjx
from kmfjax.sim.plants.joints import JointMode
from kmfjax.sim.plants.protocol import PlantState, register_plant

__all__ = ["Dynamic", "DYNAMIC"]


class Dynamic(JointMode):
    name = "dynamic"
    settles = True
    actuator = "position"

    def at_rest(self, data, q0):
        return data.replace(ctrl=q0.astype(data.ctrl.dtype))

    def actuate(self, plant, state, b, opening):
        command = jnp.clip(state.command + b, plant.joint_range[:, 0], plant.joint_range[:, 1])
        data = state.data.replace(ctrl=command.astype(state.data.ctrl.dtype))
        data = jax.lax.fori_loop(0, plant.substeps, lambda _, d: mjx.step(plant.model, d), data)
        # Site poses of the final state (mjx.step leaves them at the pre-step positions).
        data = mjx.kinematics(plant.model, data)
        return PlantState(data=data, command=command, unsettled=state.unsettled)


DYNAMIC = register_plant(Dynamic())
