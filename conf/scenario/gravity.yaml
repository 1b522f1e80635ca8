# @package _global_
# Gravity on with finite servo gains (the paper's future work "gravity compensation"):
# position servos kp = 2000, joint damping 4, 4 substeps of 2 ms. Measured on continuum9:
# the joints lag 0.01-0.02 rad behind a 0.02 rad step command and ring for a few steps;
# the static gravity sag is small (4e-4 rad at q = 0.4 rad: the links are light).
scenario:
  name: gravity
plant:
  mode: dynamic
  gravity: true
  kp: 2000.0
  damping: 4.0
  substeps: 4
