#!/usr/bin/env bash
# A real TDCR's scenarios (issue 44) on a GPU machine in one command: every (controller, scenario) a single
# run in a process of its own, all at once (their compiles overlap on the machine's cores; each process
# takes a small share of the GPU's memory), then the study's tables (experiments/continuum_report.py).
#   OUT=/some/dir bash experiments/tdcr_real_gpu.sh
#   CONTROLLERS="kmf broyden" SCENARIOS="nominal tracker_latency tracker_latency:engine.wait=2" ROBOT=tdcr2 bash ...
# A scenario may carry overrides of its own after a colon, comma-separated (its run is named after them).
# With POINTS=1 (default) also the points study on tdcr3 (experiment=continuum_points: 1, 2, 3 points).
# Test targets (seed=1000), one chunk of EPISODES. The runs and their logs are packed into $OUT/runs.tgz every
# minute and at the end (a device call brings back at most 8 files); each run stops after LIMIT_S (540) s.
set -u
OUT=${OUT:-/tmp/tdcr_real_gpu}
RUNS=${RUNS:-/tmp/tdcr_real_runs}
CONTROLLERS=${CONTROLLERS:-kmf broyden}
SCENARIOS=${SCENARIOS:-nominal tracker_latency tracker_latency:controller.latency=2 tracker_latency:engine.wait=2 tendon_friction backlash tdcr_real tdcr_real:controller.latency=2 tdcr_real:engine.wait=2}
ROBOT=${ROBOT:-tdcr2}
EPISODES=${EPISODES:-1000}
LIMIT_S=${LIMIT_S:-540}  # each run stops here, so the packing at the end still happens within a call's limit
mkdir -p "$OUT" "$RUNS"
(while sleep 60; do (cd "$RUNS" && tar czf "$OUT/runs.tgz.tmp" . && mv "$OUT/runs.tgz.tmp" "$OUT/runs.tgz"); done) &
packer=$!
# Every process takes an equal share of the GPU's memory (all of them at once must fit: 19 at 0.06 aborted).
n_runs=$(( $(echo $CONTROLLERS | wc -w) * $(echo $SCENARIOS | wc -w) + ${POINTS:-1} ))
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$(python3 -c "print(round(0.85 / $n_runs, 3))")}
t0=$(date +%s)
pids=()
for c in $CONTROLLERS; do
  for entry in $SCENARIOS; do  # scenario[:override,override...], e.g. tracker_latency:engine.wait=2
    s=${entry%%:*}; extra=(); name=${c}_$s
    if [ "$entry" != "$s" ]; then IFS=, read -ra extra <<< "${entry#*:}"; name=${name}_$(echo "${entry#*:}" | tr -c 'a-zA-Z0-9_\n' '_'); fi
    ( timeout $LIMIT_S python3 -m kmfjax.app.cli experiment=continuum seed=1000 episodes=$EPISODES engine.chunk_size=$EPISODES \
        progress=false controller=$c robot=$ROBOT scenario=$s "${extra[@]}" "$@" hydra.run.dir=$RUNS/$name \
        > "$RUNS/$name.log" 2>&1 || echo "FAILED: $name (see $RUNS/$name.log)"
      echo "done: $name after $(( $(date +%s) - t0 )) s" ) &
    pids+=($!)
  done
done
if [ "${POINTS:-1}" = 1 ]; then  # the points study on tdcr3 (item 4): 1, 2 and 3 points, paired by target
  ( timeout $LIMIT_S python3 -m kmfjax.app.cli experiment=continuum_points seed=1000 episodes=$EPISODES \
      engine.chunk_size=$EPISODES progress=false hydra.run.dir=$RUNS/points_tdcr3 > "$RUNS/points_tdcr3.log" 2>&1 \
      || echo "FAILED: points (see $RUNS/points_tdcr3.log)"
    echo "done: points after $(( $(date +%s) - t0 )) s" ) &
  pids+=($!)
fi
wait "${pids[@]}"  # the runs (not the packer)
kill $packer 2>/dev/null
(cd "$RUNS" && tar czf "$OUT/runs.tgz" .)
for f in "$RUNS"/*.log; do echo "$(basename "$f"): $(tail -n 1 "$f" | cut -c1-300)"; done
done_runs=$(for d in "$RUNS"/*/; do [ -f "$d/summary.json" ] && echo "$d"; done)
python3 experiments/continuum_report.py $done_runs | tee "$OUT/report.md"
