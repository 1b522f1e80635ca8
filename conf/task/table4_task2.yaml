# Table 4, task 2: an S-bend, joints 1-4 at +0.5, 6-9 at -0.5 rad.
kind: named
names: [table4_task2]
