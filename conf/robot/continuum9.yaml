# The paper's Table 1: nine revolute joints, standard DH, a = 0.05 m, d = 0,
# alternating twists, no base transform, gravity off (docs/design.md section 4).
name: continuum9
convention: standard
dh:
  - {a: 0.05, alpha: pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: -pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: -pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: -pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: pi/2, range: [-pi, pi]}
  - {a: 0.05, alpha: 0, range: [-pi, pi]}
sites: [link9_end]
