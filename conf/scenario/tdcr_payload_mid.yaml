# @package _global_
# A TDCR picks up an unknown 20 g tip payload at step 30 (mid-episode). KMF keeps its memory,
# DLS keeps the nominal model; targets are reachable by the loaded robot.
scenario:
  name: tdcr_payload_mid
  change_step: 30
  robot:
    tdcr:
      payload: 0.02
