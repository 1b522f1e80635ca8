# @package _global_
# The paper's robustness test: 3 control points (links 3, 6, 9), random reachable
# targets, budget 150 (the paper: 82 of 100 runs). Size: episodes=...
defaults:
  - override /task: random
  - override /arrangement: three
experiment: robustness
paper: robustness
episodes: 1000
