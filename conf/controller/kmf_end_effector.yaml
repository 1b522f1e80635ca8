# Only the last control point's regression drives the robot.
name: kmf
combine: end_effector
