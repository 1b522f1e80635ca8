# Per-point regressions combined by Eq. 26 with the last row of H (all ones).
defaults:
  - kmf_schema  # the kmf controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: kmf
combine: mean
weights: free  # per-point regressions: the least-norm command regression is fused only
