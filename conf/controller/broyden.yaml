# Model-less baseline: finite-difference probes, then Broyden's rank-one update of the
# task Jacobian, damped pseudo-inverse steps (kmfjax.baselines.BroydenConfig).
name: broyden
step_size: 0.08
damping: 0.02
max_joint_step: 0.1
probe: 0.05
