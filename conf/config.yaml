# The run config. Every key is declared in kmfjax/app/config/schema.py (RunSchema): a typo or
# a wrong type fails at start-up with Hydra's message. Choose an experiment (conf/experiment/*.yaml) with
# `experiment=table2|table4|robustness|smoke|compare|noise_sweep|far|continuum|continuum_points|tracking|tracking_points`;
# compare, noise_sweep, far, continuum, tracking and tracking_points are sweeps (`kmfjax -m experiment=...`); see conf/README.md.
defaults:
  - run_schema
  - plant: kinematic
  - controller: kmf
  - regression: default
  - task: random
  - arrangement: robot_sites
  - scenario: nominal
  - tracker: null
  # the robot after the groups it may choose for the run (a tendon robot: its plant and task)
  - robot: continuum9
  - _self_
  - experiment: null
  - override hydra/output: kmfjax
  - override hydra/job_logging: kmfjax
  - override hydra/launcher: local
  - override hydra/help: kmfjax

# Hydra's snapshot of the job (.hydra/: config.yaml, hydra.yaml, overrides.yaml) is written by kmfjax.app.cli.app
# once the run starts (not by Hydra before it), so a command refused at the start leaves a finished run as it was.
hydra:
  output_subdir: null
