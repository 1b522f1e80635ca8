"""What a run leaves on disk, and the reading of it.

``run_store`` (the run directory: manifest, chunk files with checksums, the lock, "complete"), ``run_log``
(its log file, opened once the run starts), ``report`` (``summary.json``, the end-of-run paragraph and
the paper tables), ``results`` (episodes and traces as pandas tables, ``load`` of runs and sweeps) and
``job_status`` (``kmfjax-jobs``: the jobs of a run or sweep directory and how each ended). May import
``kmfjax.app.config``, no viewer; nothing is imported here (import the modules).
"""
