#!/usr/bin/env bash
# Issue 11's runs: the TWP and both CWPs trained on the large preset (~124,000 waypoint-trajectory
# pairs from 300 single-storey cluttered train scenes), then Table 1, the guided-steps and sampling
# tables and Figure 3 on the default benchmark's val_unseen and on the clean benchmark's (run here:
# src/trajwp/shipped/large, --ckpt shipped:large/twp).
#   bash benchmarks/large.sh [WORKDIR]   (default runs/large; ~17 GB of disk: shards 2.3 GB, training cache 14 GB)
# Every step is skipped when its output is there, a killed collection resumes at the scenes not yet
# indexed and a killed training resumes from its last
# checkpoint (every 500 steps), so a rerun continues. The three trainings run side by side, one thread
# each (EPOCHS, default 3; the RGB-D CWP RGBD_EPOCHS, default 2); on 2 cores they take ~1.5 h.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
EPOCHS=${EPOCHS:-3}
RGBD_EPOCHS=${RGBD_EPOCHS:-2}
mkdir -p "${1:-runs/large}" && cd "${1:-runs/large}"
source "$HERE/large_data.sh"
train() {  # NAME EPOCHS EXTRA-ARGS...: under the default cosine schedule, once
  local name=$1 epochs=$2; shift 2
  [ -f "models/$name/done" ] && return
  log "train $name"; local start; start=$(date +%s)
  train_predictor "$name" "$epochs" cosine "$@" --json > "models/$name.json"
  echo $(( $(date +%s) - start )) > "models/$name/done"
}
mkdir -p models
train twp "$EPOCHS" & twp=$!  # the cache was built once (large_data.sh); the three runs read it
{ train cwp_depth "$EPOCHS" --model cwp --rgb none; train cwp_rgbd "$RGBD_EPOCHS" --model cwp --rgb cnn; } & cwps=$!
wait "$twp"; wait "$cwps"
for bench in default clean; do
  [ -f "tables/$bench/table1.md" ] || {
    log "benchmark $bench"
    $T benchmark predictor --shards "shards/$bench" --twp models/twp --cwp-depth models/cwp_depth \
      --cwp-rgbd models/cwp_rgbd --out "tables/$bench"
    $T viz candidates --shards "shards/$bench" --scene apt_0060 --twp models/twp --cwp models/cwp_depth \
      --out "tables/$bench/figure3.png"  # Figure 3: the first held-out scene
  }
  cat "tables/$bench/table1.md"
done
log done
