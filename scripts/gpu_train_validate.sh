#!/usr/bin/env bash
# One GPU call of cumulative training (issue 16 item 4) that also yields a current binary: the training variants run
# side by side on the GPU with a PREBUILT binary of an earlier call (scripts/gpu_objectives.sh: exported float16,
# clip probe), while this tree's SLAM binary builds (niced) on the CPUs; the new binary then validates the bundled
# weights and the new ones side by side (scripts/gpu_validate.sh: val 950/951, held-out 901-904, the VAL_DIR shards
# -- TUM fr1_rpy and the KITTI excerpt mono/stereo). If the build is not ready by BUILD_DEADLINE the old binary
# validates and shards it cannot read are skipped (the session-13 binary does not read float16 ground truth).
# Usage (GPU machine, repo root): scripts/gpu_train_validate.sh OUT INIT.pt SHARD [SHARD ...]
# Env: PREBUILT (gpubin .tgz with bin/d3flow and its libraries), VARIANTS, STEPS, MAXS, SEED, PROBES (as
#      gpu_objectives.sh), VAL_DIR, OLD ("name=weights ..." validated beside the new ones; default bundled=INIT),
#      BUILD_DEADLINE (380 s after the start), CALL_LIMIT (570 s: the validation's per-eval timeout is cut to fit),
#      VARIANTS_BIG / STEPS_BIG (used instead on a GPU of >= 120 GB, e.g. three runs side by side on an H200).
# Back in OUT: res.tgz (logs, loss curves, probe and validation tables, trajectories), the new weights
# (NAME16.pt), gpubin_new.tgz (the new binary: bin/d3flow and its libraries, RUNPATH relative) and, unless
# TRAINER_BUILD=0, gpubin_train.tgz (the same tree with the trainer layer, built while validation runs: the next
# call's PREBUILT).
set -uo pipefail
cd "$(dirname "$0")/.."
O=${1:?output folder}; INIT=${2:?init weights}; shift 2
mkdir -p "$O/r" build-old; t0=$(date +%s); stamp() { echo "[train_validate +$(( $(date +%s) - t0 )) s] $*"; }
tar xzf "${PREBUILT:?PREBUILT: the gpubin .tgz of an earlier call}" -C build-old
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader)"
# A GPU of >= 120 GB (H200) holds three 36-GB runs: VARIANTS_BIG / STEPS_BIG replace VARIANTS / STEPS there.
mem=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
if [ -n "${VARIANTS_BIG:-}" ] && [ "${mem:-0}" -ge 120000 ]; then
  export VARIANTS=$VARIANTS_BIG STEPS=${STEPS_BIG:-${STEPS:-160}}; stamp "big GPU: VARIANTS=$VARIANTS STEPS=$STEPS"
fi
( D3FLOW_GRPC_PACK=/nonexistent \
  D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=dataloader;evaluator -DD3FLOW_CORE_PARTS=ops;net;ba;slam -DD3FLOW_BUILD_TESTS=OFF" \
  D3FLOW_BUILD_ARGS="--target d3flow" nice -n 15 scripts/gpu_build.sh build-gpu > "$O/r/build.log" 2>&1
  echo $? > "$O/r/build.rc"; ) &
BIN=build-old/bin/d3flow scripts/gpu_objectives.sh "$O/r" "$INIT" "$@" 2>&1 | tee "$O/r/objectives.log"
stamp "trained"
while [ ! -f "$O/r/build.rc" ] && [ $(( $(date +%s) - t0 )) -lt "${BUILD_DEADLINE:-380}" ]; do sleep 2; done
VB=build-gpu/bin/d3flow; VD=${VAL_DIR:-.gpu/val}
if [ "$(cat "$O/r/build.rc" 2>/dev/null)" = 0 ]; then
  stamp "new binary built"
  (cd build-gpu && tar czf "$O/gpubin_new.tgz" bin/d3flow $(find . -name '*.so*' -not -path './_deps/*'))
  mkdir -p build-val && tar xzf "$O/gpubin_new.tgz" -C build-val && VB=build-val/bin/d3flow
  if [ "${TRAINER_BUILD:-1}" != 0 ]; then
    # The same tree with the trainer layer, incrementally in the same folder, while the copy above validates:
    # the next call's PREBUILT (trainer flags of this tree). Waited for until CALL_LIMIT at the end.
    ( D3FLOW_GRPC_PACK=/nonexistent \
      D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=dataloader;evaluator;trainer -DD3FLOW_CORE_PARTS=ops;net;ba;slam;losses -DD3FLOW_BUILD_TESTS=OFF" \
      D3FLOW_BUILD_ARGS="--target d3flow" nice -n 15 scripts/gpu_build.sh build-gpu > "$O/r/build_trainer.log" 2>&1
      rc=$?; [ $rc = 0 ] && (cd build-gpu && tar czf "$O/gpubin_train.tgz" bin/d3flow \
        $(find . -name '*.so*' -not -path './_deps/*'))
      echo $rc > "$O/r/build_trainer.rc"; ) &
  fi
else
  stamp "no new binary ($(cat "$O/r/build.rc" 2>/dev/null || echo 'not ready')): the old one validates, without float16-GT shards"
  tail -5 "$O/r/build.log"; VB=build-old/bin/d3flow
  mkdir -p /tmp/valold; for f in "$VD"/*.h5; do "$VB" shard info "$f" > /dev/null 2>&1 && ln -sf "$PWD/$f" /tmp/valold/; done
  VD=/tmp/valold
fi
W=(${OLD:-bundled=$INIT})
for f in "$O"/r/*16.pt; do [ -f "$f" ] || continue; n=$(basename "$f" 16.pt); mv "$f" "$O/${n}16.pt"; W+=("$n=$O/${n}16.pt"); done
left=$(( ${CALL_LIMIT:-570} - ($(date +%s) - t0) - 15 )); [ "$left" -gt 240 ] && left=240
stamp "validation of ${W[*]} (per-eval timeout $left s)"
BIN=$VB VAL_DIR=$VD SETTINGS="${SETTINGS:-rec:}" VAL_TIMEOUT=$left scripts/gpu_validate.sh "$O/r/val" "${W[@]}" \
  2>&1 | tee "$O/r/validate.log"
if [ -f "$O/r/build_trainer.log" ]; then
  while [ ! -f "$O/r/build_trainer.rc" ] && [ $(( $(date +%s) - t0 )) -lt $(( ${CALL_LIMIT:-570} - 10 )) ]; do sleep 2; done
  stamp "trainer build: rc $(cat "$O/r/build_trainer.rc" 2>/dev/null || echo 'not ready')"; tail -3 "$O/r/build_trainer.log"
fi
stamp "done"
(cd "$O" && tar czf res.tgz r && rm -rf r)
