"""Moving target paths (kmfjax.sim.trajectories), in float32 and float64.

Shapes about per-point centres, ScLERP way-point paths, their speeds and geometry against float64
NumPy (tests/dqref.py), jit/vmap, and the config validation. The jitted builders are shared
module-wide, and every test of a kind uses the same T and number of points, so each is compiled
once per dtype.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kmfjax.sim.trajectories as tr
from dqref import pose_dq, qconj, qmul, random_pose, random_quat, same_up_to_sign, translation
from kmfjax.reference.dq import sclerp as sclerp_ref

T = 200  # steps of every shape path
N = 3  # control points
SPEED = (0.002, 0.02)  # 2 mm and about 1.15 degrees per step
SIZE = (0.05, 0.03)

_shape = jax.jit(tr.shape_path, static_argnames=("shape", "T"))
_waypoints = jax.jit(tr.waypoint_path, static_argnames=("T",))
_speed = jax.jit(tr.path_speed)


@functools.cache
def _vshape(shape):
    return jax.jit(jax.vmap(lambda c, s, z, p, t: tr.shape_path(c, shape, T, s, z, p, t)))


_vwaypoints = jax.jit(jax.vmap(lambda w, s: tr.waypoint_path(w, 40, s)))

# float32 / float64 tolerances: unit-DQ constraints, relative speed (exact cases), absolute geometry
UNIT = {np.float32: 2e-6, np.float64: 1e-12}
REL = {np.float32: 2e-4, np.float64: 1e-9}
GEO = {np.float32: 2e-6, np.float64: 1e-12}


def _plane(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 2)))
    return q.T  # (2, 3) orthonormal rows u, v


def _setup(rng, dtype):
    """float64 NumPy centres (N, 8) and plane (2, 3), and the same as ``dtype`` JAX arrays."""
    center, plane = random_pose(rng, N, scale=0.3), _plane(rng)
    return center, plane, jnp.asarray(center, dtype), jnp.asarray(plane, dtype)


def _np(x):
    return np.asarray(x, dtype=np.float64)


def _angle(ra, rb):
    """Rotation angle (float64 NumPy) between quaternions ``(..., 4)``."""
    rel = qmul(qconj(ra), rb)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def _assert_unit(path, dtype):
    p = _np(path)
    assert np.all(np.isfinite(p))
    r, d = p[..., :4], p[..., 4:]
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, atol=UNIT[dtype])
    np.testing.assert_allclose(np.sum(r * d, axis=-1), 0.0, atol=UNIT[dtype])


def _off_turns(leg, steps):
    """Steps ``t -> t+1`` (a mask ``(steps,)``) that do not straddle a multiple of ``leg``."""
    t = np.arange(steps)
    m = np.ceil((t + 1e-3) / leg)
    return ~(m * leg < t + 1 - 1e-3)


@pytest.mark.parametrize("shape", tr.SHAPES)
def test_shape_paths_are_unit_and_move_at_the_set_speed(shape, dtype, rng):
    _, _, center, plane = _setup(rng, dtype)
    turn = 0.6
    path = _shape(center, shape, T, jnp.asarray(SPEED, dtype), jnp.asarray(SIZE, dtype), plane, turn)
    assert path.shape == (T, N, 8) and path.dtype == dtype
    _assert_unit(path, dtype)
    sp = _np(_speed(path))
    assert sp.shape == (T - 1, N, 2)
    trans, ang = sp[..., 0], sp[..., 1]
    # Continuity: no step is faster than the set speed.
    assert trans.max() <= SPEED[0] * (1 + REL[dtype] + (2e-5 if shape in ("ellipse", "figure_eight") else 0))
    assert ang.max() <= SPEED[1] * (1 + REL[dtype]) + 1e-6
    if shape == "line":
        leg = max(2 * SIZE[0] / SPEED[0], turn / SPEED[1])  # 50 steps: translation binds
        ok = _off_turns(leg, T - 1)
        assert ok.sum() > T // 2
        np.testing.assert_allclose(trans[ok], 2 * SIZE[0] / leg, rtol=REL[dtype])
        np.testing.assert_allclose(ang[ok], turn / leg, rtol=REL[dtype], atol=1e-6)
    else:
        # Arc length per step; the chord of one step is shorter where the curve bends.
        rtol = 1e-4 + REL[dtype] if shape == "circle" else 0.01
        np.testing.assert_allclose(trans, SPEED[0], rtol=rtol)
        assert ang.max() <= 1e-5
        np.testing.assert_allclose(_np(path[..., :4]), np.broadcast_to(_np(center)[:, :4], (T, N, 4)), atol=GEO[dtype])


@pytest.mark.parametrize("shape", tr.SHAPES)
def test_shape_offsets_are_the_same_for_every_point(shape, dtype, rng):
    c64, p64, center, plane = _setup(rng, dtype)
    path = _shape(center, shape, T, jnp.asarray(SPEED, dtype), jnp.asarray(SIZE, dtype), plane, 0.6)
    off = translation(_np(path)) - translation(c64)[None]  # (T, N, 3)
    tol = 5 * GEO[dtype] if dtype == np.float32 else GEO[dtype]
    np.testing.assert_allclose(off, np.broadcast_to(off[:, :1], off.shape), atol=tol)
    u, v = p64
    normal = np.cross(u, v)
    np.testing.assert_allclose(off @ normal, 0.0, atol=tol)  # in the plane
    x, y = off @ u, off @ v
    a, b = SIZE
    start = {"circle": (a, 0.0), "ellipse": (a, 0.0), "figure_eight": (0.0, 0.0), "line": (-a, 0.0)}[shape]
    np.testing.assert_allclose([x[0, 0], y[0, 0]], start, atol=tol)
    if shape == "ellipse":
        np.testing.assert_allclose((x / a) ** 2 + (y / b) ** 2, 1.0, atol=100 * tol)
    elif shape == "figure_eight":  # lemniscate of Gerono: (x/a)^4 - (x/a)^2 + (y/b)^2 = 0
        np.testing.assert_allclose((x / a) ** 4 - (x / a) ** 2 + (y / b) ** 2, 0.0, atol=100 * tol)
        assert x.max() > 0.99 * a and x.min() < -0.99 * a  # the whole figure is run through
    elif shape == "line":
        np.testing.assert_allclose(y, 0.0, atol=tol)
        assert np.all(np.abs(x) <= a + tol)


@pytest.mark.parametrize("shape, size", [("ellipse", (0.2, 0.05)), ("figure_eight", (0.05, 0.2))])
def test_closed_curves_have_a_uniform_speed(shape, size, dtype):
    """Big curves, short steps: the table's linear interpolation alone would ripple by ~4e-4."""
    center = jnp.broadcast_to(jnp.asarray([1.0, 0, 0, 0, 0, 0, 0, 0], dtype), (N, 8))
    speed = jnp.asarray([0.0005, 0.02], dtype)
    path = _shape(center, shape, T, speed, jnp.asarray(size, dtype), jnp.asarray(np.eye(3)[:2], dtype), 0.0)
    ratio = _np(_speed(path))[..., 0] / 0.0005
    assert ratio.max() - 1 <= (1.5e-4 if dtype == np.float32 else 2e-5)
    assert ratio.min() - 1 >= -2e-4  # the chord of a step on the bends


def test_circle_matches_float64_geometry(dtype, rng):
    c64, p64, center, plane = _setup(rng, dtype)
    path = _np(_shape(center, "circle", T, jnp.asarray(SPEED, dtype), jnp.asarray(SIZE, dtype), plane, 0.0))
    a = SIZE[0]
    phi = SPEED[0] * np.arange(T) / a
    u, v = p64
    want = translation(c64)[None] + (a * np.cos(phi))[:, None, None] * u + (a * np.sin(phi))[:, None, None] * v
    pos = translation(path)
    tol = 1e-6 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(pos, want, atol=tol)
    np.testing.assert_allclose(np.linalg.norm(pos - translation(c64)[None], axis=-1), a, atol=tol)
    np.testing.assert_allclose((pos - translation(c64)[None]) @ np.cross(u, v), 0.0, atol=tol)


def test_ellipse_arc_length_matches_float64(dtype, rng):
    """The ellipse's position at step t is at arc length speed * t (mod the perimeter) from the start."""
    c64, p64, center, plane = _setup(rng, dtype)
    path = _np(_shape(center, "ellipse", T, jnp.asarray(SPEED, dtype), jnp.asarray(SIZE, dtype), plane, 0.0))
    a, b = SIZE
    off = translation(path[:, 0]) - translation(c64[0])
    phi = np.unwrap(np.arctan2((off @ p64[1]) / b, (off @ p64[0]) / a))
    dense = np.linspace(0.0, phi[-1], 400_001)
    ds = np.sqrt((a * np.sin(dense)) ** 2 + (b * np.cos(dense)) ** 2)
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(dense))])
    assert phi[-1] > 2 * np.pi  # wrapped past one period
    np.testing.assert_allclose(np.interp(phi, dense, arc), SPEED[0] * np.arange(T), atol=2e-5)


@pytest.mark.parametrize("turn", [0.6, -1.5])
def test_line_turns_about_the_plane_normal(turn, dtype, rng):
    c64, p64, center, plane = _setup(rng, dtype)
    path = _np(_shape(center, "line", T, jnp.asarray(SPEED, dtype), jnp.asarray(SIZE, dtype), plane, turn))
    a = SIZE[0]
    leg = max(2 * a / SPEED[0], abs(turn) / SPEED[1])  # 50 (translation binds) or 75 (rotation binds)
    assert leg == round(leg)
    end, back = round(leg), round(2 * leg)
    u, v = p64
    n = np.cross(u, v)
    pos = translation(path)
    tol = 5e-6 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(pos[end], translation(c64) + a * u, atol=tol)
    np.testing.assert_allclose(pos[back], translation(c64) - a * u, atol=tol)
    rc = c64[:, :4]
    np.testing.assert_allclose(_angle(rc, path[end, :, :4]), abs(turn), atol=10 * tol)
    np.testing.assert_allclose(_angle(rc, path[back, :, :4]), 0.0, atol=10 * tol)
    spin = np.concatenate([[np.cos(turn / 2)], np.sin(turn / 2) * n])
    ok, err = same_up_to_sign(path[end, :, :4], qmul(spin, rc), 10 * tol)  # world-frame turn
    assert ok, err
    sp = _np(_speed(jnp.asarray(path)))
    steady = _off_turns(leg, T - 1)
    np.testing.assert_allclose(sp[steady, :, 0], 2 * a / leg, rtol=REL[dtype])
    np.testing.assert_allclose(sp[steady, :, 1], abs(turn) / leg, rtol=REL[dtype])
    bind = sp[steady, :, 0] / SPEED[0] if abs(turn) / SPEED[1] < 2 * a / SPEED[0] else sp[steady, :, 1] / SPEED[1]
    np.testing.assert_allclose(bind, 1.0, rtol=REL[dtype])


def test_degenerate_line_is_constant(dtype, rng):
    _, _, center, plane = _setup(rng, dtype)
    speed = jnp.asarray(SPEED, dtype)
    still = _np(_shape(center, "line", T, speed, jnp.asarray([0.0, 0.0], dtype), plane, 0.0))
    assert np.all(np.isfinite(still))
    np.testing.assert_allclose(still, np.broadcast_to(_np(center), still.shape), atol=GEO[dtype])
    # a = 0 with a turn: a rotation in place at the set angular speed.
    spin = _np(_shape(center, "line", T, speed, jnp.asarray([0.0, 0.0], dtype), plane, 0.5))
    sp = _np(_speed(jnp.asarray(spin)))
    assert sp[..., 0].max() <= 1e-6
    np.testing.assert_allclose(sp[_off_turns(25.0, T - 1), :, 1], SPEED[1], rtol=REL[dtype])


def _translated_waypoints(rng, k):
    """(k, N, 8): each point keeps one rotation, its position moves."""
    rot = random_quat(rng, N)
    pos = 0.3 * rng.normal(size=(1, N, 3)) + np.cumsum(0.01 * rng.normal(size=(k, N, 3)), axis=0)
    return pose_dq(pos, np.broadcast_to(rot, (k, N, 4)))


def _durations(wp, speed):
    trans = np.linalg.norm(translation(wp[1:]) - translation(wp[:-1]), axis=-1)
    ang = _angle(wp[:-1, :, :4], wp[1:, :, :4])
    d = np.maximum(trans / speed[0], ang / speed[1]).max(axis=-1)
    return np.concatenate([[0.0], np.cumsum(d)])


def test_waypoint_translation_moves_at_the_set_speed(dtype, rng):
    wp = _translated_waypoints(rng, 5)
    steps = 60
    path = _waypoints(jnp.asarray(wp, dtype), steps, jnp.asarray(SPEED, dtype))
    _assert_unit(path, dtype)
    cum = _durations(wp, SPEED)
    assert cum[-1] < steps - 5
    sp = _np(_speed(path))
    assert sp[..., 1].max() <= 1e-5
    far = sp[..., 0].max(axis=-1)  # (steps - 1,)
    t = np.arange(steps - 1)
    straddle = np.any((cum[None, :] > t[:, None] - 1e-3) & (cum[None, :] < t[:, None] + 1 + 1e-3), axis=-1)
    moving = (t + 1 < cum[-1]) & ~straddle
    assert moving.sum() > 10
    np.testing.assert_allclose(far[moving], SPEED[0], rtol=REL[dtype])
    assert far.max() <= SPEED[0] * (1 + REL[dtype])
    end = int(np.ceil(cum[-1]))
    assert sp[end:, :, 0].max() <= 1e-7  # held at the last way-point
    ok, err = same_up_to_sign(path[end:], np.broadcast_to(jnp.asarray(wp[-1], dtype), (steps - end, N, 8)), 0.0)
    assert ok, err  # exactly the last way-point


def _through():
    """Way-points with integer segment durations (5, 0, 5, 10 steps) and the cum times."""
    z = np.array([0.0, 0.0, 1.0])
    r0 = random_quat(np.random.default_rng(7), 2)
    turn = np.concatenate([[np.cos(0.05)], np.sin(0.05) * z])  # 0.1 rad about z
    p0 = np.array([[0.1, 0.2, 0.3], [-0.2, 0.1, 0.25]])
    pos = [p0, p0 + [[0.01, 0, 0], [0, 0.004, 0]]]
    pos += [pos[1], pos[1] + [[0, 0.004, 0], [0, 0, 0.002]], pos[1] + [[0, 0.004, 0.01], [0.02, 0, 0.002]]]
    rots = [r0, r0, r0, qmul(turn, r0), qmul(turn, r0)]
    wp = np.stack([pose_dq(p, r) for p, r in zip(pos, rots)])
    wp[2] *= -1  # the sign of a way-point does not matter
    return wp, [0, 5, 5, 10, 20]


def test_waypoint_path_passes_through_every_waypoint(dtype):
    wp, cum = _through()
    np.testing.assert_allclose(_durations(wp, SPEED), cum, atol=1e-9)
    path = _np(_waypoints(jnp.asarray(wp, dtype), 40, jnp.asarray(SPEED, dtype)))
    _assert_unit(path, dtype)
    tol = 2e-5 if dtype == np.float32 else 1e-10
    for k, t in enumerate(cum):
        ok, err = same_up_to_sign(path[t], wp[k], tol)
        assert ok, (k, t, err)
    ok, err = same_up_to_sign(path[20:], np.broadcast_to(wp[-1], (20, 2, 8)), tol)
    assert ok, err
    for t, k, u in [(2, 0, 0.4), (7, 2, 0.4), (13, 3, 0.3)]:  # inside the segments: float64 ScLERP
        ok, err = same_up_to_sign(path[t], sclerp_ref(wp[k], wp[k + 1], np.full(2, u)), tol)
        assert ok, (t, err)
    sp = _np(_speed(jnp.asarray(path)))
    # No sign jumps: consecutive poses are close as vectors, not only as poses.
    assert np.abs(np.diff(path, axis=0)).max() < 0.05
    # Rotation (segment 2) binds exactly; translations with a rotation stay within the screw's excess.
    np.testing.assert_allclose(sp[5:10, :, 1].max(axis=-1), SPEED[1], rtol=REL[dtype])
    assert sp[..., 0].max() <= SPEED[0] * 1.01
    np.testing.assert_allclose(sp[10:20, :, 0].max(axis=-1), SPEED[0], rtol=REL[dtype])


def test_waypoint_path_with_rotations_stays_near_the_set_speed(dtype, rng):
    k = 4
    wp64 = np.stack([random_pose(np.random.default_rng(11), N, 0.3)] * k)
    delta = rng.normal(size=(k, N, 3)) * 0.01
    ang = rng.uniform(0, 0.3, size=(k, N, 1))
    axis = rng.normal(size=(k, N, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    spin = np.concatenate([np.cos(ang / 2), np.sin(ang / 2) * axis], axis=-1)
    rots = [wp64[0, :, :4]]
    for j in range(1, k):
        rots.append(qmul(spin[j], rots[-1]))
    wp = pose_dq(translation(wp64) + np.cumsum(delta, axis=0), np.stack(rots))
    path = _np(_waypoints(jnp.asarray(wp, dtype), 60, jnp.asarray(SPEED, dtype)))
    _assert_unit(path, dtype)
    sp = _np(_speed(jnp.asarray(path)))
    assert sp[..., 1].max() <= SPEED[1] * (1 + REL[dtype])  # slerp: the rotation angle is exact
    assert sp[..., 0].max() <= SPEED[0] * 1.02  # the helix's chord over a step vs the segment's
    cum = _durations(wp, SPEED)
    for j in range(k - 1):
        t = np.arange(int(np.ceil(cum[j])), int(np.floor(cum[j + 1])) - 1)
        bind = np.maximum(sp[t, :, 0] / SPEED[0], sp[t, :, 1] / SPEED[1]).max(axis=-1)
        np.testing.assert_allclose(bind, 1.0, rtol=0.02)


def test_repeated_waypoints_and_vmap_equal_a_loop(dtype, rng):
    wps = np.stack([_translated_waypoints(rng, 3) for _ in range(3)])  # (3, 3, N, 8)
    wps[1, 1] = wps[1, 0]  # a zero-length segment
    wps[2, 2] = -wps[2, 1]
    speeds = np.array([SPEED, (0.001, 0.01), (0.004, 0.03)])
    batch = _vwaypoints(jnp.asarray(wps, dtype), jnp.asarray(speeds, dtype))
    assert batch.shape == (3, 40, N, 8)
    for i in range(3):
        one = _waypoints(jnp.asarray(wps[i], dtype), 40, jnp.asarray(speeds[i], dtype))
        np.testing.assert_allclose(_np(batch[i]), _np(one), atol=GEO[dtype] * 10)
        _assert_unit(one, dtype)


@pytest.mark.parametrize("shape", ["ellipse", "line"])
def test_shape_path_vmap_equals_a_loop(shape, dtype, rng):
    setups = [_setup(rng, dtype) for _ in range(3)]
    center = jnp.stack([s[2] for s in setups])
    plane = jnp.stack([s[3] for s in setups])
    speed = jnp.asarray([SPEED, (0.001, 0.01), (0.003, 0.05)], dtype)
    size = jnp.asarray([SIZE, (0.02, 0.04), (0.1, 0.01)], dtype)
    turn = jnp.asarray([0.6, -1.0, 0.0], dtype)
    batch = _vshape(shape)(center, speed, size, plane, turn)
    assert batch.shape == (3, T, N, 8)
    for i in range(3):
        one = _shape(center[i], shape, T, speed[i], size[i], plane[i], turn[i])
        np.testing.assert_allclose(_np(batch[i]), _np(one), atol=GEO[dtype] * 10)
    assert not np.allclose(_np(batch[0]), _np(batch[1]))


def test_path_speed_matches_float64_and_ignores_signs(dtype, rng):
    path64 = np.stack([random_pose(rng, N, 0.1) for _ in range(6)])  # (6, N, 8)
    trans = np.linalg.norm(np.diff(translation(path64), axis=0), axis=-1)
    ang = _angle(path64[:-1, :, :4], path64[1:, :, :4])
    signs = rng.choice([-1.0, 1.0], size=(6, N, 1))
    for p in (path64, signs * path64):
        sp = _np(_speed(jnp.asarray(p, dtype)))
        assert sp.shape == (5, N, 2)
        np.testing.assert_allclose(sp[..., 0], trans, atol=10 * GEO[dtype])
        np.testing.assert_allclose(sp[..., 1], ang, atol=1e-5 if dtype == np.float32 else 1e-10)
    batch = _np(tr.path_speed(jnp.stack([jnp.asarray(path64, dtype)] * 2)))  # leading batch axes
    assert batch.shape == (2, 5, N, 2)


GOOD = {"shape": "circle", "speed_mm": 2.0, "speed_deg": 1.0, "size_mm": [50.0, 30.0], "turn_deg": 0.0}


@pytest.mark.parametrize(
    "change, key",
    [
        ({"shape": "square"}, "task.shape"),
        ({"shape": 3}, "task.shape"),
        ({"speed_mm": 0.0}, "task.speed_mm"),
        ({"speed_mm": -1.0}, "task.speed_mm"),
        ({"speed_mm": float("nan")}, "task.speed_mm"),
        ({"speed_mm": "2"}, "task.speed_mm"),
        ({"speed_deg": 0.0}, "task.speed_deg"),
        ({"speed_deg": float("inf")}, "task.speed_deg"),
        ({"size_mm": [50.0]}, "task.size_mm"),
        ({"size_mm": 50.0}, "task.size_mm"),
        ({"size_mm": "ab"}, "task.size_mm"),
        ({"size_mm": [0.0, 30.0]}, "task.size_mm"),
        ({"size_mm": [50.0, float("nan")]}, "task.size_mm"),
        ({"shape": "ellipse", "size_mm": [50.0, 0.0]}, "task.size_mm"),
        ({"shape": "figure_eight", "size_mm": [50.0, -1.0]}, "task.size_mm"),
        ({"shape": "line", "size_mm": [-1.0, 0.0]}, "task.size_mm"),
        ({"shape": "line", "turn_deg": float("nan")}, "task.turn_deg"),
        ({"turn_deg": None}, "task.turn_deg"),
    ],
)
def test_check_path_settings_names_the_bad_key(change, key):
    with pytest.raises(ValueError) as info:
        tr.check_path_settings(**{**GOOD, **change})
    msg = str(info.value)
    assert msg.startswith(key) and "\n" not in msg


def test_check_path_settings_accepts_good_values():
    tr.check_path_settings(**GOOD)
    tr.check_path_settings("line", 1, 2, (0, 0), -90)  # a = 0: a rotation in place
    tr.check_path_settings("circle", 1.0, 1.0, [10.0, 0.0])  # b is ignored for the circle
    tr.check_path_settings("ellipse", 1.0, 1.0, np.array([10.0, 5.0]), 0.0)
    tr.check_path_settings("waypoints", 1.0, 1.0, None, 0.0)
    message = "task.shape must be one of ['circle', 'ellipse', 'figure_eight', 'line', 'waypoints'], got 'x'"
    with pytest.raises(ValueError) as info:
        tr.check_path_settings("x", 1.0, 1.0, [1.0, 1.0])
    assert str(info.value) == message
    with pytest.raises(ValueError, match="shape must be one of"):
        tr.shape_path(jnp.zeros((1, 8)), "waypoints", 4, jnp.ones(2), jnp.ones(2), jnp.eye(3)[:2])
