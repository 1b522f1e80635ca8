"""Run an experiment (the same entry point as the ``kmfjax`` console script).

    python experiments/run.py experiment=table2
    python experiments/run.py -m experiment=robustness controller.k=8,12
"""

import hydra

import kmfjax  # noqa: F401  (CPU XLA flags before JAX starts)
from kmfjax.app import cli
from kmfjax.app import schema

schema.register()


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg):
    return cli.app(cfg)


if __name__ == "__main__":
    main()
