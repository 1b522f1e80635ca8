"""Run an experiment: exactly the ``kmfjax`` command (``kmfjax.app.cli.main``), as a script.

    python experiments/run.py experiment=table2
    python experiments/run.py -m experiment=robustness controller.k=8,12

The same configs (``kmfjax._config_paths.conf_search_path``: the checkout's ``conf/``, an installed
``kmfjax/conf`` or ``$KMFJAX_CONF_DIR``), the same override check with the nearest known key, one-line
errors with exit status 2 (``--verbose``: the traceback) and, without arguments, the help.
"""

import kmfjax  # noqa: F401  (CPU XLA flags before JAX starts)
from kmfjax.app.cli import main

if __name__ == "__main__":
    main()
