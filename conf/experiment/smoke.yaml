# @package _global_
# A tiny robustness run for checking an installation: 8 episodes, budget 40.
defaults:
  - override /task: random
  - override /arrangement: three
experiment: smoke
episodes: 8
budget: 40
engine:
  chunk_size: 8
