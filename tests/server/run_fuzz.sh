#!/usr/bin/env bash
# Bounded libFuzzer run: run_fuzz.sh <fuzzer> <seconds> <work corpus dir> <seed corpus dir>
# Fails on any finding (crash, sanitizer report, leak, timeout, OOM); prints the executions made.
set -euo pipefail
fuzzer="$1"; seconds="$2"; work="$3"; seeds="$4"
mkdir -p "$work"
artifacts="$work/../$(basename "$fuzzer")_artifacts/"
mkdir -p "$artifacts"
log="$work/../$(basename "$fuzzer").log"
set +e
"$fuzzer" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len=8192 -print_final_stats=1 \
  -artifact_prefix="$artifacts" "$work" "$seeds" >"$log" 2>&1
rc=$?
set -e
grep -E "^(INFO: seed corpus|stat::number_of_executed_units|stat::new_units_added|stat::peak_rss_mb|Done )" "$log" || true
if [ $rc -ne 0 ]; then
  tail -60 "$log"
  echo "run_fuzz: $(basename "$fuzzer") found a problem (rc $rc); reproducer in $artifacts"
  exit 1
fi
echo "run_fuzz: $(basename "$fuzzer") ran ${seconds} s without a finding"
