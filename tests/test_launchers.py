"""Sweeps through Hydra's launchers (conf/hydra/launcher/), combined by ``kmfjax.app.store.results.load``.

Each sweep runs the ``kmfjax`` command in a subprocess at the suite's smoke size, so its jobs
load the episode program the other tests compiled from the session's compilation cache
(conftest.py). joblib runs the jobs in 2 worker processes; ``submitit_local`` runs every job
in a process of its own through submitit, the code path of ``hydra/launcher=slurm``. The
failed-job test runs the basic launcher in the test process (the way a failing job is
recorded and reported does not depend on the launcher: ``kmfjax.app.cli.app`` writes
``error.json`` and ``kmfjax.app.store.job_status`` reads the run directories).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from kmfjax.app.store import job_status
from kmfjax.app.store import results

from conftest import SMALL, _multirun

SEEDS = ["seed=0,1,2,3"]


def _sweep(sweep_dir, *overrides, check=True, env=None):
    cmd = [sys.executable, "-m", "kmfjax.app.cli", "-m", "experiment=robustness", *SMALL, *overrides,
           f"hydra.sweep.dir={sweep_dir}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def _assert_four_complete_runs(sweep_dir):
    table = job_status.jobs(sweep_dir)
    assert list(table["status"]) == ["complete"] * 4, table
    assert list(table["job"]) == [0, 1, 2, 3]
    df = results.load(sweep_dir, failed="raise")
    assert df.attrs["failed_jobs"] == []
    # all 4 runs, the swept seed as a column, 2 episodes each
    assert df["run_dir"].nunique() == 4
    assert df.groupby("run_dir")["seed"].agg(lambda s: tuple(sorted(set(s)))).sort_values().tolist() == [
        (0,), (1,), (2,), (3,)]
    assert df.groupby("seed").size().to_dict() == {0: 2, 1: 2, 2: 2, 3: 2}
    # different seeds are different targets: not one run copied four times
    assert df.groupby("seed")["final_dist_max"].first().nunique() == 4
    assert len(results.load(sweep_dir, table="steps")) > 0


def test_joblib_launcher_runs_four_jobs_in_parallel_workers(tmp_path):
    d = tmp_path / "joblib"
    # On the CPU: a machine of one GPU refuses two jobs at once by design (kmfjax.app.gpu_slots).
    proc = _sweep(d, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", *SEEDS,
                  env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert "Joblib.Parallel(n_jobs=2,backend=loky" in proc.stdout + proc.stderr
    _assert_four_complete_runs(d)


@pytest.mark.slow
def test_submitit_local_launcher_runs_four_jobs(tmp_path):
    d = tmp_path / "submitit"
    _sweep(d, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=30", *SEEDS)
    assert (d / ".submitit").is_dir()  # submitit ran the jobs, not the basic launcher
    _assert_four_complete_runs(d)


@pytest.mark.xdist_group("runs")  # in the process of the experiment tests, whose compiled episodes it reuses
def test_a_failed_job_is_listed_and_the_others_are_intact(tmp_path, paper_runs):
    # The basic launcher in this process: seed 0 and 1, each with a valid sigma and an injected bad one.
    d = tmp_path / "failing"
    with pytest.raises(SystemExit) as exit_:  # Hydra reports the failure too, once all jobs have run
        _multirun(["experiment=robustness", *SMALL, "seed=0,1", "sigma=0.03,-1"], d)
    assert exit_.value.code != 0
    table = job_status.jobs(d)
    assert list(table["job"]) == [0, 1, 2, 3]
    failed = table[table["status"] == "failed"]
    assert sorted(failed["sigma"]) == [-1.0, -1.0]
    assert all(e.startswith("ConfigError: sigma:") for e in failed["error"])
    assert all((Path(r) / "error.json").is_file() for r in failed["run_dir"])
    assert (table.loc[table["status"] == "complete", "sigma"] == 0.03).all()
    with pytest.warns(results.FailedJobsWarning, match=r"2 of 4 jobs are not complete"):
        df = results.load(d)
    assert sorted(j["sigma"] for j in df.attrs["failed_jobs"]) == [-1.0, -1.0]
    assert all(j["status"] == "failed" for j in df.attrs["failed_jobs"])
    # the complete jobs are whole: every episode of both seeds, with the valid sigma
    assert df.groupby("seed").size().to_dict() == {0: 2, 1: 2}
    assert (df["sigma"] == 0.03).all()
    with pytest.raises(RuntimeError, match="2 of 4 jobs are not complete"):
        results.load(d, failed="raise")
    # The same sweep again into the same directory: the complete jobs are not run again, the
    # failed ones run (and fail) again.
    done = {r: (Path(r) / "episodes.parquet").stat().st_mtime_ns for r in table.loc[table["status"] == "complete", "run_dir"]}
    with pytest.raises(SystemExit):
        _multirun(["experiment=robustness", *SMALL, "seed=0,1", "sigma=0.03,-1"], d)
    assert {r: (Path(r) / "episodes.parquet").stat().st_mtime_ns for r in done} == done
    assert list(job_status.jobs(d)["status"]) == list(table["status"])


def test_jobs_the_basic_launcher_never_started_are_listed(tmp_path):
    # The basic launcher in batches of one: the first job fails (before anything compiles), so
    # Hydra stops and the other three jobs of the grid never get a run directory.
    d = tmp_path / "stopped"
    proc = _sweep(d, "hydra.sweeper.max_batch_size=1", "sigma=-1,0.03", "seed=0,1", check=False)
    assert proc.returncode != 0
    table = job_status.jobs(d)
    assert list(table["status"]) == ["failed", "not_started", "not_started", "not_started"]
    assert list(table["job"]) == [0, 1, 2, 3]
    assert table["sigma"].tolist() == [-1.0, -1.0, 0.03, 0.03] and table["seed"].tolist() == [0, 1, 0, 1]
    with pytest.raises(FileNotFoundError, match="4 job"):
        results.load(d)


def test_an_unfinished_run_is_listed_with_its_progress(tmp_path):
    run = tmp_path / "killed"
    run.mkdir()
    (run / "manifest.json").write_text(json.dumps({"cells": 2, "episodes": 10, "total_chunks": 4, "chunks": {
        "c0000_e000000000": {"cell": 0, "start": 0, "stop": 5, "wall_s": 1.0, "attempt": 1}}}))
    row = job_status.jobs(run).iloc[0]
    assert (row["status"], row["episodes_done"], row["episodes_total"], row["chunks_done"], row["chunks_total"]) == (
        "unfinished", 5, 20, 1, 4)
    assert pd.isna(row["job"])


def test_slurm_launcher_submits_an_array_with_the_overridden_settings(tmp_path):
    # No Slurm here: stand-ins for `srun` (submitit looks for it) and `sbatch` (keeps the
    # submission file submitit wrote, then refuses it), so the test sees what a cluster would get.
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "srun").write_text("#!/bin/sh\nexit 1\n")
    (bin_dir / "sbatch").write_text('#!/bin/sh\ncp "$1" "$SBATCH_COPY"\necho "sbatch: error: not a cluster" >&2\nexit 1\n')
    for f in bin_dir.iterdir():
        f.chmod(0o755)
    copy, d = tmp_path / "submitted.sh", tmp_path / "slurm"
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "SBATCH_COPY": str(copy)}
    cmd = [sys.executable, "-m", "kmfjax.app.cli", "-m", "hydra/launcher=slurm", "hydra.launcher.partition=gpu",
           "hydra.launcher.gpus_per_task=2", "hydra.launcher.timeout_min=120", "hydra.launcher.array_parallelism=3",
           "experiment=smoke", *SEEDS, f"hydra.sweep.dir={d}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode != 0 and "not a cluster" in proc.stderr
    flags = {line.split()[1] for line in copy.read_text().splitlines() if line.startswith("#SBATCH")}
    assert {"--array=0-3%3", "--partition=gpu", "--gpus-per-task=2", "--time=120", "--cpus-per-task=8",
            "--mem=64GB"} <= flags
    # nothing ran: the sweep's four jobs are listed as not started
    assert list(job_status.jobs(d)["status"]) == ["not_started"] * 4


def test_kmfjax_jobs_command(tmp_path, capsys):
    run = tmp_path / "r"
    run.mkdir()
    (run / "error.json").write_text(json.dumps({"type": "ConfigError", "message": "controller.k: must be >= 1, got 0"}))
    assert job_status.main([str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "ConfigError: controller.k: must be >= 1, got 0" in out and "1 jobs: 1 failed" in out
    assert job_status.main([str(tmp_path / "nothing")]) == 2
