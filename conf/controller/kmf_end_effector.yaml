# Only the last control point's regression drives the robot.
defaults:
  - kmf_schema  # the kmf controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: kmf
combine: end_effector
weights: free  # per-point regressions: the least-norm command regression is fused only
