# @package _global_
# The paper's world: the kinematic plant, exact tracking, the nominal robot.
scenario:
  name: nominal
