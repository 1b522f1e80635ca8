# Shared by the GPU scripts (experiments/continuum_gpu.sh, experiments/tracking_gpu.sh): source it after
# setting OUT (where the packed runs go), RUNS (where they are made) and common (the overrides of every run).
# Every 45 s the runs so far are packed ($OUT/partial.tgz): a command stopped at its limit keeps them;
# `run NAME overrides...` makes one multirun into $RUNS/NAME and packs it into $OUT/NAME.tgz.
mkdir -p "$OUT" "$RUNS"
export PYTHONUNBUFFERED=1
(while sleep 45; do (cd $RUNS && tar czf "$OUT/partial.tgz.tmp" . && mv "$OUT/partial.tgz.tmp" "$OUT/partial.tgz"); done) &
packer=$!
run() {  # name, overrides...
  local name=$1; shift
  echo "=== $name: $* ($(date +%T))"
  python3 experiments/run.py -m $common hydra.sweep.dir=$RUNS/$name "$@" 2>&1 | grep -v -e "^WARNING" -e "Failed to import" | tail -40
  (cd $RUNS && tar czf "$OUT/$name.tgz" "$name")
  echo "=== $name done ($(date +%T))"
}
finish() {  # stop the packer, pack what there is
  kill $packer 2>/dev/null
  (cd $RUNS && tar czf "$OUT/partial.tgz" .)
}
