# @package _global_
# A tendon stretches mid-episode: from step 10 on (the median episode ends near step 23), section 1's first tendon is 0.2 units (1.6 mm at
# routing radius 8 mm) longer, so the same command pulls it less (an offset on one actuator;
# kmfjax.sim.robots.tdcr's `offsets`). DLS keeps the nominal model.
scenario:
  name: tdcr_tendon_stretch
  change_step: 10
  robot:
    tdcr:
      offsets: [-0.2]
