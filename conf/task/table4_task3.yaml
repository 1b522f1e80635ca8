# Table 4, task 3: a back-arch (Figure 8), even joints at 0.9 rad.
kind: named
names: [table4_task3]
