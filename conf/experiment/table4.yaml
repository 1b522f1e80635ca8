# @package _global_
# Paper Table 4: three reaching tasks x the three arrangements of Table 3, 32 seeds
# each. The budget is 300: the paper's own single-point run of task 3 took 185 steps.
defaults:
  - override /task: table4
  - override /arrangement: table3
experiment: table4
paper: table4
episodes: 32
budget: 300
