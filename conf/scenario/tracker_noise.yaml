# @package _global_
# A real tracker: Gaussian noise of 1 mm per axis on every observed position and of
# 0.005 rad (0.29 deg) on every orientation. Success is judged on the true poses.
scenario:
  name: tracker_noise
engine:
  noise_pos: 0.001
  noise_rot: 0.005
