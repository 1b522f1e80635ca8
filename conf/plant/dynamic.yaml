# MJX position servos track the commands for `substeps` physics steps; gravity off.
mode: dynamic
substeps: 4
gravity: false
