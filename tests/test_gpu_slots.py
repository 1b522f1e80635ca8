"""GPU claims of the joblib launcher's workers (kmfjax.app.gpu_slots), with made-up GPU lists."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from kmfjax.app import gpu_slots

# A process that claims GPUs, reports them, and holds them until its stdin closes.
HOLDER = textwrap.dedent("""
    import os, sys
    from kmfjax.app import gpu_slots
    try:
        got = gpu_slots.pin(int(sys.argv[2]), lock_dir=sys.argv[1])
    except RuntimeError as e:
        print("BUSY", e, flush=True)
    else:
        print("GOT", os.environ["CUDA_VISIBLE_DEVICES"], ",".join(got), flush=True)
    sys.stdin.read()
""")


def _holder(lock_dir, per_job, visible):
    env = {"PATH": "/usr/bin:/bin", "CUDA_VISIBLE_DEVICES": visible, "PYTHONPATH": ":".join(sys.path)}
    p = subprocess.Popen([sys.executable, "-c", HOLDER, str(lock_dir), str(per_job)], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True, env=env)
    return p, p.stdout.readline().split()


def test_workers_get_different_gpus_and_a_dead_workers_gpu_is_free_again(tmp_path):
    a, got_a = _holder(tmp_path, 1, "4,5")
    b, got_b = _holder(tmp_path, 1, "4,5")
    c, got_c = _holder(tmp_path, 1, "4,5")
    try:
        assert got_a[:2] == ["GOT", "4"] and got_b[:2] == ["GOT", "5"]  # CUDA_VISIBLE_DEVICES narrowed
        assert got_c[0] == "BUSY" and "n_jobs" in " ".join(got_c)
        a.kill()  # the OS drops a dead process's lock, however it died
        a.wait()
        d, got_d = _holder(tmp_path, 1, "4,5")
        assert got_d[:2] == ["GOT", "4"]
        d.communicate("")
    finally:
        for p in (a, b, c):
            if p.poll() is None:
                p.communicate("")


def test_several_gpus_per_job(tmp_path):
    a, got_a = _holder(tmp_path, 2, "0,1,2,3")
    b, got_b = _holder(tmp_path, 2, "0,1,2,3")
    try:
        assert got_a[:2] == ["GOT", "0,1"] and got_b[:2] == ["GOT", "2,3"]
    finally:
        a.communicate("")
        b.communicate("")


def test_a_process_keeps_its_gpus_for_later_jobs(tmp_path, monkeypatch):
    monkeypatch.setattr(gpu_slots, "_held", {})
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1,2")
    assert gpu_slots.pin(1, lock_dir=tmp_path) == ["0"]
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0")  # what the first pin left
    assert gpu_slots.pin(1, lock_dir=tmp_path) == ["0"]  # a reused worker: the same GPU, no second lock


def test_nothing_to_pin_and_bad_values(tmp_path, monkeypatch):
    monkeypatch.setattr(gpu_slots, "_held", {})
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    assert gpu_slots.visible_gpus() == [] and gpu_slots.pin(1, lock_dir=tmp_path) is None
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "-1")
    assert gpu_slots.visible_gpus() == []
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1")
    for platforms, want in [("cpu", []), ("cuda", ["0", "1"]), ("cuda,cpu", ["0", "1"]), ("", ["0", "1"])]:
        monkeypatch.setenv("JAX_PLATFORMS", platforms)  # a CPU job on a GPU machine claims no GPU
        assert gpu_slots.visible_gpus() == want, platforms
    monkeypatch.delenv("JAX_PLATFORMS")
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1")
    assert gpu_slots.pin(0, lock_dir=tmp_path) is None  # KMFJAX_GPUS_PER_JOB=0: not pinned
    with pytest.raises(ValueError, match="has 2 GPU"):
        gpu_slots.pin(3, lock_dir=tmp_path)
    with pytest.raises(ValueError, match=">= 0"):
        gpu_slots.pin(-1, lock_dir=tmp_path)


def test_jobs_at_once_is_the_joblib_default_n_jobs(monkeypatch):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1,2,3,4,5,6,7")
    monkeypatch.delenv(gpu_slots.GPUS_PER_JOB_ENV, raising=False)
    assert gpu_slots.jobs_at_once(2) == 8
    monkeypatch.setenv(gpu_slots.GPUS_PER_JOB_ENV, "4")
    assert gpu_slots.jobs_at_once(2) == 2
    monkeypatch.setenv(gpu_slots.GPUS_PER_JOB_ENV, "x")
    with pytest.raises(ValueError, match="KMFJAX_GPUS_PER_JOB must be an integer"):
        gpu_slots.jobs_at_once(2)
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    monkeypatch.delenv(gpu_slots.GPUS_PER_JOB_ENV)
    assert gpu_slots.jobs_at_once(2) == 2
    from kmfjax.app.cli import compose

    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1,2")
    assert compose(["hydra/launcher=joblib"], return_hydra=True).hydra.launcher.n_jobs == 3
