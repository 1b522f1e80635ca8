"""Runs are stored chunk by chunk: a run killed with SIGKILL and run again loses and repeats nothing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from kmfjax.app import experiment
from kmfjax.app.cli import compose
from kmfjax.app.store.run_store import Chunk, RunStore, is_complete
from kmfjax.app.config.schema import ConfigError

# 30 chunks of 2 (budget and tracing as the smoke runs, so the episode program is compiled once).
OVERRIDES = ["experiment=robustness", "episodes=60", "budget=30", "engine.chunk_size=2", "engine.trace=true",
             "progress=false"]
N_CHUNKS = 30


def _manifest(d):
    try:
        return json.loads((d / "manifest.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _cli(run_dir):
    return [sys.executable, "-m", "kmfjax.app.cli", *OVERRIDES, f"hydra.run.dir={run_dir}"]


@pytest.fixture(scope="module")
def killed_and_resumed(tmp_path_factory):
    """``(run_dir, manifest after the kill, chunk files after the kill, resumed stdout+stderr)``."""
    d = tmp_path_factory.mktemp("killed")
    proc = subprocess.Popen(_cli(d), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 900
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            m = _manifest(d)
            if m and m["chunks"]:
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.005)
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate()
    assert proc.returncode == -signal.SIGKILL, f"the run was not killed mid-way (rc {proc.returncode}): {err[-2000:]}"
    after_kill = _manifest(d)
    files = {f.name: (f.stat().st_ino, f.stat().st_mtime_ns) for f in (d / "chunks").iterdir()}
    resumed = subprocess.run(_cli(d), capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    return d, after_kill, files, resumed.stdout + resumed.stderr


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("whole")
    return d, experiment.run(compose(OVERRIDES), d)


def test_killed_run_resumes_without_recomputing_or_losing_chunks(killed_and_resumed):
    d, after_kill, files, log = killed_and_resumed
    done_before = after_kill["chunks"]
    assert 1 <= len(done_before) < N_CHUNKS, "the kill should land between the first and the last chunk"
    assert all(r["attempt"] == 1 for r in done_before.values())
    # Every finished chunk's file was in place when the run died (its record comes after the rename).
    assert {f"{name}.parquet" for name in done_before} <= set(files)
    final = _manifest(d)
    assert final["complete"] and final["attempts"] == 2 and final["total_chunks"] == N_CHUNKS
    recs = final["chunks"]
    assert len(recs) == N_CHUNKS
    for name, r in done_before.items():  # not recomputed: still the first attempt's record
        assert recs[name] == r
    assert sum(r["attempt"] == 2 for r in recs.values()) == N_CHUNKS - len(done_before)
    spans = sorted((r["start"], r["stop"]) for r in recs.values())
    assert spans == [(s, s + 2) for s in range(0, 60, 2)]  # each episode in exactly one chunk
    assert f"resuming: {2 * len(done_before)} episodes already done" in log
    summary = json.loads((d / "summary.json").read_text())
    assert summary["chunks"] == {"total": N_CHUNKS, "computed": N_CHUNKS - len(done_before),
                                 "from_earlier_attempts": len(done_before)}
    assert not (d / "chunks").exists()  # combined into the run's tables


def test_resumed_tables_equal_an_uninterrupted_run(killed_and_resumed, uninterrupted):
    d, *_ = killed_and_resumed
    whole, _ = uninterrupted
    for table in ("episodes", "steps"):
        a, b = pd.read_parquet(d / f"{table}.parquet"), pd.read_parquet(whole / f"{table}.parquet")
        a, b = a.drop(columns=["chunk_wall_s"], errors="ignore"), b.drop(columns=["chunk_wall_s"], errors="ignore")
        assert len(a) == len(b) > 0
        pd.testing.assert_frame_equal(a, b)
    ep = pd.read_parquet(d / "episodes.parquet")
    assert list(ep["episode"]) == list(range(60)) and ep["success"].nunique() == 2  # the episodes differ


def test_finished_run_is_not_run_again_and_another_config_is_refused(uninterrupted):
    d, summary = uninterrupted
    before = (d / "episodes.parquet").stat().st_mtime_ns
    again = experiment.run(compose(OVERRIDES), d)
    assert again == summary and (d / "episodes.parquet").stat().st_mtime_ns == before
    with pytest.raises(ConfigError, match=r"holds another run .*budget: 30 -> 31"):
        experiment.run(compose([*OVERRIDES, "budget=31"]), d)
    # Progress and the device count cannot change a result: not part of the fingerprint.
    assert experiment.run(compose([*OVERRIDES, "progress=true", "engine.devices=0"]), d) == summary


def test_every_json_file_a_run_writes_parses_strictly(uninterrupted, tmp_path):
    """``summary.json`` and ``manifest.json`` (and any other JSON the run leaves) have no bare NaN; the summary
    ``kmfjax.run`` returns is the one in the file."""
    from test_strict_json import _strict

    d, summary = uninterrupted
    files = sorted(d.rglob("*.json"))
    assert {f.name for f in files} >= {"summary.json", "manifest.json"}
    for f in files:
        _strict(f.read_text())
    assert _strict((d / "summary.json").read_text()) == summary
    # A run with no success (sigma out of reach; sigma is data, so no new program): its medians are null.
    none = tmp_path / "none"
    got = experiment.run(compose([*OVERRIDES, "episodes=4", "sigma=1e-9"]), none)
    text = (none / "summary.json").read_text()
    assert got["successes"] == 0 and None in got.values() and "NaN" not in text
    assert _strict(text) == got


def test_a_key_added_later_leaves_the_fingerprint_of_runs_without_it():
    """A run folder stored before ``plant.module`` existed still resumes: the key is left out while null."""
    from kmfjax.app.store.run_store import fingerprint_config

    before = {"budget": 30, "plant": {"mode": "kinematic"}}
    now = {"budget": 30, "plant": {"mode": "kinematic", "module": None}}
    assert fingerprint_config(before) == fingerprint_config(now)
    own = fingerprint_config({"budget": 30, "plant": {"mode": "halfway", "module": "mine.halfway"}})
    assert own[0] != fingerprint_config(before)[0] and own[1]["plant.module"] == "mine.halfway"
    # Another null key is still part of it (only keys added after runs were stored are left out).
    assert fingerprint_config({**before, "label": None})[0] != fingerprint_config(before)[0]


def test_store_records_a_chunk_only_after_its_files(tmp_path):
    store = RunStore(tmp_path, {"a": 1, "engine": {"devices": 1}}, n_cells=1, episodes=5, chunk_size=2)
    assert [(c.start, c.stop) for c in store.plan] == [(0, 2), (2, 4), (4, 5)]
    ch = store.plan[0]
    ep = pd.DataFrame({"episode": [0, 1], "x": [1.0, 2.0]})
    with pytest.raises(ValueError, match="2 rows for 1 episodes"):
        store.write(store.plan[2], ep, None, 1.0)
    assert not store.finished(store.plan[2])
    store.write(ch, ep, None, 0.5)
    assert store.finished(ch) and store.done_episodes == 2 and store.cell_wall(0) == 0.5
    # Reopened: the finished chunk is kept, the attempt counter moves on; a record whose file
    # is gone does not count as finished.
    again = RunStore(tmp_path, {"a": 1, "engine": {"devices": 4}}, n_cells=1, episodes=5, chunk_size=2)
    assert again.attempt == 2 and [c.start for c in again.pending(0)] == [2, 4]
    (tmp_path / "chunks" / f"{ch.name}.parquet").unlink()
    assert not again.finished(ch)
    with pytest.raises(ValueError, match=r"differs in a: 1 -> 2"):
        RunStore(tmp_path, {"a": 2}, n_cells=1, episodes=5, chunk_size=2)
    with pytest.raises(ValueError, match="chunked by 2, not 3"):
        RunStore(tmp_path, {"a": 1}, n_cells=1, episodes=5, chunk_size=3)
    assert Chunk(3, 40, 42).name == "c0003_e000000040"


def test_complete_means_summary_and_episodes(tmp_path, uninterrupted):
    """One definition of a finished run (run_store.is_complete), used by the run, ensure_run and jobs."""
    assert is_complete(uninterrupted[0])
    (tmp_path / "summary.json").write_text("{}")
    assert not is_complete(tmp_path)  # the episodes table is missing
    (tmp_path / "episodes.parquet").write_bytes(b"")
    assert is_complete(tmp_path) and not is_complete(tmp_path / "nothing")


def test_a_second_process_on_the_same_run_directory_is_refused(tmp_path, uninterrupted):
    """run.lock: a live holder refuses the run (nothing written); a dead one's lock is taken over."""
    import socket

    d = uninterrupted[0]
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (d / "run.lock").write_text(json.dumps({"host": socket.gethostname(), "pid": holder.pid}))
        with pytest.raises(ConfigError, match=rf"being written by process {holder.pid}"):
            experiment.run(compose(OVERRIDES), d)
        assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file() and p.name != "run.lock"} == before
    finally:
        holder.kill()
        holder.wait()
    # The holder is gone: its lock is taken over, the (complete) run answers, the lock is released.
    summary = experiment.run(compose(OVERRIDES), d)
    assert summary["episodes"] > 0 and not (d / "run.lock").exists()
    other = {"host": "another-host", "pid": 1}
    (d / "run.lock").write_text(json.dumps(other))
    with pytest.raises(ConfigError, match="another-host"):
        experiment.run(compose(OVERRIDES), d)
    (d / "run.lock").unlink()


def test_store_recomputes_a_chunk_whose_file_was_truncated_or_altered(tmp_path, caplog):
    store = RunStore(tmp_path, {"a": 1}, n_cells=1, episodes=6, chunk_size=2)
    ep = pd.DataFrame({"episode": [0, 1], "x": [1.0, 2.0]})
    for ch in store.plan:
        store.write(ch, ep, ep if ch.start == 4 else None, 0.5)
    recs = _manifest(tmp_path)["chunks"]
    assert set(recs[store.plan[2].name]["sha256"]) == {"episodes", "steps"} and len(recs[store.plan[0].name]["sha256"]["episodes"]) == 64
    first, second, third = (tmp_path / "chunks" / f"{ch.name}.parquet" for ch in store.plan)
    first.write_bytes(first.read_bytes()[:-10])  # truncated
    data = bytearray(second.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one byte altered, same size
    second.write_bytes(bytes(data))
    (tmp_path / "chunks" / f"{store.plan[2].name}.steps.parquet").write_bytes(b"")  # its steps lost
    caplog.set_level("WARNING", logger="kmfjax")
    again = RunStore(tmp_path, {"a": 1}, n_cells=1, episodes=6, chunk_size=2)
    assert [c.start for c in again.pending(0)] == [0, 2, 4]
    assert "truncated or altered" in caplog.text and store.plan[0].name in caplog.text
    # Rewritten, they are finished again.
    for ch in again.plan:
        again.write(ch, ep, None, 0.5)
    assert RunStore(tmp_path, {"a": 1}, n_cells=1, episodes=6, chunk_size=2).pending(0) == []


def test_a_run_resumed_over_a_damaged_chunk_recomputes_it(tmp_path, uninterrupted, monkeypatch):
    """A run that died after 3 chunks, one of whose files was then truncated: the resumed run computes that
    chunk again and its tables equal the uninterrupted run's."""
    calls = []
    real = experiment.run_chunk

    def dies_after_three(*args):
        if len(calls) == 3:
            raise KeyboardInterrupt("killed")
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(experiment, "run_chunk", dies_after_three)
    with pytest.raises(KeyboardInterrupt):
        experiment.run(compose(OVERRIDES), tmp_path)
    monkeypatch.setattr(experiment, "run_chunk", real)
    damaged = tmp_path / "chunks" / "c0000_e000000002.parquet"
    damaged.write_bytes(damaged.read_bytes()[: damaged.stat().st_size // 2])
    summary = experiment.run(compose(OVERRIDES), tmp_path)
    assert summary["chunks"] == {"total": N_CHUNKS, "computed": N_CHUNKS - 2, "from_earlier_attempts": 2}
    whole, _ = uninterrupted
    a, b = (pd.read_parquet(d / "episodes.parquet").drop(columns=["chunk_wall_s"]) for d in (tmp_path, whole))
    pd.testing.assert_frame_equal(a, b)
