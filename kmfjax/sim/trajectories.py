"""Moving targets for trajectory tracking: one target DQ per control point and step.

A path for one episode is an array ``(T, n, 8)``: for every step ``t = 0 .. T-1`` one unit pose DQ
(layout ``[real w x y z, dual w x y z]``, ``r + eps/2 t r``, as in ``kmfjax.dq``) per control point.
Every builder is pure JAX with static shapes: ``T`` (and ``shape``) are Python values, the arrays may
be traced; ``jax.jit`` them with ``static_argnames=("shape", "T")`` / ``("T",)`` and ``jax.vmap``
them over episodes (a leading batch axis on the array arguments).

- ``shape_path``: every point runs the same planar shape about its own centre pose, in phase:

  - ``circle`` (radius ``a``), ``ellipse`` (semi-axes ``a`` along ``u``, ``b`` along ``v``) and
    ``figure_eight`` (lemniscate of Gerono ``a sin(phi) u + b sin(phi) cos(phi) v``) are closed
    curves run at a constant speed along the curve, ``speed[0]`` metres per step, with the rotation
    held at the centre's. The circle uses ``phi = s / a``; the ellipse and the figure eight invert
    a dense table of cumulative chord length (``_TABLE`` samples of one period) with ``jnp.interp``
    and refine ``phi`` by one Newton step on the arc length.
  - ``line``: out and back on the segment ``centre -/+ a u`` (a triangle wave in the arc length),
    the rotation turning by ``turn`` radians about the plane's normal ``u x v`` (world frame) in
    proportion, from the centre's rotation at the segment's start to ``R(normal, turn) r_centre``
    at its end. One leg takes ``max(2 a / speed[0], |turn| / speed[1])`` steps.

- ``waypoint_path``: ScLERP (``kmfjax.dq.sclerp``) from way-point to way-point, each segment timed
  so that the point that moves farthest moves at the set speed.
- ``path_speed``: per step and point, the translation (m) and rotation angle (rad) between
  consecutive poses, for checks and for the caller.
- ``check_path_settings``: validation of the config's ``task.*`` values (mm and degrees).

``speed`` is ``(2,)`` ``[metres per step, radians per step]``; ``size`` is ``(2,)`` ``[a, b]`` metres;
``plane`` is ``(2, 3)``, two orthonormal world-frame vectors ``(u, v)``.
"""

from __future__ import annotations

import math
import numbers

import jax.numpy as jnp

from kmfjax.dq import dq_from_pose, dq_translation, qconj, qmul, sclerp

__all__ = ["SHAPES", "check_path_settings", "path_speed", "shape_path", "waypoint_path"]

#: The shapes of ``shape_path``; the config's ``task.shape`` also takes ``"waypoints"``.
SHAPES = ("circle", "ellipse", "figure_eight", "line")

_TABLE = 2048  # samples of one period in the arc-length table of the ellipse and the figure eight
_MIN_STEPS = 1e-6  # floor of a way-point segment's duration (steps) where it divides


def _dtype(x):
    x = jnp.asarray(x)
    return x.dtype if jnp.issubdtype(x.dtype, jnp.floating) else jnp.result_type(float)


def _unit(x):
    """``x / |x|`` along the last axis; 0 stays 0."""
    n2 = jnp.sum(x * x, axis=-1, keepdims=True)
    return jnp.where(n2 > 0, x / jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)


def _plane(plane):
    """Re-orthonormalised ``(u, v, normal)``, each ``(3,)``, from ``plane (2, 3)``."""
    u = _unit(plane[0])
    v = _unit(plane[1] - jnp.dot(plane[1], u) * u)
    return u, v, _unit(jnp.cross(u, v))


def _steps(dist, rate):
    """Steps to cover ``dist >= 0`` at ``rate`` per step: 0 for no distance, ``inf`` for no rate."""
    return jnp.where(dist > 0, dist / jnp.where(dist > 0, rate, 1.0), 0.0)


def _rot_angle(ra, rb):
    """Rotation angle (rad, in ``[0, pi]``) from ``ra`` to ``rb``, ``(..., 4)`` each; sign-invariant."""
    rel = qmul(qconj(ra), rb)
    vec = jnp.sqrt(jnp.sum(rel[..., 1:] ** 2, axis=-1))
    return 2.0 * jnp.arctan2(vec, jnp.abs(rel[..., 0]))


def _curve(shape: str, phi, a, b):
    """Coefficients ``(..., 2)`` on ``(u, v)`` of the closed curve ``shape`` at angle ``phi (...)``."""
    if shape == "circle":
        x, y = a * jnp.cos(phi), a * jnp.sin(phi)
    elif shape == "ellipse":
        x, y = a * jnp.cos(phi), b * jnp.sin(phi)
    else:  # figure_eight: lemniscate of Gerono, through the centre at phi = 0
        x, y = a * jnp.sin(phi), b * jnp.sin(phi) * jnp.cos(phi)
    return jnp.stack([x, y], axis=-1)


def _curve_speed(shape: str, phi, a, b):
    """``|d curve / d phi|`` ``(...)`` of the ellipse or the figure eight."""
    if shape == "ellipse":
        x, y = -a * jnp.sin(phi), b * jnp.cos(phi)
    else:
        x, y = a * jnp.cos(phi), b * jnp.cos(2.0 * phi)
    return jnp.sqrt(x * x + y * y)


def _closed_curve(shape: str, s, a, b):
    """``(T, 2)`` plane coefficients at arc lengths ``s (T,)`` (wrapped over periods).

    Ellipse and figure eight: ``phi`` from the cumulative chord table by ``jnp.interp``, then one
    Newton step on the arc length within the table's cell (trapezoid rule of ``|p'(phi)|``): the
    linear interpolation alone makes the speed ripple by up to ~5e-4 relative with ``_TABLE``
    samples, the Newton step leaves ~1e-5 (measured in float64 for sizes 1-20 cm, 0.5-2 mm/step).
    """
    if shape == "circle":
        return _curve(shape, s / jnp.where(a > 0, a, 1.0), a, b)
    phis = jnp.linspace(0.0, 2.0 * jnp.pi, _TABLE + 1, dtype=s.dtype)
    pts = _curve(shape, phis, a, b)
    seg = jnp.sqrt(jnp.sum(jnp.diff(pts, axis=0) ** 2, axis=-1))
    cum = jnp.concatenate([jnp.zeros(1, s.dtype), jnp.cumsum(seg)])
    length = cum[-1]
    s_mod = jnp.where(length > 0, jnp.mod(s, jnp.where(length > 0, length, 1.0)), 0.0)
    phi = jnp.interp(s_mod, cum, phis)
    i = jnp.clip(jnp.searchsorted(cum, s_mod, side="right") - 1, 0, _TABLE - 1)
    rate = _curve_speed(shape, phi, a, b)
    s_phi = cum[i] + (phi - phis[i]) * 0.5 * (_curve_speed(shape, phis[i], a, b) + rate)
    phi = phi - jnp.where(rate > 0, (s_phi - s_mod) / jnp.where(rate > 0, rate, 1.0), 0.0)
    return _curve(shape, phi, a, b)


def shape_path(center, shape: str, T: int, speed, size, plane, turn=0.0):
    """The path ``(T, n, 8)`` of every point running ``shape`` about its own centre.

    ``center (n, 8)``: unit DQs, the centre pose of each point's path; ``shape``: one of ``SHAPES``
    (static); ``T``: steps (static); ``speed (2,)`` ``[m/step, rad/step]``; ``size (2,)`` ``[a, b]``
    metres; ``plane (2, 3)``: ``(u, v)``, orthonormal world-frame vectors (re-orthonormalised here);
    ``turn ()``: radians, the line's turn about ``u x v`` (the other shapes ignore it).

    Step 0 is at ``phi = 0``: the circle and the ellipse start at ``centre + a u``, the figure eight
    at the centre, the line at ``centre - a u``. The closed curves move ``speed[0]`` metres along the
    curve per step (the chord of a step is a little shorter where the curve bends) and keep the
    centre's rotation; the line moves at whichever of ``speed`` binds, the other proportionally
    slower. Every point gets the same world-frame offset, added to its centre's position; the
    rotation keeps the centre's sign. ``a = 0`` (and ``turn = 0`` for the line) is a constant path.
    """
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {list(SHAPES)}, got {shape!r}")
    dtype = _dtype(center)
    center = jnp.asarray(center, dtype)
    speed = jnp.asarray(speed, dtype)
    a, b = jnp.asarray(size, dtype)[0], jnp.asarray(size, dtype)[1]
    u, v, normal = _plane(jnp.asarray(plane, dtype))
    turn = jnp.asarray(turn, dtype)
    steps = jnp.arange(int(T), dtype=dtype)
    rot = center[..., :4]  # (n, 4)
    pos = dq_translation(center)  # (n, 3)
    if shape == "line":
        leg = jnp.maximum(_steps(2.0 * a, speed[0]), _steps(jnp.abs(turn), speed[1]))
        moving = leg > 0
        x = jnp.mod(steps / jnp.where(moving, leg, 1.0), 2.0)
        tau = jnp.where(moving, 1.0 - jnp.abs(1.0 - x), 0.0)  # (T,): 0 -> 1 -> 0 -> ...
        offset = ((2.0 * tau - 1.0) * a)[:, None] * u  # (T, 3)
        half = 0.5 * turn * tau
        spin = jnp.concatenate([jnp.cos(half)[:, None], jnp.sin(half)[:, None] * normal], axis=-1)
        rots = qmul(spin[:, None, :], rot[None])  # (T, n, 4), world-frame turn
    else:
        coef = _closed_curve(shape, steps * speed[0], a, b)  # (T, 2)
        offset = coef[:, :1] * u + coef[:, 1:] * v
        rots = jnp.broadcast_to(rot, (int(T),) + rot.shape)
    return dq_from_pose(pos[None] + offset[:, None, :], rots)


def waypoint_path(waypoints, T: int, speed):
    """ScLERP through ``waypoints (K, n, 8)`` (unit DQs, ``K >= 2``, in order) -> ``(T, n, 8)``.

    ``T``: steps (static); ``speed (2,)`` ``[m/step, rad/step]``. Segment ``k`` (way-point ``k`` to
    ``k + 1``) lasts ``d_k = max_i max(|t_i,k+1 - t_i,k| / speed[0], angle_i / speed[1])`` steps,
    with ``angle_i`` the rotation angle between the two way-points of point ``i``; step ``t`` with
    ``cum_k <= t < cum_k+1`` (``cum_k = d_0 + ... + d_k-1``) is ``sclerp`` at
    ``u = (t - cum_k) / max(d_k, _MIN_STEPS)`` of each point's segment (a repeated way-point is a
    segment of no duration, never selected, that divides by no zero); past the last way-point the
    path holds it. So the path is at way-point ``k`` at time ``cum_k`` (when that is a whole step)
    and the point that moves farthest moves at the set speed: exactly so for its
    rotation angle and for a translation without rotation. Along a screw that rotates, the
    position follows a helix, and the bound is on its chord ``|t_k+1 - t_k|``: the chord of one
    step is slightly longer than ``speed[0]``, by at most about ``theta_k^2 / 24`` relative for a
    segment rotating by ``theta_k`` (the pitch-free case; 0.4% at 0.3 rad).

    The signs of the way-points are aligned first (each made to have a non-negative real dot
    product with the one before), so the path has no sign jumps; poses are equal to the given
    way-points up to sign.
    """
    dtype = _dtype(waypoints)
    wp = jnp.asarray(waypoints, dtype)
    K = wp.shape[0]
    if K < 2:
        raise ValueError(f"a way-point path needs at least 2 way-points, got {K}")
    speed = jnp.asarray(speed, dtype)
    dots = jnp.sum(wp[:-1, :, :4] * wp[1:, :, :4], axis=-1)  # (K-1, n)
    flips = jnp.cumprod(jnp.where(dots < 0, -1.0, 1.0).astype(dtype), axis=0)
    wp = wp * jnp.concatenate([jnp.ones_like(flips[:1]), flips])[..., None]
    trans = jnp.linalg.norm(dq_translation(wp[1:]) - dq_translation(wp[:-1]), axis=-1)
    angle = _rot_angle(wp[:-1, :, :4], wp[1:, :, :4])
    dur = jnp.max(jnp.maximum(_steps(trans, speed[0]), _steps(angle, speed[1])), axis=-1)  # (K-1,)
    cum = jnp.concatenate([jnp.zeros(1, dtype), jnp.cumsum(dur)])  # (K,)
    t = jnp.arange(int(T), dtype=dtype)
    k = jnp.sum(t[:, None] >= cum[None, 1:-1], axis=-1)  # (T,) segment index in [0, K-2]
    frac = jnp.clip((t - cum[k]) / jnp.maximum(dur[k], _MIN_STEPS), 0.0, 1.0)
    out = sclerp(wp[k], wp[k + 1], jnp.broadcast_to(frac[:, None], (int(T), wp.shape[1])))
    return jnp.where((t >= cum[-1])[:, None, None], wp[-1][None], out)


def path_speed(path):
    """Per step and point: ``[translation (m), rotation angle (rad)]`` between consecutive poses.

    ``path (..., T, n, 8)`` unit DQs -> ``(..., T-1, n, 2)``; invariant to the sign of every pose.
    """
    path = jnp.asarray(path, _dtype(path))
    a, b = path[..., :-1, :, :], path[..., 1:, :, :]
    trans = jnp.linalg.norm(dq_translation(b) - dq_translation(a), axis=-1)
    return jnp.stack([trans, _rot_angle(a[..., :4], b[..., :4])], axis=-1)


def _number(key: str, x) -> float:
    if isinstance(x, bool) or not isinstance(x, numbers.Real) or not math.isfinite(float(x)):
        raise ValueError(f"{key} must be a finite number, got {x!r}")
    return float(x)


def check_path_settings(shape, speed_mm, speed_deg, size_mm, turn_deg=0.0) -> None:
    """Validate a path's config values; raise ``ValueError`` with a one-line message naming the key.

    ``shape``: one of ``SHAPES`` or ``"waypoints"``; ``speed_mm > 0`` (mm per step);
    ``speed_deg > 0`` (degrees per step); ``size_mm``: two finite numbers ``[a, b]`` in mm, with
    ``a > 0`` for the closed curves, ``a >= 0`` for the line and ``b > 0`` for the ellipse and the
    figure eight (``None`` is allowed for way-points, which have no size); ``turn_deg``: finite.
    """
    names = list(SHAPES) + ["waypoints"]
    if not isinstance(shape, str) or shape not in names:
        raise ValueError(f"task.shape must be one of {names}, got {shape!r}")
    for key, x in (("task.speed_mm", speed_mm), ("task.speed_deg", speed_deg)):
        if _number(key, x) <= 0:
            raise ValueError(f"{key} must be > 0, got {x!r}")
    if not (shape == "waypoints" and size_mm is None):
        try:
            if isinstance(size_mm, (str, bytes)):
                raise TypeError
            size = list(size_mm)
        except TypeError:
            size = None
        if size is None or len(size) != 2:
            raise ValueError(f"task.size_mm must be two numbers [a, b] in mm, got {size_mm!r}")
        a, b = (_number("task.size_mm", x) for x in size)
        if shape == "line" and a < 0:
            raise ValueError(f"task.size_mm: the line's half length a must be >= 0, got {a!r}")
        if shape in ("circle", "ellipse", "figure_eight") and a <= 0:
            raise ValueError(f"task.size_mm: a must be > 0 for shape {shape!r}, got {a!r}")
        if shape in ("ellipse", "figure_eight") and b <= 0:
            raise ValueError(f"task.size_mm: b must be > 0 for shape {shape!r}, got {b!r}")
    _number("task.turn_deg", turn_deg)
