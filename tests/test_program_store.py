"""The stored programs (``kmfjax.engine.program_store``): used on a second start, the same bits as the jitted
function, and refused after a version or source change or when damaged."""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kmfjax.engine import program_store


@dataclasses.dataclass(frozen=True)
class Static:
    scale: int = 3


def _fn(static):
    @jax.jit
    def f(tree, x):
        return {"y": jnp.sin(x) * static.scale + tree["a"] @ tree["b"], "n": jnp.sum(x > 0)}

    return f


ARGS = ({"a": np.arange(6.0, dtype=np.float32).reshape(2, 3), "b": np.ones((3, 4), np.float32)},
        np.linspace(-1, 1, 4).astype(np.float32))


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A fresh store in ``tmp_path`` with fresh counters and no programs in memory."""
    monkeypatch.setattr(program_store, "stats", {"hit": 0, "miss": 0, "reject": 0})
    program_store.forget()
    with program_store.using(tmp_path) as folder:
        yield folder
    program_store.forget()


def _call(static=Static()):
    return program_store.call("test", static, _fn(static), ARGS)


def _forget():
    """As a new process would start: nothing in memory."""
    program_store.forget()


def _same(a, b):
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_stored_then_loaded_with_the_same_bits(store):
    expected = _fn(Static())(*ARGS)
    first = _call()
    assert program_store.stats == {"hit": 0, "miss": 1, "reject": 0}
    assert len(list(store.glob("*.program"))) == 1 and len(list(store.glob("*.json"))) == 1
    _forget()
    second = _call()
    assert program_store.stats == {"hit": 1, "miss": 1, "reject": 0}
    _same(first, expected)
    _same(second, expected)
    # Other static data or other shapes are other programs.
    _call(Static(scale=4))
    assert program_store.stats["miss"] == 2 and len(list(store.glob("*.program"))) == 2


@pytest.mark.parametrize("change", ["source", "version"])
def test_a_source_or_version_change_is_not_loaded(store, monkeypatch, change):
    _call()
    _forget()
    if change == "source":
        monkeypatch.setattr(program_store, "source_hash", lambda: "edited")
    else:
        real = program_store._version
        monkeypatch.setattr(program_store, "_version", lambda d: "0.0.1" if d == "jaxlib" else real(d))
    out = _call()
    assert program_store.stats == {"hit": 0, "miss": 2, "reject": 0}
    assert len(list(store.glob("*.program"))) == 2  # compiled anew under its own key
    _same(out, _fn(Static())(*ARGS))


def test_the_source_hash_sees_every_python_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    h = program_store.tree_hash(tmp_path)
    (tmp_path / "notes.txt").write_text("not code")
    assert program_store.tree_hash(tmp_path) == h
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")  # one byte
    edited = program_store.tree_hash(tmp_path)
    assert edited != h
    (tmp_path / "sub" / "c.py").write_text("")  # a new, empty module
    assert program_store.tree_hash(tmp_path) not in (h, edited)
    # The whole package, every layer: a stored program must not outlive an edit of a controller (kmfjax/control)
    # or of the plant (kmfjax/sim), not only of the engine's own folder where this module lives.
    import kmfjax

    package = os.path.dirname(kmfjax.__file__)
    assert os.path.isfile(os.path.join(package, "control", "kmf.py"))
    assert program_store.source_hash() == program_store.tree_hash(package)
    assert program_store.source_hash() != program_store.tree_hash(os.path.dirname(program_store.__file__))


@pytest.mark.parametrize("damage", ["truncated", "other_key"])
def test_a_damaged_entry_is_refused_and_replaced(store, damage):
    expected = _fn(Static())(*ARGS)
    _call()
    _forget()
    (path,) = store.glob("*.program")
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    else:  # a file whose recorded key is not the one it is stored under
        meta, payload, tree = pickle.loads(path.read_bytes())
        path.write_bytes(pickle.dumps(({**meta, "static": "something else"}, payload, tree)))
    with pytest.warns(RuntimeWarning, match="cannot be used"):
        out = _call()
    assert program_store.stats == {"hit": 0, "miss": 2, "reject": 1}
    _same(out, expected)
    _forget()
    _call()  # the replacement is a good entry
    assert program_store.stats["hit"] == 1


def test_a_program_that_cannot_be_exported_runs_jitted_and_is_not_tried_again(store, monkeypatch):
    tries = []

    def refuse(jitted, args):
        tries.append(1)
        raise ValueError("a custom call that jax.export does not allow")

    monkeypatch.setattr(program_store, "_export", refuse)
    _same(_call(), _fn(Static())(*ARGS))
    assert len(list(store.glob("*.unexportable"))) == 1 and not list(store.glob("*.program"))
    _forget()
    _same(_call(), _fn(Static())(*ARGS))
    assert len(tries) == 1


def test_static_data_without_a_stable_description_is_not_stored(store):
    class Opaque:  # its repr is an address
        pass

    out = program_store.call("test", Opaque(), _fn(Static()), ARGS)
    _same(out, _fn(Static())(*ARGS))
    assert not list(store.glob("*.program"))


def test_old_entries_are_pruned(store, monkeypatch):
    monkeypatch.setattr(program_store, "MAX_ENTRIES", 2)
    for scale in (1, 2, 3, 4):
        _call(Static(scale=scale))
    assert len(list(store.glob("*.program"))) == 2 and len(list(store.glob("*.json"))) == 2


def test_off_and_bad_folders(tmp_path):
    with program_store.using(None):
        assert program_store.folder() is None
        _same(program_store.call("test", Static(), _fn(Static()), ARGS), _fn(Static())(*ARGS))
    with pytest.raises(ValueError, match="empty path"):
        program_store.use("")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with program_store.using(blocker / "sub") as folder:
        assert folder is None  # cannot be created: a warning in the log, and no store


def test_a_second_process_loads_the_program(tmp_path):
    """Across processes: the second start loads the stored program (and gives the same bits)."""
    code = textwrap.dedent(f"""
        import sys, numpy as np
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from test_program_store import _call, ARGS
        from kmfjax.engine import program_store
        program_store.use({str(tmp_path / 'store')!r})
        out = _call()
        np.save({str(tmp_path)!r} + f"/y{{sys.argv[1]}}.npy", np.asarray(out["y"]))
        print(program_store.stats)
    """)
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    runs = [subprocess.run([sys.executable, "-c", code, str(i)], env=env, capture_output=True, text=True, check=True)
            for i in (1, 2)]
    assert "'miss': 1" in runs[0].stdout.splitlines()[-1], runs[0].stdout
    assert "'hit': 1" in runs[1].stdout.splitlines()[-1], runs[1].stdout
    np.testing.assert_array_equal(np.load(tmp_path / "y1.npy"), np.load(tmp_path / "y2.npy"))


def test_episodes_through_a_stored_program_are_the_same_bits(store):
    """The engine's episode program: jitted, exported and stored, then loaded, all the same bits."""
    from kmfjax.sim import robots
    from kmfjax.control.episode import EpisodeSettings
    from kmfjax.control.kmf import KMFConfig
    from kmfjax.engine.rollout import EngineConfig, oracle_assignment, run_episodes
    from kmfjax.sim.plant import make_plant
    from kmfjax.sim.targets import random_tasks

    robot = robots.make("planar2")
    plant = make_plant(robot)
    with program_store.using(None):
        tasks = random_tasks(plant, jax.random.key(3), 4, -0.6, 0.6)
    S = oracle_assignment(robot, plant)
    cfg, engine = KMFConfig(), EngineConfig(chunk_size=4)  # test_traced's program (one XLA cache entry)

    def run():
        return run_episodes(plant, tasks, cfg, jax.random.key(0), S=S, engine=engine, episode=EpisodeSettings(budget=25))

    with program_store.using(None):
        plain = run()
    stored = run()
    assert program_store.stats == {"hit": 0, "miss": 1, "reject": 0}
    _forget()
    loaded = run()
    assert program_store.stats == {"hit": 1, "miss": 1, "reject": 0}
    for out in (stored, loaded):
        assert out.keys() == plain.keys()
        for k in plain:
            if k != "wall_s":
                np.testing.assert_array_equal(out[k], plain[k], err_msg=k)
    assert plain["success"].any()
