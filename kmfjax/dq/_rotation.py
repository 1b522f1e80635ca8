"""Rotation conversions: quaternion <-> 3x3 matrix <-> ZYX Euler angles.

Quaternions ``(..., 4)`` are ``[w, x, y, z]``; matrices ``(..., 3, 3)`` are
active rotations acting on column vectors (row-major, as MuJoCo's ``xmat``).
"""

from __future__ import annotations

import jax.numpy as jnp

from ._quat import qcanonical, qmul, qnormalize
from ._safe import as_float, safe_sqrt


def quat_to_matrix(q: jnp.ndarray) -> jnp.ndarray:
    """Rotation matrix of a quaternion. ``(..., 4)`` -> ``(..., 3, 3)``.

    The quaternion is normalised first, so any non-zero quaternion works.
    """
    w, x, y, z = jnp.moveaxis(qnormalize(q), -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def quat_from_matrix(m: jnp.ndarray) -> jnp.ndarray:
    """Unit quaternion of a rotation matrix, scalar part ``>= 0``.

    ``(..., 3, 3)`` -> ``(..., 4)``. Shepperd's method: of the four
    algebraically equal formulas the one with the largest square root is
    selected with ``jnp.where`` (no Python branching), so it is accurate for
    every rotation, including rotations of pi.
    """
    m = as_float(m)
    r00, r01, r02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    r10, r11, r12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    r20, r21, r22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    t = jnp.stack(
        [
            1 + r00 + r11 + r22,
            1 + r00 - r11 - r22,
            1 - r00 + r11 - r22,
            1 - r00 - r11 + r22,
        ],
        axis=-1,
    )
    # The largest of the four is >= 1, so the floor only guards the branches
    # that are not selected.
    h = 0.5 * jnp.sqrt(jnp.maximum(t, 0.25))  # (..., 4)
    inv = 0.25 / h
    cands = jnp.stack(
        [
            jnp.stack([h[..., 0], (r21 - r12) * inv[..., 0], (r02 - r20) * inv[..., 0], (r10 - r01) * inv[..., 0]], -1),
            jnp.stack([(r21 - r12) * inv[..., 1], h[..., 1], (r01 + r10) * inv[..., 1], (r02 + r20) * inv[..., 1]], -1),
            jnp.stack([(r02 - r20) * inv[..., 2], (r01 + r10) * inv[..., 2], h[..., 2], (r12 + r21) * inv[..., 2]], -1),
            jnp.stack([(r10 - r01) * inv[..., 3], (r02 + r20) * inv[..., 3], (r12 + r21) * inv[..., 3], h[..., 3]], -1),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4)
    best = jnp.argmax(t, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return qcanonical(qnormalize(q))


def _axis_quat(angle: jnp.ndarray, axis: int) -> jnp.ndarray:
    half = 0.5 * angle
    parts = [jnp.cos(half), jnp.zeros_like(half), jnp.zeros_like(half), jnp.zeros_like(half)]
    parts[1 + axis] = jnp.sin(half)
    return jnp.stack(parts, axis=-1)


def euler_zyx_to_quat(ypr: jnp.ndarray) -> jnp.ndarray:
    """Quaternion of intrinsic ZYX Euler angles, the paper's listing.

    ``ypr: (..., 3)`` = ``[yaw, pitch, roll]`` in radians, meaning
    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (SciPy's ``from_euler("ZYX", ...)``).
    Returns ``(..., 4)``.
    """
    ypr = as_float(ypr)
    qz = _axis_quat(ypr[..., 0], 2)
    qy = _axis_quat(ypr[..., 1], 1)
    qx = _axis_quat(ypr[..., 2], 0)
    return qmul(qmul(qz, qy), qx)


def quat_to_euler_zyx(q: jnp.ndarray) -> jnp.ndarray:
    """Intrinsic ZYX Euler angles ``[yaw, pitch, roll]`` of a quaternion.

    ``(..., 4)`` -> ``(..., 3)``; yaw and roll in ``(-pi, pi]``, pitch in
    ``[-pi/2, pi/2]``. Sign invariant (``q`` and ``-q`` give the same angles).
    At gimbal lock (pitch = +-pi/2) yaw and roll are not unique; the value is
    finite but the split between them is arbitrary.
    """
    m = quat_to_matrix(q)
    yaw = jnp.arctan2(m[..., 1, 0], m[..., 0, 0])
    pitch = jnp.arctan2(-m[..., 2, 0], safe_sqrt(m[..., 2, 1] ** 2 + m[..., 2, 2] ** 2))
    roll = jnp.arctan2(m[..., 2, 1], m[..., 2, 2])
    return jnp.stack([yaw, pitch, roll], axis=-1)
