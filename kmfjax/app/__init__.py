"""Layer 6, the application, grouped by what it does (may import every layer below):

- ``kmfjax.app.config``: what a run is configured by, the composed config to a typed plan (``schema``,
  ``task_settings``, ``plan``, ``config_error``);
- ``kmfjax.app.store``: what a run leaves on disk, and the reading of it (``run_store``, ``run_log``,
  ``report``, ``results``, ``job_status``);
- ``kmfjax.app.view``: how one looks at a run (``show``, ``show_tracking``, ``render``, ``render_tdcr``,
  ``notebook``);
- here, what ties them: the run loop (``experiment``, ``cells``), the command line (``cli``), launch
  helpers (``gpu_slots``) and the kernel tour (``demo``).

Within the layer, ``config`` imports none of the others, ``store`` only ``config``, ``view`` ``config``
and ``store``; the modules here may import all three (``tests/test_layers.py``). Nothing is imported
here, so ``import kmfjax.app`` stays light.
"""
