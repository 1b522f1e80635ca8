"""Episodes sharded over several devices give the single-device results (forced 2-device CPU)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from kmfjax.engine.rollout import EngineConfig, episode_devices

# One subprocess (XLA reads the device count once, at start-up): the robustness workload
# at a small size on 1 device in one chunk of 10, on 2 devices in chunks of 4 = 2 episodes
# per device (another batch shape: 2, not 10; in the last chunk device 1's half is all
# padding), and on 1 device in chunks of 1 (run as 2: a batch of one would round
# differently), per-episode arrays. One compilation for device 0, then two (shape 2,
# devices 0 and 1) at once: each device compiles the program for itself, so 2 devices test
# the sharding as 4 did with three compilations instead of five (the fixture: 97 s -> 52 s
# on 2 cores). The controller is Broyden: sharding is the engine's, the same for every
# controller, and Broyden's program compiles in under half the time of KMF's.
SCRIPT = textwrap.dedent(
    """
    import dataclasses, json, sys
    import kmfjax, jax, numpy as np
    from kmfjax.engine.rollout import run_episodes
    from kmfjax.app.experiment import cell_inputs, plan
    assert jax.local_device_count() == 2, jax.devices()
    cfg = kmfjax.compose(["experiment=robustness", "episodes=10", "budget=25", "progress=false", "controller=broyden"])
    p = plan(cfg)
    key = jax.random.key(int(cfg.seed))
    c = cell_inputs(p, p.cells[0], key)
    out = {}
    for name, devices, chunk in (("one", 1, 10), ("two", 2, 4), ("one_by_1", 1, 1)):
        engine = dataclasses.replace(p.engine, devices=devices, chunk_size=chunk)
        res = run_episodes(c.plant, c.tasks, p.controller, jax.random.fold_in(key, 1), S=c.S, engine=engine, episode=p.episode)
        out[name] = {k: np.asarray(res[k]).tolist() for k in ("success", "steps", "explore_steps", "reason", "final_dist", "final_q")}
    # A run of 4 episodes (its own tasks, built for episodes 0..3 alone), chunks of 2 as above.
    c4 = cell_inputs(p, p.cells[0], key, count=4)
    res = run_episodes(c4.plant, c4.tasks, p.controller, jax.random.fold_in(key, 1), S=c4.S,
                       engine=dataclasses.replace(p.engine, chunk_size=2), episode=p.episode)
    out["first4"] = {k: np.asarray(res[k]).tolist() for k in out["one"]}
    out["same_tasks"] = bool(np.array_equal(np.asarray(c4.tasks.targets), np.asarray(c.tasks.targets)[:4]))
    print('RESULT ' + json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def sharded_runs():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [x for x in proc.stdout.splitlines() if x.startswith('RESULT ')]
    assert line, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(line[-1][len('RESULT '):])


def test_results_do_not_depend_on_devices_chunks_or_run_size(sharded_runs):
    """Bit for bit: 1 device in one chunk of 10; 2 devices with 2 episodes each (so also another
    batch shape); 1 device, one episode at a time; a run of only the first 4 episodes."""
    one = sharded_runs["one"]
    assert len(one["steps"]) == 10
    for other in ("two", "one_by_1"):
        for k in one:
            np.testing.assert_array_equal(np.asarray(sharded_runs[other][k]), np.asarray(one[k]), err_msg=f"{other}: {k}")
    # Reproducible whatever the number of episodes in the run: a 4-episode run is the first 4.
    assert sharded_runs["same_tasks"]
    for k in one:
        np.testing.assert_array_equal(np.asarray(sharded_runs["first4"][k]), np.asarray(one[k])[:4], err_msg=k)
    # The check is not vacuous: the episodes did different things.
    assert len({tuple(np.round(q, 3)) for q in one["final_q"]}) == 10 and 0 < sum(one["success"]) < 10


def test_device_count_is_validated():
    with pytest.raises(ValueError, match="engine.devices must be >= 0"):
        EngineConfig(devices=-1)
    with pytest.raises(ValueError, match=r"engine.devices=64: only \d+ local device"):
        episode_devices(64)
    assert len(episode_devices(1)) == 1 and episode_devices(0) == episode_devices(len(episode_devices(0)))
