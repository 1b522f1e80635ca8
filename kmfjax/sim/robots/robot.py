"""A robot: an MJCF model plus its control-point sites and actuated joints.

The controller never sees a ``Robot``'s joints; only the plant
(``kmfjax.sim.plant``) uses them. ``Robot`` holds the compiled ``mujoco.MjModel``
(host side); ``kmfjax.sim.plant.make_plant`` puts it on the device with MJX.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """An MJCF robot with named control points.

    Attributes:
      name: a label.
      xml: the MJCF text it was compiled from.
      model: the compiled ``mujoco.MjModel``.
      sites: control-point site names, base to tip (the last is the end
        effector, the paper's point ``n``).
      joints: names of the actuated joints, in actuator order (``m`` of them).
      actuator: ``"position"`` or ``"motor"``: what the actuators take.
    """

    name: str
    xml: str
    model: mujoco.MjModel
    sites: tuple[str, ...]
    joints: tuple[str, ...]
    actuator: str = "position"

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def n_points(self) -> int:
        return len(self.sites)

    @property
    def site_ids(self) -> np.ndarray:
        return np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, s) for s in self.sites])

    @property
    def qpos_adr(self) -> np.ndarray:
        """qpos address of each actuated joint, ``(m,)``."""
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joints]
        return np.array([self.model.jnt_qposadr[i] for i in ids])

    @property
    def joint_range(self) -> np.ndarray:
        """``(m, 2)`` joint ranges; unlimited joints get ``[-inf, inf]``."""
        out = []
        for j in self.joints:
            i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)
            lo, hi = self.model.jnt_range[i]
            out.append((lo, hi) if lo < hi else (-np.inf, np.inf))
        return np.array(out, dtype=float)

    def assignment(self) -> np.ndarray:
        """``S (n, m)``: 1 where actuated joint ``j`` moves control point ``i`` (read from the model)."""
        model = self.model
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        ids = self.site_ids
        base = data.site_xpos[ids].copy(), data.site_xmat[ids].copy()
        S = np.zeros((len(ids), len(self.joints)))
        for j, adr in enumerate(self.qpos_adr):
            data.qpos[:] = model.qpos0
            data.qpos[adr] += 0.1
            mujoco.mj_kinematics(model, data)
            S[:, j] = (np.abs(data.site_xpos[ids] - base[0]).max(axis=1) > 1e-9) | (
                np.abs(data.site_xmat[ids] - base[1]).max(axis=1) > 1e-9
            )
        return S

    def with_sites(self, sites: Sequence[str]) -> "Robot":
        """The same robot with another choice of control points (validated)."""
        return _validated(dataclasses.replace(self, sites=tuple(sites)))

    def all_sites(self) -> list[str]:
        return [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(self.model.nsite)]

    def site_poses(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Host-side (C MuJoCo) world poses of the control points at joint vector ``q``.

        Returns ``(xpos (n, 3), xmat (n, 3, 3))``. For tests and target making;
        the plant uses MJX.
        """
        data = mujoco.MjData(self.model)
        data.qpos[self.qpos_adr] = np.asarray(q, dtype=float)
        mujoco.mj_kinematics(self.model, data)
        ids = self.site_ids
        return data.site_xpos[ids].copy(), data.site_xmat[ids].reshape(-1, 3, 3).copy()


def _validated(robot: Robot) -> Robot:
    model = robot.model
    if model.nu == 0:
        raise ValueError(f"robot {robot.name!r} has no actuators; the controller needs at least one")
    if len(robot.sites) == 0:
        raise ValueError(f"robot {robot.name!r}: choose at least one control-point site")
    if len(set(robot.sites)) != len(robot.sites):
        dup = sorted({s for s in robot.sites if robot.sites.count(s) > 1})
        raise ValueError(f"robot {robot.name!r}: duplicate control-point site(s) {dup}")
    known = set(robot.all_sites())
    for s in robot.sites:
        if s not in known:
            raise ValueError(
                f"robot {robot.name!r} has no site named {s!r}; its sites are {sorted(known)}"
            )
    # Every control point must be moved by some actuated joint.
    moved = robot.assignment().any(axis=1)
    for s, ok in zip(robot.sites, moved):
        if not ok:
            raise ValueError(f"robot {robot.name!r}: no actuated joint moves control-point site {s!r}")
    return robot


def _actuated_joints(model: mujoco.MjModel) -> tuple[str, ...]:
    names = []
    for a in range(model.nu):
        if model.actuator_trntype[a] != int(mujoco.mjtTrn.mjTRN_JOINT):
            raise ValueError(f"actuator {a} does not act on a joint; only joint actuators are supported")
        j = model.actuator_trnid[a, 0]
        jtype = model.jnt_type[j]
        if jtype not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"actuated joint {j} is not a hinge or slide joint")
        names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint#{j}")
    return tuple(names)


def _actuator_kind(model: mujoco.MjModel) -> str:
    # A position servo has a bias (-kp * q); a motor has none.
    biased = np.abs(model.actuator_biasprm[:, 1]).max() > 0 if model.nu else False
    return "position" if biased else "motor"


def from_xml(xml: str, sites: Sequence[str], name: str = "robot") -> Robot:
    """A ``Robot`` from MJCF text; ``sites`` are the control points (validated)."""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        raise ValueError(f"robot {name!r}: the MJCF does not compile: {e}") from None
    robot = Robot(
        name=name,
        xml=xml,
        model=model,
        sites=tuple(sites),
        joints=_actuated_joints(model),
        actuator=_actuator_kind(model),
    )
    return _validated(robot)


def load(path, sites: Sequence[str], name: str | None = None) -> Robot:
    """A ``Robot`` from a user's MJCF file with named sites.

    ``sites`` names the control points, base to tip. Errors name the file or
    the site: a file that does not exist or parse, a missing site, a model
    without actuators, a site that no actuated joint moves.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"MJCF file {str(path)!r} does not exist")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as e:
        raise ValueError(f"MJCF file {str(path)!r} does not parse: {e}") from None
    robot = Robot(
        name=name or path.stem,
        xml=path.read_text(),
        model=model,
        sites=tuple(sites),
        joints=_actuated_joints(model),
        actuator=_actuator_kind(model),
    )
    return _validated(robot)
