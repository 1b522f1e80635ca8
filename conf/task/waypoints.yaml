# A moving target through random reachable way-points: way-point 0 a random joint vector (as task=random
# draws them), each next one a random step of at most 0.1 rad per joint from it; every control point passes
# through its poses there, joined by ScLERP, the farthest-moving point at 2 mm or 1 degree per step
# (kmfjax.sim.path_tasks).
kind: trajectory
shape: waypoints
waypoints: 12
waypoint_range: 0.1
speed_mm: 2.0
speed_deg: 1.0
q_range: 1.5
