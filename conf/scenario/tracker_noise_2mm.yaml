# @package _global_
# A worse tracker: Gaussian noise of 2 mm per axis on every observed position and of 1 degree
# (0.01745 rad) on every orientation. Success is judged on the true poses.
scenario:
  name: tracker_noise_2mm
engine:
  noise_pos: 0.002
  noise_rot: 0.017453
