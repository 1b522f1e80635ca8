# Adam, 25 iterations (100 fused) after a 3-step Gauss-Newton warm start
# (kmfjax.control.regression.RegressionConfig; measured by experiments/bench_regression.py).
optimizer: adam
