# @package _global_
# Paper Table 2: one control point at the end effector, the last n joints enabled
# (n = 2..9), from q = 0 to the printed target; 32 seeds per DOF.
defaults:
  - override /task: table2
  - override /arrangement: end_effector
experiment: table2
paper: table2
episodes: 32
dofs: [2, 3, 4, 5, 6, 7, 8, 9]
