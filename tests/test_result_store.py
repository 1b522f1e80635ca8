"""The kept results of a deterministic program (``kmfjax.engine.result_store``): a second call with the same
inputs reads them back bit for bit without running (or loading) the program; other inputs, another program or a
damaged file compute them again; with the program store off nothing is kept."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.engine import program_store, result_store
from kmfjax.sim import robots
from kmfjax.sim.plant import make_plant
from kmfjax.sim.targets import random_tasks


@jax.jit
def _f(key, x, scale):
    return {"y": jnp.sin(x) * scale + jax.random.normal(key, x.shape), "n": jnp.sum(x > 0), "k": key}


def _args(seed=0, n=5):
    return jax.random.key(seed), np.linspace(-1, 1, n).astype(np.float32), np.float32(2.0)


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(result_store, "stats", {"hit": 0, "miss": 0})
    monkeypatch.setattr(program_store, "stats", {"hit": 0, "miss": 0, "reject": 0})
    program_store.forget()
    with program_store.using(tmp_path) as folder:
        yield folder
    program_store.forget()


def _same(a, b):
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert jax.typeof(x) == jax.typeof(y)  # shape, dtype and weak type
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_second_call_reads_the_results_without_the_program(store, monkeypatch):
    first = result_store.call("t", "s", _f, _args())
    assert result_store.stats == {"hit": 0, "miss": 1} and program_store.stats["miss"] == 1
    program_store.forget()  # as a new process: nothing in memory

    def no_program(*a, **k):
        raise AssertionError("a kept result must not reach the program store")

    monkeypatch.setattr(program_store, "call", no_program)
    second = result_store.call("t", "s", _f, _args())
    assert result_store.stats == {"hit": 1, "miss": 1}
    _same(first, second)
    _same(first, _f(*_args()))


@pytest.mark.parametrize("change", ["key", "values", "shape", "static", "name"])
def test_other_inputs_compute_again(store, change):
    result_store.call("t", "s", _f, _args())
    name, static, args = "t", "s", _args()
    if change == "key":
        args = _args(seed=1)
    elif change == "values":
        args = (args[0], args[1] + np.float32(1e-6), args[2])
    elif change == "shape":
        args = _args(n=6)
    elif change == "static":
        static = "other"
    else:
        name = "u"
    out = result_store.call(name, static, _f, args)
    assert result_store.stats == {"hit": 0, "miss": 2}
    _same(out, _f(*args))
    assert len(list((store / "results").glob("*.results"))) == 2


def test_damaged_entry_is_computed_again(store):
    first = result_store.call("t", "s", _f, _args())
    (path,) = (store / "results").glob("*.results")
    path.write_bytes(path.read_bytes()[:20])
    again = result_store.call("t", "s", _f, _args())
    assert result_store.stats == {"hit": 0, "miss": 2}
    _same(first, again)
    assert result_store.call("t", "s", _f, _args()) is not None and result_store.stats["hit"] == 1  # rewritten


def test_an_unwritable_folder_only_keeps_nothing(store):
    (store / "results").write_text("a file where the folder would be")
    out = result_store.call("t", "s", _f, _args())
    _same(out, _f(*_args()))
    result_store.call("t", "s", _f, _args())
    assert result_store.stats == {"hit": 0, "miss": 2}


def test_large_results_are_not_kept(store, monkeypatch):
    monkeypatch.setattr(result_store, "MAX_BYTES", 8)
    result_store.call("t", "s", _f, _args())
    assert not list(store.glob("results/*.results"))
    result_store.call("t", "s", _f, _args())
    assert result_store.stats == {"hit": 0, "miss": 2}


def test_weakly_typed_results_are_not_kept(store):
    weak = jax.jit(lambda x: (x * 2, 3.0))
    out = result_store.call("w", "s", weak, (np.float32(1.0),))
    assert jax.typeof(out[1]).weak_type and result_store.stats == {"hit": 0, "miss": 1}
    again = result_store.call("w", "s", weak, (np.float32(1.0),))
    assert jax.typeof(again[1]).weak_type and result_store.stats == {"hit": 0, "miss": 2}


def test_without_a_store_nothing_is_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(result_store, "stats", {"hit": 0, "miss": 0})
    with program_store.using(None):  # the suite's own store is on (tests/conftest.py)
        assert program_store.folder() is None
        _same(result_store.call("t", "s", _f, _args()), _f(*_args()))
    assert result_store.stats == {"hit": 0, "miss": 0}


def test_random_tasks_through_kept_results_are_bit_identical(store):
    plant = make_plant(robots.make("planar2"))
    draw = functools.partial(random_tasks, plant, jax.random.key(7), 70, -0.6, 0.6, min_dist=0.1, first_index=3)
    direct = draw()
    first = draw(call=functools.partial(result_store.call, "targets"))
    program_store.forget()
    second = draw(call=functools.partial(result_store.call, "targets"))
    assert result_store.stats == {"hit": 2, "miss": 2}  # two blocks of 64, each computed once, read once
    _same(direct, first)
    _same(direct, second)
