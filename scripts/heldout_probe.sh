#!/usr/bin/env bash
# Held-out learning measurement (docs/training.md §11): for each given weights, the static-flow EPE, the pose error of
# the clip's DBA output and the dynamic-mask IoU against ground truth on one 6-frame clip of each of the four
# held-out synthetic sequences (seeds 901-904: room with 2 movers, static street, street with 3 movers, static
# room; never in a training shard), measured before any optimiser step (`d3flow overfit --init W --steps 1`, row
# "first"). Ground truth is read by the measurement only. Cheap on the CPU (~8 s per weights and clip at 128x96).
# Usage: scripts/heldout_probe.sh DEVICE OUT_DIR name=weights.pt [name=weights.pt ...]   (name=random: no --init)
# Env: BIN, SIZE (128x96), FRAMES (6), ITERS (4), THREADS (1), PROBE_SET (heldout | driving: three fast forward drives,
#      seeds 990-992 of `synth --preset driving`, for the flow magnitude at KITTI-like motion), EXTRA (more `d3flow overfit` flags, e.g. "--init-translation
#      identity --ba-fixed-frames 1": the clip starts as the SLAM starts, from zero motion)
set -euo pipefail
cd "$(dirname "$0")/.."
DEV="${1:?device}"; OUTD="${2:?output folder}"; shift 2
BIN="${BIN:-$( [ -x build-gpu/bin/d3flow ] && echo build-gpu/bin/d3flow || echo build/bin/d3flow )}"
SIZE="${SIZE:-128x96}"
mkdir -p "$OUTD"
PROBE_SET="${PROBE_SET:-heldout}"
if [ "$PROBE_SET" = driving ]; then
  # Fast forward driving (`synth --preset driving`, 0.35-1.5 m per frame; seeds never in a training shard): the
  # flow magnitude the network reaches on KITTI-like motion.
  SPECS=("990 driving -" "991 driving -" "992 driving -"); SEEDS="990 991 992"
else
  SPECS=("901 room 2" "902 street 0" "903 street 3" "904 room 0"); SEEDS="901 902 903 904"
fi
for spec in "${SPECS[@]}"; do
  read -r seed scene movers <<< "$spec"
  [ -f "$OUTD/h$seed.h5" ] && continue
  if [ "$scene" = driving ]; then
    "$BIN" synth "$OUTD/s$seed" --preset driving --seed "$seed" --frames 24 --width 256 --height 192 --mono \
      --layout pointodyssey --threads 1 --quiet > /dev/null
  else
    "$BIN" synth "$OUTD/s$seed" --scene "$scene" --dynamic-objects "$movers" --frames 24 --width 256 --height 192 --seed "$seed" \
      --mono --layout pointodyssey --threads 1 --quiet > /dev/null
  fi
  # Pair thresholds for 128-px frames (the defaults are for full-size ones); only the clip's first pair is used.
  "$BIN" prepare pointodyssey "$OUTD/s$seed" --out "$OUTD/h$seed.h5" --resize "$SIZE" --window 6 --prior object \
    --flow-lo 0.5 --min-parallax 0.1 --min-inliers 20 > "$OUTD/prepare_$seed.log" 2>&1
  rm -rf "$OUTD/s$seed"
done
echo "model,seed,init_epe8,epe8,epe_px,init_rot_deg,rot_deg,init_trans_rel,trans_rel,mask_iou,dynamic_fraction,flow_ratio,target_ratio8,static_ratio8,mask_mean_dynamic,mask_mean_static,fd_mean_dynamic,fd_mean_static,art_iou,tres_mean_dynamic,tres_mean_static,target_art_iou,static_epe_movers_px" \
  > "$OUTD/heldout_probe.csv"
for mw in "$@"; do
  m=${mw%%=*}; w=${mw#*=}
  INIT=(); [ "$w" != random ] && INIT=(--init "$w")
  for s in $SEEDS; do
    "$BIN" overfit --shard "$OUTD/h$s.h5" --device "$DEV" --threads "${THREADS:-1}" --frames "${FRAMES:-6}" \
      --iters "${ITERS:-4}" --steps 1 --measure-every 1 "${INIT[@]}" ${EXTRA:-} --no-progress --log "$OUTD/${m}_$s.csv" \
      > "$OUTD/${m}_$s.txt" 2>&1 || { echo "$m $s failed: $(tail -1 "$OUTD/${m}_$s.txt")" >&2; continue; }
    # CSV columns: step,loss,geo,flow,prior_mask,art_mask,dyn_l1,epe8,epe_px,rot_deg,trans_m,trans_rel,mask_iou,...
    awk -F, -v m="$m" -v s="$s" '$1=="init"{e0=$8; r0=$10; t0=$12} $1=="0"{print m","s","e0","$8","$9","r0","$10","t0","$12","$13","$14","$16","$17","$18","$19","$20","$21","$22","$23","$24","$25","$26","$27}' \
      "$OUTD/${m}_$s.csv" >> "$OUTD/heldout_probe.csv"
  done
done
awk -F, 'NR>1{n[$1]++; e[$1]+=$4; r[$1]+=$7; t[$1]+=$9; f[$1]+=$12; g[$1]+=$13; h[$1]+=$14} END{for (m in n) printf "%s: mean EPE %.3f px (1/8 grid), rotation %.2f deg, translation %.1f %% of |t|, flow magnitude x%.3f of GT (1/8 grid: target x%.3f, induced x%.3f) over %d clips\n", m, e[m]/n[m], r[m]/n[m], 100*t[m]/n[m], f[m]/n[m], g[m]/n[m], h[m]/n[m], n[m]}' \
  "$OUTD/heldout_probe.csv" | sort
