#!/usr/bin/env bash
# Issue 18 item 2 with the bundled defaults: `d3flow eval` runs one at a time (alone on the GPU), so the frames/s
# of each is the SLAM's own -- the weights' recorded motion filter and keyframe settings ("rec:"), not forced
# keyframes -- against other settings (e.g. DROID's keyframe removal) on the same GPU, weights and frames, each with
# its ATE (a faster SLAM that is less accurate must say so). No build: BIN may be an earlier call's binary.
# Usage (GPU machine, repo root): scripts/gpu_speed_real.sh OUT "name|spec|flags" ["name|spec|flags" ...]
#   e.g. "tum320|.gpu/val/val_tum.h5|--height 240 --width 320"
#        "syn808|synth:scene=street,dynamic=2,frames=200,width=808,height=240,seed=990,mono=1|"
# Env: BIN (build-gpu/bin/d3flow), WEIGHTS (models/d3flow_h200_run16a.pt), SETTINGS ("name:flags;...", default
#      "rec:;droid:--keyframe-thresh 4.0 --motion-damping 0"), TIMEOUT (per run, 200 s).
# Out: OUT/speed_real.csv (sequence, setting, wall_s, the eval's CSV row: frames, keyframes, ATE, fps, peak MB).
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
O=${1:?usage: gpu_speed_real.sh OUT "name|spec|flags" ...}; shift; mkdir -p "$O"
B=${BIN:-build-gpu/bin/d3flow}; W=${WEIGHTS:-models/d3flow_h200_run16a.pt}
IFS=';' read -ra SET <<< "${SETTINGS:-rec:;droid:--keyframe-thresh 4.0 --motion-damping 0}"
t0=$(date +%s); hdr=""
for sq in "$@"; do
  IFS='|' read -r sn spec sflags <<< "$sq"
  for st in "${SET[@]}"; do
    stn=${st%%:*}; sargs=${st#*:}; tag="${sn}__${stn}"
    s=$(date +%s.%N)
    # shellcheck disable=SC2086
    timeout "${TIMEOUT:-200}" "$B" eval "$spec" --weights "$W" --device "${DEVICE:-cuda}" --mode mono $sflags $sargs \
      --quiet --output-format csv --no-baseline --out "$O/$tag" > "$O/$tag.csv" 2> "$O/$tag.err"
    rc=$?; e=$(awk -v a="$s" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }')
    [ -n "$hdr" ] || { hdr=$(head -n 1 "$O/$tag.csv"); [ -n "$hdr" ] && echo "sequence,setting,rc,wall_s,$hdr" > "$O/speed_real.csv"; }
    row=$(sed -n 2p "$O/$tag.csv"); echo "$sn,$stn,$rc,$e,$row" >> "$O/speed_real.csv"
    echo "[gpu_speed_real +$(( $(date +%s) - t0 )) s] $tag rc=$rc wall $e s: $row"
    [ "$rc" = 0 ] || tail -3 "$O/$tag.err"
  done
done
