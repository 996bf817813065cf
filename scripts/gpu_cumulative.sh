#!/usr/bin/env bash
# One GPU call of cumulative training (issue 16 item 4) with two training variants side by side: both start from
# $INIT, train concurrently on the same shards for TRAIN_S seconds, are exported, and are validated together with
# the earlier weights on the same GPU: synthetic val sequences 950/951 (never trained on), the held-out set 901-904
# (scripts/eval_heldout.sh) and every GT-carrying shard in $VAL_SHARDS (e.g. TUM fr1_rpy prepared with GT).
# Usage (GPU machine, repo root): scripts/gpu_cumulative.sh OUT
# Env: PREBUILT (gpubin .tgz of an earlier call, else scripts/gpu_build.sh builds), INIT (weights to start from),
#      SHARDS (training shard files, space-separated), VARIANTS ("name:flags;name:flags", default "A:;B:--ba-fixed-frames 1"),
#      TRAIN_S (270), STEPS (OneCycle length, 200), BATCH (6 per variant), LR (2.5e-4),
#      OLD (earlier weights to validate too, "name=path name=path"; names without "_"), VAL_SHARDS, FILTER (0.3),
#      HELDOUT_FRAMES (64), VAL_TIMEOUT (200 s per eval).
set -uo pipefail
cd "$(dirname "$0")/.."
O="${1:?output folder}"; mkdir -p "$O"
t0=$(date +%s); stamp() { echo "[gpu_cumulative +$(( $(date +%s) - t0 )) s] $*"; }
B=build-gpu/bin/d3flow
if [ -n "${PREBUILT:-}" ] && [ -f "$PREBUILT" ]; then mkdir -p build-gpu && tar xzf "$PREBUILT" -C build-gpu; fi
if ! "$B" --version > "$O/version.txt" 2>&1; then
  stamp "build"; D3FLOW_BUILD_ARGS="--target d3flow" scripts/gpu_build.sh build-gpu > "$O/build.log" 2>&1 || { tail -30 "$O/build.log"; exit 1; }
fi
stamp "$(head -1 "$O/version.txt"); $(nvidia-smi --query-gpu=name,memory.total --format=csv,noheader)"
INIT="${INIT:?INIT: weights to start from}"
S=(); for f in ${SHARDS:?SHARDS: training shard files}; do S+=(--shard "$f"); done
IFS=';' read -ra VS <<< "${VARIANTS:-A:;B:--ba-fixed-frames 1}"
C=(--device cuda --frames 6 --iters 10 --crop 224x160 --batch "${BATCH:-6}" --init "$INIT" --lr "${LR:-2.5e-4}"
   --steps "${STEPS:-200}" --pct-start 0.05 --max-seconds "${TRAIN_S:-270}" --checkpoint-every 100000 --prefetch 4
   --no-progress)
stamp "train ${#VS[@]} variants concurrently from $INIT: ${VARIANTS:-A:;B:--ba-fixed-frames 1}"
for v in "${VS[@]}"; do
  n=${v%%:*}; "$B" train "${S[@]}" "${C[@]}" ${v#*:} --output "$O/ck$n" --loss-log "$O/loss$n.csv" > "$O/train$n.log" 2>&1 &
done
wait
NEW=()
for v in "${VS[@]}"; do
  n=${v%%:*}; echo "-- $n: ${v#*:}"; tail -5 "$O/train$n.log"
  "$B" export "$O/ck$n" --variant full --out "$O/$n.pt" 2>&1 | tail -1 && NEW+=("$n=$O/$n.pt"); rm -rf "$O/ck$n"
done
stamp "validation, all weights side by side: ${OLD:-} ${NEW[*]}"
ALL=(${OLD:-} "${NEW[@]}"); TH="--filter-thresh ${FILTER:-0.3}"; VT=${VAL_TIMEOUT:-200}
mkdir -p "$O/ev"
for mw in "${ALL[@]}"; do
  m=${mw%%=*}; w=${mw#*=}
  for f in ${VAL_SHARDS:-}; do
    timeout "$VT" "$B" eval "$f" --weights "$w" --device cuda $TH --quiet --output-format csv --no-baseline \
      > "$O/ev/${m}_$(basename "$f" .h5).csv" 2> "$O/ev/${m}_$(basename "$f" .h5).err" &
  done
  for sv in room:0:950 street:3:951; do IFS=: read -r sc dy sd <<< "$sv"
    timeout "$VT" "$B" eval "synth:scene=$sc,dynamic=$dy,frames=32,width=256,height=192,seed=$sd,mono=1" --weights "$w" \
      --device cuda $TH --quiet --output-format csv --no-baseline > "$O/ev/${m}_val$sd.csv" 2> "$O/ev/${m}_val$sd.err" &
  done
done
BIN=$B FRAMES=${HELDOUT_FRAMES:-64} JOBS=64 EVAL_ARGS="$TH" timeout "$VT" bash scripts/eval_heldout.sh cuda "$O/ho" "${ALL[@]}" \
  > "$O/heldout.txt" 2>&1 &
wait
for f in "$O"/ev/*.csv; do echo "$(basename "$f" .csv),$(tail -n 1 "$f" | cut -d, -f1-12)"; done | tee "$O/val.csv"
grep -v " rc=" "$O/heldout.txt" | cut -c1-160
stamp "done"
