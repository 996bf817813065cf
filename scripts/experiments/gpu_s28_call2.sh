#!/usr/bin/env bash
# Session 28 call 2 (issue 18), kept as it ran (from .gpu/s28/call2.sh): no build -- call 1's binary
# (.gpu/s28/gpubin_new.tgz, the gpubin_new.tgz that scripts/gpu_issue18_ab.sh writes) and session 26's (.gpu/s27/gpubin_s26.tgz).
#  - per-stage profiles (bench-slam --profile) of B3 (fp16 + volume) at 240x320 and B8 (fp16) at 240x808;
#  - 2,000 frames at 240x320 with B3 (peak memory);
#  - alternating old / new rows at both sizes; TUM with the old defaults, B3 and B3 with --frontend-iters 3,1 / 2,1.
# Usage (GPU machine, repo root; carry .gpu/s27 and .gpu/s28): scripts/experiments/gpu_s28_call2.sh OUT
set -uo pipefail
cd "$(dirname "$0")/../.."
O=$1; C=.gpu/s28; mkdir -p "$O/t" bo bn; t0=$(date +%s); stamp() { echo "[c2 +$(( $(date +%s) - t0 )) s] $*"; }
el() { echo $(( $(date +%s) - t0 )); }
LIMIT=${LIMIT:-540}; M=models/d3flow_h200_run16a.pt; B3="--net-dtype float16 --frontend-corr volume"; B8="--net-dtype float16"; H="--net-dtype float16"
tar xzf .gpu/s27/gpubin_s26.tgz -C bo; OLD=$PWD/bo/bin/d3flow; tar xzf $C/gpubin_new.tgz -C bn; NEW=$PWD/bn/bin/d3flow
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader); $(nproc) cpus; B3: $B3; B8: $B8"
wall() { python3 -c "print('%.1f' % ($(date +%s.%N) - $1))"; }
tum() { local n=$1 b=$2; shift 2; [ "$(el)" -lt "$LIMIT" ] || return 0; local s=$(date +%s.%N); timeout $((585 - $(el))) "$b" eval .gpu/s27/val/val_tum.h5 --device cuda --weights $M --preset tum --height 240 --width 320 --no-baseline --quiet --out "$O/t/tum_$n" "$@" > "$O/t/tum_$n.txt" 2>&1; stamp "TUM $n rc=$? wall $(wall $s) s ($*)"; tail -1 "$O/t/tum_$n.txt"; }
run() { local n=$1 b=$2 f=$3; shift 3; [ "$(el)" -lt "$LIMIT" ] || return 0; timeout $((585 - $(el))) "$b" bench-slam --device cuda --frames $f --keyframe-every 0 --max-keyframes 64 --weights $M "$@" > "$O/t/bench_$n.txt" 2>&1; stamp "bench $n rc=$? ($*)"; grep -E "^\| 240|rror" "$O/t/bench_$n.txt" | head -4; }
run 320_old1 $OLD 200 --sizes 240x320
run 320_prof_b3 $NEW 200 --sizes 240x320 $B3 --profile --profile-frames 200
run 320_h16 $NEW 200 --sizes 240x320 $H
run 808_old $OLD 200 --sizes 240x808
run 808_prof_b8 $NEW 200 --sizes 240x808 $B8 --profile --profile-frames 200
run 808_h16vol $NEW 200 --sizes 240x808 $H --frontend-corr volume
run 320_old2 $OLD 200 --sizes 240x320
run 320_b3 $NEW 200 --sizes 240x320 $B3
tum b3 $NEW $B3
tum old $OLD
run 320_2000_b3 $NEW 2000 --sizes 240x320 $B3 --samples 20
tum b3_it31 $NEW $B3 --frontend-iters 3,1
tum def $NEW
tum b3_it21 $NEW $B3 --frontend-iters 2,1
tar czf "$O/t.tgz" -C "$O" t && rm -rf "$O/t"; stamp done
