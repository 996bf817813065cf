#!/usr/bin/env bash
# Issue 18, staged after session 28: the GPU side by side of the opt-in levers written in session 28 without a GPU
# (--encoder-graphs on: CUDA graphs of the per-frame encoders and the motion filter; --dba-fused on: the fused no-grad
# DBA step, where this build has it) against this tree's defaults (float16 network on CUDA, stored frontend volumes at
# 240x320) and an older binary, in one call on one GPU:
#  - t=0: build this tree (d3flow + the CUDA tests named in TESTS); meanwhile OLD, when given, runs TUM for its ATE;
#  - the cuda twins of the levers and of the defaults, the oracle SLAM on CUDA;
#  - bench-slam 240x320 rows alternating OLD (with OLDFLAGS) / the defaults / each lever / all levers, with a
#    --profile row of all levers; 240x808 defaults and all levers; TUM with the defaults and all levers.
# Usage (GPU machine, repo root): scripts/gpu_issue18_next.sh OUT [OLD.tgz]
#   OLD.tgz: an earlier call's gpubin tarball, e.g. .gpu/s28/gpubin_new.tgz (session 28's build, before the auto
#   defaults: give OLDFLAGS="--net-dtype float16 --frontend-corr volume" to run it as the defaults run now).
# Env: VAL (folder with val_tum.h5 / val_kitti.h5, default .gpu/val), WEIGHTS (models/d3flow_h200_run16a.pt),
#      LIMIT (seconds after which no new row starts, default 520), OLDFLAGS (extra flags of the OLD rows).
set -uo pipefail
cd "$(dirname "$0")/.."
O=${1:?usage: gpu_issue18_next.sh OUT [OLD.tgz]}; OLDTGZ=${2:-}; VAL=${VAL:-.gpu/val}; M=${WEIGHTS:-models/d3flow_h200_run16a.pt}
LIMIT=${LIMIT:-520}; OLDFLAGS=${OLDFLAGS:-}; mkdir -p "$O/t"; t0=$(date +%s); stamp() { echo "[n18 +$(( $(date +%s) - t0 )) s] $*"; }
el() { echo $(( $(date +%s) - t0 )); }
OLD=""; if [ -n "$OLDTGZ" ]; then mkdir -p bo && tar xzf "$OLDTGZ" -C bo && OLD=$PWD/bo/bin/d3flow; fi
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader); $(nproc) cpus; old: ${OLD:-none} $OLDFLAGS"
wall() { python3 -c "print('%.1f' % ($(date +%s.%N) - $1))"; }
left() { echo $(( 585 - $(el) )); }
tum() { local n=$1 b=$2; shift 2; [ "$(el)" -lt "$LIMIT" ] || return 0; local s=$(date +%s.%N); timeout "$(left)" "$b" eval $VAL/val_tum.h5 --device cuda --weights $M --preset tum --height 240 --width 320 --no-baseline --quiet --out "$O/t/tum_$n" "$@" > "$O/t/tum_$n.txt" 2>&1; stamp "TUM $n rc=$? wall $(wall $s) s ($*)"; tail -1 "$O/t/tum_$n.txt"; }
# The cuda twins of the session-28 levers and defaults, and the oracle SLAM end to end on CUDA (a full test build
# takes too long for one call).
TESTS="core_ba_dba_fused_cuda_test evaluator_slam_dba_fused_cuda_test evaluator_slam_encoder_graphs_cuda_test
  evaluator_slam_net_dtype_cuda_test evaluator_slam_frontend_corr_cuda_test evaluator_slam_cuda_test"; TESTS=$(echo $TESTS)
op=""; if [ -n "$OLD" ]; then ( tum old $OLD $OLDFLAGS ) & op=$!; fi
D3FLOW_GRPC_PACK=/nonexistent \
D3FLOW_CMAKE_ARGS="-DD3FLOW_LAYERS=dataloader;evaluator -DD3FLOW_CORE_PARTS=ops;net;ba;slam -DD3FLOW_BUILD_TESTS=ON" \
D3FLOW_BUILD_ARGS="--target d3flow $TESTS" \
  nice -n 5 scripts/gpu_build.sh build-gpu > "$O/t/build.log" 2>&1 || { tail -40 "$O/t/build.log"; stamp "build failed"; }
stamp "built"; NEW=$PWD/build-gpu/bin/d3flow
[ -x "$NEW" ] && (cd build-gpu && tar czf "$O/gpubin_new.tgz" bin/d3flow $(find . -name '*.so*' -not -path './_deps/*'))
[ -n "$op" ] && wait $op
[ -x "$NEW" ] || { tar czf "$O/t.tgz" -C "$O" t; exit 1; }
(cd build-gpu && timeout 200 ctest -R "dba_fused_cuda|slam_dba_fused_cuda|encoder_graphs_cuda|net_dtype_cuda|frontend_corr_cuda|evaluator/slam_cuda" --output-on-failure --timeout 120) > "$O/t/ctest.log" 2>&1
stamp "cuda tests: $(grep -E "tests passed|tests failed" "$O/t/ctest.log")"; grep -E "\*\*\*Failed|FAILED|Failure|Not Run|Timeout" "$O/t/ctest.log" | head -20
HELP=$("$NEW" bench-slam --help 2>&1)
ENC=""; echo "$HELP" | grep -q -- "--encoder-graphs" && ENC="--encoder-graphs on"
DBA=""; echo "$HELP" | grep -q -- "--dba-fused" && DBA="--dba-fused on"
ALL="$ENC $DBA"; stamp "levers: enc='$ENC' dba='$DBA'"
run() { local n=$1 b=$2; shift 2; [ "$(el)" -lt "$LIMIT" ] || return 0; timeout "$(left)" "$b" bench-slam --device cuda --frames 200 --keyframe-every 0 --max-keyframes 64 --weights $M "$@" > "$O/t/bench_$n.txt" 2>&1; stamp "bench $n rc=$? ($*)"; grep -E "^\| 240|rror|graphs .* captured" "$O/t/bench_$n.txt" | head -6; }
[ -n "$OLD" ] && run 320_old1 $OLD --sizes 240x320 $OLDFLAGS
run 320_def1 $NEW --sizes 240x320
[ -n "$ENC" ] && run 320_enc $NEW --sizes 240x320 $ENC
[ -n "$DBA" ] && run 320_dba $NEW --sizes 240x320 $DBA
run 320_all_prof $NEW --sizes 240x320 $ALL --profile --profile-frames 200
[ -n "$OLD" ] && run 320_old2 $OLD --sizes 240x320 $OLDFLAGS
run 320_def2 $NEW --sizes 240x320
run 320_all2 $NEW --sizes 240x320 $ALL
run 808_def $NEW --sizes 240x808
run 808_all $NEW --sizes 240x808 $ALL
tum def $NEW
tum all $NEW $ALL
tum all_b $NEW $ALL
tum def_b $NEW
tar czf "$O/t.tgz" -C "$O" t && rm -rf "$O/t"; stamp done
