# @package _global_
# Realistic joint ranges: commands clipped to +-0.8 rad (the random targets stay within
# +-0.6 rad, so every target is reachable) in the dynamic plant.
scenario:
  name: joint_limits
plant:
  mode: dynamic
  joint_limit: 0.8
