#!/usr/bin/env bash
# experiments/same_results.py on two trees at once, one process per run and tree (a machine with many cores
# does a refactor's proof in minutes), each in a fresh HOME (clean caches) on the CPU; then the comparison.
#   BASE=/path/to/tree/before NEW=/path/to/tree/after ONLY="robustness,kmf_tdcr2" DEST=/dir \
#     bash experiments/same_results_parallel.sh
# The script itself is this tree's (it uses only the top-level API, so it runs on both trees).
set -u
HERE=$(cd "$(dirname "$0")" && pwd); DEST=${DEST:-/tmp/same}; NEW=${NEW:-$(dirname "$HERE")}
ONLY=${ONLY:-$(python3 -c "import sys; sys.path.insert(0, '$HERE'); import same_results as s; print(','.join(s.RUNS))")}
mkdir -p "$DEST"
t0=$(date +%s)
for side in base new; do
  tree=$BASE; [ $side = new ] && tree=$NEW
  for name in ${ONLY//,/ }; do
    ( home=$(mktemp -d); HOME=$home JAX_PLATFORMS=cpu PYTHONPATH=$tree python3 "$HERE/same_results.py" run \
        "$DEST/$side" --only "$name" > "$DEST/$side.$name.log" 2>&1 || echo "FAILED: $side $name" ) &
  done
done
wait
echo "same_results_parallel: ran in $(( $(date +%s) - t0 )) s"
grep -h "FAILED\|Error" "$DEST"/*.log | head -20
python3 "$HERE/same_results.py" compare "$DEST/base" "$DEST/new"
