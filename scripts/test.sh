#!/usr/bin/env bash
# Run the CPU test suite (sets up and builds first if needed). Extra args go to ctest, e.g. -R geometry.
# GPU machine: D3FLOW_TEST_LABELS=cuda scripts/test.sh   runs only the tests labelled cuda.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR="${D3FLOW_BUILD_DIR:-build}"
bash scripts/setup.sh
start=$(date +%s)
cd "$BUILD_DIR"
if [ -n "${D3FLOW_TEST_LABELS:-}" ]; then
  ctest --output-on-failure -L "$D3FLOW_TEST_LABELS" -j "${D3FLOW_TEST_JOBS:-2}" "$@"
else
  ctest --output-on-failure -LE cuda -j "${D3FLOW_TEST_JOBS:-2}" "$@"
fi
echo "test: ctest finished in $(( $(date +%s) - start )) s"
