#!/usr/bin/env bash
# The long soak (outside CI): server/soak_test for D3FLOW_SOAK_SECONDS (default 600) with D3FLOW_SOAK_CLIENTS
# clients (default 6) and D3FLOW_SOAK_RESTARTS kill -9 restarts (default 3), failing when the server's RSS grows
# more than D3FLOW_SOAK_RSS_GROWTH_MAX (default 0.25 = 25 %) after warm-up. The CI version is the same test with
# its defaults (25 s, 4 clients, 1 restart; ctest -R server/soak_test).
# Usage: tests/server/soak.sh [build dir, default build]
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR="${1:-build}"
export D3FLOW_SOAK_SECONDS="${D3FLOW_SOAK_SECONDS:-600}"
export D3FLOW_SOAK_CLIENTS="${D3FLOW_SOAK_CLIENTS:-6}"
export D3FLOW_SOAK_RESTARTS="${D3FLOW_SOAK_RESTARTS:-3}"
export D3FLOW_SOAK_RSS_GROWTH_MAX="${D3FLOW_SOAK_RSS_GROWTH_MAX:-0.25}"
cmake --build "$BUILD_DIR" -j "${D3FLOW_JOBS:-2}" --target server_soak_test server_test_serve
log="$BUILD_DIR/soak.log"
rc=0
"$BUILD_DIR/tests/server/server_soak_test" >"$log" 2>&1 || rc=$?
grep -E '^soak:|OK \]|FAILED|PASSED|Failure|Expected|Which is' "$log" || true
echo "soak.sh: exit $rc (full log: $log)"
exit $rc
