# The KMF multi-point controller with the measured defaults (kmfjax.controller.KMFConfig):
# one fused regression for all points (Eq. 29), oracle actuator assignment.
name: kmf
