// process_* from /proc/self/stat, /proc/self/fd, /proc/stat (btime) and getrlimit.
#include "common/process_metrics.h"

#include <dirent.h>
#include <sys/resource.h>
#include <unistd.h>

#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

namespace d3flow {
namespace metrics {
namespace {

double BootTimeSeconds() {
  std::ifstream f("/proc/stat");
  std::string key;
  double v = 0;
  while (f >> key) {
    if (key == "btime") {
      f >> v;
      return v;
    }
    f.ignore(1 << 20, '\n');
  }
  return 0;
}

}  // namespace

ProcessStats ReadProcessStats() {
  ProcessStats s;
  const double ticks = double(::sysconf(_SC_CLK_TCK));
  const double page = double(::sysconf(_SC_PAGESIZE));
  {
    std::ifstream f("/proc/self/stat");
    std::string line;
    std::getline(f, line);
    // The command name (field 2) is in parentheses and may hold spaces: fields after the last ')'.
    const auto close = line.rfind(')');
    if (close != std::string::npos) {
      std::istringstream in(line.substr(close + 2));
      std::vector<std::string> v;
      std::string tok;
      while (in >> tok) v.push_back(tok);
      // v[0] = field 3 (state); field n is v[n - 3].
      auto field = [&](int n) { return size_t(n - 3) < v.size() ? std::stod(v[size_t(n - 3)]) : 0.0; };
      if (v.size() > 21 && ticks > 0) {
        s.cpu_seconds = (field(14) + field(15)) / ticks;
        s.threads = field(20);
        s.start_time_seconds = BootTimeSeconds() + field(22) / ticks;
        s.virtual_bytes = field(23);
        s.resident_bytes = field(24) * page;
      }
    }
  }
  if (DIR* d = ::opendir("/proc/self/fd")) {
    int n = 0;
    while (dirent* e = ::readdir(d)) {
      if (e->d_name[0] != '.') ++n;
    }
    ::closedir(d);
    s.open_fds = double(n - 1);  // not the descriptor opendir itself holds
  }
  rlimit rl{};
  if (::getrlimit(RLIMIT_NOFILE, &rl) == 0) s.max_fds = rl.rlim_cur == RLIM_INFINITY ? 0 : double(rl.rlim_cur);
  return s;
}

void RegisterProcessMetrics(Registry* registry) {
  Counter* cpu = registry->GetCounter("process_cpu_seconds_total", "Total user and system CPU time spent in seconds");
  Gauge* rss = registry->GetGauge("process_resident_memory_bytes", "Resident memory size in bytes");
  Gauge* vms = registry->GetGauge("process_virtual_memory_bytes", "Virtual memory size in bytes");
  Gauge* fds = registry->GetGauge("process_open_fds", "Number of open file descriptors");
  Gauge* max_fds = registry->GetGauge("process_max_fds", "Maximum number of open file descriptors");
  Gauge* start = registry->GetGauge("process_start_time_seconds", "Start time of the process since unix epoch in seconds");
  Gauge* threads = registry->GetGauge("process_threads", "Number of OS threads in the process");
  auto refresh = [=] {
    const ProcessStats s = ReadProcessStats();
    // The counter only goes up: add what the kernel counted since the last scrape.
    const double delta = s.cpu_seconds - cpu->Value();
    if (delta > 0) cpu->Inc(delta);
    rss->Set(s.resident_bytes);
    vms->Set(s.virtual_bytes);
    fds->Set(s.open_fds);
    max_fds->Set(s.max_fds);
    start->Set(s.start_time_seconds);
    threads->Set(s.threads);
  };
  refresh();
  registry->AddCollector("process", refresh);
}

}  // namespace metrics
}  // namespace d3flow
