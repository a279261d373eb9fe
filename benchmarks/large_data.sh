# Sourced by benchmarks/large.sh and benchmarks/converge.sh, in their work folder: the large preset's
# training scenes and shards, the default and clean benchmarks' val_unseen shards, and the training cache.
# Each step is skipped when its output is there. WORKERS (default 2) processes generate and collect.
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
[ -f shards/train/index.json ] || { log "collect large"; $T collect --preset large --data large --split train --out shards/train --workers "$WORKERS"; }
for bench in default clean; do
  [ -f "shards/$bench/index.json" ] || { log "collect $bench"; $T collect --data "$bench" --split val_unseen --out "shards/$bench" --workers "$WORKERS"; }
done
"$PY" -c "from trajwp.data.training_cache import build_training_cache as build; build('shards/train', image_size=64)"
