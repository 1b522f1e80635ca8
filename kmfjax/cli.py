"""The ``kmfjax`` command: Hydra's ``@hydra.main`` over ``conf/config.yaml``.

    kmfjax experiment=robustness episodes=1000
    kmfjax -m experiment=robustness controller.k=8,12 sigma=0.02,0.03

``experiments/run.py`` is the same entry point as a script.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from . import experiment, schema
from .robots.registry import conf_dir

__all__ = ["app", "main", "compose", "ensure_run"]


def compose(overrides=(), return_hydra: bool = False) -> DictConfig:
    """The composed run config for command-line style ``overrides`` (for Python and Jupyter).

    ``compose(["experiment=table2", "episodes=4"])`` is what ``kmfjax
    experiment=table2 episodes=4`` would run (without Hydra's run directory;
    ``return_hydra=True`` adds the ``hydra`` node, e.g. a sweep's parameters).
    """
    from hydra import compose as _compose
    from hydra import initialize_config_dir

    schema.register()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return _compose(config_name="config", overrides=list(overrides), return_hydra_config=return_hydra)


def ensure_run(run_dir, overrides=(), multirun: bool = False) -> Path:
    """Run ``kmfjax <overrides>`` into ``run_dir`` unless a finished run is already there.

    A run is finished when ``summary.json`` exists (a multirun when every job
    directory under ``run_dir`` has one). Runs in a subprocess with this
    Python, so a notebook kernel stays small. Returns ``Path(run_dir)``.
    """
    run_dir = Path(run_dir)
    if multirun:
        jobs = [p.parent for p in run_dir.glob("*/.hydra")]
        if jobs and all((j / "summary.json").is_file() for j in jobs):
            return run_dir
        where = f"hydra.sweep.dir={run_dir}"
    else:
        if (run_dir / "summary.json").is_file():
            return run_dir
        where = f"hydra.run.dir={run_dir}"
    cmd = [sys.executable, "-m", "kmfjax.cli", *(["-m"] if multirun else []), *overrides, where]
    subprocess.run(cmd, check=True)
    return run_dir


def app(cfg: DictConfig) -> dict:
    """Run one composed config into Hydra's run (or sweep job) directory."""
    return experiment.run(cfg, HydraConfig.get().runtime.output_dir)


def main() -> None:
    """Console script: the config directory is the repository's ``conf/`` (or ``$KMFJAX_CONF_DIR``)."""
    schema.register()
    hydra.main(version_base="1.3", config_path=str(conf_dir()), config_name="config")(app)()


if __name__ == "__main__":
    main()
