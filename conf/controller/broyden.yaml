# Model-less baseline: finite-difference probes, then Broyden's rank-one update of the
# task Jacobian, damped pseudo-inverse steps (kmfjax.baselines.BroydenConfig).
defaults:
  - broyden_schema  # the broyden controller's keys and types (kmfjax.schema.controller_schema)
  - _self_
name: broyden
step_size: 0.08
damping: 0.02
max_joint_step: 0.1
probe: 0.05
