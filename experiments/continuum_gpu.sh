#!/usr/bin/env bash
# The continuum-robot study's GPU runs (issue 33), in one command on a GPU machine, in priority order:
# each multirun shares its compiled programs between its jobs (one process); after each one its runs are
# packed into $OUT/<name>.tgz, so what finished comes back even if the command is stopped.
#   OUT=/some/dir bash experiments/continuum_gpu.sh [A B C ...]
# Test targets (seed=1000), 1,000 a cell, one chunk of 1,000 episodes.
set -u
OUT=${OUT:-/tmp/continuum_gpu}
RUNS=/tmp/continuum_runs
common="experiment=continuum seed=1000 episodes=1000 engine.chunk_size=1000 progress=false"
source "$(dirname "$0")/gpu_runs.sh"
for part in ${@:-A B C}; do
  case $part in
    A) run A controller=kmf,broyden robot=tdcr2 scenario=nominal,tracker_noise,tdcr_payload,tdcr_stiffness,tdcr_sideways ;;
    B) run B controller=kmf,broyden robot=tdcr3 scenario=nominal,tracker_noise,tdcr_payload ;;
    C) run C controller=kmf robot=tdcr2,tdcr3 sigma=0.01 budget=300 ;;
    D) run D controller=kmf,broyden robot=tdcr2 scenario=tdcr_payload_mid,tdcr_tendon_stretch ;;
    E) run E controller=dls,kmf_paper robot=tdcr2 scenario=nominal ;;
    F) echo "=== F: bench ($(date +%T))"
       python3 experiments/bench.py --plants kinematic,quasistatic --batches 1024 --reference 0 --split-batch 0 \
         2>&1 | grep -v -e "^WARNING" -e "Failed to import" | tee "$OUT/bench.txt" | tail -30 ;;
    G) python3 experiments/run.py experiment=continuum_points seed=1000 engine.chunk_size=1000 progress=false \
         hydra.run.dir=$RUNS/G 2>&1 | grep -v -e "^WARNING" -e "Failed to import" | tail -20
       (cd $RUNS && tar czf "$OUT/G.tgz" G) ;;
  esac
done
finish
