#!/usr/bin/env bash
# One GPU call with a PREBUILT binary (e.g. scripts/gpu_build_and_train.sh's gpubin.tgz): validates the given weights
# side by side under their recorded SLAM settings (scripts/gpu_validate.sh: held-out 901-904, val 950/951, the VAL_DIR
# shards -- TUM fr1_rpy at two sizes, the KITTI excerpt mono and stereo), then the issue-18 rows with the bundled
# weights under their recorded settings, each run alone on the GPU: `bench-slam` at 240x808, whole and with
# `--edge-chunk 8`, and the per-stage profile at 240x320 (skipped when the call runs out of time).
# Usage (GPU machine, repo root): scripts/gpu_validate_and_bench.sh OUT name=weights.pt [name=weights.pt ...]
# Env: PREBUILT (gpubin .tgz), VAL_DIR, VT (270 s per eval), FRAMES (200, bench-slam), WEIGHTS (the bench's;
#      models/d3flow_h200_run16a.pt).
# Back in OUT: validate.csv, r.tgz (validation log and trajectories, bench-slam outputs).
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
O=${1:?output folder}; shift; mkdir -p "$O/r" bb; t0=$(date +%s); stamp() { echo "[validate_and_bench +$(( $(date +%s) - t0 )) s] $*"; }
tar xzf "${PREBUILT:?PREBUILT: the gpubin .tgz of an earlier call}" -C bb; B=$PWD/bb/bin/d3flow
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader); $($B --version | head -1)"
mem=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1); J=30; [ "${mem:-0}" -lt 120000 ] && J=20
BIN=$B VAL_DIR=${VAL_DIR:?VAL_DIR} JOBS=$J VAL_TIMEOUT=${VT:-270} SETTINGS="rec:" scripts/gpu_validate.sh "$O/r/vn" "$@" \
  > "$O/r/vn.log" 2>&1
stamp "validated $*"; tail -n 40 "$O/r/vn.log"
cp "$O/r/vn/validate.csv" "$O/validate.csv" 2>/dev/null
run() {
  local n=$1; shift
  "$B" bench-slam --device cuda --frames "${FRAMES:-200}" --keyframe-every 0 --max-keyframes 64 \
    --weights "${WEIGHTS:-models/d3flow_h200_run16a.pt}" "$@" > "$O/r/bench_$n.txt" 2>&1
  stamp "bench $n rc=$? ($*)"; grep -E "^\||^profile|^ " "$O/r/bench_$n.txt" | head -45
}
[ $(( $(date +%s) - t0 )) -lt 400 ] && run whole808 --sizes 240x808
[ $(( $(date +%s) - t0 )) -lt 460 ] && run chunk8_808 --sizes 240x808 --edge-chunk 8
[ $(( $(date +%s) - t0 )) -lt 500 ] && run prof320 --sizes 240x320 --profile --profile-frames "${FRAMES:-200}"
stamp done
tar czf "$O/r.tgz" -C "$O" r && rm -rf "$O/r"
