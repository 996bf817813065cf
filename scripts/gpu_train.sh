#!/usr/bin/env bash
# Train the bundled model and the paper's loss ablations (full = DF + prior, SF, DF) side by side on one GPU from
# the shards in $SHARD_DIR (made on a CPU machine with `d3flow synth` + `d3flow prepare --no-gt`, models/README.md),
# then export each run's network weights. The three runs share the GPU for the same wall time and the same number
# of steps: a short probe measures the step time of three concurrent runs and sets --steps (the OneCycle length) so
# the schedule ends inside TRAIN_S seconds.
# Usage (GPU machine): scripts/gpu_train.sh OUT_DIR
# Env: TRAIN_S (wall seconds for the runs, default 300), SHARD_DIR (default .train_data/shards), ITERS (10),
#      CROP (224x160), BATCH (1), VARIANTS ("full sf df"), BIN (build-gpu/bin/d3flow), EXTRA (more train flags)
set -uo pipefail
cd "$(dirname "$0")/.."
OUTD="${1:?output folder}"
mkdir -p "$OUTD"
BIN="${BIN:-build-gpu/bin/d3flow}"
S="${SHARD_DIR:-.train_data/shards}"
VARIANTS=(${VARIANTS:-full sf df})
TRAIN_S="${TRAIN_S:-300}"
# Static (TartanAir-like) and dynamic (PointOdyssey-like) shards get equal total weight.
stat=($(ls "$S"/static*.h5)); dyn=($(ls "$S"/dyn*.h5))
SHARDS=()
for f in "${stat[@]}"; do SHARDS+=(--shard "$f:${#dyn[@]}"); done
for f in "${dyn[@]}"; do SHARDS+=(--shard "$f:${#stat[@]}"); done
echo "shards: ${#stat[@]} static, ${#dyn[@]} dynamic"
COMMON=(--device cuda --frames 6 --iters "${ITERS:-10}" --batch "${BATCH:-1}" --crop "${CROP:-224x160}" --seed 1
        --no-progress ${EXTRA:-})

lines() { [ -f "$1" ] && wc -l < "$1" || echo 0; }
wait_lines() {  # n files...: until every file has >= n lines (or 120 s)
  local n=$1; shift; local t0=$(date +%s)
  while :; do
    local ok=1; for f in "$@"; do [ "$(lines "$f")" -ge "$n" ] || ok=0; done
    [ $ok = 1 ] && return 0; [ $(( $(date +%s) - t0 )) -gt 120 ] && return 1; sleep 0.2
  done
}

# Probe: the step time of the concurrent runs (steps 10 -> 30).
pids=(); logs=()
for v in "${VARIANTS[@]}"; do
  "$BIN" train "${SHARDS[@]}" "${COMMON[@]}" --variant "$v" --steps 100000 --stop-after 40 \
    --output "$OUTD/probe_$v" --loss-log "$OUTD/probe_$v.csv" > "$OUTD/probe_$v.log" 2>&1 & pids+=($!)
  logs+=("$OUTD/probe_$v.csv")
done
wait_lines 10 "${logs[@]}"; t10=$(date +%s.%N)
wait_lines 30 "${logs[@]}"; t30=$(date +%s.%N)
kill "${pids[@]}" 2>/dev/null; wait 2>/dev/null
rm -rf "$OUTD"/probe_*/
STEP_S=$(python3 -c "print(max(($t30 - $t10) / 20.0, 1e-3))")
STEPS=$(python3 -c "print(int(max(($TRAIN_S - 25) / $STEP_S * 0.92, 50)))")
echo "probe: ${#VARIANTS[@]} concurrent runs, $STEP_S s/step each -> --steps $STEPS for ${TRAIN_S} s"

t0=$(date +%s); pids=()
for v in "${VARIANTS[@]}"; do
  timeout -s TERM $(( TRAIN_S + 60 )) "$BIN" train "${SHARDS[@]}" "${COMMON[@]}" --variant "$v" --steps "$STEPS" \
    --checkpoint-every 200 --output "$OUTD/ckpt_$v" --loss-log "$OUTD/loss_$v.csv" > "$OUTD/train_$v.log" 2>&1 &
  pids+=($!)
done
for i in "${!pids[@]}"; do wait "${pids[$i]}"; echo "train ${VARIANTS[$i]}: rc=$?"; done
echo "train wall: $(( $(date +%s) - t0 )) s for $STEPS steps x ${#VARIANTS[@]} runs"
for v in "${VARIANTS[@]}"; do
  tail -n 2 "$OUTD/train_$v.log"
  "$BIN" export "$OUTD/ckpt_$v" --variant "$v" --out "$OUTD/$v.pt" 2>&1 | tail -n 1
done
