"""kmfjax.engine.op_count, and what it shows of the engine's programs: an episode program on the kinematic
plant holds MJX's kinematics once (the start pose comes from the loop's own kinematics), the target draw
holds it once, and the Gauss-Newton line search evaluates its two trial points with one copy of the objective."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.dq import qmul
from kmfjax.engine import op_count
from kmfjax.engine.rollout import compiled_chunk, oracle_assignment
from kmfjax.engine.traced import numbers, structure
from kmfjax.sim import robots
from kmfjax.sim.plant import PlantConfig, make_plant, poses_at
from kmfjax.sim.targets import _draw, random_tasks


def test_scans_count_their_length_and_origins_name_kmfjax_functions():
    def f(q):
        return jax.lax.scan(lambda c, _: (qmul(c, q), None), q, None, length=7)[0]

    static, per_call = op_count.count(jax.make_jaxpr(f)(np.array([1.0, 0, 0, 0], np.float32)))
    inside = [o for o in static if "dq/_quat:qmul" in o]
    assert inside and all(per_call[o] == 7 * static[o] for o in inside)
    assert not any(o.startswith("mjx") for o in static)


def test_loop_trips_multiply_nested_loops_and_unrolled_ones_have_none():
    def f(x, unroll):
        def outer(c, _):
            inner = jax.lax.scan(lambda d, _: (d * 1.5, None), c, None, length=6, unroll=unroll)[0]
            return inner + 1.0, None
        return jax.lax.scan(outer, x, None, length=5)[0]

    x = np.float32(1.0)
    assert op_count.loop_trips(jax.make_jaxpr(lambda x: f(x, 1))(x)) == (5, 6)  # 6 trips of the inner loop a step
    assert op_count.loop_trips(jax.make_jaxpr(lambda x: f(x, 4))(x)) == (5, 2)  # 6 iterations in 2 trips
    assert op_count.loop_trips(jax.make_jaxpr(lambda x: f(x, True))(x)) == (5, 0)  # no loop left


def _episode_jaxpr(mode: str, jaxpr: bool = False, trace: bool = False):
    robot = robots.make("planar2")
    plant = make_plant(robot, PlantConfig(mode=mode))
    tasks = random_tasks(plant, jax.random.key(0), 2, -0.5, 0.5)
    cfg, episode = KMFConfig(), EpisodeSettings(budget=10)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(1), i))(np.arange(2))
    extra = {"numbers": {k: np.asarray(v, np.float32) for k, v in numbers(cfg).items()},
             "episode": {k: np.asarray(v, np.float32) for k, v in numbers(episode).items()},
             "noise": np.zeros(2, np.float32), "dropout": np.zeros(2, np.float32), "lookahead": np.int32(1),
             "budget": None}
    fn = compiled_chunk(structure(cfg), structure(episode), trace)
    S = np.asarray(oracle_assignment(robot, plant), np.float32)
    program = jax.make_jaxpr(fn)(plant, tasks, keys, S, None, extra)
    return program if jaxpr else op_count.count(program, depth=4)[0]


def _mjx_under(static, function: str) -> int:
    return sum(n for o, n in static.items() if o.startswith("mjx") and function in o)


def test_an_episode_program_on_the_kinematic_plant_holds_mjx_kinematics_once():
    actuate, reset = "protocol:_actuate", "protocol:_reset"  # the jitted bodies of plant.actuate and plant.reset
    static = _episode_jaxpr("kinematic")
    assert _mjx_under(static, actuate) > 0
    assert _mjx_under(static, reset) == 0
    # The dynamic plant still starts from reset (its physics steps cannot make the start pose).
    assert _mjx_under(_episode_jaxpr("dynamic"), reset) > 0


def test_the_target_draw_holds_mjx_kinematics_once():
    plant = make_plant(robots.make("continuum9"))
    lo = np.full(9, -0.5, np.float32)
    one = op_count.count(jax.make_jaxpr(lambda q: poses_at(plant, q))(lo))[0]
    draw = op_count.count(jax.make_jaxpr(lambda *a: _draw(*a, 16))(
        plant, jax.random.key(0), np.arange(4, dtype=np.int32), lo, -lo, np.zeros(9, np.float32), np.float32(0)))[0]
    mjx = lambda c: sum(n for o, n in c.items() if o.startswith("mjx"))  # noqa: E731
    # vmap's batching adds a few (measured 1.13x one call); two calls, the start's and the candidates', were 2.1x.
    assert 0 < mjx(one) <= mjx(draw) < 1.5 * mjx(one)


def test_the_line_search_evaluates_the_objective_once_per_step():
    """``_gauss_newton``'s step: one evaluation of the distances for both trial points (a loop of two), one for the
    point weights, and the residual's own."""
    from kmfjax.control.regression import RegressionConfig, _gauss_newton

    rng = np.random.default_rng(0)
    k, n = 6, 3
    D = np.tile(np.array([1.0, 0, 0, 0, 0, 0, 0, 0], np.float32), (n, 1))
    Qs = np.tile(D[:, None], (1, k, 1))
    Qs = Qs + 0.01 * rng.standard_normal(Qs.shape).astype(np.float32)
    w = np.full(k, 0.1, np.float32)
    cfg = RegressionConfig()
    jaxpr = jax.make_jaxpr(lambda w: _gauss_newton(D, Qs, np.ones(n, np.float32), np.ones(k, np.float32), w, cfg,
                                                     irls=True))(w)
    static = op_count.count(jaxpr, depth=16)[0]
    trials = sum(v for o, v in static.items() if "_gauss_newton.<locals>.step" in o and "dists_sq" in o
                 and "point_weights" not in o)
    weights = sum(v for o, v in static.items() if "point_weights" in o and "dists_sq" in o)
    assert weights > 0 and trials == pytest.approx(weights, rel=0.1)  # one evaluation each, not two for the trials


def test_an_engine_step_launches_few_loop_trips():
    """The platform-free proxy of a GPU's kernels per step: the trips of the loops inside one step of the
    episode program (KMF's defaults). Each trip launches its body's kernels on a GPU. The solver's small
    loops are unrolled (``regression.UNROLL``): 307 trips a step before (the power iteration, FISTA's 60
    iterations four times, the line search), 73 now; a new loop in the step, or an unroll undone, shows here."""
    length, trips = op_count.loop_trips(_episode_jaxpr("kinematic", jaxpr=True, trace=True))
    assert length == 12  # the scan of a traced episode: budget 10 + 1, and the opening iteration
    assert trips <= 80, trips
    # Untraced, the loop over steps ends when the batch has finished (its trips are data), with the same step.
    untraced = _episode_jaxpr("kinematic", jaxpr=True)
    assert op_count.loop_trips(untraced) == (None, trips)
    # That loop asks once for the whole batch whether it has finished (one bool, not one per episode: a
    # batched condition is lowered as a select between old and new carries on every trip).
    (program,) = [e for e in untraced.jaxpr.eqns if "jaxpr" in e.params]  # the jitted chunk
    (steps,) = [e for e in program.params["jaxpr"].eqns if e.primitive.name == "while"]
    assert steps.params["cond_jaxpr"].out_avals[0].shape == ()
