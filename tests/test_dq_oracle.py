"""kmfjax.dq against independent oracles (pytransform3d, SciPy), float64."""

from __future__ import annotations

import jax
import numpy as np
import pytest
import pytransform3d.rotations as pr
import pytransform3d.transformations as pt
from scipy.spatial.transform import Rotation, Slerp

import kmfjax.dq as kd
from dqref import random_pose, random_quat, same_up_to_sign

N = 64
ATOL = 1e-10


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def test_qmul_qconj_vs_pytransform3d(rng):
    p, q = random_quat(rng, N), random_quat(rng, N)
    got = np.asarray(kd.qmul(p, q))
    want = np.stack([pr.concatenate_quaternions(a, b) for a, b in zip(p, q)])
    np.testing.assert_allclose(got, want, atol=ATOL)
    np.testing.assert_allclose(np.asarray(kd.qconj(p)), np.stack([pr.q_conj(a) for a in p]), atol=ATOL)
    scaled = p * rng.uniform(0.1, 3.0, size=(N, 1))
    np.testing.assert_allclose(np.asarray(kd.qnorm(scaled)), np.linalg.norm(scaled, axis=-1), atol=ATOL)
    np.testing.assert_allclose(np.asarray(kd.qnormalize(scaled)), p, atol=ATOL)


def test_quat_matrix_vs_pytransform3d(rng):
    q = random_quat(rng, N)
    R = np.asarray(kd.quat_to_matrix(q))
    np.testing.assert_allclose(R, np.stack([pr.matrix_from_quaternion(a) for a in q]), atol=ATOL)
    ok, err = same_up_to_sign(kd.quat_from_matrix(R), q, ATOL)
    assert ok, err
    assert np.all(np.asarray(kd.quat_from_matrix(R))[:, 0] >= 0)


@pytest.mark.parametrize("angle", [np.pi, np.pi - 1e-7, 1e-9, 0.0])
def test_quat_from_matrix_special_angles(rng, angle):
    axes = rng.normal(size=(N, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    rot = Rotation.from_rotvec(angle * axes)
    got = np.asarray(kd.quat_from_matrix(rot.as_matrix()))
    want = rot.as_quat(scalar_first=True)
    ok, err = same_up_to_sign(got, want, 1e-9)
    assert ok, err


def test_qexp_qlog_vs_scipy(rng):
    q = kd.qcanonical(random_quat(rng, N))
    rotvec = Rotation.from_quat(np.asarray(q), scalar_first=True).as_rotvec()
    log = np.asarray(kd.qlog(q))
    np.testing.assert_allclose(log[:, 0], 0.0, atol=ATOL)
    np.testing.assert_allclose(log[:, 1:], rotvec / 2, atol=ATOL)
    v = rng.normal(size=(N, 3))
    want = Rotation.from_rotvec(2 * v).as_quat(scalar_first=True)
    ok, err = same_up_to_sign(kd.qexp(np.concatenate([np.zeros((N, 1)), v], -1)), want, 1e-9)
    assert ok, err
    # A general (non-unit) quaternion: exp(s + v) = e^s exp(v).
    s = rng.normal(size=(N, 1))
    got = np.asarray(kd.qexp(np.concatenate([s, v], -1)))
    np.testing.assert_allclose(got, np.exp(s) * np.asarray(kd.qexp(np.concatenate([0 * s, v], -1))), atol=1e-9)


def test_qpow_vs_scipy(rng):
    q = np.asarray(kd.qcanonical(random_quat(rng, N)))
    w = rng.uniform(-2, 2, size=N)
    rotvec = Rotation.from_quat(q, scalar_first=True).as_rotvec()
    want = Rotation.from_rotvec(w[:, None] * rotvec).as_quat(scalar_first=True)
    ok, err = same_up_to_sign(kd.qpow(q, w), want, 1e-9)
    assert ok, err


def test_euler_zyx_vs_scipy(rng):
    ypr = np.stack(
        [rng.uniform(-np.pi, np.pi, N), rng.uniform(-1.5, 1.5, N), rng.uniform(-np.pi, np.pi, N)], -1
    )
    want = Rotation.from_euler("ZYX", ypr).as_quat(scalar_first=True)
    ok, err = same_up_to_sign(kd.euler_zyx_to_quat(ypr), want, ATOL)
    assert ok, err
    np.testing.assert_allclose(np.asarray(kd.quat_to_euler_zyx(want)), ypr, atol=1e-9)
    np.testing.assert_allclose(np.asarray(kd.quat_to_euler_zyx(-want)), ypr, atol=1e-9)


def test_dq_mul_conj_vs_pytransform3d(rng):
    p, q = random_pose(rng, N), random_pose(rng, N)
    got = np.asarray(kd.dq_mul(p, q))
    want = np.stack([pt.concatenate_dual_quaternions(a, b) for a, b in zip(p, q)])
    np.testing.assert_allclose(got, want, atol=ATOL)
    np.testing.assert_allclose(np.asarray(kd.dq_conj(p)), np.stack([pt.dq_q_conj(a) for a in p]), atol=ATOL)


def test_pose_roundtrip_vs_pytransform3d(rng):
    pos = rng.normal(size=(N, 3))
    quat = random_quat(rng, N)
    got = np.asarray(kd.dq_from_pose(pos, quat))
    want = np.stack([pt.dual_quaternion_from_pq(np.r_[a, b]) for a, b in zip(pos, quat)])
    np.testing.assert_allclose(got, want, atol=ATOL)
    p_back, q_back = kd.dq_to_pose(got)
    np.testing.assert_allclose(np.asarray(p_back), pos, atol=ATOL)
    np.testing.assert_allclose(np.asarray(q_back), quat, atol=ATOL)
    np.testing.assert_allclose(np.asarray(kd.dq_translation(got)), pos, atol=ATOL)
    pq = np.stack([pt.pq_from_dual_quaternion(a) for a in got])
    np.testing.assert_allclose(pq[:, :3], pos, atol=ATOL)


def test_matrix_vs_pytransform3d(rng):
    dq = random_pose(rng, N)
    T = np.asarray(kd.dq_to_matrix(dq))
    np.testing.assert_allclose(T, np.stack([pt.transform_from_dual_quaternion(a) for a in dq]), atol=ATOL)
    ok, err = same_up_to_sign(kd.dq_from_matrix(T), dq, ATOL)
    assert ok, err
    want = np.stack([pt.dual_quaternion_from_transform(a) for a in T])
    ok, err = same_up_to_sign(kd.dq_from_matrix(T), want, ATOL)
    assert ok, err


def test_dq_from_mujoco_layouts(rng):
    dq = random_pose(rng, N)
    T = np.asarray(kd.dq_to_matrix(dq))
    xpos, xmat = T[:, :3, 3], T[:, :3, :3]
    a = kd.dq_from_mujoco(xpos, xmat)
    b = kd.dq_from_mujoco(xpos, xmat.reshape(N, 9))
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=0)
    ok, err = same_up_to_sign(a, dq, ATOL)
    assert ok, err


@pytest.mark.parametrize("t", [0.0, 0.1, 0.5, 0.77, 1.0])
def test_sclerp_vs_pytransform3d(rng, t):
    p, q = random_pose(rng, N), random_pose(rng, N)
    got = np.asarray(kd.sclerp(p, q, t))
    # pytransform3d takes the screw as given; give it the shorter one.
    diff = np.asarray(kd.dq_mul(kd.dq_conj(p), q))
    q_short = np.where(diff[:, :1] < 0, -q, q)
    want = np.stack([pt.dual_quaternion_sclerp(a, b, t) for a, b in zip(p, q_short)])
    ok, err = same_up_to_sign(got, want, 1e-9)
    assert ok, err


@pytest.mark.parametrize("t", [0.0, 0.2, 0.5, 0.9, 1.0])
def test_sclerp_decoupled_vs_scipy_slerp_and_a_straight_line(rng, t):
    """DQ Robotics' reading of the paper's ScLERP: SciPy's Slerp for the rotation, the position on
    the straight line between the end points."""
    p, q = random_pose(rng, N), random_pose(rng, N)
    pos, quat = (np.asarray(a) for a in kd.dq_to_pose(kd.sclerp_decoupled(p, q, t)))
    (tp, rp), (tq, rq) = (tuple(np.asarray(a) for a in kd.dq_to_pose(x)) for x in (p, q))
    for i in range(N):
        ends = Rotation.from_quat(np.stack([rp[i], rq[i]]), scalar_first=True)
        want = Slerp([0.0, 1.0], ends)(t).as_quat(scalar_first=True)
        ok, err = same_up_to_sign(quat[i:i + 1], want[None], 1e-9)
        assert ok, (i, err)
    np.testing.assert_allclose(pos, (1 - t) * tp + t * tq, atol=ATOL)


@pytest.mark.parametrize("t", [-1.5, 0.0, 0.3, 1.0, 2.5])
def test_dq_pow_vs_pytransform3d(rng, t):
    dq = np.asarray(kd.dq_canonical(random_pose(rng, N)))
    got = np.asarray(kd.dq_pow(dq, t))
    want = np.stack([pt.dual_quaternion_power(a, t) for a in dq])
    ok, err = same_up_to_sign(got, want, 1e-9)
    assert ok, err


def test_dq_log_exp_roundtrip(rng):
    dq = np.asarray(kd.dq_canonical(random_pose(rng, N)))
    ok, err = same_up_to_sign(kd.dq_exp(kd.dq_log(dq)), dq, 1e-10)
    assert ok, err
    # Screw parameters: log = theta/2 l + eps (h/2 l + theta/2 m).
    for a, lg in zip(dq[:8], np.asarray(kd.dq_log(dq[:8]))):
        qv, s_axis, h, theta = pt.screw_parameters_from_dual_quaternion(a)
        l = s_axis
        m = np.cross(qv, l)
        np.testing.assert_allclose(lg[1:4], theta / 2 * l, atol=1e-9)
        np.testing.assert_allclose(lg[5:8], h * theta / 2 * l + theta / 2 * m, atol=1e-8)
