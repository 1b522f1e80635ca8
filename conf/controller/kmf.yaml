# The KMF multi-point controller with the measured defaults (kmfjax.control.kmf.KMFConfig):
# one fused regression for all points (Eq. 29), oracle actuator assignment.
defaults:
  - kmf_schema  # the kmf controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: kmf
