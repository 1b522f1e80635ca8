# Model-less baseline: finite-difference probes, then Broyden's rank-one update of the
# task Jacobian, damped pseudo-inverse steps (kmfjax.control.baselines.BroydenConfig).
defaults:
  - broyden_schema  # the broyden controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: broyden
# Every setting's default is the config dataclass's (step_size, damping, max_joint_step, probe):
# `kmfjax --cfg job controller=broyden` shows them.
