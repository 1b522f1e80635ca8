"""``plant=kinematic``, the paper's setting: joint positions follow the commands exactly.

Joint-position commands (as in the Robotics Toolbox): joint positions = commanded positions clipped to the joint
ranges; ``mjx.kinematics`` gives the site poses. No physics runs, and the start pose comes from the engine's
opening iteration, so the compiled program holds MJX's kinematics once.
"""

from __future__ import annotations

import jax.numpy as jnp

from kmfjax.sim.plants.joints import JointMode
from kmfjax.sim.plants.protocol import PlantState, kinematics, register_plant

__all__ = ["Kinematic", "KINEMATIC"]


class Kinematic(JointMode):
    name = "kinematic"
    opening = True
    steps_physics = False

    def actuate(self, plant, state, b, opening):
        command = jnp.clip(state.command + b, plant.joint_range[:, 0], plant.joint_range[:, 1])
        return PlantState(data=kinematics(plant, state.data, command), command=command, unsettled=state.unsettled)


KINEMATIC = register_plant(Kinematic())
