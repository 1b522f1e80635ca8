# @package _global_
# Paper Table 4: three reaching tasks x the three arrangements of Table 3, 32 seeds
# each. The budget is 300: the paper's own single-point run of task 3 took 185 steps.
# The arm is continuum9 with continuous joints, as in the paper's simulation (no joint limits):
# with continuum9's [-pi, pi] limits (robot=continuum9) every local controller, DLS on the true
# model included, stalls on task 3 at a joint limit (docs/far-targets.md).
defaults:
  - override /task: table4
  - override /arrangement: table3
  - override /robot: continuum9_continuous
experiment: table4
paper: table4
episodes: 32
budget: 300
