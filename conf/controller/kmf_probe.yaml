# Fused KMF with the discovery phase (probe every actuator, Eq. 17) instead of the oracle S.
defaults:
  - kmf_schema  # the kmf controller's keys and types (kmfjax.app.config.schema.controller_schema)
  - _self_
name: kmf
discovery: probe
