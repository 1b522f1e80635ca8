# @package _global_
# A TDCR's backbone is 30% less stiff than its nominal (ageing, temperature: NiTi softens), from the
# start. DLS keeps the nominal model.
scenario:
  name: tdcr_stiffness
  robot:
    tdcr:
      stiffness: 0.14
