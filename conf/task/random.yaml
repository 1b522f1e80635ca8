# Random reachable targets: joints uniform in home +- q_range (rad); targets are the
# control points' poses there.
kind: random
q_range: 0.6
