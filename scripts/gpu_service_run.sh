#!/usr/bin/env bash
# The evaluation service on the GPU, end to end, in one call (issue 17 item 2): build with the gRPC pack
# (scripts/gpu_build.sh), start `d3flow serve --device cuda` with the bundled weights, submit a real sequence with
# `d3flow submit` (trajectory + ATE), run `d3flow eval` in-process on the same frames and settings (service
# overhead = submit wall time / eval wall time - 1), then N = 1, 2, 4 concurrent jobs on one GPU (jobs/hour, GPU
# memory sampled with nvidia-smi), and the queue limit (--workers 1 --queue 1, 4 clients: RESOURCE_EXHAUSTED for
# the rest, the server keeps serving), and a job too large for the GPU (RESOURCE_EXHAUSTED, the server keeps
# serving). Logs go to a work folder and, packed, to OUT/service_logs.tgz (one file: the
# device tool returns at most 8); the summary lines are printed as they come.
# Usage (GPU machine, repo root; .deps/ as in scripts/gpu_build.sh incl. .deps/grpc.tar.xz):
#   LIMIT=570 scripts/gpu_service_run.sh OUT [sequence dir (default .deps/data/tum_fr1_rpy)]
# Env: STEPS ("1 2 3 4": which of the steps below run), CONC_FRAMES (100: frames per job of the N-concurrent and queue steps, so that the whole script fits one
#      10-minute call with the build; 0 = FRAMES), PREBUILT (a .tgz of build-gpu/bin from an earlier call's gRPC build: no build if it runs), WEIGHTS (models/d3flow_h200_run16a.pt), SIZE (240x320 = HxW working resolution), FRAMES (0 = all),
#      PRESET (tum), BUILD_DIR (build-gpu), CONCURRENCY ("1 2 4"), WORK (/tmp/d3flow_service),
#      DEVICE (cuda; cpu with USE_BUILT=1 BUILD_DIR=build for a dry run of this script on the CPU box),
#      D3FLOW_CMAKE_ARGS (default: only the layers the service needs -- dataloader, evaluator, server; core ops, net,
#      ba, slam -- so the build fits the call).
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${1:?usage: gpu_service_run.sh OUT [sequence dir]}; SEQ=${2:-.deps/data/tum_fr1_rpy}
mkdir -p "$OUT"; RESULTS=$(cd "$OUT" && pwd)
OUT=${WORK:-/tmp/d3flow_service}; rm -rf "$OUT"; mkdir -p "$OUT"
pack() { tar czf "$RESULTS/service_logs.tgz" -C "$(dirname "$OUT")" "$(basename "$OUT")" 2>/dev/null; }
trap pack EXIT
export D3FLOW_CMAKE_ARGS="${D3FLOW_CMAKE_ARGS:--DD3FLOW_LAYERS=dataloader;evaluator;server -DD3FLOW_CORE_PARTS=ops;net;ba;slam -DD3FLOW_BUILD_TESTS=OFF}"
LIMIT=${LIMIT:-570}; WEIGHTS=${WEIGHTS:-models/d3flow_h200_run16a.pt}; SIZE=${SIZE:-240x320}; FRAMES=${FRAMES:-0}
PRESET=${PRESET:-tum}; BUILD_DIR=${BUILD_DIR:-build-gpu}; DEV=${DEVICE:-cuda}; CONCURRENCY=${CONCURRENCY:-1 2 4}
H=${SIZE%x*}; W=${SIZE#*x}; STEPS=${STEPS:-1 2 3 4}
want() { [[ " $STEPS " == *" $1 "* ]]; }
T0=$(date +%s); el() { echo $(( $(date +%s) - T0 )); }
left() { echo $(( LIMIT - $(el) )); }
now() { date +%s.%N; }
secs() { python3 -c "print('%.2f' % ($2 - $1))"; }
BIN=$BUILD_DIR/bin/d3flow
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
[ -d "$SEQ" ] || { echo "gpu_service_run: $SEQ not found (stage ../shared/data/real/tum_fr1_rpy there)"; exit 1; }

BUILT=0
if [ -n "${PREBUILT:-}" ] && [ -f "$PREBUILT" ]; then
  # A binary of an earlier call (build-gpu/bin/d3flow built with the gRPC pack): its RPATH names the pack's lib/
  # by absolute path, so the pack is unpacked at the same place and also put on LD_LIBRARY_PATH.
  mkdir -p "$BUILD_DIR" && tar xzf "$PREBUILT" -C "$BUILD_DIR"
  [ -d .deps/grpc ] || { [ -f .deps/grpc.tar.xz ] && tar -C .deps -xJf .deps/grpc.tar.xz; }
  export LD_LIBRARY_PATH="$PWD/.deps/grpc/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  if "$BIN" serve --help > "$OUT/build.log" 2>&1; then BUILT=1; echo "prebuilt binary from $PREBUILT (no build) t=$(el)"
  else echo "prebuilt binary does not run: $(tail -1 "$OUT/build.log"); building"; fi
fi
if [ "$BUILT" = 0 ] && [ -n "${USE_BUILT:-}" ] && "$BIN" serve --help > /dev/null 2>&1; then
  BUILT=1; echo "using the existing $BIN (USE_BUILT)"
fi
if [ "$BUILT" = 0 ]; then
  D3FLOW_BUILD_ARGS="--target d3flow" bash scripts/gpu_build.sh "$BUILD_DIR" > "$OUT/build.log" 2>&1
  echo "build rc=$? t=$(el)"; grep -E "gRPC pack|gpu_build|error" "$OUT/build.log" | head -20; pack
fi
[ -x "$BIN" ] || { tail -40 "$OUT/build.log"; exit 1; }
"$BIN" --version | tee "$OUT/version.txt"
ldd "$BIN" | grep -E "grpc|protobuf|sqlite|torch_cuda|not found" | tee "$OUT/ldd.txt"

# Clear errors first (cheap): a wrong device and wrong-variant weights.
"$BIN" eval "$SEQ" --device cuda:99 --weights "$WEIGHTS" --max-frames 2 --no-baseline > "$OUT/err_device.txt" 2>&1
echo "eval --device cuda:99 -> rc=$? $(tail -1 "$OUT/err_device.txt")"

serve() {  # serve <log> <extra args...>: starts a server, sets ADDR and SPID
  local log=$1; shift
  rm -f "$OUT/port"
  "$BIN" serve --address 127.0.0.1:0 --metrics-host 127.0.0.1 --metrics-port 0 --port-file "$OUT/port" \
    --device "$DEV" --weights "$WEIGHTS" --memory-only --drain-grace 5 "$@" > "$log" 2>&1 &
  SPID=$!
  for _ in $(seq 1 300); do [ -s "$OUT/port" ] && break; kill -0 $SPID 2>/dev/null || break; sleep 0.2; done
  ADDR=$(cat "$OUT/port" 2>/dev/null)
  [ -n "$ADDR" ] || { echo "serve did not start:"; tail -20 "$log"; }
}
stop() { kill -TERM $SPID 2>/dev/null; wait $SPID 2>/dev/null; }
gpumem() {  # gpumem <file> &: samples the server's GPU memory (MiB) every 0.2 s
  while kill -0 $SPID 2>/dev/null; do
    nvidia-smi --query-compute-apps=pid,used_memory --format=csv,noheader,nounits 2>/dev/null | awk -v p=$SPID -F', ' '$1==p {print $2}'
    sleep 0.2
  done > "$1"
}
peak() { sort -n "$1" 2>/dev/null | tail -1; }
FR=(); [ "$FRAMES" -gt 0 ] && FR=(--frames "$FRAMES")
EF=(); [ "$FRAMES" -gt 0 ] && EF=(--max-frames "$FRAMES")
OPTS=(--option preset=$PRESET --option height=$H --option width=$W)
CONC_FRAMES=${CONC_FRAMES:-100}; CF=("${FR[@]}"); [ "$CONC_FRAMES" -gt 0 ] && CF=(--frames "$CONC_FRAMES")

# 1. One job through the service, then the same frames in-process.
if want 1; then
serve "$OUT/serve1.log" --workers 1 --queue 8
gpumem "$OUT/mem1.txt" & MP=$!
t=$(now)
"$BIN" submit "$SEQ" --server "$ADDR" --mode mono "${FR[@]}" "${OPTS[@]}" --out "$OUT/trajectory.txt" \
  --timeout 600 > "$OUT/submit1.txt" 2>&1
SUBMIT_RC=$?; SUBMIT_S=$(secs $t $(now))
echo "submit rc=$SUBMIT_RC wall $SUBMIT_S s t=$(el)"; grep -E "^submit:|^run:|^progress:|ATE|scale correction" "$OUT/submit1.txt" | head -10
# The server's /metrics after the job (issue 19 item 3): the d3flow_gpu_* series of a CUDA build, process_*.
MPORT=$(grep -o "metrics port [0-9]*" "$OUT/serve1.log" | grep -o "[0-9]*$" | head -1)
if [ -n "$MPORT" ]; then
  python3 -c "import urllib.request,sys; sys.stdout.write(urllib.request.urlopen('http://127.0.0.1:$MPORT/metrics', timeout=10).read().decode())" \
    > "$OUT/metrics1.txt" 2>&1
  echo "metrics (port $MPORT):"; grep -E "^(d3flow_gpu_|process_resident|process_cpu|process_open_fds|process_start)" "$OUT/metrics1.txt" | head -12
  grep -E "^d3flow_slam_fps|^d3flow_eval_jobs|^d3flow_eval_job_seconds_(sum|count)|^d3flow_build_info" "$OUT/metrics1.txt" | head -10
else echo "metrics: no port in serve1.log"; fi
stop; wait $MP 2>/dev/null
echo "service job GPU memory peak: $(peak "$OUT/mem1.txt") MiB (nvidia-smi, whole process)"
t=$(now)
"$BIN" eval "$SEQ" --device "$DEV" --weights "$WEIGHTS" --preset $PRESET --height $H --width $W "${EF[@]}" \
  --no-baseline --quiet --out "$OUT/eval" > "$OUT/eval.txt" 2>&1
EVAL_RC=$?; EVAL_S=$(secs $t $(now))
echo "eval rc=$EVAL_RC wall $EVAL_S s t=$(el)"; cat "$OUT/eval.txt" | tail -5
echo "service overhead: submit $SUBMIT_S s vs eval $EVAL_S s = $(python3 -c "print('%+.1f %%' % (100 * ($SUBMIT_S / $EVAL_S - 1)))")" \
  | tee "$OUT/overhead.txt"
fi

# 2. N concurrent jobs on one GPU (--workers N).
want 2 || CONCURRENCY=""
for N in $CONCURRENCY; do
  [ $(left) -lt 90 ] && { echo "skip N=$N (time)"; continue; }
  serve "$OUT/serveN$N.log" --workers $N --queue 8
  gpumem "$OUT/memN$N.txt" & MP=$!
  t=$(now); pids=()
  for k in $(seq 1 $N); do
    "$BIN" submit "$SEQ" --server "$ADDR" --mode mono "${CF[@]}" "${OPTS[@]}" --out "$OUT/traj_N${N}_$k.txt" \
      --timeout 600 > "$OUT/submitN${N}_$k.txt" 2>&1 & pids+=($!)
  done
  ok=0; for p in "${pids[@]}"; do wait $p && ok=$((ok + 1)); done
  S=$(secs $t $(now)); stop; wait $MP 2>/dev/null
  for k in $(seq 1 $N); do grep -q "^ATE (RMSE)" "$OUT/submitN${N}_$k.txt" || { echo "N=$N job $k failed:"; tail -3 "$OUT/submitN${N}_$k.txt"; grep -m2 "failed" "$OUT/serveN$N.log"; }; done
  echo "N=$N (${CF[*]:-all frames}): $ok/$N succeeded in $S s -> $(python3 -c "print('%.0f' % ($ok * 3600 / $S))") jobs/hour," \
       "GPU memory peak $(peak "$OUT/memN$N.txt") MiB t=$(el)" | tee -a "$OUT/concurrency.txt"
done

# 3. The queue limit: 1 worker, 1 queue slot, 4 clients at once.
if want 3 && [ $(left) -gt 60 ]; then
  serve "$OUT/serveQ.log" --workers 1 --queue 1
  pids=()
  for k in 1 2 3 4; do
    "$BIN" submit "$SEQ" --server "$ADDR" --mode mono --frames 60 "${OPTS[@]}" --out "$OUT/traj_Q$k.txt" \
      --timeout 600 > "$OUT/submitQ$k.txt" 2>&1 & pids+=($!)
  done
  for p in "${pids[@]}"; do wait $p; done
  echo "queue limit: $(grep -l RESOURCE_EXHAUSTED "$OUT"/submitQ*.txt | wc -l) of 4 clients got RESOURCE_EXHAUSTED," \
       "$(grep -l "^trajectory (TUM" "$OUT"/submitQ*.txt | wc -l) got a result" | tee "$OUT/queue.txt"
  "$BIN" submit "$SEQ" --server "$ADDR" --mode mono --frames 10 "${OPTS[@]}" --out "$OUT/traj_after.txt" \
    > "$OUT/submit_after.txt" 2>&1 && echo "after the burst: a new job succeeds (the server keeps serving)"
  stop
fi
# 4. A job too large for the GPU (issue 17 item 5): 1200x1600 working size (OOM_H x OOM_W) -> the correlation
#    volumes (3.6 GB per edge) do not fit;
#    the job must fail with RESOURCE_EXHAUSTED naming the device, and the same server must then run a normal job.
#    (GPU only: on the CPU box this would ask the host for tens of GiB.)
if want 4 && [ "$DEV" != cpu ] && [ $(left) -gt 45 ]; then
  serve "$OUT/serveOOM.log" --workers 1 --queue 2
  "$BIN" submit "$SEQ" --server "$ADDR" --mode mono --frames ${OOM_FRAMES:-8} --option preset=$PRESET --option height=${OOM_H:-1200} \
    --option width=${OOM_W:-1600} --out "$OUT/traj_oom.txt" --timeout 300 > "$OUT/submit_oom.txt" 2>&1
  echo "oversized job: rc=$? $(grep -m1 -o 'RESOURCE_EXHAUSTED.*' "$OUT/submit_oom.txt" | cut -c1-200)" | tee "$OUT/oom.txt"
  grep -m1 "failed" "$OUT/submit_oom.txt" | cut -c1-300 | tee -a "$OUT/oom.txt"
  # Beyond what the network can index at all: refused before any allocation, with the limit.
  "$BIN" submit "$SEQ" --server "$ADDR" --mode mono --frames 8 --option preset=$PRESET --option height=2400 \
    --option width=3200 --out "$OUT/traj_huge.txt" --timeout 300 > "$OUT/submit_huge.txt" 2>&1
  echo "3200x2400 job: rc=$? $(grep -m1 "failed" "$OUT/submit_huge.txt" | cut -c1-300)" | tee -a "$OUT/oom.txt"
  "$BIN" submit "$SEQ" --server "$ADDR" --mode mono --frames 10 "${OPTS[@]}" --out "$OUT/traj_after_oom.txt" \
    > "$OUT/submit_after_oom.txt" 2>&1 && echo "after the oversized job: a normal job succeeds on the same server" | tee -a "$OUT/oom.txt"
  stop
fi
echo "done t=$(el)"
