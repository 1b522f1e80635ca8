# Table 4, task 1: a gentle bend, every joint at 0.2 rad.
kind: named
names: [table4_task1]
