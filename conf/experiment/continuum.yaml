# @package _global_
# KMF against the baselines on tendon-driven continuum robots (issue 33): random reachable targets
# (random actuator commands, settled), every section end a control point, on the quasi-static plant:
#   kmfjax -m experiment=continuum                         (every controller x robot x scenario below)
#   kmfjax experiment=continuum controller=kmf robot=tdcr3  (one cell)
# then: python experiments/compare.py multirun/continuum/<date_time>
# Scenarios: nominal, tracker noise (1 mm, 0.29 deg), a tip payload from the start and mid-episode,
# a 30% softer backbone, a tendon that stretches mid-episode, the robot mounted sideways.
defaults:
  - override /robot: tdcr2
  - override /plant: quasistatic
  - override /task: random_tdcr
  - override /arrangement: robot_sites
experiment: continuum
episodes: 1000
sigma: 0.03
budget: 150
hydra:
  sweeper:
    params:
      controller: kmf,kmf_paper,broyden,dls
      robot: tdcr2,tdcr3
      scenario: nominal,tracker_noise,tdcr_payload,tdcr_payload_mid,tdcr_stiffness,tdcr_tendon_stretch,tdcr_sideways
