# Position servos with gravity on (-9.81 m/s^2 along z): the paper's future work.
mode: dynamic
substeps: 4
gravity: true
