# @package _global_
# Tracker noise level of the noise sweep: 0 m per position axis and 0 rad (0.0 degrees)
# per rotation-vector axis (kmfjax.sim.tracker); success is judged on the true poses.
engine:
  noise_pos: 0
  noise_rot: 0
