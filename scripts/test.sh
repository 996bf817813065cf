#!/usr/bin/env bash
# Run the CPU test suite (sets up and builds first if needed). Extra args go to ctest, e.g. -R geometry.
# Without extra args it then runs the sanitizer stage (tests/server/sanitize.sh: the torch-free server part built
# with clang -fsanitize=address,undefined into build-asan, its tests, and bounded libFuzzer runs);
# D3FLOW_SANITIZE=0 skips it, D3FLOW_FUZZ_SECONDS (60) sets the fuzzing time per target.
# GPU machine: D3FLOW_TEST_LABELS=cuda scripts/test.sh   runs only the tests labelled cuda.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${D3FLOW_BUILD_DIR:-build}"
bash scripts/setup.sh
start=$(date +%s)
(
  cd "$BUILD_DIR"
  if [ -n "${D3FLOW_TEST_LABELS:-}" ]; then
    ctest --output-on-failure -L "$D3FLOW_TEST_LABELS" -j "${D3FLOW_TEST_JOBS:-2}" "$@"
  else
    ctest --output-on-failure -LE cuda -j "${D3FLOW_TEST_JOBS:-2}" "$@"
  fi
)
echo "test: ctest finished in $(( $(date +%s) - start )) s"
if [ $# -eq 0 ] && [ -z "${D3FLOW_TEST_LABELS:-}" ] && [ "${D3FLOW_SANITIZE:-1}" != "0" ]; then
  san_start=$(date +%s)
  bash tests/server/sanitize.sh "${D3FLOW_SANITIZE_BUILD_DIR:-build-asan}"
  echo "test: sanitizer stage finished in $(( $(date +%s) - san_start )) s"
fi
