# One Slurm job per point of the sweep, submitted as a job array by hydra-submitit-launcher
# (`pip install -e ".[cluster]"`). Every key is overridable, e.g.
#   kmfjax -m hydra/launcher=slurm hydra.launcher.partition=gpu hydra.launcher.gpus_per_task=4 engine.devices=0 ...
# See README, "Running a sweep on a cluster".
defaults:
  - submitit_slurm
partition: null          # null: the cluster's default partition
gpus_per_task: 1         # with more than one, set engine.devices=0 so that the job uses them all
cpus_per_task: 8         # XLA compiles on the CPU: a few cores per job shorten the start
mem_gb: 64
timeout_min: 240         # Slurm's time limit per job, in minutes
array_parallelism: 64    # at most this many jobs of the array at once
max_num_timeout: 3       # a job that hits its time limit is requeued (up to 3 times) and resumes from its stored chunks
