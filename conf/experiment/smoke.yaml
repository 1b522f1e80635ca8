# @package _global_
# A tiny robustness run for checking an installation: 8 episodes, budget 40, the robot's own
# control points (robot.sites), so it runs on every robot (robot=NAME).
defaults:
  - override /task: random
  - override /arrangement: robot_sites
experiment: smoke
episodes: 8
budget: 40
engine:
  chunk_size: 8
