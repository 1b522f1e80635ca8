# @package _global_
# Joint friction loss 50 N m against servos of kp = 1e4 (damping 20): stick-slip errors
# up to frictionloss / kp = 5 mrad per joint.
scenario:
  name: friction
plant:
  mode: dynamic
  kp: 10000.0
  damping: 20.0
  frictionloss: 50.0
  substeps: 4
