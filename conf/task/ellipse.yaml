# A moving target: an ellipse of semi-axes 60 and 30 mm about a random reachable pose, in a random plane,
# at 2 mm per step along it, the orientation held (kmfjax.sim.path_tasks).
kind: trajectory
shape: ellipse
size_mm: [60.0, 30.0]
speed_mm: 2.0
speed_deg: 1.0
plane: random
q_range: 1.5
