# @package _global_
# Tracker noise level of the noise sweep: 0.002 m per position axis and 0.017453 rad (1.0 degrees)
# per rotation-vector axis (kmfjax.sim.tracker); success is judged on the true poses.
engine:
  noise_pos: 0.002
  noise_rot: 0.017453
