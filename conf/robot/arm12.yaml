# A 12-joint spatial arm of kmfjax's own making (for the many-joints study): links of 4-6 cm,
# twists in a non-repeating pattern of +-pi/2 and 0 with two joints offset along their axes, so
# that no two consecutive links bend in the same plane; joints limited to +-2 rad.
name: arm12
convention: standard
dh:
  - {a: 0.06, alpha: pi/2, range: [-2, 2]}
  - {a: 0.05, alpha: -pi/2, range: [-2, 2]}
  - {a: 0.06, alpha: 0, range: [-2, 2]}
  - {a: 0.04, d: 0.02, alpha: pi/2, range: [-2, 2]}
  - {a: 0.05, alpha: pi/2, range: [-2, 2]}
  - {a: 0.06, alpha: -pi/2, range: [-2, 2]}
  - {a: 0.04, alpha: 0, range: [-2, 2]}
  - {a: 0.05, alpha: -pi/2, range: [-2, 2]}
  - {a: 0.05, d: 0.02, alpha: pi/2, range: [-2, 2]}
  - {a: 0.04, alpha: -pi/2, range: [-2, 2]}
  - {a: 0.05, alpha: pi/2, range: [-2, 2]}
  - {a: 0.04, alpha: 0, range: [-2, 2]}
sites: [link12_end]
