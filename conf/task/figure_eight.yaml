# A moving target: a figure eight (lemniscate of Gerono, 100 mm wide, 60 mm high) about a random reachable
# pose, in a random plane, at 2 mm per step along it, the orientation held (kmfjax.sim.path_tasks).
kind: trajectory
shape: figure_eight
size_mm: [50.0, 60.0]
speed_mm: 2.0
speed_deg: 1.0
plane: random
q_range: 1.5
