# @package hydra
# Run and sweep directories: one folder per run, named by the experiment.
run:
  dir: outputs/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: multirun/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  name: kmfjax
