# Table 2's target: the pose at q8 = 0.7, q9 = -0.5 (kmfjax.sim.targets).
kind: named
names: [table2]
