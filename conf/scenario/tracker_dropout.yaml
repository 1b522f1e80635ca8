# @package _global_
# Marker dropouts: each control point is missing (NaN) on 5% of the frames, in runs of 1
# to 3 frames (kmfjax.sim.tracker), independently per point; no noise. A controller holds on a
# frame with a point missing (the frame counts against the budget).
scenario:
  name: tracker_dropout
engine:
  dropout_rate: 0.05
  dropout_burst: 3
