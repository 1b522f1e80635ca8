# @package _global_
# Joint friction loss 50 N m against servos of kp = 1e4 (damping 20): stick-slip errors
# up to frictionloss / kp = 5 mrad per joint. Measured on continuum9 at home
# (`python experiments/bench_plant.py --scenarios friction`): a 0.02 rad step command on every
# joint is 74% done after one controller step (4 physics steps of 2 ms), overshoots by 43%
# (damping ratio about 0.26) and takes 23 controller steps to stay within 5%.
scenario:
  name: friction
plant:
  mode: dynamic
  kp: 10000.0
  damping: 20.0
  frictionloss: 50.0
  substeps: 4
