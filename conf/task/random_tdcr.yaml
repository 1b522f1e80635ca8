# Random reachable targets for a tendon robot: actuator commands uniform in home +- q_range within
# the actuators' ranges, settled from the straight robot (the quasi-static plant); targets are the
# control points' poses there, at least min_dist (dq_dist) from home (the farthest of `candidates`).
kind: random
q_range: 1.9
min_dist: 0.05
candidates: 4
