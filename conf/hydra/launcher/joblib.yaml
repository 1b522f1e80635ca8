# Several jobs of a sweep at once on this machine (hydra-joblib-launcher; `pip install -e ".[cluster]"`).
# Each job runs in a worker process of its own (loky: a fresh interpreter, so JAX is never forked;
# the plugin accepts no other backend). n_jobs: one job per GPU of this machine (2 on a machine
# without GPUs); each job then claims GPUs of its own before JAX starts (kmfjax.app.gpu_slots:
# KMFJAX_GPUS_PER_JOB GPUs each, default 1). See README, "Running a sweep on a cluster".
# (This file shares its name with the plugin's schema, which Hydra checks it against.)
n_jobs: ${kmfjax.jobs_at_once:2}
backend: loky
prefer: processes
verbose: 0
