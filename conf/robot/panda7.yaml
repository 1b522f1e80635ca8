# Franka Emika Panda: the published kinematics (Craig's modified DH) and joint
# limits, with the flange (d = 0.107 m) as the `tool` site.
name: panda7
convention: modified
dh:
  - {a: 0.0, d: 0.333, alpha: 0, range: [-2.8973, 2.8973]}
  - {a: 0.0, d: 0.0, alpha: -pi/2, range: [-1.7628, 1.7628]}
  - {a: 0.0, d: 0.316, alpha: pi/2, range: [-2.8973, 2.8973]}
  - {a: 0.0825, d: 0.0, alpha: pi/2, range: [-3.0718, -0.0698]}
  - {a: -0.0825, d: 0.384, alpha: -pi/2, range: [-2.8973, 2.8973]}
  - {a: 0.0, d: 0.0, alpha: pi/2, range: [-0.0175, 3.7525]}
  - {a: 0.088, d: 0.0, alpha: pi/2, range: [-2.8973, 2.8973]}
tool: {d: 0.107}
sites: [tool]
# Joint 4 and 6 ranges exclude 0: the home pose is the range midpoint unless set.
home: [0.0, 0.0, 0.0, -1.5708, 0.0, 1.5708, 0.785]
