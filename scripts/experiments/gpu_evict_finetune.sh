#!/usr/bin/env bash
# One GPU call (docs/benchmarks.md, "GPU verification (H100, session 5)"): build d3flow into $BUILD (kept while the
# machine stays warm), then at the same time (a) `bench-slam` at 240x320 over 2000 frames with 64 keyframe slots and
# a kept keyframe every 8 frames (eviction runs; memory is the point, its fps is shared with the training run) and
# (b) finetuning of the bundled model (`d3flow train --init`, a fresh OneCycle sized to the time left); then the
# finetuned weights on the validation sequences (seeds 950/951, motion-filter sweep) and the held-out sequences
# (seeds 901-904) at thresholds 0.3 and 0.6, all evals at once. Outputs in OUT (logs.tgz, ev/*.csv, ft.pt).
# Usage (GPU machine, repo root; .deps/ as in scripts/gpu_build.sh): LIMIT=seconds scripts/experiments/gpu_evict_finetune.sh /abs/OUT
# Env: LIMIT (585), BUILD (/tmp/d3f-build), INIT (default: a previous call's export /tmp/d3f-ft/last.pt, else
#      models/d3flow_h200_run16a.pt), SHARD_DIR (.train_data/gpu_shards), EVAL_S (115 s kept for the evals),
#      STEP_CS (95: the assumed centiseconds per training step), SEED (5), BENCH (1; 0 skips the bench).
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT=$1; T0=$(date +%s); el() { echo $(( $(date +%s) - T0 )); }
LIMIT=${LIMIT:-585}; B=${BUILD:-/tmp/d3f-build}; BIN=$B/bin/d3flow; FT=/tmp/d3f-ft; mkdir -p $FT
pack() { tar czf $OUT/logs.tgz -C $OUT --exclude=logs.tgz --exclude='*.pt' --exclude='*.ply' --exclude='*.png' . 2>/dev/null; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
if [ ! -x $BIN ]; then
TORCH_PREFIX=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
cmake -S . -B $B -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$TORCH_PREFIX" -DD3FLOW_WITH_OPENCV=OFF \
  -DD3FLOW_WITH_GRPC=OFF -DCMAKE_CUDA_ARCHITECTURES=90 -DD3FLOW_GTEST_SOURCE="$PWD/.deps/googletest" \
  "-DD3FLOW_LAYERS=dataloader;evaluator;trainer" "-DD3FLOW_CORE_PARTS=ops;net;ba;losses;slam" > $OUT/cmake.log 2>&1 || tail -30 $OUT/cmake.log
cmake --build $B -j16 --target d3flow > $OUT/build.log 2>&1; echo "build rc=$? t=$(el)"; grep error $OUT/build.log | head
else echo "build kept from the previous call"; fi
[ -x $BIN ] || exit 1
if [ "${BENCH:-1}" = 1 ]; then
  timeout $(( LIMIT - 25 - $(el) )) $BIN bench-slam --device cuda --sizes 240x320 --frames 2000 \
    --max-keyframes 64 --keyframe-every 8 --samples 20 > $OUT/bench_slam_2000_320.txt 2>&1 &
  BP=$!
fi
INIT=${INIT:-$( [ -f $FT/last.pt ] && echo $FT/last.pt || echo models/d3flow_h200_run16a.pt )}
S=${SHARD_DIR:-.train_data/gpu_shards}; stat=($(ls $S/static*.h5)); dyn=($(ls $S/dyn*.h5)); SH=()
for f in "${stat[@]}"; do SH+=(--shard "$f:${#dyn[@]}"); done
for f in "${dyn[@]}"; do SH+=(--shard "$f:${#stat[@]}"); done
TT=$(( LIMIT - ${EVAL_S:-115} - $(el) ))
STEPS=$(( (TT - 20) * 100 / ${STEP_CS:-95} ))
RUN=$FT/run_$(date +%s)
echo "finetune from $INIT: $STEPS steps, at most $TT s (${#stat[@]} static + ${#dyn[@]} dynamic shards) t=$(el)"
nvidia-smi dmon -s mu -d 10 > $OUT/dmon.txt 2>&1 & DM=$!
timeout $TT $BIN train "${SH[@]}" --device cuda --frames 6 --iters 10 --batch 1 --crop 224x160 --seed ${SEED:-5} \
  --no-progress --variant full --init $INIT --steps $STEPS --checkpoint-every 40 --output $RUN \
  --loss-log $OUT/loss_ft.csv > $OUT/train_ft.log 2>&1
echo "train rc=$? t=$(el)"; tail -3 $OUT/train_ft.log; wc -l < $OUT/loss_ft.csv
$BIN export $RUN --variant full --out $OUT/ft.pt 2>&1 | tail -1 && cp $OUT/ft.pt $FT/last.pt
pack
V1="synth:scene=room,dynamic=0,frames=32,width=256,height=192,seed=950,mono=1"
V2="synth:scene=street,dynamic=3,frames=32,width=256,height=192,seed=951,mono=1"
H=("dyn_room=synth:scene=room,dynamic=2,frames=64,width=256,height=192,seed=901,mono=1"
   "dyn_street=synth:scene=street,dynamic=3,frames=64,width=256,height=192,seed=903,mono=1"
   "static_room=synth:scene=room,dynamic=0,frames=64,width=256,height=192,seed=904,mono=1"
   "static_street=synth:scene=street,dynamic=0,frames=64,width=256,height=192,seed=902,mono=1")
EL=$(( LIMIT - 12 - $(el) ))
ev() { timeout $EL $BIN eval "$2" --device cuda --quiet --output-format csv --no-baseline --weights $OUT/ft.pt \
  --filter-thresh $3 > $OUT/ev/$1_$3.csv 2> $OUT/ev/$1_$3.err; }
mkdir -p $OUT/ev
if [ -f $OUT/ft.pt ] && [ $EL -gt 20 ]; then
  for t in 0.15 0.3 0.6 1.2 2.4; do ev val_static_room "$V1" $t & ev val_dyn_street "$V2" $t & done
  for t in 0.3 0.6; do for h in "${H[@]}"; do ev "${h%%=*}" "${h#*=}" $t & done; done
  wait $(jobs -p | grep -v "^${BP:-x}$" | grep -v "^$DM$") 2>/dev/null
  echo "evals done t=$(el)"
  for f in $OUT/ev/*.csv; do echo "$(basename $f .csv): $(tail -n 1 $f | cut -d, -f1-12)"; done
fi
[ -n "${BP:-}" ] && wait $BP; echo "bench rc=$? t=$(el)"; tail -8 $OUT/bench_slam_2000_320.txt
kill $DM 2>/dev/null; pack; echo "done t=$(el)"
