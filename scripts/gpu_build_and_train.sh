#!/usr/bin/env bash
# One GPU call that needs no earlier binary (issue 16 item 4, a fresh machine with nothing from an earlier session):
# builds this tree's trainer + SLAM (`d3flow` only, no tests, no server: ~135 s on an H200 machine's 16 cores), packs
# it as OUT/gpubin.tgz (the next call's PREBUILT / BIN), then trains the VARIANTS side by side from INIT until the
# call's LIMIT (scripts/gpu_objectives.sh: float16 export with the recorded SLAM settings, optional clip probe).
# On a GPU below 120 GB only VARIANTS_SMALL trains (one 37-GB run).
# Usage (GPU machine, repo root): scripts/gpu_build_and_train.sh OUT INIT.pt SHARD[:weight] [SHARD[:weight] ...]
# Env: VARIANTS / VARIANTS_SMALL ("name:flags;..."), SEED (22), STEPS (150), LR (1e-4), LIMIT (545 s: the call's
#      budget; the training gets what the build leaves, less 75 s for export and packing), PROBES (as
#      gpu_objectives.sh; default none -- the held-out probe needs all four h90*.h5 shards, made on the CPU box).
# Back in OUT: gpubin.tgz, NAME16.pt, t.tgz (build log, training logs, loss curves).
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
O=${1:?output folder}; INIT=${2:?init weights}; shift 2
mkdir -p "$O/t"; t0=$(date +%s); stamp() { echo "[build_and_train +$(( $(date +%s) - t0 )) s] $*"; }
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader)"
D3FLOW_GRPC_PACK=/nonexistent \
D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=dataloader;evaluator;trainer -DD3FLOW_CORE_PARTS=ops;net;ba;slam;losses -DD3FLOW_BUILD_TESTS=OFF" \
D3FLOW_BUILD_ARGS="--target d3flow" scripts/gpu_build.sh build-gpu > "$O/t/build.log" 2>&1 \
  || { tail -40 "$O/t/build.log"; stamp "build failed"; exit 1; }
stamp "built"
(cd build-gpu && tar czf "$O/gpubin.tgz" bin/d3flow $(find . -name '*.so*' -not -path './_deps/*'))
B=$PWD/build-gpu/bin/d3flow
V=${VARIANTS:?VARIANTS}
mem=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
[ "${mem:-0}" -lt 120000 ] && { V=${VARIANTS_SMALL:-${V%%;*}}; stamp "small GPU: $V"; }
MAXS=$(( ${LIMIT:-545} - ($(date +%s) - t0) - 75 ))
stamp "training for at most $MAXS s: $V"
BIN=$B SEED=${SEED:-22} STEPS=${STEPS:-150} MAXS=$MAXS LR=${LR:-1e-4} PROBES="${PROBES:-}" VARIANTS="$V" \
  scripts/gpu_objectives.sh "$O/t" "$INIT" "$@" > "$O/t/objectives.log" 2>&1
stamp "done"; tail -n 30 "$O/t/objectives.log"
mv "$O"/t/*16.pt "$O"/ 2>/dev/null; ls -la "$O"
tar czf "$O/t.tgz" -C "$O" t && rm -rf "$O/t"
