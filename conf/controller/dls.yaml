# Model-based oracle: damped least squares with the true Jacobian of the (nominal) MJX
# model at the measured joints (kmfjax.control.baselines.DLSConfig).
defaults:
  - dls_schema  # the dls controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: dls
# Every setting's default is the config dataclass's (step_size, damping, max_joint_step):
# `kmfjax --cfg job controller=dls` shows them.
