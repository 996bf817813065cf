#!/usr/bin/env bash
# One GPU call that keeps the GPU training the whole time (issue 16 item 4) with no build: the training variants
# run side by side with a PREBUILT binary (scripts/gpu_objectives.sh: float16 export), while the same binary
# validates weights that already exist (OLD, e.g. the bundled model and weight averages made on the CPU box) under
# several SLAM settings (SWEEP_SETTINGS, scripts/gpu_validate.sh); once the training is done, the new weights are
# validated under NEW_SETTINGS with whatever time the call has left. On a GPU below 120 GB only the variants of
# VARIANTS_SMALL train (one 36-GB run leaves room for the validation).
# Usage (GPU machine, repo root): scripts/gpu_train_sweep.sh OUT INIT.pt SHARD[:weight] [SHARD[:weight] ...]
# Env: PREBUILT (gpubin .tgz: bin/d3flow + libraries), VARIANTS / VARIANTS_SMALL (name:flags;...), STEPS, MAXS,
#      SEED, LR (as gpu_objectives.sh), OLD ("name=weights ..."), VAL_DIR, SWEEP_SETTINGS and NEW_SETTINGS ("rec:":
#      the weights' recorded SLAM settings), JOBS (30; JOBS_SMALL 20 below 120 GB), CALL_LIMIT (570 s).
# Back in OUT: t/ (training logs, loss curves; NAME16.pt moved to OUT), v/ (the OLD weights' table), vn/ (the new
# weights' table), both validate.csv + traj.tgz.
set -uo pipefail
cd "$(dirname "$0")/.." || exit 1
O=${1:?output folder}; INIT=${2:?init weights}; shift 2
t0=$(date +%s); stamp() { echo "[train_sweep +$(( $(date +%s) - t0 )) s] $*"; }
mkdir -p "$O" build-old && tar xzf "${PREBUILT:?PREBUILT: the gpubin .tgz of an earlier call}" -C build-old
B=$PWD/build-old/bin/d3flow
stamp "$(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader)"
mem=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -1)
V=${VARIANTS:?VARIANTS}; J=${JOBS:-30}
if [ "${mem:-0}" -lt 120000 ]; then V=${VARIANTS_SMALL:-${V%%;*}}; J=${JOBS_SMALL:-20}; stamp "small GPU: VARIANTS=$V"; fi
( BIN=$B PROBES="" VARIANTS="$V" scripts/gpu_objectives.sh "$O/t" "$INIT" "$@" > "$O/train.log" 2>&1 ) &
tp=$!
if [ -n "${OLD:-}" ]; then
  # shellcheck disable=SC2086
  BIN=$B VAL_DIR=${VAL_DIR:-.gpu/val} JOBS=$J VAL_TIMEOUT=${SWEEP_TIMEOUT:-330} SETTINGS="${SWEEP_SETTINGS:-rec:}" \
    scripts/gpu_validate.sh "$O/v" $OLD > "$O/v.log" 2>&1
  stamp "sweep of OLD done"
fi
wait "$tp"; stamp "trained"; tail -n 12 "$O/train.log"
W=()
for f in "$O"/t/*16.pt; do [ -f "$f" ] || continue; n=$(basename "$f" 16.pt); mv "$f" "$O/${n}16.pt"; W+=("$n=$O/${n}16.pt"); done
left=$(( ${CALL_LIMIT:-570} - ($(date +%s) - t0) - 15 )); [ "$left" -gt 300 ] && left=300
if [ ${#W[@]} -gt 0 ] && [ "$left" -gt 40 ]; then
  stamp "validation of ${W[*]} (per-eval timeout $left s)"
  BIN=$B VAL_DIR=${VAL_DIR:-.gpu/val} JOBS=$J VAL_TIMEOUT=$left SETTINGS="${NEW_SETTINGS:-rec:}" \
    scripts/gpu_validate.sh "$O/vn" "${W[@]}" > "$O/vn.log" 2>&1
fi
stamp "done"
for l in v vn; do [ -f "$O/$l.log" ] && { echo "== $l"; tail -n 45 "$O/$l.log"; }; done
