# Model-based oracle: damped least squares with the true Jacobian of the (nominal) MJX
# model at the measured joints (kmfjax.baselines.DLSConfig).
defaults:
  - dls_schema  # the dls controller's keys and types (kmfjax.schema.controller_schema)
  - _self_
name: dls
step_size: 0.08
damping: 0.02
max_joint_step: 0.1
