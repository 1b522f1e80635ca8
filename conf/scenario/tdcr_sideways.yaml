# @package _global_
# The TDCR is mounted sideways: gravity along +x instead of -z. DLS keeps the nominal (upright)
# model.
scenario:
  name: tdcr_sideways
  robot:
    tdcr:
      gravity: [9.81, 0.0, 0.0]
