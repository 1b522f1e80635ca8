# Table 4's three reaching tasks (our definitions; kmfjax.sim.targets documents them).
kind: named
names: [table4_task1, table4_task2, table4_task3]
