#!/usr/bin/env bash
# The main job, end to end on one machine: set up (scripts/setup.sh), make a small synthetic dynamic sequence
# (`d3flow synth`), start `d3flow serve` on a free loopback port with the bundled weights (models/), submit the
# sequence (`d3flow submit`), print the ATE and where the outputs are, stop the server (trap on exit).
# Usage: scripts/demo.sh [--no-setup]
# The default is sized for a first run on a 2-core CPU (<= 3 min after set-up): 30 frames of 160x120. The full-size
# version (40 frames of 320x240) is meant for a GPU: D3FLOW_DEMO_SIZE=320x240 D3FLOW_DEMO_FRAMES=40
# D3FLOW_DEMO_DEVICE=cuda scripts/demo.sh --no-setup (the build of scripts/gpu_build.sh: D3FLOW_BUILD_DIR=build-gpu).
# Env: D3FLOW_BUILD_DIR (build), D3FLOW_DEMO_OUT (demo_out), D3FLOW_DEMO_FRAMES (30), D3FLOW_DEMO_SIZE (160x120),
#      D3FLOW_DEMO_MODE (mono), D3FLOW_DEMO_DEVICE (cpu), D3FLOW_WEIGHTS (default: the first models/*.pt, else the
#      SLAM runner's own default).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${D3FLOW_BUILD_DIR:-build}"
OUT="${D3FLOW_DEMO_OUT:-demo_out}"
FRAMES="${D3FLOW_DEMO_FRAMES:-30}"
SIZE="${D3FLOW_DEMO_SIZE:-160x120}"
MODE="${D3FLOW_DEMO_MODE:-mono}"
DEVICE="${D3FLOW_DEMO_DEVICE:-cpu}"
W="${SIZE%x*}"; H="${SIZE#*x}"
[[ "$W" =~ ^[0-9]+$ && "$H" =~ ^[0-9]+$ && $((W % 8)) -eq 0 && $((H % 8)) -eq 0 ]] \
  || { echo "demo: D3FLOW_DEMO_SIZE=$SIZE: expected WxH, both multiples of 8 (e.g. 160x120)" >&2; exit 1; }

t_setup0=$(date +%s)
if [ "${1:-}" != "--no-setup" ]; then
  scripts/setup.sh
fi
t_setup1=$(date +%s)
BIN="$BUILD_DIR/bin/d3flow"
[ -x "$BIN" ] || { echo "demo: $BIN not found (run scripts/setup.sh)" >&2; exit 1; }

t0=$(date +%s)
rm -rf "$OUT" && mkdir -p "$OUT"
echo "demo: synthesising a dynamic room ($FRAMES frames, ${W}x${H}, 2 moving boxes) -> $OUT/seq"
"$BIN" synth "$OUT/seq" --frames "$FRAMES" --width "$W" --height "$H" --dynamic-objects 2 --seed 3 --quiet

WEIGHTS="${D3FLOW_WEIGHTS:-}"
if [ -z "$WEIGHTS" ]; then
  WEIGHTS="$(ls models/*.pt 2>/dev/null | head -n1 || true)"
fi
serve_args=(serve --address 127.0.0.1:0 --metrics-host 127.0.0.1 --metrics-port 0 --port-file "$OUT/port"
            --drain-grace 10 --state-dir "$OUT/state" --device "$DEVICE")  # a fresh job store per demo run
if [ -n "$WEIGHTS" ]; then
  serve_args+=(--weights "$WEIGHTS")
  echo "demo: weights $WEIGHTS"
else
  echo "demo: no models/*.pt: the SLAM runner uses its default --weights"
fi
"$BIN" "${serve_args[@]}" > "$OUT/serve.log" 2>&1 &
SERVER_PID=$!
stop_server() {
  if kill -0 "$SERVER_PID" 2>/dev/null; then
    kill -TERM "$SERVER_PID" 2>/dev/null || true
    wait "$SERVER_PID" 2>/dev/null || true
  fi
}
trap stop_server EXIT

for _ in $(seq 1 300); do
  [ -s "$OUT/port" ] && break
  kill -0 "$SERVER_PID" 2>/dev/null || { echo "demo: the server exited:" >&2; cat "$OUT/serve.log" >&2; exit 1; }
  sleep 0.2
done
[ -s "$OUT/port" ] || { echo "demo: the server did not start in 60 s" >&2; cat "$OUT/serve.log" >&2; exit 1; }
ADDR="$(cat "$OUT/port")"
echo "demo: d3flow serve on $ADDR (log $OUT/serve.log)"

"$BIN" submit "$OUT/seq" --server "$ADDR" --mode "$MODE" --out "$OUT/trajectory.txt" \
  --plot "$OUT/trajectory.png" --ply "$OUT/points.ply"
t1=$(date +%s)

stop_server
trap - EXIT
echo
echo "demo: outputs in $OUT/: trajectory.txt (TUM, camera->world), trajectory.png (top-down plot)," \
     "points.ply (when the runner returned points), serve.log"
echo "demo: set-up $((t_setup1 - t_setup0)) s, demo $((t1 - t0)) s ($(nproc) cores, $FRAMES frames ${W}x${H}, $DEVICE)"
if [ "$DEVICE" = "cpu" ]; then
  echo "demo: full size on a GPU (build with scripts/gpu_build.sh): D3FLOW_BUILD_DIR=build-gpu D3FLOW_DEMO_SIZE=320x240" \
       "D3FLOW_DEMO_FRAMES=40 D3FLOW_DEMO_DEVICE=cuda scripts/demo.sh --no-setup"
fi
