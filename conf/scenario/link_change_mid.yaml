# @package _global_
# The robot changes mid-episode: from step 30 on, link 5 is 50% longer. Nobody tells the
# controllers; KMF keeps its memory (scenario.reset_memory=true empties it at the change),
# DLS keeps the original model. Targets are reachable by the changed robot.
scenario:
  name: link_change_mid
  link: 5
  link_factor: 1.5
  change_step: 30
