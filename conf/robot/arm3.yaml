# A 3-DOF arm (base yaw, shoulder and elbow pitch), as in the KMF orientation paper.
name: arm3
convention: standard
dh:
  - {d: 0.1, a: 0.0, alpha: pi/2, range: [-pi, pi]}
  - {a: 0.2, alpha: 0, range: [-pi, pi]}
  - {a: 0.2, alpha: 0, range: [-pi, pi]}
sites: [link3_end]
