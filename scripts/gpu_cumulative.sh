#!/usr/bin/env bash
# One GPU call of cumulative training (issue 16 item 4) with two training variants side by side: both start from
# $INIT, train concurrently on the same shards for TRAIN_S seconds, are exported, and are validated together with
# the earlier weights on the same GPU: synthetic val sequences 950/951 (never trained on), the held-out set 901-904
# (scripts/eval_heldout.sh) and every GT-carrying shard in the folder $VAL_DIR (e.g. TUM fr1_rpy prepared with GT);
# the first two with scripts/gpu_learn.sh's validation step.
# Usage (GPU machine, repo root): scripts/gpu_cumulative.sh OUT
# Env: PREBUILT (gpubin .tgz of an earlier call, else scripts/gpu_build.sh builds), INIT (weights to start from),
#      SHARDS (training shard files, space-separated), VARIANTS ("name:flags;name:flags", default "A:;B:--ba-fixed-frames 1"),
#      TRAIN_S (270), STEPS (OneCycle length, 200), BATCH (6 per variant), LR (2.5e-4),
#      OLD (earlier weights to validate too, "name=path name=path"; names without "_"), VAL_DIR, FILTER (0.3),
#      HELDOUT_FRAMES (64), VAL_TIMEOUT (200 s per eval), BIN (build-gpu/bin/d3flow).
set -uo pipefail
cd "$(dirname "$0")/.."
O="${1:?output folder}"; mkdir -p "$O"
t0=$(date +%s); stamp() { echo "[gpu_cumulative +$(( $(date +%s) - t0 )) s] $*"; }
B=${BIN:-build-gpu/bin/d3flow}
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
W=(); for mw in "${ALL[@]}"; do W+=("${mw#*=}"); done
# val 950/951 and the GT shards in VAL_DIR: step 5 of scripts/gpu_learn.sh (rows named by the weights' file names),
# the held-out set beside it.
BIN=$B SKIP="1 2 3 4" VAL_WEIGHTS="${W[*]}" VAL_DIR="${VAL_DIR:-}" VAL_THRESH="${FILTER:-0.3}" VAL_TIMEOUT="$VT" \
  bash scripts/gpu_learn.sh "$O" > "$O/val.log" 2>&1 &
BIN=$B FRAMES=${HELDOUT_FRAMES:-64} JOBS=64 EVAL_ARGS="$TH" timeout "$VT" bash scripts/eval_heldout.sh cuda "$O/ho" "${ALL[@]}" \
  > "$O/heldout.txt" 2>&1 &
wait
cat "$O/val.txt" 2>/dev/null || tail -5 "$O/val.log"
grep -v " rc=" "$O/heldout.txt" | cut -c1-160
stamp "done"
