# @package _global_
# Tracker noise level of the noise sweep: 0.0005 m per position axis and 0.004363 rad (0.25 degrees)
# per rotation-vector axis (kmfjax.sim.tracker); success is judged on the true poses.
engine:
  noise_pos: 0.0005
  noise_rot: 0.004363
