# @package _global_
# Soft, under-damped servos (this was the `gravity` scenario before the links got mass):
# position servos kp = 2000, joint damping 4, 4 physics steps of 2 ms per controller step,
# gravity on but nearly irrelevant (0.1 kg links). Measured on continuum9 at home
# (`python experiments/bench_plant.py --scenarios soft_servo`): the static sag is 8e-4 rad
# (0.5 mm at the tip); a 0.02 rad step command on every joint is 75% done after one
# controller step, overshoots by 76% (damping ratio about 0.09) and takes 15 controller
# steps to stay within 5%: the joints lag and ring for several steps after every command.
scenario:
  name: soft_servo
plant:
  mode: dynamic
  gravity: true
  kp: 2000.0
  damping: 4.0
  substeps: 4
