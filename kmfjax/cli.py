"""The ``kmfjax`` command: Hydra's ``@hydra.main`` over ``conf/config.yaml``.

    kmfjax experiment=robustness episodes=1000
    kmfjax -m experiment=robustness controller.k=8,12 sigma=0.02,0.03

``experiments/run.py`` is the same entry point as a script.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import subprocess
import sys
import traceback
import warnings
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from . import experiment, gpu_slots, schema
from .job_status import ERROR_FILE
from .robots.registry import conf_search_path
from .run_store import atomic_write, is_complete
from .schema import ConfigError

log = logging.getLogger("kmfjax")

# conf/hydra/launcher/joblib.yaml shares its name with the plugin's structured config, so Hydra
# checks it against that schema (typos in hydra.launcher.* fail) and says the matching is deprecated.
_SCHEMA_MATCHING = r"\s*'hydra/launcher/joblib' is validated against ConfigStore schema"
warnings.filterwarnings("ignore", message=_SCHEMA_MATCHING, category=UserWarning)

# `${kmfjax.jobs_at_once:N}`: one job per GPU of this machine (N without GPUs); the joblib launcher's n_jobs.
OmegaConf.register_new_resolver("kmfjax.jobs_at_once", gpu_slots.jobs_at_once, replace=True)

__all__ = ["app", "main", "compose", "ensure_run"]


def compose(overrides=(), return_hydra: bool = False) -> DictConfig:
    """The composed run config for command-line style ``overrides`` (for Python and Jupyter).

    ``compose(["experiment=table2", "episodes=4"])`` is what ``kmfjax
    experiment=table2 episodes=4`` would run (without Hydra's run directory;
    ``return_hydra=True`` adds the ``hydra`` node, e.g. a sweep's parameters).
    """
    from hydra import compose as _compose
    from hydra import initialize_config_dir, initialize_config_module

    schema.register()
    where = conf_search_path()
    if where.startswith("pkg://"):
        init = initialize_config_module(config_module=where[len("pkg://"):], version_base="1.3")
    else:
        init = initialize_config_dir(config_dir=where, version_base="1.3")
    with init, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_SCHEMA_MATCHING, category=UserWarning)
        return _compose(config_name="config", overrides=list(overrides), return_hydra_config=return_hydra)


def ensure_run(run_dir, overrides=(), multirun: bool = False) -> Path:
    """Run ``kmfjax <overrides>`` into ``run_dir`` unless a finished run is already there.

    A run is finished when it is complete (``kmfjax.run_store.is_complete``: ``summary.json`` and
    ``episodes.parquet``; a multirun when every job directory under ``run_dir`` is). Runs in a subprocess with this
    Python, so a notebook kernel stays small. Returns ``Path(run_dir)``.
    """
    run_dir = Path(run_dir)
    if multirun:
        jobs = [p.parent for p in run_dir.glob("*/.hydra")]
        if jobs and all(is_complete(j) for j in jobs):
            return run_dir
        where = f"hydra.sweep.dir={run_dir}"
    else:
        if is_complete(run_dir):
            return run_dir
        where = f"hydra.run.dir={run_dir}"
    cmd = [sys.executable, "-m", "kmfjax.cli", *(["-m"] if multirun else []), *overrides, where]
    subprocess.run(cmd, check=True)
    return run_dir


def _pin_gpus(hc) -> None:
    """Under the joblib launcher, give this worker process GPUs of its own (``kmfjax.gpu_slots``)."""
    if not str(hc.launcher.get("_target_", "")).endswith("JoblibLauncher"):
        return
    try:
        per_job = gpu_slots.gpus_per_job()
    except ValueError as e:
        raise ConfigError(str(e)) from None
    from ._compat import jax_backends_started

    before = os.environ.get("CUDA_VISIBLE_DEVICES")
    mine = gpu_slots.pin(per_job)
    if mine is None:
        return
    if jax_backends_started() and before != os.environ.get("CUDA_VISIBLE_DEVICES"):
        log.warning("JAX started before the job could pin its GPUs; it sees CUDA_VISIBLE_DEVICES=%s", before)
    log.info("job %s: GPU(s) %s of this machine (CUDA_VISIBLE_DEVICES)", hc.job.get("num"), ",".join(mine))


def _record_failure(out: Path, e: Exception) -> None:
    """Leave ``error.json`` in the job's run directory (``kmfjax.job_status`` reports the job as failed)."""
    body = {"type": type(e).__name__, "message": str(e), "traceback": traceback.format_exc(),
            "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / ERROR_FILE, lambda f: f.write_text(json.dumps(body, indent=1)))
    except OSError as err:
        log.warning("could not write %s: %s", out / ERROR_FILE, err)
    log.error("failed: %s: %s (%s)", body["type"], body["message"], out / ERROR_FILE)


def app(cfg: DictConfig) -> dict:
    """Run one composed config into Hydra's run (or sweep job) directory.

    Under the joblib launcher the job first claims its GPU(s) (``kmfjax.gpu_slots``). A job
    that raises leaves ``error.json`` (type, message, traceback) in its run directory and
    re-raises, so Hydra reports it too; running the job again removes the file when it starts
    (while it runs, ``kmfjax.jobs`` lists it as unfinished).
    """
    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    (out / ERROR_FILE).unlink(missing_ok=True)
    try:
        _pin_gpus(hc)
        summary = experiment.run(cfg, out)
    except Exception as e:
        _record_failure(out, e)
        raise
    return summary


def main() -> None:
    """Console script: the configs are the package's (``kmfjax.robots.registry.conf_search_path``: the
    installed ``kmfjax/conf``, the checkout's ``conf/``, or ``$KMFJAX_CONF_DIR``); add folders of one's own
    with ``hydra.searchpath=[file:///path]`` or ``--config-dir /path``."""
    schema.register()
    hydra.main(version_base="1.3", config_path=conf_search_path(), config_name="config")(app)()


if __name__ == "__main__":
    # Through the module's own name, so that launchers that pickle the task function (joblib,
    # submitit) refer to kmfjax.cli.app instead of copying this __main__'s.
    from kmfjax.cli import main as _main

    _main()
