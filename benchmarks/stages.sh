#!/usr/bin/env bash
# Joint against two-stage TWP training at about equal wall-clock (issue 11), on the single-storey
# cluttered benchmark of Table 1:  bash benchmarks/stages.sh [WORKDIR]   (default runs/stages)
# Every step is skipped when its output is there, so a rerun continues a killed one.
set -euo pipefail
T="$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/trajwp"
[ -x "$T" ] || T=trajwp
mkdir -p "${1:-runs/stages}" && cd "${1:-runs/stages}"
log() { echo "[$(date +%T)] $*"; }
[ -f data/dataset.json ] || { log generate; $T dataset generate --out data --two-storey-share 0 --workers 2; }
[ -f shards/train/index.json ] || { log collect train; $T collect --data data --split train --out shards/train --workers 2; }
[ -f shards/val_unseen/index.json ] || { log collect val; $T collect --data data --split val_unseen --out shards/val_unseen --workers 2; }
train() {  # NAME EXTRA-ARGS...
  local name=$1; shift
  [ -f "$name/done" ] && return
  log "train $name"; local start; start=$(date +%s)
  $T train twp --shards shards/train --val-shards shards/val_unseen --out "$name" "$@" $( [ -d "$name" ] && echo --resume )
  echo $(( $(date +%s) - start )) > "$name/done"
}
train joint --epochs 6
# Stage 1 (encoder + prior) costs about a joint epoch; a stage-2 epoch on cached F_env a few seconds.
printf 'train:\n  stages: two_stage\n  stage1_epochs: 4\n' > two_stage.yaml
train two_stage --epochs 20 --config two_stage.yaml
for run in joint two_stage; do
  [ -f "$run/eval.json" ] || { log "eval $run"; $T eval predictor --shards shards/val_unseen --ckpt "$run" --json > "$run/eval.json"; }
  echo "$run: $(cat "$run/done") s"
done
log done
