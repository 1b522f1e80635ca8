# Per-point regressions; each actuator gets the mean proposal of the points it moves.
defaults:
  - kmf_schema  # the kmf controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: kmf
combine: per_actuator
weights: free  # per-point regressions: the least-norm command regression is fused only
