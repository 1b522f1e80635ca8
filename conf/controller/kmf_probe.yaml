# Fused KMF with the discovery phase (probe every actuator, Eq. 17) instead of the oracle S.
name: kmf
discovery: probe
