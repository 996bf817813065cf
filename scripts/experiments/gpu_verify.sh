#!/usr/bin/env bash
# GPU verification in one budget-guarded call: build, the cuda tests of the DBA kernel and NCCL/AMP, bench-ba,
# bench-slam (240x320 x 2000 frames with 64 keyframe slots: fps, peak memory, memory while evicting; then 240x808) and
# the training step time with --amp off vs bf16. Logs in OUT/call2_logs.tgz.
# Usage (GPU machine, repo root; .deps/ as in scripts/gpu_build.sh): LIMIT=seconds scripts/experiments/gpu_verify.sh OUT
# Env: SHARD_DIR (default .train_data/gpu_shards: static_room_b.h5, dyn_room_b.h5 from models/README.md).
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT=$1; W=/tmp/w2; mkdir -p $W
LIMIT=${LIMIT:-430}
T0=$(date +%s); el() { echo $(( $(date +%s) - T0 )); }
left() { echo $(( LIMIT - $(el) )); }
pack() { tar czf $OUT/call2_logs.tgz -C /tmp $(cd /tmp && ls w2/*.txt w2/*.log w2/*.csv 2>/dev/null | sort -u) 2>/dev/null; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
TORCH_PREFIX=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
cmake -S . -B build-gpu -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$TORCH_PREFIX" -DD3FLOW_WITH_OPENCV=OFF \
  -DD3FLOW_WITH_GRPC=OFF -DCMAKE_CUDA_ARCHITECTURES=90 -DD3FLOW_GTEST_SOURCE="$PWD/.deps/googletest" \
  "-DD3FLOW_LAYERS=dataloader;evaluator;trainer" "-DD3FLOW_CORE_PARTS=ops;net;ba;losses;slam" > $W/cmake.log 2>&1 || tail -30 $W/cmake.log
cmake --build build-gpu -j16 --target d3flow core_ba_dba_cuda_test trainer_nccl_test -- -k > $W/build.log 2>&1
echo "build rc=$? t=$(el)"; grep -E "error" $W/build.log | head -30
CT=$(( $(left) - 70 )); [ $CT -gt 120 ] && CT=120; [ $CT -lt 40 ] && CT=40
(cd build-gpu && timeout $CT ctest -R "core/ba/dba_cuda|trainer/nccl|trainer/amp_cuda" --timeout 120 --output-on-failure > $W/ctest.log 2>&1); echo "ctest rc=$? t=$(el)"
grep -E "Test +#|tests passed|FAILED|Failure|Expected|Which is|error|\[ +OK|SKIP" $W/ctest.log | head -40
pack
timeout 20 build-gpu/bin/d3flow bench-ba --device cuda --repeats 5 > $W/bench_ba.txt 2>&1; tail -14 $W/bench_ba.txt; echo "t=$(el)"
pack
# 2000 frames, a kept keyframe every 8 for 64 slots (eviction runs); a stderr line per 100 frames shows memory
# even when the time limit cuts the run short.
L=$(( $(left) - 25 )); [ $L -gt 250 ] && L=250
[ $L -gt 15 ] && timeout $L build-gpu/bin/d3flow bench-slam --device cuda --sizes 240x320 --frames 2000 --max-keyframes 64 \
  --keyframe-every 8 --samples 20 > $W/bench_slam_320.txt 2>&1
tail -12 $W/bench_slam_320.txt; echo "t=$(el)"; pack
L=$(( $(left) - 3 )); [ $L -gt 50 ] && L=50
[ $L -gt 12 ] && timeout $L build-gpu/bin/d3flow bench-slam --device cuda --sizes 240x808 --frames $(( L * 3 )) --max-keyframes 128 > $W/bench_slam_808.txt 2>&1
tail -8 $W/bench_slam_808.txt; echo "t=$(el)"; pack
S=${SHARD_DIR:-.train_data/gpu_shards}
for amp in off bf16; do
  [ $(left) -lt 45 ] && { echo "skip train amp $amp (time)"; continue; }
  timeout 40 build-gpu/bin/d3flow train --shard $S/static_room_b.h5:1 --shard $S/dyn_room_b.h5:1 --device cuda \
    --frames 6 --iters 10 --batch 1 --crop 224x160 --seed 1 --no-progress --amp $amp --steps 1000 --stop-after 30 \
    --output $W/t_$amp --loss-log $W/t_$amp.csv > $W/t_$amp.log 2>&1 &
  P=$!; t5=""; t25=""; while kill -0 $P 2>/dev/null; do n=$(wc -l < $W/t_$amp.csv 2>/dev/null || echo 0)
    [ -z "$t5" ] && [ "$n" -ge 5 ] && t5=$(date +%s.%N); [ "$n" -ge 25 ] && { t25=$(date +%s.%N); break; }; sleep 0.1; done
  kill $P 2>/dev/null; wait $P 2>/dev/null
  [ -n "$t25" ] && echo "amp $amp: $(python3 -c "print('%.3f s/step (steps 5-25)' % (($t25 - $t5)/20))")"
  grep -E "peak|amp" $W/t_$amp.log | tail -2
done
echo "done t=$(el)"; pack
