# @package _global_
# Gravity that matters, with well-damped servos: links of 1.4 kg (continuum9's default is
# 0.1 kg) on position servos kp = 1e3 N m/rad, joint damping 56, armature 0.02, gravity on,
# one controller step = 10 physics steps of 10 ms. Measured on continuum9 at home
# (`python experiments/bench_plant.py --scenarios gravity`): the static sag is 0.022 rad on
# the most loaded joint and moves the tip by 13.7 mm; a 0.02 rad step command on every
# joint is 86% done after one controller step and within 5% after two, with 2% overshoot
# (damping ratio about 0.8). The sag depends on the configuration: the commands that reach a
# pose are not the joint angles that make it.
scenario:
  name: gravity
robot:
  link_mass: 1.4
plant:
  mode: dynamic
  gravity: true
  kp: 1000.0
  damping: 56.0
  armature: 0.02
  timestep: 0.01
  substeps: 10
