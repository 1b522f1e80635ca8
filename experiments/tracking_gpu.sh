#!/usr/bin/env bash
# The tracking study's GPU runs (issue 34), in one command on a GPU machine, in priority order: each
# multirun shares its compiled programs between its jobs (one process); after each one its runs are packed
# into $OUT/<name>.tgz, so what finished comes back even if the command is stopped.
#   OUT=/some/dir bash experiments/tracking_gpu.sh [A B C ...]
# Test paths (seed=1000), 1,000 a cell, one chunk of 1,000 episodes.
#   A: the circle at continuum9's tip: kmf, broyden, dls x exact, 0.5 mm tracker (the goals' cells)
#   B: three points, each on its own way-point path (experiment=tracking_points): kmf, broyden, dls
#   C: tdcr2's tip with a 0.5 mm tracker, the circle and way-points of its settled poses: kmf, broyden
#   D: the rest of experiment=tracking's grid: kmf, broyden, dls x ellipse, figure eight, line, way-points
#   E: kmf_paper on the circle; the scenarios tracker_noise (1 mm) and gravity (a dynamic plant)
set -u
OUT=${OUT:-/tmp/tracking_gpu}
RUNS=/tmp/tracking_runs
common="seed=1000 episodes=1000 engine.chunk_size=1000 progress=false"
source "$(dirname "$0")/gpu_runs.sh"
for part in ${@:-A B C D E}; do
  case $part in
    A) run A experiment=tracking task=circle scenario=nominal controller=kmf,broyden,dls tracker=exact,noise_05mm ;;
    B) run B experiment=tracking_points scenario=nominal controller=kmf,broyden,dls ;;
    C) run C experiment=tracking scenario=nominal robot=tdcr2 plant=quasistatic arrangement=robot_sites \
         robot.sites=[section2_end] controller=kmf,broyden tracker=noise_05mm task=circle,waypoints_tdcr ;;
    D) run D experiment=tracking scenario=nominal controller=kmf,broyden,dls task=ellipse,figure_eight,line_turn,waypoints ;;
    E) run E experiment=tracking task=circle controller=kmf,kmf_paper scenario=tracker_noise,gravity ;;
  esac
done
finish
