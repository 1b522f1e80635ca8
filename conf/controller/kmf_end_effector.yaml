# Only the last control point's regression drives the robot.
name: kmf
combine: end_effector
weights: free  # per-point regressions: the least-norm command regression is fused only
