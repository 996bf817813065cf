// RunServeUntilSignal: `d3flow serve`'s main loop -- start the Server, wait for SIGTERM/SIGINT, drain gracefully.
#pragma once

#include <memory>
#include <string>

#include "server/job_runner.h"
#include "server/options.h"

namespace d3flow {
namespace server {

struct ServeOptions {
  ServerOptions server;
  std::string port_file;  // when set, the bound "host:port" is written here once serving (tests, scripts)
};

// Blocks SIGTERM/SIGINT in every thread, starts the server, waits for one of them, then Drain(drain_grace_s):
// running jobs finish or are cancelled after the grace period; new Submits get UNAVAILABLE meanwhile.
// Returns 0 after a clean drain, 1 when jobs had to be cancelled. Throws as Server's constructor / Start.
int RunServeUntilSignal(const ServeOptions& options, std::shared_ptr<JobRunner> runner);

}  // namespace server
}  // namespace d3flow
