# @package _global_
# Tracker noise level of the noise sweep: 0.001 m per position axis and 0.008727 rad (0.5 degrees)
# per rotation-vector axis (kmfjax.sim.tracker); success is judged on the true poses.
engine:
  noise_pos: 0.001
  noise_rot: 0.008727
