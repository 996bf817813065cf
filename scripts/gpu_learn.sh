#!/usr/bin/env bash
# One GPU call of issue 16 (make the network learn), in this order, each step's output under OUT:
#   1. build the d3flow binary (scripts/gpu_build.sh, target d3flow only)
#   2. the learnability probe at full size (d3flow overfit on the GT shard $OVERFIT_SHARD)        -> overfit*.csv
#   3. training throughput, old (batch 1) and new settings side by side (d3flow bench-train)       -> bench_train.txt
#   4. cumulative training from $INIT on the shards in $SHARD_DIR for TRAIN_S seconds             -> loss.csv, new.pt
#   5. validation of $INIT and the new weights side by side on the same GPU (synthetic sequences
#      never trained on; real shards in $VAL_DIR if present)                                      -> val_*.txt
# Usage (GPU machine): scripts/gpu_learn.sh OUT
# Env: TRAIN_S (default 240), BATCH (4), ITERS (10), CROP (224x160), LR (2.5e-4), INIT (models/d3flow_h200_run16a.pt),
#      SHARD_DIR (.train_data/shards), OVERFIT_SHARD (.train_data/overfit/dyn.h5), OVERFIT_STEPS (150),
#      BENCH_BATCHES (1,4,8), STEPS (OneCycle length; default: sized from bench-train's s/step, else 400), PREBUILT (a gpubin .tgz of an earlier call: skips the build if it runs), SKIP (space-separated step numbers to skip), EXTRA (more train flags),
#      PROFILE_SLAM (weights or "random": step 6, bench-slam --profile; PROFILE_SIZES, PROFILE_FRAMES, PROFILE_S)
set -uo pipefail
cd "$(dirname "$0")/.."
OUTD="${1:?output folder}"; mkdir -p "$OUTD"
BIN="${BIN:-build-gpu/bin/d3flow}"
SKIP=" ${SKIP:-} "
skip() { [[ "$SKIP" == *" $1 "* ]]; }
t_start=$(date +%s)
stamp() { echo "[gpu_learn +$(( $(date +%s) - t_start )) s] $*"; }

if [ -n "${PREBUILT:-}" ] && [ -f "$PREBUILT" ] && ! skip 1; then
  # A binary returned by an earlier call (build-gpu/bin/d3flow + its .so files, $ORIGIN-relative RPATH): use it if
  # it runs here, else build.
  mkdir -p build-gpu && tar xzf "$PREBUILT" -C build-gpu
  if "$BIN" --version > "$OUTD/prebuilt.txt" 2>&1; then stamp "prebuilt binary from $PREBUILT: $(head -1 "$OUTD/prebuilt.txt")"; SKIP="$SKIP 1 "
  else stamp "prebuilt binary does not run ($(tail -1 "$OUTD/prebuilt.txt")): building"; fi
fi
if ! skip 1; then
  stamp "build"
  D3FLOW_BUILD_ARGS="--target d3flow" scripts/gpu_build.sh build-gpu > "$OUTD/build.log" 2>&1 || { tail -30 "$OUTD/build.log"; exit 1; }
  nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
fi
INIT="${INIT-models/d3flow_h200_run16a.pt}"   # INIT= (empty): train from random initialisation
COMMON=(--device cuda --frames 6 --iters "${ITERS:-10}" --crop "${CROP:-224x160}")

if ! skip 2; then
  stamp "overfit (learnability probe): the fixed design and the design before, concurrently"
  OS="${OVERFIT_SHARD:-.train_data/overfit/dyn.h5}"; OST="${OVERFIT_STEPS:-150}"
  declare -A OV=([new]="" [new_masks]="--w-prior 1 --w-art 1 --w-dyn 0.05 --art-threshold 4"
                 [before]="--init-translation unit --random-dynamic-heads --art-from-induced-flow"
                 [fixed1]="--ba-fixed-frames 1")
  KEYS=(${OVERFIT_VARIANTS:-${!OV[@]}})
  for k in "${KEYS[@]}"; do
    "$BIN" overfit --shard "$OS" "${COMMON[@]}" --steps "$OST" --lr 5e-4 --measure-every 5 --no-progress \
      --log "$OUTD/overfit_$k.csv" ${OV[$k]} > "$OUTD/overfit_$k.txt" 2>&1 &
  done
  wait
  for k in "${KEYS[@]}"; do echo "-- overfit $k: ${OV[$k]}"; grep -E "^(overfit|init|first|last|best|loss)" "$OUTD/overfit_$k.txt"; done
fi

S="${SHARD_DIR:-.train_data/shards}"
SHARDS=(); for f in "$S"/*.h5; do SHARDS+=(--shard "$f"); done
if ! skip 3; then
  stamp "bench-train"
  "$BIN" bench-train "${SHARDS[@]}" "${COMMON[@]}" --batch "${BENCH_BATCHES:-1,4,8}" --steps 20 --warmup 5 \
    --prefetch 4 2>&1 | grep -v "^\[" | tee "$OUTD/bench_train.txt"
fi

if ! skip 4; then
  # Inside a fixed call limit (LIMIT s for the whole script, 0 = none), training gets what is left after the
  # validation's share (VAL_S).
  TRAIN_S="${TRAIN_S:-240}"
  if [ "${LIMIT:-0}" -gt 0 ]; then
    left=$(( LIMIT - ($(date +%s) - t_start) - ${VAL_S:-130} ))
    [ "$left" -lt "$TRAIN_S" ] && TRAIN_S=$left
    if [ "$TRAIN_S" -lt 45 ]; then
      stamp "only $TRAIN_S s left for training: training and validation skipped"; SKIP="$SKIP 5 "; TRAIN_S=0
    fi
  fi
fi
if ! skip 4 && [ "$TRAIN_S" -gt 0 ]; then
  stamp "train $TRAIN_S s from ${INIT:-random initialisation}"
  # --steps: the OneCycle length; the run stops at --max-seconds (checkpoint) -- the schedule is sized from the
  # step time so that it ends about when the time does.
  INITARG=(); [ -n "$INIT" ] && INITARG=(--init "$INIT")
  if [ -z "${STEPS:-}" ] && [ -f "$OUTD/bench_train.txt" ]; then
    # No STEPS given: size the OneCycle to what fits TRAIN_S at the s/step bench-train measured for this batch (90 %:
    # start-up and the first steps are slower), so the run ends annealed rather than stopped at the peak rate.
    sps=$(awk -v b="${BATCH:-4}" '$1 == b { print $2 }' "$OUTD/bench_train.txt" | head -1)
    [ -n "$sps" ] && STEPS=$(awk -v t="$TRAIN_S" -v s="$sps" 'BEGIN { n = int(0.9 * t / s); print (n < 20 ? 20 : n) }')
    stamp "OneCycle sized from bench-train: ${sps:-?} s/step at batch ${BATCH:-4} -> ${STEPS:-400} steps"
  fi
  "$BIN" train "${SHARDS[@]}" "${COMMON[@]}" --batch "${BATCH:-4}" "${INITARG[@]}" --lr "${LR:-2.5e-4}" \
    --steps "${STEPS:-400}" --pct-start 0.05 --max-seconds "$TRAIN_S" --checkpoint-every 100000 \
    --prefetch 4 --output "$OUTD/ckpt" --loss-log "$OUTD/loss.csv" --no-progress ${EXTRA:-} > "$OUTD/train.log" 2>&1
  echo "train rc=$?"; tail -4 "$OUTD/train.log"
  "$BIN" export "$OUTD/ckpt" --variant full --out "$OUTD/new_raw.pt" 2>&1 | tail -1
  rm -rf "$OUTD/ckpt"
fi

if ! skip 5; then
  stamp "validation (synthetic sequences never trained on; both weights side by side)"
  V=("val_room=synth:scene=room,dynamic=0,frames=32,width=256,height=192,seed=950,mono=1"
     "val_street=synth:scene=street,dynamic=3,frames=32,width=256,height=192,seed=951,mono=1")
  for f in ${VAL_DIR:-.train_data/val}/*.h5; do [ -f "$f" ] && V+=("$(basename "$f" .h5)=$f"); done
  mkdir -p "$OUTD/ev"
  for w in ${VAL_WEIGHTS:-$INIT $OUTD/new_raw.pt}; do
    [ -f "$w" ] || continue
    n=$(basename "$w" .pt)
    for v in "${V[@]}"; do for th in ${VAL_THRESH:-0.3 2.4}; do
      timeout "${VAL_TIMEOUT:-150}" "$BIN" eval "${v#*=}" --weights "$w" --device cuda --filter-thresh "$th" --quiet \
        --output-format csv --no-baseline > "$OUTD/ev/${n}_${v%%=*}_$th.csv" 2> "$OUTD/ev/${n}_${v%%=*}_$th.err" &
    done; done
  done
  wait
  for f in "$OUTD"/ev/*.csv; do echo "$(basename "$f" .csv): $(tail -n 1 "$f" | cut -d, -f1-12)"; done | tee "$OUTD/val.txt"
  head -n 1 "$(ls "$OUTD"/ev/*.csv | head -1)" 2>/dev/null
  rm -rf "$OUTD/ev"
fi
if [ -n "${PROFILE_SLAM:-}" ] && ! skip 6; then
  # 6. SLAM speed and its stage profile (issue 18): $PROFILE_SLAM = the weights (or "random").
  stamp "bench-slam --profile with ${PROFILE_SLAM}"
  W=(); [ "$PROFILE_SLAM" != random ] && W=(--weights "$PROFILE_SLAM")
  timeout "${PROFILE_S:-150}" "$BIN" bench-slam --device cuda --sizes "${PROFILE_SIZES:-240x320,240x808}" \
    --frames "${PROFILE_FRAMES:-300}" --profile --profile-frames "${PROFILE_FRAMES:-300}" --keyframe-every 8 \
    --max-keyframes 64 "${W[@]}" 2>/dev/null | tee "$OUTD/bench_slam_profile.txt"
fi
stamp "done"
