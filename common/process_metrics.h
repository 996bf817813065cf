// The standard process_* metrics of Prometheus client libraries, read from /proc/self at every scrape (Linux):
//   process_cpu_seconds_total       user + system CPU time (counter)
//   process_resident_memory_bytes   resident set size
//   process_virtual_memory_bytes    virtual memory size
//   process_open_fds                open file descriptors
//   process_max_fds                 the RLIMIT_NOFILE soft limit
//   process_start_time_seconds      start time since the Unix epoch
//   process_threads                 threads of the process
// Names follow the Prometheus client convention (no d3flow_ prefix) so standard dashboards and alerts apply.
// Torch-free, cheap (a few small /proc reads per scrape).
#pragma once

#include "common/metrics.h"

namespace d3flow {
namespace metrics {

// Registers the series and a collector refreshing them (idempotent per registry).
void RegisterProcessMetrics(Registry* registry);

// One reading of /proc/self (fields 0 when unreadable).
struct ProcessStats {
  double cpu_seconds = 0;
  double resident_bytes = 0;
  double virtual_bytes = 0;
  double open_fds = 0;
  double max_fds = 0;
  double start_time_seconds = 0;
  double threads = 0;
};
ProcessStats ReadProcessStats();

}  // namespace metrics
}  // namespace d3flow
