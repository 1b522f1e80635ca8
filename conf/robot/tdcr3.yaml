# A tendon-driven continuum robot: 3 sections of 5 disks (0.3 m), a ball joint between disks,
# 3 tendons a section at 120 degrees (9 tendon-length servos), gravity along -z
# (kmfjax.sim.robots.tdcr). Runs on the quasi-static plant: plant=quasistatic.
name: tdcr3
tdcr:
  sections: 3
  disks: 5
  spacing: 0.02
  disk_radius: 0.01
  joint: ball
  stiffness: 0.2
  damping: 0.04
  tendons: 3
  routing_radius: 0.008
  actuator: length
  kp: 0.04
  range: [0.0, 1.5]
  disk_mass: 0.005
  payload: 0.0
  gravity: [0.0, 0.0, -9.81]
  timestep: 0.2
home: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
sites: [section1_end, section2_end, section3_end]
