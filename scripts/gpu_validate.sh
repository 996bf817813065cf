#!/usr/bin/env bash
# Side-by-side validation of several weights on one GPU (issue 16 items 4-5): every (weights, sequence, SLAM
# setting) is one `d3flow eval`, all run concurrently, and one table comes out (OUT/validate.csv + a text summary).
# Sequences: synthetic val 950/951 (32 frames, never trained on), the held-out set 901-904 (HELDOUT_FRAMES, 64),
# and the GT-carrying shards of VAL_DIR (TUM fr1_rpy at its shard size; KITTI excerpt mono and, when the shard is
# stereo, stereo). SLAM settings (SETTINGS, "name:flags;..."): default "rec:" (the weights' recorded settings: the
# bundled model and gpu_objectives.sh's exports record keyframe threshold 1.0 + motion damping 0.5 since session 20)
# and "droid:--keyframe-thresh 4.0 --motion-damping 0" (DROID's keyframe removal, no motion model).
# Usage (GPU machine, repo root): scripts/gpu_validate.sh OUT name=weights.pt [name=weights.pt ...]
# Env: BIN (build-gpu/bin/d3flow), VAL_DIR, FILTER (0.3; "" = the weights' own), SETTINGS, HELDOUT_FRAMES (64),
#      SMALL (120x160: TUM also at this HxW, the CPU demo's size; "" = not), VAL_TIMEOUT (240 s per eval),
#      SKIP_SYNTH (1 = only the VAL_DIR shards), DEVICE (cuda), JOBS (32 runs at once).
set -uo pipefail
cd "$(dirname "$0")/.."
O="${1:?output folder}"; shift; mkdir -p "$O/ev"
B=${BIN:-build-gpu/bin/d3flow}; DEV=${DEVICE:-cuda}; F=${HELDOUT_FRAMES:-64}; VT=${VAL_TIMEOUT:-240}
TH=(); [ -n "${FILTER-0.3}" ] && TH=(--filter-thresh "${FILTER-0.3}")
t0=$(date +%s)
SEQ=()
# The real sequences first: their 300-frame runs are the longest and must not queue behind the short ones.
for f in ${VAL_DIR:-}/*.h5; do
  [ -f "$f" ] || continue
  n=$(basename "$f" .h5)
  SEQ+=("${n}_mono|$f|--mode mono")
  if "$B" shard info "$f" 2>/dev/null | grep -qi "stereo"; then SEQ+=("${n}_stereo|$f|--mode stereo"); fi
  # TUM also at the CPU demo's working size (160x120), where run 12t lost to #9 on the CPU box.
  SM=${SMALL-120x160}
  case "$n" in *tum*) [ -n "$SM" ] && SEQ+=("${n}_mono${SM}|$f|--mode mono --height ${SM%x*} --width ${SM#*x}");; esac
done
if [ "${SKIP_SYNTH:-0}" != 1 ]; then
  SEQ+=("val950|synth:scene=room,dynamic=0,frames=32,width=256,height=192,seed=950,mono=1|"
        "val951|synth:scene=street,dynamic=3,frames=32,width=256,height=192,seed=951,mono=1|"
        "ho901|synth:scene=room,dynamic=2,frames=$F,width=256,height=192,seed=901,mono=1|"
        "ho902|synth:scene=street,dynamic=0,frames=$F,width=256,height=192,seed=902,mono=1|"
        "ho903|synth:scene=street,dynamic=3,frames=$F,width=256,height=192,seed=903,mono=1|"
        "ho904|synth:scene=room,dynamic=0,frames=$F,width=256,height=192,seed=904,mono=1|")
fi
IFS=';' read -ra SET <<< "${SETTINGS:-rec:;droid:--keyframe-thresh 4.0 --motion-damping 0}"
n=0
for sq in "${SEQ[@]}"; do
  IFS='|' read -r sn spec sflags <<< "$sq"
  for mw in "$@"; do
    m=${mw%%=*}; w=${mw#*=}
    for st in "${SET[@]}"; do
      sname=${st%%:*}; sargs=${st#*:}
      tag="${m}__${sn}__${sname}"
      while [ "$(jobs -rp | wc -l)" -ge "${JOBS:-32}" ]; do sleep 0.5; done
      ( timeout "$VT" "$B" eval "$spec" --weights "$w" --device "$DEV" "${TH[@]}" $sflags $sargs --quiet \
          --output-format csv --no-baseline --out "$O/ev/$tag" > "$O/ev/$tag.csv" 2> "$O/ev/$tag.err"
        echo "$tag rc=$? $(( $(date +%s) - t0 )) s" >> "$O/ev/rc.txt" ) &
      n=$((n + 1))
    done
  done
done
echo "gpu_validate: $n runs started ($# weights x ${#SEQ[@]} sequences x ${#SET[@]} settings)"
wait
{
  echo "weights,sequence,setting,$(head -n 1 "$(ls "$O"/ev/*.csv | head -1)" 2>/dev/null)"
  for f in "$O"/ev/*.csv; do
    t=$(basename "$f" .csv)
    row=$(tail -n 1 "$f" | grep -v '^sequence' || true)
    [ -n "$row" ] || row="(no result: $(tail -n 1 "$O/ev/$t.err" 2>/dev/null | cut -c1-120))"
    echo "${t//__/,},$row"
  done
} > "$O/validate.csv"
cp "$O/ev/rc.txt" "$O/rc.txt" 2>/dev/null
# The trajectories of the real sequences (small) travel back; the rest of ev/ does not.
mkdir -p "$O/traj"
for d in "$O"/ev/*/; do
  t=$(basename "$d"); [[ $t == *tum* || $t == *kitti* ]] || continue
  find "$d" -name 'traj_*.tum' | while read -r x; do cp "$x" "$O/traj/${t}_$(basename "$x")"; done
done
(cd "$O" && tar czf traj.tgz traj && rm -rf traj)
rm -rf "$O/ev"
echo "gpu_validate: done in $(( $(date +%s) - t0 )) s"
cut -d, -f1-3,9-14 "$O/validate.csv" | column -t -s, 2>/dev/null || cat "$O/validate.csv"
