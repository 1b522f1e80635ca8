# @package _global_
# Tracker noise level of the noise sweep: 0.003 m per position axis and 0.026180 rad (1.5 degrees)
# per rotation-vector axis (kmfjax.sim.tracker); success is judged on the true poses.
engine:
  noise_pos: 0.003
  noise_rot: 0.026180
