# Per-point regressions combined by Eq. 26 with the last row of H (all ones).
name: kmf
combine: mean
weights: free  # per-point regressions: the least-norm command regression is fused only
