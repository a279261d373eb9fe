# Sourced by benchmarks/large.sh and benchmarks/converge.sh, in their work folder: the large preset's
# training scenes and shards, the default and clean benchmarks' val_unseen shards, and the training cache
# (each step skipped when its output is there; WORKERS, default 2, processes generate and collect); and
# train_predictor, the one way both scripts train a model on them.
T="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.venv/bin/trajwp"
[ -x "$T" ] || T=trajwp
PY="$(dirname "$T")/python"; [ -x "$PY" ] || PY=python3
WORKERS=${WORKERS:-2}
log() { echo "[$(date +%T)] $*"; }
# The training scenes: the large preset without two-storey homes (the TWP's labels are of the ground
# storey); the evaluation scenes: the default benchmark (cluttered, with them) and the clean one.
# The large set is of seed 1: seed 0's large preset holds the default benchmark's val_unseen homes under the
# same indices (its single-storey ones byte for byte), which the models would then be scored on.
[ -f large/dataset.json ] || { log "generate large"; $T dataset generate --preset large --two-storey-share 0 --seed 1 --out large --workers "$WORKERS"; }
[ -f default/dataset.json ] || { log "generate default"; $T dataset generate --out default --workers "$WORKERS"; }
[ -f clean/dataset.json ] || { log "generate clean"; $T dataset generate --style clean --out clean --workers "$WORKERS"; }
# collect always runs: index.json grows shard by shard, so a killed collection is not done when it exists;
# a rerun collects only the scenes not yet indexed (and checks the others' checksums)
log "collect large"; $T collect --preset large --data large --split train --out shards/train --workers "$WORKERS"
for bench in default clean; do
  log "collect $bench"; $T collect --data "$bench" --split val_unseen --out "shards/$bench" --workers "$WORKERS"
done
"$PY" -c "from trajwp.data.training_cache import build_training_cache as build; build('shards/train', image_size=64)"
train_predictor() {  # NAME EPOCHS SCHEDULE ARGS...: models/NAME trained to EPOCHS epochs on one thread, resumed where it stands
  local name=$1 epochs=$2 schedule=$3; shift 3
  printf 'train:\n  epochs: %s\n  threads: 1\n  schedule: %s\n' "$epochs" "$schedule" > "models/$name.yaml"
  $T train twp --shards shards/train --val-shards shards/default --out "models/$name" --config "models/$name.yaml" \
    "$@" $( [ -f "models/$name/trainer.pt" ] && echo --resume )
}
