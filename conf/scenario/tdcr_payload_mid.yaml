# @package _global_
# A TDCR picks up an unknown 20 g tip payload at step 10 (mid-episode: KMF has explored and is closing in; the median episode ends near step 23). KMF keeps its memory,
# DLS keeps the nominal model; targets are reachable by the loaded robot.
scenario:
  name: tdcr_payload_mid
  change_step: 10
  robot:
    tdcr:
      payload: 0.02
