# The KMF controller in the paper's form, as kmfjax ran it before the real-conditions work: the paper's
# free weights (b = A^T w with w in a box), 6 exploration steps at the start and 6 more
# after every discrepancy above 0.02, k = 12 of a memory of 64, fixed step bound, no dither.
# Kept to measure the new defaults against (kmfjax.control.kmf.KMFConfig documents both).
defaults:
  - kmf_schema  # the kmf controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: kmf
label: kmf_paper
k: 12
capacity: 64
n_explore: 6
n_reexplore: null
weights: free
dither: 0.0
track_dither: 0.0
track_reexplore: 6
surprise: fixed
trust: fixed
