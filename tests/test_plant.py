"""The MJX plant: poses against a NumPy DH chain, modes, batching, errors, CPU flags."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kmfjax.dq as kd
from dqref import CONTINUUM9_ALPHA, dh_chain
from kmfjax.sim import robots
from kmfjax.sim.plant import PlantConfig, actuate, joint_positions, make_plant, observe, poses_at, reset, unobserved

ALL_SITES = [f"link{i}_end" for i in range(1, 10)]


@pytest.fixture(scope="module")
def c9():
    return robots.make("continuum9", sites=ALL_SITES)


@pytest.fixture(scope="module")
def kin(c9):
    return make_plant(c9)


def test_mjx_site_poses_match_numpy_dh_chain(kin, rng):
    qs = rng.uniform(-np.pi, np.pi, (16, 9))
    poses = np.asarray(jax.jit(jax.vmap(lambda q: poses_at(kin, q)))(qs.astype(np.float32)))
    for q, P in zip(qs, poses):
        Ts = dh_chain(q, a=0.05, alpha=CONTINUUM9_ALPHA)
        want = np.stack([T[:3, 3] for T in Ts])
        np.testing.assert_allclose(np.asarray(kd.dq_translation(P)), want, atol=1e-6)
        R = np.asarray(kd.quat_to_matrix(P[:, :4]))
        np.testing.assert_allclose(R, np.stack([T[:3, :3] for T in Ts]), atol=1e-6)


def test_table2_target_reproduces_paper(kin):
    from kmfjax.sim.targets import named_task

    task = named_task(kin, "table2")
    ee = task.targets[-1]
    np.testing.assert_allclose(np.asarray(kd.dq_translation(ee)), [0.4218, 0.0240, 0.0605], atol=6e-5)
    np.testing.assert_allclose(np.asarray(kd.quat_to_euler_zyx(ee[:4])), [0.6202, -0.6009, 2.7578], atol=1e-4)


def test_controller_interface_observe_actuate(kin):
    s = reset(kin)
    P0 = observe(kin, s)
    assert P0.shape == (9, 8)
    s1 = actuate(kin, s, jnp.full(9, 0.1))
    np.testing.assert_allclose(np.asarray(joint_positions(kin, s1)), 0.1, atol=1e-6)
    np.testing.assert_allclose(np.asarray(observe(kin, s1)), np.asarray(poses_at(kin, jnp.full(9, 0.1))), atol=1e-6)


def test_enabled_joints_and_clipping(c9):
    plant = make_plant(c9, PlantConfig(n_enabled=2))
    s = actuate(plant, reset(plant), jnp.full(9, 0.3))
    q = np.asarray(joint_positions(plant, s))
    np.testing.assert_allclose(q, [0] * 7 + [0.3, 0.3], atol=1e-7)
    s = actuate(plant, s, jnp.full(9, 10.0))
    np.testing.assert_allclose(np.asarray(joint_positions(plant, s))[-2:], np.pi, atol=1e-6)


# The dynamic tests below share one compiled actuate (the plant is an argument; its settings are data).
@pytest.mark.xdist_group("plant_dynamic")
def test_dynamic_converges_and_agrees_with_kinematic(c9, kin):
    dyn = make_plant(c9, PlantConfig(mode="dynamic", substeps=4))
    b = jnp.asarray(np.random.default_rng(1).uniform(-0.1, 0.1, 9), jnp.float32)
    s = actuate(dyn, reset(dyn), b)
    q = np.asarray(joint_positions(dyn, s))
    assert np.abs(q - np.asarray(b)).max() < 1e-3  # settled within the default substeps
    for _ in range(5):
        s = actuate(dyn, s, jnp.zeros(9))
    sk = actuate(kin, reset(kin), b)
    np.testing.assert_allclose(np.asarray(observe(dyn, s)), np.asarray(observe(kin, sk)), atol=1e-4)


@pytest.mark.xdist_group("plant_dynamic")
def test_dynamic_settings_change_the_plant(c9):
    grav = make_plant(c9, PlantConfig(mode="dynamic", gravity=True, kp=1e3, damping=5.0))
    nominal = make_plant(c9, PlantConfig(mode="dynamic"))
    assert float(grav.model.opt.gravity[2]) == pytest.approx(-9.81)
    assert float(nominal.model.opt.gravity[2]) == 0.0
    qg = joint_positions(grav, actuate(grav, reset(grav, jnp.full(9, 0.4)), jnp.zeros(9)))
    assert np.abs(np.asarray(qg) - 0.4).max() > 1e-4  # a soft servo sags under gravity


def test_substeps_are_data_one_program_for_every_count():
    robot = robots.make("planar2")
    plants = {k: make_plant(robot, PlantConfig(mode="dynamic", substeps=k)) for k in (1, 3, 10)}
    step = jax.jit(lambda p, s, b: actuate(p, s, b))  # a cache of its own
    b = jnp.array([0.3, -0.2])
    out = {k: step(p, reset(p), b) for k, p in plants.items()}
    assert step._cache_size() == 1  # one compiled program for 1, 3 and 10 substeps
    # 3 substeps are 3 single substeps under the same command (the first sets it, then zero increments).
    one = plants[1]
    s = step(one, reset(one), b)
    for _ in range(2):
        s = step(one, s, jnp.zeros(2))
    np.testing.assert_array_equal(np.asarray(s.data.qpos), np.asarray(out[3].data.qpos))
    np.testing.assert_array_equal(np.asarray(s.data.qvel), np.asarray(out[3].data.qvel))
    assert not np.array_equal(np.asarray(out[3].data.qpos), np.asarray(out[10].data.qpos))


def _name(mx, adr):
    return bytes(mx.names[adr:]).split(b"\0", 1)[0].decode()


def test_robots_that_compute_alike_share_a_program_and_keep_their_names():
    """continuum9 and continuum9_continuous differ in their name and joint ranges only (ranges are data)."""
    sites = ["link3_end", "link9_end"]
    limited, continuous = (make_plant(robots.make(n, sites=sites)) for n in ("continuum9", "continuum9_continuous"))
    assert jax.tree_util.tree_structure(limited) == jax.tree_util.tree_structure(continuous)
    step = jax.jit(lambda p, s, b: actuate(p, s, b))  # a cache of its own
    b = jnp.full(9, 0.5)
    s_lim, s_cont = (step(p, reset(p), b) for p in (limited, continuous))
    for _ in range(8):  # 4.5 rad: past continuum9's range, not past the continuous robot's
        s_lim, s_cont = step(limited, s_lim, b), step(continuous, s_cont, b)
    assert step._cache_size() == 1
    assert np.asarray(joint_positions(limited, s_lim)).max() < 4.0 < np.asarray(joint_positions(continuous, s_cont)).min()
    mx = continuous.model
    assert _name(mx, 0) == "kmfjax"
    assert [_name(mx, a) for a in mx.name_siteadr[continuous.site_ids]] == sites
    assert [_name(mx, a) for a in mx.name_jntadr] == [f"joint{i}" for i in range(1, 10)]


def test_pulse_mode_moves_joints():
    robot = robots.make("planar2", actuator="motor", damping=0.05)
    plant = make_plant(robot, PlantConfig(mode="pulse", substeps=10))
    s = actuate(plant, reset(plant), jnp.array([0.5, 0.0]))
    q = np.asarray(joint_positions(plant, s))
    assert np.all(np.isfinite(q)) and abs(q[0]) > 1e-5


@pytest.mark.parametrize("name", ["continuum9", "planar2", "arm3", "panda7", "snake"])
def test_builtin_robot_smoke_vmap(name):
    robot = robots.make(name)
    plant = make_plant(robot)
    m = robot.n_joints
    q0 = jnp.broadcast_to(jnp.asarray(robot.home, jnp.float32), (8, m))

    @jax.jit
    def run(q0, b):
        s = jax.vmap(lambda q: reset(plant, q))(q0)
        s = jax.vmap(lambda st, x: actuate(plant, st, x))(s, b)
        return jax.vmap(lambda st: observe(plant, st))(s)

    out = np.asarray(run(q0, 0.05 * jnp.ones((8, m))))
    assert out.shape == (8, robot.n_points, 8) and np.all(np.isfinite(out))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_enabled": 10}, "between 1 and 9"),
        ({"n_enabled": 0}, "between 1 and 9"),
        ({"mode": "pulse"}, "needs torque motors"),
    ],
)
def test_bad_plant_settings(c9, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_plant(c9, PlantConfig(**kwargs))


@pytest.mark.parametrize("kwargs, key", [({"mode": "magic"}, "plant.mode"), ({"substeps": 0}, "plant.substeps"),
                                         ({"kp": -1.0}, "plant.kp"), ({"timestep": 0.0}, "plant.timestep")])
def test_bad_plant_config_values(kwargs, key):
    with pytest.raises(ValueError, match=key):
        PlantConfig(**kwargs)


def test_plant_is_fast_on_cpu(kin):
    """The CPU flags are in place: a compiled kinematics call takes milliseconds, not seconds."""
    if jax.default_backend() == "cpu":
        assert "--xla_cpu_use_fusion_emitters=false" in os.environ.get("XLA_FLAGS", "")
    f = jax.jit(jax.vmap(lambda q: poses_at(kin, q)))
    q = jnp.zeros((64, 9))
    jax.block_until_ready(f(q))
    t0 = time.perf_counter()
    for _ in range(10):
        jax.block_until_ready(f(q + 0.01))
    per_call = (time.perf_counter() - t0) / 10
    assert per_call < 0.25, per_call  # without the flag: seconds per call (docs/design.md section 6)


def _flags_in_subprocess(env_extra):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "KMFJAX_XLA_FLAGS")}
    env.update(env_extra)
    code = "import os, kmfjax; print(os.environ.get('XLA_FLAGS', ''))"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.strip()


def test_xla_flags_added_but_never_override_the_user():
    """The CPU flags are added for the jaxlib versions that have them (0.10; a GPU machine's 0.11 has
    neither, and there nothing is added), never over a flag the user set."""
    from kmfjax import _xla_flags

    assert _flags_in_subprocess({"KMFJAX_XLA_FLAGS": "0"}) == ""
    if _xla_flags.jaxlib_version() not in _xla_flags.FLAG_VERSIONS:
        assert _flags_in_subprocess({}) == ""
        assert _flags_in_subprocess({"XLA_FLAGS": "--xla_dump_to=/tmp/x"}) == "--xla_dump_to=/tmp/x"
        return
    assert _flags_in_subprocess({}) == (
        "--xla_cpu_use_fusion_emitters=false --xla_cpu_enable_concurrency_optimized_scheduler=false"
    )
    mine = "--xla_cpu_use_fusion_emitters=true --xla_dump_to=/tmp/x"
    got = _flags_in_subprocess({"XLA_FLAGS": mine})
    assert got.startswith(mine) and "--xla_cpu_use_fusion_emitters=false" not in got
    assert "--xla_cpu_enable_concurrency_optimized_scheduler=false" in got


def test_xla_flags_only_for_the_jaxlib_versions_that_have_them(monkeypatch):
    from kmfjax import _xla_flags

    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.delenv("KMFJAX_XLA_FLAGS", raising=False)
    monkeypatch.setattr(_xla_flags, "_backends_started", lambda: False)
    # jaxlib 0.11 aborts on --xla_cpu_use_fusion_emitters: nothing is added there.
    assert _xla_flags.configure((0, 11)) == [] and "XLA_FLAGS" not in os.environ
    assert _xla_flags.configure((0, 10)) == list(_xla_flags.CPU_FLAGS)
    assert os.environ["XLA_FLAGS"] == " ".join(_xla_flags.CPU_FLAGS)
    assert _xla_flags.jaxlib_version() == tuple(int(x) for x in jax.__version__.split(".")[:2])


def test_the_gravity_scenario_sags_a_centimetre_on_well_damped_servos():
    """What conf/scenario/gravity.yaml states, measured again: tip sag at home >= 1 cm, a step command
    settles within 5% in 2 controller steps with little overshoot."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from bench_plant import scenario_table

    (g,) = scenario_table(["gravity"], settle_steps=60, horizon=10)
    assert g["tip_mm"] >= 10.0 and g["settle_steps"] <= 2 and g["overshoot"] < 0.05, g


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["f32", "f64"])
def test_an_unobserved_start_actuated_by_zero_is_reset_bit_for_bit(c9, dtype):
    """The engine's opening iteration: ``actuate(unobserved(q), 0)`` is ``reset(q)``, clipping included."""
    with jax.enable_x64(dtype == np.float64):
        plant = make_plant(c9)
        for q in np.random.default_rng(7).uniform(-4.0, 4.0, (4, 9)).astype(dtype):  # some beyond the ranges
            want, got = reset(plant, q), actuate(plant, unobserved(plant, q), np.zeros(9, dtype))
            np.testing.assert_array_equal(np.asarray(observe(plant, got)), np.asarray(observe(plant, want)))
            np.testing.assert_array_equal(np.asarray(got.command), np.asarray(want.command))
        before = unobserved(plant, np.zeros(9, dtype))
        assert not np.any(np.asarray(before.data.site_xmat))  # nothing computed yet


def test_unobserved_is_for_the_kinematic_and_quasistatic_plants_only(c9):
    with pytest.raises(ValueError, match="kinematic and quasistatic plants"):
        unobserved(make_plant(c9, PlantConfig(mode="dynamic")), np.zeros(9, np.float32))


def test_putting_a_plant_on_the_device_compiles_nothing(c9):
    """Its arrays are made on the host and copied: no small conversion program is compiled at each start
    (only MJX's own ``put_model`` compiles one, warmed here)."""
    from kmfjax.engine import compile_time
    from kmfjax.sim._mjx import mjx

    jax.clear_caches()
    mjx.put_model(c9.model)
    before = compile_time.totals()
    make_plant(c9, PlantConfig(joint_limit=1.0, n_enabled=5))
    assert (compile_time.totals() - before).compile_s == 0.0
