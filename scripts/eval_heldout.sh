#!/usr/bin/env bash
# Held-out synthetic evaluation of trained weights (docs/benchmarks.md): four sequences the training shards never
# saw (seeds 901-904, rooms and streets, with and without moving objects, 64 frames at 256x192, mono), one
# `d3flow eval` per (weights, sequence), run in parallel, tables concatenated into OUT_DIR/heldout.csv.
# Usage: scripts/eval_heldout.sh DEVICE OUT_DIR name=weights.pt [name=weights.pt ...]
#   name=random: the network with random weights; name=baseline: only the ORB-VO baseline (OpenCV builds);
#   name=oracle: ground-truth correspondences and masks instead of the network (an upper bound, not a result)
# Env: BIN (default build/bin/d3flow, or build-gpu/bin/d3flow when it exists), FRAMES (64), JOBS (parallel runs),
#      BASELINE=1 to also print the ORB-VO baseline rows (OpenCV builds only), EVAL_ARGS (more `d3flow eval` flags
#      for every run, e.g. "--filter-thresh 0.3").
set -uo pipefail
cd "$(dirname "$0")/.."
DEV="${1:?device}"; OUTD="${2:?output folder}"; shift 2
BIN="${BIN:-$( [ -x build-gpu/bin/d3flow ] && echo build-gpu/bin/d3flow || echo build/bin/d3flow )}"
F="${FRAMES:-64}"
mkdir -p "$OUTD"
SEQS=("dyn_room=synth:scene=room,dynamic=2,frames=$F,width=256,height=192,seed=901,mono=1"
      "dyn_street=synth:scene=street,dynamic=3,frames=$F,width=256,height=192,seed=903,mono=1"
      "static_room=synth:scene=room,dynamic=0,frames=$F,width=256,height=192,seed=904,mono=1"
      "static_street=synth:scene=street,dynamic=0,frames=$F,width=256,height=192,seed=902,mono=1")
JOBS="${JOBS:-4}"
run_one() {  # model weights seqname spec
  local m=$1 w=$2 s=$3 spec=$4 extra=(--no-baseline)
  [ "${BASELINE:-0}" = 1 ] && extra=()
  extra+=(${EVAL_ARGS:-})
  if [ "$w" = baseline ]; then extra=(--baseline-only); elif [ "$w" = oracle ]; then extra+=(--oracle); elif [ "$w" != none ]; then extra+=(--weights "$w"); fi
  "$BIN" eval "$spec" --device "$DEV" --quiet --output-format csv "${extra[@]}" --out "$OUTD/${m}_$s" \
    > "$OUTD/${m}_$s.csv" 2> "$OUTD/${m}_$s.err"
  echo "$m $s rc=$?"
}
n=0
for mw in "$@"; do
  m=${mw%%=*}; w=${mw#*=}; [ "$w" = random ] && w=none
  for sq in "${SEQS[@]}"; do
    run_one "$m" "$w" "${sq%%=*}" "${sq#*=}" &
    n=$((n + 1)); [ $((n % JOBS)) = 0 ] && wait
  done
done
wait
{ echo "model,seqname,sequence,method,mode,align,frames,keyframes,ate_rmse,ate_pct_path,rpe_trans,rpe_rot_deg,fps,peak_mem_mb,note"
  for f in "$OUTD"/*_*.csv; do
    b=$(basename "$f" .csv); [ "$b" = heldout ] && continue
    m=${b%%_*}; s=${b#*_}
    tail -n +2 "$f" | sed "s/^/$m,$s,/"
  done; } > "$OUTD/heldout.csv"
(column -s, -t 2>/dev/null || cat) < "$OUTD/heldout.csv" | cut -c1-200
