# @package _global_
# One arrangement: the robot's own control points (robot.sites).
arrangements: {}
