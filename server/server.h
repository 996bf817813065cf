// Server: the gRPC server of `d3flow serve` -- EvaluationService + grpc.health.v1.Health + reflection, TLS,
// limits, the job manager and the /metrics exposer -- with Start / Drain / Shutdown. gRPC stays out of this
// header (pimpl) so the CLI compiles quickly.
#pragma once

#include <memory>
#include <string>

#include "common/metrics.h"
#include "server/job_runner.h"
#include "server/options.h"

namespace d3flow {
namespace server {

class JobManager;

class Server {
 public:
  // runner may be null (every Submit answers UNAVAILABLE: no model). registry: null = metrics::DefaultRegistry().
  // Throws InvalidArgument (options), IoError (unreadable token/TLS file, cannot bind the metrics port).
  Server(const ServerOptions& options, std::shared_ptr<JobRunner> runner, metrics::Registry* registry = nullptr);
  ~Server();  // Shutdown(0) if still running
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Binds and starts serving. Throws IoError naming the address when it cannot bind.
  void Start();
  int port() const;          // the bound gRPC port (after Start)
  int metrics_port() const;  // -1 when the exposer is off
  std::string address() const;  // host:bound-port

  // Graceful drain (SIGTERM): health -> NOT_SERVING, Submit -> UNAVAILABLE; queued and running jobs get
  // grace_s to finish, then they are cancelled; then the gRPC server shuts down (open streams end).
  // Returns true when every job finished within the grace period.
  bool Drain(double grace_s);
  // Immediate stop: cancels jobs, shuts the gRPC server down.
  void Shutdown();

  JobManager& jobs();
  metrics::Registry& registry();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace server
}  // namespace d3flow
