# Per-point regressions; each actuator gets the mean proposal of the points it moves.
name: kmf
combine: per_actuator
weights: free  # per-point regressions: the least-norm command regression is fused only
