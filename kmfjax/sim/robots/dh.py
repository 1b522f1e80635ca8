"""Denavit-Hartenberg tables: parsing, forward kinematics, and MJCF generation.

A DH row is a mapping with keys ``d``, ``theta`` (offset), ``a``, ``alpha``,
``type`` (``revolute`` or ``prismatic``) and ``range`` ``[min, max]`` (radians
or metres; default ``[-pi, pi]`` for a revolute joint), or ``range: null`` for a continuous
revolute joint (no limit: the plant never clips it, as in the paper's simulation, which lists
joint limits as future work; docs/far-targets.md shows what a ``[-pi, pi]`` limit does to Table 4's
task 3). Angles may be numbers or strings such as ``"pi/2"``, ``"-pi/2"``,
``"0.5*pi"``, ``"90deg"``. Two conventions:

- ``standard`` (default, the paper's Table 1):
  ``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, joint ``i`` acting about
  (revolute) or along (prismatic) the z axis of frame ``i-1``;
- ``modified`` (Craig, as Franka publishes the Panda):
  ``T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)`` with the row's
  ``a``/``alpha`` being ``a_{i-1}``/``alpha_{i-1}``.

The generated MJCF has one body per link (``link1`` ... ``linkN``), joints
``joint1`` ... ``jointN``, one site at the end of every link
(``link1_end`` ... ``linkN_end``: the origin of DH frame ``i``), an optional
fixed ``tool`` site, capsule geoms, small masses and one actuator per joint
(``act1`` ... ``actN``; position servos or torque motors).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

_ANGLE = re.compile(r"^\s*([+-]?)\s*(\d*\.?\d*)\s*\*?\s*pi\s*(?:/\s*(\d+\.?\d*))?\s*$")
_DEG = re.compile(r"^\s*([+-]?\d*\.?\d+)\s*deg\s*$")


def parse_angle(value, where: str = "angle") -> float:
    """A number, or a string ``"[+-][c][*]pi[/n]"`` or ``"<x>deg"``, in radians."""
    if isinstance(value, bool):
        raise ValueError(f"{where}: expected a number or an expression like 'pi/2', got {value!r}")
    if isinstance(value, (int, float, np.floating, np.integer)):
        return float(value)
    if isinstance(value, str):
        m = _ANGLE.match(value)
        if m:
            sign = -1.0 if m.group(1) == "-" else 1.0
            coef = float(m.group(2)) if m.group(2) not in ("", ".") else 1.0
            den = float(m.group(3)) if m.group(3) else 1.0
            return sign * coef * math.pi / den
        m = _DEG.match(value)
        if m:
            return math.radians(float(m.group(1)))
        try:
            return float(value)
        except ValueError:
            pass
    raise ValueError(f"{where}: expected a number or an expression like 'pi/2' or '90deg', got {value!r}")


@dataclasses.dataclass(frozen=True)
class DHRow:
    """One link: ``d``, ``theta`` offset, ``a``, ``alpha``, joint type and range."""

    d: float = 0.0
    theta: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    type: str = "revolute"
    range: tuple[float, float] = (-math.pi, math.pi)  # (-inf, inf): a continuous joint

    @property
    def continuous(self) -> bool:
        return not (math.isfinite(self.range[0]) and math.isfinite(self.range[1]))


_ROW_KEYS = {"d", "theta", "a", "alpha", "type", "range"}


def parse_row(row, index: int) -> DHRow:
    """Validate one DH row (a mapping or a ``DHRow``); errors name the row and key."""
    where = f"robot.dh[{index}]"
    if isinstance(row, DHRow):
        row = dataclasses.asdict(row)
    if not isinstance(row, Mapping):
        raise ValueError(f"{where}: expected a mapping with keys {sorted(_ROW_KEYS)}, got {row!r}")
    unknown = set(row) - _ROW_KEYS
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_ROW_KEYS)}")
    jtype = str(row.get("type", "revolute"))
    if jtype not in ("revolute", "prismatic"):
        raise ValueError(f"{where}: type must be 'revolute' or 'prismatic', got {jtype!r}")
    vals = {}
    for key in ("d", "theta", "a", "alpha"):
        v = row.get(key, 0.0)
        vals[key] = parse_angle(v, f"{where}.{key}") if key in ("theta", "alpha") else _number(v, f"{where}.{key}")
    rng = row.get("range", (-math.pi, math.pi) if jtype == "revolute" else (-0.1, 0.1))
    if rng is None:  # a continuous joint
        rng = (-math.inf, math.inf)
    if not isinstance(rng, Sequence) or isinstance(rng, str) or len(rng) != 2:
        raise ValueError(f"{where}.range: expected [min, max], got {rng!r}")
    lo, hi = (parse_angle(x, f"{where}.range") for x in rng)
    if not lo <= hi:
        raise ValueError(f"{where}.range: min must be <= max, got [{lo}, {hi}]")
    if (lo, hi) == (-math.inf, math.inf) and jtype != "revolute":
        raise ValueError(f"{where}.range: only a revolute joint may be continuous (range: null)")
    return DHRow(type=jtype, range=(lo, hi), **vals)


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        try:
            return float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: expected a number, got {v!r}") from None
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{where}: must be finite, got {v}")
    return v


def parse_table(table) -> list[DHRow]:
    """Validate a whole table (a sequence of rows). At least one row."""
    if isinstance(table, (str, bytes)) or not isinstance(table, Sequence) or len(table) == 0:
        raise ValueError(f"a DH table is a non-empty list of rows, got {table!r}")
    return [parse_row(r, i) for i, r in enumerate(table)]


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _tz(d):
    T = np.eye(4)
    T[2, 3] = d
    return T


def _tx(a):
    T = np.eye(4)
    T[0, 3] = a
    return T


def fk(rows: Sequence[DHRow], q, convention: str = "standard") -> list[np.ndarray]:
    """Float64 NumPy forward kinematics: the 4x4 world pose of every DH frame 1..N."""
    T = np.eye(4)
    out = []
    for row, qi in zip(rows, np.asarray(q, dtype=float)):
        theta = row.theta + (qi if row.type == "revolute" else 0.0)
        d = row.d + (qi if row.type == "prismatic" else 0.0)
        if convention == "standard":
            T = T @ _rz(theta) @ _tz(d) @ _tx(row.a) @ _rx(row.alpha)
        else:
            T = T @ _rx(row.alpha) @ _tx(row.a) @ _rz(theta) @ _tz(d)
        out.append(T.copy())
    return out


def _quat_of(T: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of the rotation block of a 4x4 transform."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3]).reshape(9))
    return q


def _fmt(v) -> str:
    return " ".join(f"{x:.12g}" for x in np.asarray(v, dtype=float).reshape(-1))


def mjcf_from_dh(
    rows: Sequence[DHRow],
    *,
    name: str = "dh_robot",
    convention: str = "standard",
    tool: Mapping | None = None,
    gravity: bool = False,
    contacts: bool = False,
    actuator: str = "position",
    kp: float = 1e5,
    damping: float = 200.0,
    armature: float = 0.0,
    frictionloss: float = 0.0,
    timestep: float = 0.002,
    link_radius: float = 0.01,
    link_mass: float = 0.1,
    limited: bool = False,
) -> str:
    """MJCF XML of a DH chain (see the module docstring for names).

    ``actuator``: ``"position"`` (servo with gain ``kp`` tracking a commanded
    joint position) or ``"motor"`` (torque; the Eq. 18 pulse mode).
    ``limited``: whether MuJoCo enforces joint ranges with constraints (off
    by default: the plant clips commands to the range, which is much faster
    in MJX, docs/design.md section 6). ``tool``: optional fixed transform after the
    last frame, ``{d, a, alpha, theta}`` in the same convention, with a site
    ``tool``.
    """
    if convention not in ("standard", "modified"):
        raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")
    if actuator not in ("position", "motor"):
        raise ValueError(f"actuator must be 'position' or 'motor', got {actuator!r}")
    rows = list(rows)
    n = len(rows)
    lines = [f'<mujoco model="{name}">']
    lines.append('  <compiler angle="radian" autolimits="true"/>')
    grav = "0 0 -9.81" if gravity else "0 0 0"
    lines.append(f'  <option timestep="{timestep:g}" integrator="Euler" gravity="{grav}"/>')
    flags = [] if contacts else ['contact="disable"']
    if flags:
        lines[-1] = lines[-1][:-2] + f'><flag {" ".join(flags)}/></option>'
    lines.append("  <default>")
    lines.append(
        f'    <joint damping="{damping:g}" armature="{armature:g}" frictionloss="{frictionloss:g}"/>'
    )
    lines.append(f'    <geom type="capsule" size="{link_radius:g}" rgba="0.3 0.5 0.8 1"/>')
    lines.append('    <site size="0.008" rgba="1 0.3 0.2 1"/>')
    lines.append("  </default>")
    lines.append("  <worldbody>")
    indent = "    "
    depth = 0
    placement = np.eye(4)  # transform from the parent body frame to this body's frame
    for i, row in enumerate(rows, start=1):
        if convention == "modified":
            placement = placement @ _rx(row.alpha) @ _tx(row.a)
        pos, quat = placement[:3, 3], _quat_of(placement)
        pad = indent + "  " * depth
        lines.append(f'{pad}<body name="link{i}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
        lo, hi = row.range
        jt = "hinge" if row.type == "revolute" else "slide"
        lim = ' limited="false"' if row.continuous else f' range="{lo:.12g} {hi:.12g}" limited="{str(limited).lower()}"'
        lines.append(f'{pad}  <joint name="joint{i}" type="{jt}" axis="0 0 1"{lim}/>')
        # The rest of this link's transform, in its (joint-moved) body frame.
        if convention == "standard":
            rest = _rz(row.theta) @ _tz(row.d) @ _tx(row.a) @ _rx(row.alpha)
        else:
            rest = _rz(row.theta) @ _tz(row.d)
        end = rest[:3, 3]
        inertia_pos = 0.5 * end
        lines.append(
            f'{pad}  <inertial pos="{_fmt(inertia_pos)}" mass="{link_mass:g}" diaginertia="1e-4 1e-4 1e-4"/>'
        )
        if np.linalg.norm(end) > 1e-9:
            lines.append(f'{pad}  <geom fromto="0 0 0 {_fmt(end)}" mass="0"/>')
        lines.append(f'{pad}  <site name="link{i}_end" pos="{_fmt(end)}" quat="{_fmt(_quat_of(rest))}"/>')
        placement = rest
        depth += 1
    if tool is not None:
        trow = parse_row(dict(tool), n)
        if convention == "standard":
            tT = placement @ _rz(trow.theta) @ _tz(trow.d) @ _tx(trow.a) @ _rx(trow.alpha)
        else:
            tT = placement @ _rx(trow.alpha) @ _tx(trow.a) @ _rz(trow.theta) @ _tz(trow.d)
        pad = indent + "  " * depth
        lines.append(f'{pad}<site name="tool" pos="{_fmt(tT[:3, 3])}" quat="{_fmt(_quat_of(tT))}"/>')
    for d in range(depth - 1, -1, -1):
        lines.append(indent + "  " * d + "</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    for i, row in enumerate(rows, start=1):
        if actuator == "position":
            lo, hi = row.range
            ctrl = ' ctrllimited="false"' if row.continuous else f' ctrlrange="{lo:.12g} {hi:.12g}"'
            lines.append(f'    <position name="act{i}" joint="joint{i}" kp="{kp:g}"{ctrl}/>')
        else:
            lines.append(f'    <motor name="act{i}" joint="joint{i}" gear="1"/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines)
