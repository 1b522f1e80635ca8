# @package _global_
# KMF against the baselines on the same random targets (3 control points), per scenario:
#   kmfjax -m experiment=compare      (every controller x every scenario below)
# then: python experiments/compare.py multirun/compare/<date_time>
defaults:
  - override /task: random
  - override /arrangement: three
experiment: compare
episodes: 1000
hydra:
  sweeper:
    params:
      controller: kmf,broyden,dls
      scenario: nominal,gravity,friction,joint_limits,link_change,link_change_mid,tracker_noise
