#!/usr/bin/env bash
# AddressSanitizer + UndefinedBehaviorSanitizer build of the torch-free part of the server (request validation,
# upload assembly, image codec, job manager, service, client; test runners) with clang, then its sanitizer tests:
# server/service_test, server/concurrency_test and server/restart_test (the durable job store) under
# ASan/UBSan/LSan, and the libFuzzer targets server/fuzz_submit and server/fuzz_image for D3FLOW_FUZZ_SECONDS
# each (default 60). Torch is not built (the SLAM adapter is replaced by the no-runner stub, core parts off), so
# nothing uninstrumented is heavy.
# Usage: tests/server/sanitize.sh [build dir, default build-asan]    Called by scripts/test.sh.
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR="${1:-build-asan}"
JOBS="${D3FLOW_JOBS:-$(nproc)}"
FUZZ_SECONDS="${D3FLOW_FUZZ_SECONDS:-60}"
start=$(date +%s)

need=()
command -v clang++ >/dev/null || need+=(clang)
ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1 || need+=(libclang-rt-dev)
if ((${#need[@]})); then
  echo "sanitize: installing ${need[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

export CCACHE_DIR="${CCACHE_DIR:-$HOME/.cache/ccache}"
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$PWD}"
SAN="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -fsanitize=fuzzer-no-link"
if [ ! -f "$BUILD_DIR/CMakeCache.txt" ]; then
  cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
    -DCMAKE_C_FLAGS="$SAN" -DCMAKE_CXX_FLAGS="$SAN" -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g" \
    -DD3FLOW_CORE_PARTS="" -DD3FLOW_LAYERS="dataloader;evaluator;server" -DD3FLOW_SANITIZE_TESTS=ON \
    -DD3FLOW_FUZZ_SECONDS="$FUZZ_SECONDS" >/dev/null
else
  cmake "$BUILD_DIR" -DD3FLOW_FUZZ_SECONDS="$FUZZ_SECONDS" >/dev/null
fi
cmake --build "$BUILD_DIR" -j "$JOBS" --target server_service_test server_concurrency_test server_restart_test \
  server_test_serve server_fuzz_submit \
  server_fuzz_image
built=$(date +%s)
echo "sanitize: build finished in $(( built - start )) s ($BUILD_DIR)"
(cd "$BUILD_DIR" && ctest --output-on-failure -L sanitize -j "${D3FLOW_TEST_JOBS:-2}")
echo "sanitize: tests finished in $(( $(date +%s) - built )) s (total $(( $(date +%s) - start )) s)"
