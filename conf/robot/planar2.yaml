# A 2-link planar arm, as in the Encoderless / Kinematic-Free controller papers.
name: planar2
convention: standard
dh:
  - {a: 0.3, alpha: 0, range: [-pi, pi]}
  - {a: 0.25, alpha: 0, range: [-pi, pi]}
sites: [link2_end]
