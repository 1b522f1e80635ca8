# A moving target: every control point runs a circle of radius 50 mm (a 10 cm circle) about its pose at a
# random reachable joint vector (drawn as task=random's targets are), in a plane of random orientation,
# at 2 mm per step, its orientation held (kmfjax.sim.path_tasks). The episode runs `budget` steps with no
# stop on success; metrics from lock-on (every point within 5 mm and 5 degrees; kmfjax.analysis.tracking).
kind: trajectory
shape: circle
size_mm: [50.0, 50.0]
speed_mm: 2.0
speed_deg: 1.0
plane: random
q_range: 1.5
