// The serve loop: signals are blocked process-wide and taken with sigwait (no work in a signal handler).
#include "server/serve.h"

#include <signal.h>

#include <cstdio>
#include <fstream>

#include "common/error.h"
#include "common/log.h"
#include "server/server.h"

namespace d3flow {
namespace server {

int RunServeUntilSignal(const ServeOptions& options, std::shared_ptr<JobRunner> runner) {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  // Before any thread starts, so gRPC's and the workers' threads inherit the mask.
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  Server server(options.server, std::move(runner));
  server.Start();
  if (!options.port_file.empty()) {
    const std::string tmp = options.port_file + ".tmp";
    {
      std::ofstream f(tmp);
      if (!f) throw IoError(tmp, "cannot write the port file");
      f << server.address() << "\n";
    }
    if (std::rename(tmp.c_str(), options.port_file.c_str()) != 0) throw IoError(options.port_file, "cannot rename");
  }
  std::printf("d3flow serve: listening on %s (metrics port %d)\n", server.address().c_str(), server.metrics_port());
  std::fflush(stdout);
  int sig = 0;
  sigwait(&set, &sig);
  D3FLOW_LOG(kInfo) << "d3flow serve: " << (sig == SIGTERM ? "SIGTERM" : "SIGINT") << ", draining (grace "
                    << options.server.drain_grace_s << " s)";
  const bool clean = server.Drain(options.server.drain_grace_s);
  D3FLOW_LOG(kInfo) << "d3flow serve: stopped" << (clean ? "" : " (jobs were cancelled)");
  return clean ? 0 : 1;
}

}  // namespace server
}  // namespace d3flow
