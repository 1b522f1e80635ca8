# Plain projected gradient descent from w = 0 (no warm start), 200 iterations.
warm_start: zero
iterations: 200
fused_iterations: 200
