#!/usr/bin/env bash
# The supervised row of issue 16 item 5: DROID's supervised objective (`--loss supervised`, reads gt/) and the
# paper's self-supervised one (`--loss self`, never reads gt/) trained side by side on one GPU from the same
# weights, on the same ground-truth-carrying synthetic shards, for the same steps, batch and crop; both exported
# (float16) and measured with the clip probe (scripts/heldout_probe.sh: flow EPE, pose error, flow magnitude ratio
# against the generator's ground truth, on clips never trained on). Tells a self-supervision problem from a domain
# gap: if supervision lengthens the flow on fast driving clips and self-supervision does not, the loss is at fault.
# Usage (GPU machine, repo root): scripts/gpu_objectives.sh OUT INIT.pt SHARD[:weight] [SHARD[:weight] ...]
# Env: BIN (build-gpu/bin/d3flow), STEPS (160), BATCH (8), CROP (224x160), ITERS (10), LR (2.5e-4), MAXS (240 s
#      per run), PROBES ("driving:.gpu/dp heldout:.gpu/hp224": set:folder of probe shards, see heldout_probe.sh; empty: none),
#      DEVICE (cuda; cpu for a dry run), SEED (14: the clip order; run 8/9 used 14), PROBE_SIZE (224x160), PROBE_ITERS (10),
#      VARIANTS ("self:--loss self;supervised:--loss supervised": name:flags of each run, all side by side, e.g.
#      add "selfdyn:--loss self --w-dyn 0.05" for the L1 prior on F_d; a variant's own --lr, --crop, --iters,
#      --batch, --frames, --steps, --pct-start, --max-seconds or --seed replaces the script's), EXPORT_KF / EXPORT_DAMP
#      (1.0 / 0.5: the SLAM settings recorded with each export, the bundled model's since session 20).
set -uo pipefail
cd "$(dirname "$0")/.."
O=${1:?output folder}; INIT=${2:?init weights}; shift 2
[ $# -ge 1 ] || { echo "gpu_objectives: no shards" >&2; exit 2; }
B=${BIN:-build-gpu/bin/d3flow}; mkdir -p "$O"
SH=(); for s in "$@"; do SH+=(--shard "$s"); done
t0=$(date +%s)
pids=(); names=(); declare -A FLAGS_OF
IFS=';' read -ra VS <<< "${VARIANTS:-self:--loss self;supervised:--loss supervised}"
for v in "${VS[@]}"; do
  name=${v%%:*}; flags=${v#*:}; names+=("$name"); FLAGS_OF[$name]=$flags
  # The script's settings, each left out where the variant sets its own (the trainer takes an option once:
  # "--crop: At Most 1 required but received 2" killed run 13c of session 18).
  defs=()
  for kv in "--frames=6" "--iters=${ITERS:-10}" "--crop=${CROP:-224x160}" "--batch=${BATCH:-8}" "--lr=${LR:-2.5e-4}" \
            "--steps=${STEPS:-160}" "--pct-start=0.05" "--max-seconds=${MAXS:-240}" "--seed=${SEED:-14}"; do
    k=${kv%%=*}; [[ " $flags " == *" $k "* ]] || defs+=("$k" "${kv#*=}")
  done
  # shellcheck disable=SC2086
  "$B" train "${SH[@]}" $flags --output "/tmp/obj_$name" --init "$INIT" --device "${DEVICE:-cuda}" "${defs[@]}" \
    --checkpoint-every 100000 --no-progress --loss-log "$O/loss_$name.csv" > "$O/train_$name.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
echo "gpu_objectives: ${#names[@]} runs trained in $(( $(date +%s) - t0 )) s"
PW=("start=$INIT")
for obj in "${names[@]}"; do
  grep -E "trained steps|loss first|non-finite" "$O/train_$obj.log" | sed "s/^/  $obj: /"
  ck=$(ls -t /tmp/obj_$obj/ckpt-*.pt 2>/dev/null | head -1)
  [ -n "$ck" ] || { echo "  $obj: no checkpoint"; tail -5 "$O/train_$obj.log"; continue; }
  # An SF / DF ablation run is exported as what it is (SF: no dynamic branch in the file; eval then runs it as SF).
  var=full; for vv in sf df; do [[ " ${FLAGS_OF[$obj]} " == *" --variant $vv "* ]] && var=$vv; done
  "$B" export "$ck" --fp16 --variant "$var" --filter-thresh 0.3 --keyframe-thresh "${EXPORT_KF:-1.0}" \
    --motion-damping "${EXPORT_DAMP:-0.5}" --out "$O/${obj}16.pt" > "$O/export_$obj.log" 2>&1 \
    && PW+=("$obj=$O/${obj}16.pt") || tail -3 "$O/export_$obj.log"
done
for pr in ${PROBES-driving:.gpu/dp heldout:.gpu/hp224}; do
  set_=${pr%%:*}; dir=${pr#*:}
  mkdir -p "$O/probe_$set_"; cp "$dir"/h*.h5 "$O/probe_$set_/" 2>/dev/null
  echo "probe $set_:"
  PROBE_SET=$set_ SIZE=${PROBE_SIZE:-224x160} ITERS=${PROBE_ITERS:-10} BIN="$B" scripts/heldout_probe.sh "${DEVICE:-cuda}" "$O/probe_$set_" "${PW[@]}" 2>&1 | sed 's/^/  /'
  cp "$O/probe_$set_/heldout_probe.csv" "$O/probe_$set_.csv" 2>/dev/null; rm -f "$O/probe_$set_"/h*.h5
done
echo "gpu_objectives: done in $(( $(date +%s) - t0 )) s"
