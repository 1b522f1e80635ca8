"""Layer 6, the application: configs to a typed plan (``schema``, ``plan``), the run loop
(``experiment``, ``cells``, ``run_store``, ``run_log``, ``report``), the command line (``cli``,
``job_status``, ``show``, ``render``, ``demo``), results on disk (``results``), the notebooks'
helpers (``notebook``) and launch helpers (``gpu_slots``). May import every layer below.
"""
