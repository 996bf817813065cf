#!/usr/bin/env bash
# Training data at scale (issue 16 part 3): >= 20,000 distinct synthetic frames with `d3flow synth --preset diverse`
# (room / street / outdoor, forward / handheld / rotation-heavy / smooth paths, focal lengths, lighting changes,
# motion blur, 0-6 movers of varied size and speed, texture styles), prepared into shard format v2 (JPEG images,
# deflated priors) WITHOUT ground truth, in shard files of <= ~20 MiB; plus the real sequences of
# ../shared/data/real (TUM fr1_rpy, the KITTI excerpt, the DAVIS videos) as unlabeled real_*.h5 shards.
#
# Usage: scripts/make_train_data.sh OUT_DIR [FRAMES]      (FRAMES default 20000; 100 frames per sequence)
# Env:   D3FLOW_BIN (default build/bin/d3flow, else build-*/bin/d3flow), SIZE (240x176), SEQ_FRAMES (100),
#        SEQS_PER_SHARD (10), SEED0 (100000), QUALITY (90), JOBS (2), WINDOW (6, pair-selection window; 8 costs
#        ~30 % more prepare time), REAL (1 = also the real shards),
#        REAL_DIR (../shared/data/real next to the repository), PRESET (diverse; driving = fast forward drives in
#        streets/outdoors, 0.35-1.5 m per frame), PREFIX (synth; the shard file names PREFIX_NNN.h5),
#        GT (0; 1 = keep ground truth poses, depth and dynamic masks -- not the flow -- as float16 (`prepare
#        --gt-half`), for the supervised baseline `d3flow train --loss supervised`; ~4x larger shards).
# Pair selection (OpenCV) runs here, on the CPU machine; the GPU machine only reads the shards.
# Seeds SEED0.. are far from the held-out synthetic seeds (901-904) and from the earlier training seeds.
# OUT_DIR/manifest.txt gets each sequence's drawn options (scene, motion, focal, movers, blur, lighting, textures).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT_DIR=${1:?usage: scripts/make_train_data.sh OUT_DIR [FRAMES]}
FRAMES=${2:-20000}
SIZE=${SIZE:-240x176}
SEQ_FRAMES=${SEQ_FRAMES:-100}
SEQS_PER_SHARD=${SEQS_PER_SHARD:-10}
SEED0=${SEED0:-100000}
PRESET=${PRESET:-diverse}
PREFIX=${PREFIX:-synth}
QUALITY=${QUALITY:-90}
JOBS=${JOBS:-2}
WINDOW=${WINDOW:-6}
REAL=${REAL:-1}
REAL_DIR=${REAL_DIR:-$(cd .. && pwd)/shared/data/real}
if [[ -z "${D3FLOW_BIN:-}" ]]; then
  D3FLOW_BIN=build/bin/d3flow
  [[ -x $D3FLOW_BIN ]] || D3FLOW_BIN=$(ls -t build-*/bin/d3flow 2>/dev/null | head -1 || true)
fi
[[ -x "$D3FLOW_BIN" ]] || { echo "make_train_data: no d3flow binary (set D3FLOW_BIN)" >&2; exit 2; }
W=${SIZE%x*}
H=${SIZE#*x}
NSEQ=$(( (FRAMES + SEQ_FRAMES - 1) / SEQ_FRAMES ))
NSHARD=$(( (NSEQ + SEQS_PER_SHARD - 1) / SEQS_PER_SHARD ))
mkdir -p "$OUT_DIR"
TMP="$OUT_DIR/.tmp_synth.$$"   # per process: two runs on one OUT_DIR must not share (or delete) it
trap 'rm -rf "$TMP" "$TMP.log"' EXIT
t0=$(date +%s)
echo "make_train_data: $NSEQ sequences x $SEQ_FRAMES frames at ${W}x${H} -> $NSHARD synthetic shards in $OUT_DIR"
for ((g = 0; g < NSHARD; ++g)); do
  shard=$(printf "%s/%s_%03d.h5" "$OUT_DIR" "$PREFIX" "$g")
  n=$(( NSEQ - g * SEQS_PER_SHARD < SEQS_PER_SHARD ? NSEQ - g * SEQS_PER_SHARD : SEQS_PER_SHARD ))
  seed=$(( SEED0 + g * SEQS_PER_SHARD ))
  if [[ -f "$shard" ]]; then echo "  $shard exists, kept"; continue; fi
  rm -rf "$TMP"
  # Lossless PNG intermediates (TartanAir layout); mono; the preset draws everything else from each seed.
  if ! "$D3FLOW_BIN" synth "$TMP" --preset "$PRESET" --sequences "$n" --seed "$seed" --frames "$SEQ_FRAMES" \
      --width "$W" --height "$H" --mono --layout tartanair --threads "$JOBS" --quiet --verbose \
      > /dev/null 2> "$TMP.log"; then
    cat "$TMP.log" >&2
    exit 1
  fi
  grep '^synth seq_' "$TMP.log" | sed "s|^synth |$(basename "$shard") |" >> "$OUT_DIR/manifest.txt"
  rm -f "$TMP.log"
  GTF=(--no-gt)
  if [[ "${GT:-0}" == 1 ]]; then GTF=(--gt-half); find "$TMP" -maxdepth 2 -type d -name flow -exec rm -rf {} +; fi
  # --prior object: the generator's object mask (all boxes) as the static-background prior; --no-gt: training
  # shards carry no ground truth at all.
  "$D3FLOW_BIN" prepare tartanair "$TMP" --out "$shard" "${GTF[@]}" --image-codec jpeg --jpeg-quality "$QUALITY" \
    --prior object --window "$WINDOW" --jobs "$JOBS" --quiet | sed 's/^/  /'
  rm -rf "$TMP"
done

if [[ "$REAL" == 1 ]]; then
  if [[ ! -d "$REAL_DIR" ]]; then
    echo "make_train_data: $REAL_DIR not found: real shards skipped" >&2
  else
    PRIOR=${REAL_PRIOR:-saliency}
    # TUM fr1_rpy (handheld, rotation-dominant, 640x480 -> 320x240).
    [[ -f "$OUT_DIR/real_tum_fr1_rpy.h5" ]] || \
      "$D3FLOW_BIN" prepare tum "$REAL_DIR/tum_fr1_rpy" --out "$OUT_DIR/real_tum_fr1_rpy.h5" --no-gt \
        --image-codec jpeg --jpeg-quality "$QUALITY" --prior "$PRIOR" --resize 320x240 --window "$WINDOW" --jobs "$JOBS" --quiet | sed 's/^/  /'
    # KITTI excerpt: staged as a KITTI odometry folder (image_0/1 links, calib.txt with P0/P1, times.txt at 10 Hz).
    if [[ ! -f "$OUT_DIR/real_kitti_seq1.h5" ]]; then
      K="$OUT_DIR/.tmp_kitti.$$/sequences/kitti_seq1"
      rm -rf "$OUT_DIR/.tmp_kitti.$$"
      mkdir -p "$K"
      ln -s "$REAL_DIR/kitti_seq1/image_l_kitti" "$K/image_0"
      ln -s "$REAL_DIR/kitti_seq1/image_r_kitti" "$K/image_1"
      awk 'NR <= 2 && NF >= 12 { printf "P%d: %s\n", NR - 1, $0 }' "$REAL_DIR/kitti_seq1/calib_kitti.txt" > "$K/calib.txt"
      n=$(ls "$K/image_0/" | grep -c '\.png$')
      awk -v n="$n" 'BEGIN { for (i = 0; i < n; ++i) printf "%.6e\n", i * 0.1 }' > "$K/times.txt"
      "$D3FLOW_BIN" prepare kitti "$K" --out "$OUT_DIR/real_kitti_seq1.h5" --no-gt --image-codec jpeg \
        --jpeg-quality "$QUALITY" --prior "$PRIOR" --resize 528x160 --window "$WINDOW" --jobs "$JOBS" --quiet | sed 's/^/  /'
      rm -rf "$OUT_DIR/.tmp_kitti.$$"
    fi
    # DAVIS 2016 videos: plain image folders, guessed intrinsics (fx = fy = 0.9 W, centre principal point).
    [[ -f "$OUT_DIR/real_davis.h5" ]] || \
      "$D3FLOW_BIN" prepare images "$REAL_DIR/davis2016_dynamic/DAVIS/JPEGImages/480p" --out "$OUT_DIR/real_davis.h5" \
        --no-gt --image-codec jpeg --jpeg-quality "$QUALITY" --prior "$PRIOR" --resize 320x180 --window "$WINDOW" --jobs "$JOBS" \
        --quiet | sed 's/^/  /'
  fi
fi

t1=$(date +%s)
echo "make_train_data: done in $((t1 - t0)) s"
total_frames=0
for f in "$OUT_DIR"/"$PREFIX"_*.h5 "$OUT_DIR"/real_*.h5; do
  [[ -f "$f" ]] || continue
  fr=$("$D3FLOW_BIN" shard info "$f" | awk '/sequences [0-9]+, frames/ { print $4 }')
  printf "  %-40s %8.2f MiB %6d frames\n" "$(basename "$f")" "$(echo "$(stat -c %s "$f") / 1048576" | bc -l)" "$fr"
  total_frames=$((total_frames + fr))
done
synth_bytes=$(cat "$OUT_DIR"/"$PREFIX"_*.h5 2>/dev/null | wc -c)
real_bytes=$( (cat "$OUT_DIR"/real_*.h5 2>/dev/null || true) | wc -c)
synth_frames=0
for f in "$OUT_DIR"/"$PREFIX"_*.h5; do
  [[ -f "$f" ]] || continue
  synth_frames=$((synth_frames + $("$D3FLOW_BIN" shard info "$f" | awk '/sequences [0-9]+, frames/ { print $4 }')))
done
printf "make_train_data: synthetic %d frames %.1f MiB (%.1f KiB/frame); real %.1f MiB; total %d frames %.1f MiB in %s\n" \
  "$synth_frames" "$(echo "$synth_bytes / 1048576" | bc -l)" \
  "$(echo "if ($synth_frames > 0) $synth_bytes / 1024 / $synth_frames else 0" | bc -l)" \
  "$(echo "$real_bytes / 1048576" | bc -l)" "$total_frames" "$(echo "($synth_bytes + $real_bytes) / 1048576" | bc -l)" "$OUT_DIR"
