#!/usr/bin/env bash
# The shipped navigators' recipe end to end (the README's "Results"): on the default benchmark's train
# split, the `twp`, `twp-no-ten` (`--no-trajectory`) and `cwp` (`--cwp shipped:cwp_depth`) navigators
# of issue 24's recipe, seeds 0, 1 and 2 each on one teacher cache per candidate kind, their three
# ensembles (the TWP ones acting with the guidance in ten small steps), Tables 3-4 with Figure 5, and
# the full agent with every instruction swapped within its scene. It ends by printing the `trajwp ship`
# command that would make them the shipped set; it ships nothing itself.
#   bash benchmarks/navigators.sh [WORKDIR]   (default runs/navigators; DATA, default WORKDIR/data/r2r,
#                                              is generated with seed 0 when absent; TRAJWP, another
#                                              trajwp executable than .venv's)
# Every step is skipped when its output is there and a killed training resumes from its last epoch
# (OUT/trainer.pt; seeds 1 and 2, and twp-no-ten, reuse seed 0's teacher cache with --cache-from): run
# it again, in another session too, and it continues. It trains one navigator at a time: two at once
# on 2 cores take longer than both one after the other. On 2 cores: each teacher cache about 20-30
# min, each navigator's 4 epochs 12-18 min, each evaluation of 360 episodes 4-5 min, the benchmark
# about 30 min.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
T=${TRAJWP:-"$HERE/../.venv/bin/trajwp"}
[ -x "$T" ] || T=trajwp
PY="$(dirname "$T")/python"; [ -x "$PY" ] || PY=python3
mkdir -p "${1:-runs/navigators}" && cd "${1:-runs/navigators}"
DATA=${DATA:-data/r2r}
log() { echo "[$(date +%T)] $*"; }
[ -f "$DATA/dataset.json" ] || { log "generate $DATA"; $T dataset generate --out "$DATA" --seed 0 --workers 2; }
[ -f "${DATA}_swap/dataset.json" ] || $T dataset swap-instructions --data "$DATA" --out "${DATA}_swap"
mkdir -p cfg
RECIPE='train: {dagger_epochs: 2, paraphrases: 8, feature_dropout: 0.4, val_every: 100SEED}
model: {step_embedding: true}
agent: {view_features: encoder, instruction_match: true}'
echo "${RECIPE/SEED/}" > cfg/full_enc.yaml
for k in 1 2; do echo "${RECIPE/SEED/, seed: $k, cache_seed: 0}" > "cfg/s$k.yaml"; done
EPOCHS=4
BASE=(--data "$DATA" --twp shipped --view-encoder shipped:encoder --epochs "$EPOCHS" --dagger-rounds 0
  --val-episodes 0 --workers 2)
trained() { [ -f "$1/stages/stage1/model.safetensors" ] && [ "$(tail -n 1 "$1/log.csv" | cut -d, -f2)" = "$EPOCHS" ]; }
seed_config() { [ -z "$1" ] && echo cfg/full_enc.yaml || echo "cfg/s${1#_s}.yaml"; }  # "" _s1 _s2
train() {  # OUT CONFIG CACHE-OF EXTRA-ARGS...: one navigator, reusing the teacher cache of CACHE-OF where given
  local out=$1 config=$2 cache_of=$3; shift 3
  trained "$out" && return
  log "train $out"
  $T train ten "${BASE[@]}" --out "$out" --config "$config" $([ -f "$out/config.json" ] && echo --resume) \
    ${cache_of:+--cache-from "$cache_of/cache/expert"} "$@" >> "$out.log" 2>&1
  log "$out: $(tail -n 1 "$out/log.csv")"
}
ensemble() {  # ENSEMBLE RUN [guided]: seeds 0-2 of RUN joined; guided: acting with the ten small steps
  local out=$1 run=$2 guided=${3:-}
  [ -f "$out/model.safetensors" ] && return
  $T train ensemble --navigator "$run/stages/stage1" --navigator "${run}_s1/stages/stage1" \
    --navigator "${run}_s2/stages/stage1" --out "$out"
  [ -n "$guided" ] || return 0
  "$PY" - "$out" <<'EOF'
import json
import pathlib
import sys

root = pathlib.Path(sys.argv[1])
for path in [root / "config.json", *sorted((root / "members").glob("*/config.json"))]:
    config = json.loads(path.read_text())
    config["agent"].update(guidance_step=5.0, guidance_substeps=10)
    path.write_text(json.dumps(config, indent=1))
EOF
}
for s in "" _s1 _s2; do train "ten$s" "$(seed_config "$s")" "${s:+ten}"; done
for s in "" _s1 _s2; do train "ten_no_trajectory$s" "$(seed_config "$s")" ten --no-trajectory; done
for s in "" _s1 _s2; do train "ten_cwp$s" "$(seed_config "$s")" "${s:+ten_cwp}" --cwp shipped:cwp_depth; done
ensemble ens_twp ten guided
ensemble ens_no_trajectory ten_no_trajectory guided
ensemble ens_cwp ten_cwp
log "benchmark nav"
$T benchmark nav --data "$DATA" --agent twp=ens_twp --agent twp-no-guidance=ens_twp \
  --agent twp-no-ten=ens_no_trajectory --agent cwp=ens_cwp --out bench --workers 2 --sweep 0 1 3 5 10 \
  --sweep-episodes 48 >> bench.log 2>&1
[ -f eval_ens_twp_swap/summary.json ] || $T eval nav --data "${DATA}_swap" --scenes "$DATA" --split val_unseen \
  --agent twp --ckpt ens_twp --workers 2 --out eval_ens_twp_swap >> eval_ens_twp_swap.log 2>&1
cat bench/table4.md
log "done; to ship them: $T ship --navigator twp=$PWD/ens_twp --navigator twp-no-ten=$PWD/ens_no_trajectory" \
  "--navigator cwp=$PWD/ens_cwp --nav-tables $PWD/bench"
