#!/usr/bin/env bash
# Install every Debian package d3flow needs (idempotent) and build Release into build/.
# Usage: scripts/setup.sh [--no-build]      Env: D3FLOW_JOBS (default: nproc), D3FLOW_BUILD_DIR (default: build)
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ccache pkg-config git
  libtorch-dev libgloo-dev                      # LibTorch 1.13 (CPU) + Gloo headers for c10d
  libeigen3-dev libhdf5-dev zlib1g-dev libcli11-dev nlohmann-json3-dev
  libstb-dev                                    # stb_image(_write).h: JPEG codec of shard format v2
  libopencv-dev libopencv-contrib-dev           # decode, features, LK, essential matrix, saliency, plots
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libcivetweb-dev civetweb                      # HTTP /metrics exposer
  libsqlite3-dev sqlite3                        # durable job store of d3flow serve (--state-dir)
  libgtest-dev libgmock-dev
  python3-h5py python3-numpy                    # shard cross-check in tests
  prometheus                                    # promtool check metrics
  iproute2 procps
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${#missing[@]} packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

[ "${1:-}" = "--no-build" ] && exit 0

BUILD_DIR="${D3FLOW_BUILD_DIR:-build}"
JOBS="${D3FLOW_JOBS:-$(nproc)}"
export CCACHE_DIR="${CCACHE_DIR:-$HOME/.cache/ccache}"
# Relative paths in the cache keys: clones in other folders (CI) reuse the same cache entries.
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$PWD}"
start=$(date +%s)
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release ${D3FLOW_CMAKE_ARGS:-} >/dev/null
cmake --build "$BUILD_DIR" -j "$JOBS"
echo "setup: build finished in $(( $(date +%s) - start )) s ($BUILD_DIR)"
