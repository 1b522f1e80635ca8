# @package _global_
# The robot changed: link 5 is 50% longer (DH a and d x 1.5) than the model says.
# Targets are reachable by the changed robot; DLS keeps the original model.
scenario:
  name: link_change
  link: 5
  link_factor: 1.5
