"""What the three joint plants share: a robot whose actuators drive joints, and the check of its settings."""

from __future__ import annotations

import numpy as np

from kmfjax.sim.plants.protocol import PlantMode

__all__ = ["JointMode"]


class JointMode(PlantMode):
    """A mode for robots whose actuators drive joints (``Robot.drives == "joints"``); a command is a pose.

    ``actuator``: the kind of actuator the mode needs (``"motor"``: torque motors, ``"position"``: position
    servos; ``None``: any)."""

    actuator: str | None = None

    def serves(self, robot) -> bool:
        return getattr(robot, "drives", "joints") == "joints"

    def check_robot(self, config, robot) -> None:
        """The mode needs the robot's kind of actuator, ``kp`` needs servos and ``joint_limit`` must leave every
        joint a range."""
        drives = getattr(robot, "drives", "joints")
        if not self.serves(robot):
            raise ValueError(f"plant.mode: {self.name!r} cannot serve robot {robot.name!r}: its actuators drive "
                             f"{drives}, not joints, so a command is not a pose: plant=quasistatic")
        has = {"motor": "torque motors", "position": "position servos"}.get(robot.actuator, repr(robot.actuator))
        if self.actuator is not None and robot.actuator != self.actuator:
            needs = {"motor": "needs torque motors", "position": "needs position servos"}[self.actuator]
            raise ValueError(f"plant.mode: {self.name!r}{self.needs_note} {needs}; robot {robot.name!r} has {has}"
                             f"; a DH robot is built with them by robot.actuator={self.actuator}")
        if config.kp is not None and robot.actuator != "position":
            raise ValueError(f"plant.kp: applies to position servos; robot {robot.name!r} has {has}")
        if config.joint_limit is not None:
            jr = np.asarray(robot.joint_range, dtype=float)
            lim = config.joint_limit
            if np.any(np.maximum(jr[:, 0], -lim) > np.minimum(jr[:, 1], lim)):
                raise ValueError(f"plant.joint_limit: {lim} leaves no range for some joints of {robot.name!r}")

    #: Said after the mode's name in the actuator message (pulse: `` (Eq. 18)``).
    needs_note: str = ""
