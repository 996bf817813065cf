#!/usr/bin/env bash
# Issue 18, staged after session 29 (CPU-written, not run yet): the GPU side by side of the two kernels written in
# session 29 without a GPU -- the parallel fused DBA step (`--dba-fused on`, core/ba/cuda/ba_fused_kernel.cu) and,
# where the build has it, the tiled on-the-fly correlation (`--alt-corr-kernel tiled`) -- against this tree's
# defaults and an older binary, in one call on one GPU.
#  MODE=ab (default, one call, build included):
#   - t=0: build d3flow + the CUDA tests in TESTS; meanwhile OLD, when given, runs TUM for its ATE;
#   - the CUDA twins (the parallel fused DBA, the tiled correlation, the shared graph-capture step of the encoder and
#     BA graph caches, the oracle SLAM);
#   - `d3flow bench-dba` (FastStep vs fused, per kernel) and `bench-net --slam-pass` at both sizes, also with
#     `--cudnn-benchmark on` (the update network at fixed shapes after cuDNN's autotuner);
#   - bench-slam 240x320 rows alternating OLD / defaults / --dba-fused on, a --profile row of --dba-fused on;
#     240x808: defaults / tiled / fused / both; TUM with the defaults and with --dba-fused on.
#  MODE=tests: only the core CUDA tests of the new code (the fused DBA, the correlation kernels, the update and BA
#   graphs), built alone: for a call with less device time than MODE=ab needs.
#  MODE=long (a second call on the warm machine, reusing build-gpu): 2,000 frames with the motion filter at both
#   sizes with the defaults and with FLAGS (e.g. FLAGS="--dba-fused on --alt-corr-kernel tiled"), TUM and KITTI ATE
#   with FLAGS.
# Usage (GPU machine, repo root): [MODE=ab|long] scripts/gpu_issue18_s30.sh OUT [OLD.tgz]
#   OLD.tgz: e.g. .gpu/s29/gpubin_s29.tgz (session 29's call-1 build, 304ed33: give OLDFLAGS="--encoder-graphs on"
#   to run it as the defaults run now).
# Env: VAL (folder with val_tum.h5 / val_kitti.h5, default .gpu/s27/val), WEIGHTS (models/d3flow_h200_run16a.pt),
#      END (seconds after the start by which every row ends, default 585), LIMIT (seconds after which no new row
#      starts, default END - 30), OLDFLAGS, FLAGS (MODE=long).
# SERVICE=1 (both modes; carry .deps/grpc.tar.xz and .deps/data/tum_fr1_rpy): MODE=ab builds the server too (the
#   gRPC pack, the server layer), and MODE=long ends with the service on that binary (scripts/gpu_service_run.sh
#   step 1, USE_BUILT: WatchJob's Progress.fps and /metrics d3flow_slam_fps against the in-process eval, issue 18
#   item 4) in the time its rows leave. Without it: a third call, STEPS=1 LIMIT=570 scripts/gpu_service_run.sh OUT
#   .deps/data/tum_fr1_rpy.
set -uo pipefail
cd "$(dirname "$0")/.."
O=${1:?usage: gpu_issue18_s30.sh OUT [OLD.tgz]}; OLDTGZ=${2:-}; VAL=${VAL:-.gpu/s27/val}; M=${WEIGHTS:-models/d3flow_h200_run16a.pt}
MODE=${MODE:-ab}; LIMIT=${LIMIT:-$(( ${END:-585} - 30 ))}; OLDFLAGS=${OLDFLAGS:-}; FLAGS=${FLAGS:-}; SERVICE=${SERVICE:-0}
mkdir -p "$O/t"; t0=$(date +%s); stamp() { echo "[s30 +$(( $(date +%s) - t0 )) s] $*"; }
el() { echo $(( $(date +%s) - t0 )); }
END=${END:-585}; left() { echo $(( END - $(el) )); }
wall() { python3 -c "print('%.1f' % ($(date +%s.%N) - $1))"; }
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm --format=csv,noheader); $(nproc) cpus; mode $MODE"
OLD=""; if [ -n "$OLDTGZ" ]; then mkdir -p bo && tar xzf "$OLDTGZ" -C bo && OLD=$PWD/bo/bin/d3flow; fi
NEW=$PWD/build-gpu/bin/d3flow
ev() {  # ev NAME BIN SEQ.h5 [flags]: one eval run, its table row
  local n=$1 b=$2 seq=$3; shift 3; [ "$(el)" -lt "$LIMIT" ] || return 0; local s=$(date +%s.%N) extra=()
  [[ "$seq" == *tum* ]] && extra=(--preset tum --height 240 --width 320)
  timeout "$(left)" "$b" eval "$seq" --device cuda --weights $M "${extra[@]}" --no-baseline --quiet --out "$O/t/ev_$n" "$@" \
    > "$O/t/ev_$n.txt" 2>&1; stamp "eval $n rc=$? wall $(wall $s) s ($*)"; grep -E "^\| (tum|kitti)" "$O/t/ev_$n.txt" | tail -1
}
bs() {  # bs NAME BIN FRAMES [flags]: one bench-slam row with the motion filter the weights record
  local n=$1 b=$2 f=$3; shift 3; [ "$(el)" -lt "$LIMIT" ] || return 0
  timeout "$(left)" "$b" bench-slam --device cuda --frames "$f" --keyframe-every 0 --max-keyframes 64 --weights $M "$@" \
    > "$O/t/bench_$n.txt" 2>&1; stamp "bench $n rc=$? ($*)"; grep -E "^\| 240|rror|graphs .* captured|corr .* dtype" "$O/t/bench_$n.txt" | head -7
}
if [ "$MODE" = tests ]; then
  # The core CUDA tests of the new GPU code alone (no d3flow binary, no evaluator tests): for a call with too little
  # device time left for the build of MODE=ab (~340 s) and its rows.
  D3FLOW_GRPC_PACK=/nonexistent \
  D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=dataloader;evaluator -DD3FLOW_CORE_PARTS=ops;net;ba;slam -DD3FLOW_BUILD_TESTS=ON" \
  D3FLOW_BUILD_ARGS="--target core_ba_dba_fused_cuda_test core_ops_correlation_cuda_test core_slam_update_graphs_cuda_test core_slam_ba_graphs_cuda_test" \
    timeout $(( END - 40 )) scripts/gpu_build.sh build-gpu > "$O/t/build.log" 2>&1 || { tail -30 "$O/t/build.log"; stamp "build rc=$?"; }
  stamp "built"
  (cd build-gpu && timeout $(left) ctest -R "core/(ba/dba_fused|ops/correlation|slam/update_graphs|slam/ba_graphs)_cuda" --output-on-failure \
    --timeout 120) > "$O/t/ctest.log" 2>&1
  stamp "cuda tests: $(grep -E "tests passed|tests failed" "$O/t/ctest.log")"
  grep -E "^\[ +(OK|FAILED|SKIPPED) +\]|Failure|Expected|Which is|actual|  [0-9]+/[0-9]+ Test" "$O/t/ctest.log" | head -60
  tar czf "$O/t.tgz" -C "$O" t && rm -rf "$O/t"; stamp done; exit 0
fi
if [ "$MODE" = long ]; then
  [ -x "$NEW" ] || { stamp "no $NEW: run MODE=ab first"; exit 1; }
  bs 320_2000_def $NEW 2000 --sizes 240x320
  bs 320_2000_flags $NEW 2000 --sizes 240x320 $FLAGS
  bs 808_2000_flags $NEW 2000 --sizes 240x808 $FLAGS
  ev tum_flags $NEW $VAL/val_tum.h5 $FLAGS
  ev kitti_flags $NEW $VAL/val_kitti.h5 $FLAGS
  ev kitti_def $NEW $VAL/val_kitti.h5
  if [ "$SERVICE" = 1 ] && "$NEW" serve --help > /dev/null 2>&1; then
    stamp "service (step 1, $(( 580 - $(el) )) s left)"
    USE_BUILT=1 BUILD_DIR=build-gpu STEPS=1 LIMIT=$(( 580 - $(el) )) WORK=/tmp/d3flow_service_s30 \
      scripts/gpu_service_run.sh "$O/svc" .deps/data/tum_fr1_rpy 2>&1 | tee "$O/t/service.txt" | grep -E "^(submit|progress|eval|service|d3flow_slam_fps|run:)|fps" | head -20
  fi
  tar czf "$O/t.tgz" -C "$O" t && rm -rf "$O/t"; stamp done; exit 0
fi
TESTS="core_ba_dba_fused_cuda_test evaluator_slam_dba_fused_cuda_test core_ops_correlation_cuda_test
  evaluator_slam_encoder_graphs_cuda_test core_slam_ba_graphs_cuda_test core_slam_update_graphs_cuda_test evaluator_slam_cuda_test
  evaluator_slam_graphs_cuda_test evaluator_slam_frontend_corr_cuda_test"; TESTS=$(echo $TESTS)
op=""; if [ -n "$OLD" ]; then ( ev old $OLD $VAL/val_tum.h5 $OLDFLAGS ) & op=$!; fi
PACK=/nonexistent; LAYERS="dataloader;evaluator"
[ "$SERVICE" = 1 ] && { PACK=.deps/grpc; LAYERS="dataloader;evaluator;server"; }
D3FLOW_GRPC_PACK=$PACK \
D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=$LAYERS -DD3FLOW_CORE_PARTS=ops;net;ba;slam -DD3FLOW_BUILD_TESTS=ON" \
D3FLOW_BUILD_ARGS="--target d3flow $TESTS" \
  nice -n 5 scripts/gpu_build.sh build-gpu > "$O/t/build.log" 2>&1 || { tail -40 "$O/t/build.log"; stamp "build failed"; }
stamp "built"
[ -x "$NEW" ] && (cd build-gpu && tar czf "$O/gpubin_new.tgz" bin/d3flow $(find . -name '*.so*' -not -path './_deps/*'))
[ -n "$op" ] && wait $op
[ -x "$NEW" ] || { tar czf "$O/t.tgz" -C "$O" t; exit 1; }
(cd build-gpu && timeout 200 ctest -R "dba_fused_cuda|correlation_cuda|encoder_graphs_cuda|ba_graphs_cuda|update_graphs_cuda|slam_graphs_cuda|frontend_corr_cuda|evaluator/slam_cuda" \
  --output-on-failure --timeout 150) > "$O/t/ctest.log" 2>&1
stamp "cuda tests: $(grep -E "tests passed|tests failed" "$O/t/ctest.log")"; grep -E "\*\*\*Failed|FAILED|Failure|Not Run|Timeout" "$O/t/ctest.log" | head -20
if "$NEW" bench-dba --help > /dev/null 2>&1; then
  timeout 40 "$NEW" bench-dba --device cuda > "$O/t/bench_dba.txt" 2>&1; stamp "bench-dba rc=$?"; grep -E "^\|" "$O/t/bench_dba.txt" | head -12
fi
TILED=""; "$NEW" bench-slam --help 2>&1 | grep -q -- "--alt-corr-kernel" && TILED="--alt-corr-kernel tiled"
stamp "tiled: '${TILED}'"
# The rows in the order of what they decide (the build takes ~340 s of the call): the defaults / the fused DBA / the
# update graphs at 240x320, the old binary, the tiled and hybrid correlation and the update graphs at 240x808, then
# the repeats, TUM, the per-kernel benches and the profile.
DBA="--dba-fused on"
bs 320_def1 $NEW 200 --sizes 240x320
bs 320_dba1 $NEW 200 --sizes 240x320 $DBA
UG="--cuda-graphs on"  # the update network's graphs with the edge-count buckets (net::UpdateGraphOptions::edge_bucket)
bs 320_ug1 $NEW 200 --sizes 240x320 $UG
[ -n "$OLD" ] && bs 320_old1 $OLD 200 --sizes 240x320 $OLDFLAGS
bs 808_def $NEW 200 --sizes 240x808
[ -n "$TILED" ] && bs 808_tiled $NEW 200 --sizes 240x808 $TILED
HYB=""; "$NEW" bench-slam --help 2>&1 | grep -q "hybrid" && HYB="--frontend-corr hybrid"
[ -n "$HYB" ] && bs 808_hybrid $NEW 200 --sizes 240x808 $HYB
bs 808_ug $NEW 200 --sizes 240x808 $UG
bs 320_def2 $NEW 200 --sizes 240x320
bs 320_dba2 $NEW 200 --sizes 240x320 $DBA
bs 320_ug2 $NEW 200 --sizes 240x320 $UG
# The buckets leave the update network at most 8 shapes per grid, so cuDNN's autotuner (process-wide) tunes each
# graph's shapes once, in its warm-up (the eager backend and filler still meet new shapes).
bs 320_ug_cudnn $NEW 200 --sizes 240x320 $UG --cudnn-benchmark on
[ -n "$OLD" ] && bs 320_old2 $OLD 200 --sizes 240x320 $OLDFLAGS
bs 808_dba $NEW 200 --sizes 240x808 $DBA
[ -n "$TILED" ] && bs 808_both $NEW 200 --sizes 240x808 $TILED $DBA
[ -n "$HYB" ] && bs 808_hybrid_tiled $NEW 200 --sizes 240x808 $HYB $TILED
ev tum_def $NEW $VAL/val_tum.h5
ev tum_dba $NEW $VAL/val_tum.h5 $DBA
ev tum_ug $NEW $VAL/val_tum.h5 $UG
for s in 240x320 240x808; do
  [ "$(el)" -lt "$LIMIT" ] || break
  timeout 40 "$NEW" bench-net --device cuda --slam-pass $s > "$O/t/net_$s.txt" 2>&1; stamp "bench-net --slam-pass $s rc=$?"
  grep -iE "corr|update pass" "$O/t/net_$s.txt" | head -8
done
for s in 240x320 240x808; do
  # cuDNN's autotuner at fixed shapes (the warm-ups tune): what bucketed edge counts could buy the update network.
  [ "$(el)" -lt "$LIMIT" ] || break
  timeout "$(left)" "$NEW" bench-net --device cuda --slam-pass $s --cudnn-benchmark on > "$O/t/net_${s}_cudnnbench.txt" 2>&1
  stamp "bench-net --slam-pass $s --cudnn-benchmark on rc=$?"; grep -iE "update pass|encoder" "$O/t/net_${s}_cudnnbench.txt" | head -6
done
bs 320_dba_prof $NEW 200 --sizes 240x320 $DBA --profile --profile-frames 200
[ "$(el)" -lt "$LIMIT" ] && timeout "$(left)" "$NEW" bench-dba --device cuda --frames 33 --fixed 1 --edges 120 > "$O/t/bench_dba_p32.txt" 2>&1 \
  && { stamp "bench-dba P=32"; grep -E "^\|" "$O/t/bench_dba_p32.txt" | head -6; }
tar czf "$O/t.tgz" -C "$O" t && rm -rf "$O/t"; stamp done
