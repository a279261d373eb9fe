#!/usr/bin/env bash
# Issue 26's runs to the end: the TWP and the depth-only CWP trained on the large preset (the data of
# benchmarks/large.sh) until both validation losses are flat for two epochs, with equal budgets: both
# train side by side, one thread each, an epoch at a time under a constant learning rate after the
# warm-up (`train: {schedule: constant}`, so a run extended epoch by epoch ends with the weights of
# one planned that long), and both go on until both have converged (benchmarks/converged.py) or reach
# MAX_EPOCHS (default 20, the paper's). Then Table 1 on the default benchmark's val_unseen.
#   bash benchmarks/converge.sh [WORKDIR]   (default runs/converge; ~17 GB of disk, as large.sh)
# Every step is skipped when its output is there, a killed collection resumes at the scenes not yet
# indexed and a killed training resumes from its last
# checkpoint (every 500 steps): run it again, in another session too, and it continues. The log of
# each epoch is models/NAME.log; the curves are models/NAME/log.csv.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
FIRST_EPOCHS=${FIRST_EPOCHS:-3}
MAX_EPOCHS=${MAX_EPOCHS:-20}
mkdir -p "${1:-runs/converge}" && cd "${1:-runs/converge}"
source "$HERE/large_data.sh"
train() {  # NAME EPOCHS EXTRA-ARGS...: under the constant schedule, its output appended to models/NAME.log
  local name=$1 epochs=$2; shift 2
  log "train $name to epoch $epochs"
  train_predictor "$name" "$epochs" constant "$@" >> "models/$name.log" 2>&1
}
epochs_done() { [ -f "models/$1/log.csv" ] && echo $(( $(wc -l < "models/$1/log.csv") - 1 )) || echo 0; }
mkdir -p models
epochs=$FIRST_EPOCHS
while :; do
  for name in twp cwp_depth; do [ "$(epochs_done $name)" -gt "$epochs" ] && epochs=$(epochs_done $name); done
  train twp "$epochs" & twp=$!
  train cwp_depth "$epochs" --model cwp --rgb none & cwp=$!
  wait "$twp"; wait "$cwp"
  "$PY" "$HERE/converged.py" models/twp models/cwp_depth && break
  [ "$epochs" -ge "$MAX_EPOCHS" ] && { log "not flat after $MAX_EPOCHS epochs"; break; }
  epochs=$((epochs + 1))
done
[ -f tables/default/table1.md ] || $T benchmark predictor --shards shards/default --twp models/twp \
  --cwp-depth models/cwp_depth --out tables/default
cat tables/default/table1.md
log done
