# @package _global_
# A TDCR carries an unknown 20 g tip payload (the robot's own disks weigh 50 g in all), from the
# start. Nobody tells the controllers; DLS keeps the nominal model. Targets are reachable by the
# loaded robot.
scenario:
  name: tdcr_payload
  robot:
    tdcr:
      payload: 0.02
