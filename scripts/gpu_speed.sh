#!/usr/bin/env bash
# Issue 18 side by side in one GPU call: builds the SLAM (no trainer, no server) with the CUDA parity tests, runs
# them, then times the per-level correlation lookup (D3FLOW_FUSED_CORR=0, the old path) against the fused one
# (ops::AltCorrLevels, the default) on the same GPU, weights and frames:
#   1. `d3flow bench-slam --profile` at SIZES (the synthetic bench sequence, a kept keyframe forced every 8 frames:
#      the setting of the session-13 profile in docs/benchmarks.md), frames/s + the stage breakdown;
#   2. `d3flow eval` of the real TUM fr1_rpy shard at 240x320 with the weights' motion filter (preset tum): wall
#      time, frames/s and the ATE of both (a faster SLAM that is less accurate must say so).
# Usage (GPU machine, repo root): scripts/gpu_speed.sh OUT
# Env: BUILD_DIR (build-gpu), SKIP_BUILD (1: use BUILD_DIR as it is), WEIGHTS (models/d3flow_h200_run16a.pt),
#      SIZES (240x320,240x808), FRAMES (300), TUM (.gpu/val/val_tum.h5; "" = skip), VARIANTS
#      ("name:ENV=V:flags[:binary];...", each a full set of runs; default
#      "old:D3FLOW_FUSED_CORR=0:;fused::;fusedfb64::--filler-batch 64"; a fourth field runs another binary, e.g. an
#      earlier call's build), PROFILE ("all" or the variant names that get --profile; default all), BENCH_MODES
#      ("name:bench-slam flags;...", default "kf8:--keyframe-every 8"; the weights' recorded motion filter and
#      keyframe settings instead, the setting issue 18 item 2 asks for: "rec:--keyframe-every 0" -- since session 21
#      bench-slam applies them as eval does; before, "--filter-thresh 0.3" gave the filter and DROID's keyframes).
#      The network's precision (SlamOptions::amp, docs/model.md "Inference precision"): VARIANTS="fp32::;fp16::--amp
#      fp16;bf16::--amp bf16" (each variant's flags go to bench-slam and to the TUM eval; its ATE is in tum_<name>.txt).
set -uo pipefail
cd "$(dirname "$0")/.."
O=${1:?usage: gpu_speed.sh OUT}; mkdir -p "$O"
BD=${BUILD_DIR:-build-gpu}; B=$BD/bin/d3flow; WTS=${WEIGHTS:-models/d3flow_h200_run16a.pt}
SIZES=${SIZES:-240x320,240x808}; FR=${FRAMES:-300}; TUM=${TUM-.gpu/val/val_tum.h5}
t0=$(date +%s); stamp() { echo "[gpu_speed +$(( $(date +%s) - t0 )) s] $*"; }
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader)"
if [ "${SKIP_BUILD:-0}" != 1 ]; then
  D3FLOW_GRPC_PACK=/nonexistent \
  D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=dataloader;evaluator -DD3FLOW_CORE_PARTS=ops;net;ba;slam -DD3FLOW_BUILD_TESTS=ON ${D3FLOW_CMAKE_ARGS:-}" \
  D3FLOW_BUILD_ARGS="--target d3flow core_ops_correlation_cuda_test core_ops_correlation_test core_ba_dba_cuda_threads_test core_slam_profile_cuda_test evaluator_slam_amp_cuda_test" \
    scripts/gpu_build.sh "$BD" > "$O/build.log" 2>&1 || { tail -40 "$O/build.log"; stamp "build failed"; exit 1; }
  stamp "built"
fi
(cd "$BD" && ctest -R "core/ops/correlation|core/ba/dba_cuda_threads|core/slam/profile_cuda|evaluator/slam_amp_cuda" \
   --output-on-failure --timeout 300) \
  > "$O/ctest.log" 2>&1
stamp "tests: $(grep -E "tests passed|tests failed" "$O/ctest.log")"
grep -E "^ *[0-9]+/[0-9]+ Test" "$O/ctest.log"
IFS=';' read -ra VS <<< "${VARIANTS:-old:D3FLOW_FUSED_CORR=0:;fused::;fusedfb64::--filler-batch 64}"
IFS=';' read -ra MODES <<< "${BENCH_MODES:-kf8:--keyframe-every 8}"
for md in "${MODES[@]}"; do
  mn=${md%%:*}; mflags=${md#*:}
  for v in "${VS[@]}"; do
    IFS=':' read -r n env flags bin <<< "$v"
    PF=(); [[ "${PROFILE:-all}" == all || " ${PROFILE:-} " == *" $n "* ]] && PF=(--profile --profile-frames "$FR")
    # shellcheck disable=SC2086
    env $env "${bin:-$B}" bench-slam --device cuda --sizes "$SIZES" --frames "$FR" "${PF[@]}" \
      $mflags --max-keyframes 64 --weights "$WTS" $flags > "$O/bench_${mn}_$n.txt" 2>&1
    stamp "bench-slam $mn $n ($env $flags) rc=$?"
    grep -E "^\||^profile" "$O/bench_${mn}_$n.txt" | head -60
  done
done
if [ -n "$TUM" ] && [ -f "$TUM" ]; then
  for v in "${VS[@]}"; do
    IFS=':' read -r n env flags bin <<< "$v"
    s=$(date +%s.%N)
    # shellcheck disable=SC2086
    env $env "${bin:-$B}" eval "$TUM" --device cuda --weights "$WTS" --preset tum --height 240 --width 320 $flags \
      --no-baseline --quiet --out "$O/tum_$n" > "$O/tum_$n.txt" 2>&1
    rc=$?; e=$(python3 -c "print('%.2f' % ($(date +%s.%N) - $s))")
    stamp "TUM eval $n ($env $flags) rc=$rc wall $e s"; tail -4 "$O/tum_$n.txt"
  done
fi
stamp "done"
