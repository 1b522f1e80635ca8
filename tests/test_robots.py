"""Robots: DH -> MJCF against a NumPy DH chain, built-ins, user MJCF files, errors."""

from __future__ import annotations

import numpy as np
import pytest

from dqref import CONTINUUM9_ALPHA, dh_chain
from kmfjax.sim import robots
from kmfjax.sim.robots.dh import fk, parse_angle, parse_table


def test_continuum9_host_poses_match_numpy_dh_chain(rng):
    robot = robots.make("continuum9", sites=[f"link{i}_end" for i in range(1, 10)])
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 9)
        xpos, xmat = robot.site_poses(q)
        Ts = dh_chain(q, a=0.05, alpha=CONTINUUM9_ALPHA)
        np.testing.assert_allclose(xpos, np.stack([T[:3, 3] for T in Ts]), atol=1e-12)
        np.testing.assert_allclose(xmat, np.stack([T[:3, :3] for T in Ts]), atol=1e-12)


def test_panda7_matches_published_zero_pose_and_modified_dh(rng):
    robot = robots.make("panda7")
    xpos, _ = robot.site_poses(np.zeros(7))
    np.testing.assert_allclose(xpos[0], [0.088, 0.0, 0.926], atol=1e-12)  # Franka's FK at q = 0
    rows = parse_table(robots.builtin_spec("panda7")["dh"])
    q = rng.uniform(-1, 1, 7)
    flange = np.eye(4)
    flange[2, 3] = 0.107
    T = fk(rows, q, "modified")[-1] @ flange
    xpos, xmat = robot.site_poses(q)
    np.testing.assert_allclose(xpos[0], T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(xmat[0], T[:3, :3], atol=1e-12)


def test_continuous_joints_are_never_clipped(rng):
    """``range: null``: a continuous joint (unlimited range, plant never clips), same kinematics."""
    import jax.numpy as jnp

    from kmfjax.sim.plant import PlantConfig, actuate, joint_positions, make_plant, reset

    free = robots.make("continuum9_continuous", sites=["link9_end"])
    limited = robots.make("continuum9", sites=["link9_end"])
    assert np.all(np.isinf(free.joint_range)) and np.all(np.isfinite(limited.joint_range))
    q = rng.uniform(-np.pi, np.pi, 9)
    for a, b in zip(free.site_poses(q), limited.site_poses(q)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    # Beyond pi: the limited arm stops at its limit, the continuous one goes on (and 2 pi is a full turn).
    outs = {}
    for name, robot in (("free", free), ("limited", limited)):
        plant = make_plant(robot, PlantConfig())
        state = reset(plant, jnp.zeros(9))
        for _ in range(4):
            state = actuate(plant, state, jnp.full(9, 1.0))
        outs[name] = np.asarray(joint_positions(plant, state))
    np.testing.assert_allclose(outs["free"], 4.0, atol=1e-6)
    np.testing.assert_allclose(outs["limited"], np.pi, atol=1e-6)
    with pytest.raises(ValueError, match="only a revolute joint may be continuous"):
        robots.make({"name": "p", "dh": [{"a": 0.1}, {"type": "prismatic", "range": None}]})


@pytest.mark.parametrize("name", ["continuum9", "continuum9_continuous", "planar2", "arm3", "panda7", "snake", "arm12"])
def test_builtin_robots_build(name):
    robot = robots.make(name)
    assert robot.model.nu == robot.n_joints >= 2
    assert robot.n_points >= 1
    assert np.all(robot.joint_range[:, 0] <= robot.joint_range[:, 1])
    assert robot.home.shape == (robot.n_joints,)


def test_snake_is_parameterised():
    spec = robots.builtin_spec("snake")
    spec["snake"] = {**spec["snake"], "n_links": 30}
    robot = robots.make(spec)
    assert robot.n_joints == 30 and robot.sites == ("link30_end",)


def test_prismatic_joint_and_angle_expressions():
    assert parse_angle("pi/2") == pytest.approx(np.pi / 2)
    assert parse_angle("-pi/2") == pytest.approx(-np.pi / 2)
    assert parse_angle("0.5*pi") == pytest.approx(np.pi / 2)
    assert parse_angle("90deg") == pytest.approx(np.pi / 2)
    robot = robots.make({"name": "rp", "dh": [{"a": 0.1, "alpha": 0}, {"type": "prismatic", "a": 0.0, "range": [0, 0.2]}]})
    p0, _ = robot.site_poses([0.3, 0.0])
    p1, _ = robot.site_poses([0.3, 0.1])
    np.testing.assert_allclose(p1[-1] - p0[-1], [0, 0, 0.1], atol=1e-12)


def test_user_mjcf_file(tmp_path):
    xml = robots.mjcf_from_dh(parse_table([{"a": 0.2}, {"a": 0.2}]), name="mine")
    path = tmp_path / "mine.xml"
    path.write_text(xml)
    robot = robots.make({"name": "mine", "mjcf": str(path), "sites": ["link1_end", "link2_end"]})
    assert robot.n_joints == 2 and robot.sites == ("link1_end", "link2_end")
    assert robots.load(path, ["link2_end"]).name == "mine"


@pytest.mark.parametrize(
    "spec, message",
    [
        ("no_such_robot", "unknown robot 'no_such_robot'"),
        ({"name": "x", "dh": [{"a": 0.1, "alpah": 0.0}]}, r"robot.dh\[0\]: unknown key"),
        ({"name": "x", "dh": [{"a": "long"}]}, r"robot.dh\[0\].a: expected a number"),
        ({"name": "x", "dh": [{"a": 0.1, "range": [1.0, -1.0]}]}, r"robot.dh\[0\].range: min must be <= max"),
        ({"name": "x", "dh": [{"a": 0.1, "type": "ball"}]}, "type must be 'revolute' or 'prismatic'"),
        ({"name": "x", "dh": []}, "non-empty list of rows"),
        ({"name": "x", "dh": [{"a": 0.1}], "sites": ["link7_end"]}, "has no site named 'link7_end'"),
        ({"name": "x", "dh": [{"a": 0.1}], "sites": ["link1_end", "link1_end"]}, "duplicate control-point"),
        ({"name": "x", "dh": [{"a": 0.1}], "colour": "red"}, "unknown key"),
        ({"name": "x"}, "exactly one of 'dh', 'snake', 'tdcr' or 'mjcf'"),
        ({"name": "x", "mjcf": "/no/such/file.xml", "sites": ["a"]}, "does not exist"),
    ],
)
def test_bad_robot_specs_are_clear_errors(spec, message):
    with pytest.raises(ValueError, match=message):
        robots.make(spec)


def test_mjcf_errors_name_the_problem(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ValueError, match="does not parse"):
        robots.load(bad, ["s"])
    no_act = tmp_path / "noact.xml"
    no_act.write_text(
        '<mujoco><worldbody><body><joint type="hinge"/><geom size="0.1"/><site name="s"/></body></worldbody></mujoco>'
    )
    with pytest.raises(ValueError, match="no actuators"):
        robots.load(no_act, ["s"])
    unmoved = tmp_path / "unmoved.xml"
    unmoved.write_text(
        '<mujoco><worldbody><site name="fixed" pos="1 0 0"/><body><joint name="j" type="hinge"/>'
        '<geom size="0.1"/><site name="s" pos="0.1 0 0"/></body></worldbody>'
        '<actuator><position joint="j"/></actuator></mujoco>'
    )
    with pytest.raises(ValueError, match="no actuated joint moves control-point site 'fixed'"):
        robots.load(unmoved, ["fixed"])
    assert robots.load(unmoved, ["s"]).n_joints == 1


def test_the_robot_schema_and_the_kinds_come_from_one_spec():
    """``RobotSchema`` (the run config's), ``SPEC_KEYS`` (what ``make`` accepts) and the kinds' keys are one
    source's: ``registry.RobotSpec``. A kind is registered under a spec key; another key is refused."""
    import dataclasses

    from kmfjax.app.config.schema import RobotSchema
    from kmfjax.sim.robots import registry

    spec_fields = [f.name for f in dataclasses.fields(registry.RobotSpec)]
    assert [f.name for f in dataclasses.fields(RobotSchema)] == spec_fields
    assert registry.SPEC_KEYS == set(spec_fields)
    assert list(registry.KINDS) == ["dh", "snake", "tdcr", "mjcf"] and set(registry.KINDS) <= registry.SPEC_KEYS
    with pytest.raises(ValueError, match=r"^robot kind 'urdf': not a key of a robot spec"):
        registry.register_kind("urdf", lambda spec, name, sites: None)
    assert "urdf" not in registry.KINDS
