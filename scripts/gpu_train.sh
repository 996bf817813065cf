#!/usr/bin/env bash
# Train the bundled model and the paper's loss ablations on one GPU from shards in .train_data/shards/
# (made on a CPU machine with `d3flow synth` + `d3flow prepare`, see models/README.md), then export the weights.
# Usage (GPU machine): scripts/gpu_train.sh OUT_DIR     Env: FULL_S, ABL_S (seconds per run), ITERS, STEPS_*
set -uo pipefail
cd "$(dirname "$0")/.."
OUTD="${1:?output folder}"
BIN=build-gpu/bin/d3flow
S=.train_data/shards
SHARDS=(--shard $S/static_room.h5:1 --shard $S/static_street.h5:1 --shard $S/dyn_room.h5:1 --shard $S/dyn_street.h5:1)
COMMON=(--device cuda --frames 6 --iters "${ITERS:-8}" --batch 1 --checkpoint-every 100 --seed 1 --no-progress)
run() {  # name variant steps seconds
  local name=$1 variant=$2 steps=$3 secs=$4
  echo "== train $name (variant $variant, $steps steps, at most $secs s) =="
  local t0=$(date +%s)
  timeout -s TERM "$secs" "$BIN" train "${SHARDS[@]}" "${COMMON[@]}" --variant "$variant" --steps "$steps" \
    --output "$OUTD/ckpt_$name" --loss-log "$OUTD/loss_$name.csv" > "$OUTD/train_$name.log" 2>&1
  echo "rc=$? wall=$(( $(date +%s) - t0 )) s"; tail -n 4 "$OUTD/train_$name.log"
  "$BIN" export "$OUTD/ckpt_$name" --out "$OUTD/$name.pt" 2>&1 | tail -n 1
}
run full full "${STEPS_FULL:-1000}" "${FULL_S:-240}"
run sf sf "${STEPS_ABL:-400}" "${ABL_S:-90}"
run df df "${STEPS_ABL:-400}" "${ABL_S:-90}"
