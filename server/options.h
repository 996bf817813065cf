// ServerOptions: every knob of `d3flow serve` (address, workers, queue, limits, auth, TLS, drain, TTL, metrics),
// validated up front with messages that name the field and the violated constraint.
#pragma once

#include <string>

namespace d3flow {
namespace server {

struct ServerOptions {
  // gRPC listen address host:port; port 0 picks a free port (Server::port()).
  std::string address = "127.0.0.1:50051";
  // Prometheus /metrics HTTP exposer: host and port (-1 = off, 0 = free port).
  std::string metrics_host = "127.0.0.1";
  int metrics_port = 9464;

  int workers = 1;                 // jobs run at once (one SLAM run each)
  int queue_capacity = 8;          // jobs waiting for a worker; Submit beyond it -> RESOURCE_EXHAUSTED
  int max_concurrent_uploads = 4;  // Submit streams open at once; more -> RESOURCE_EXHAUSTED
  int max_frames_per_job = 2000;   // header.num_frames limit -> OUT_OF_RANGE
  int max_image_width = 2048;      // decoded image size limit -> OUT_OF_RANGE
  int max_image_height = 2048;
  int max_message_bytes = 8 << 20;  // gRPC receive limit per message (one frame); never unlimited
  double default_job_deadline_s = 1800;  // run-time limit of a job when the header gives none
  double max_job_deadline_s = 7200;      // header.deadline_seconds above it -> INVALID_ARGUMENT
  double result_ttl_s = 3600;      // finished jobs (and their results, idempotency keys) are kept this long
  double drain_grace_s = 30;       // on SIGTERM: running/queued jobs get this long, then they are cancelled

  // Durable job store (server/job_store.h): "" = jobs live in memory only (lost with the process). Otherwise job
  // records, results and the uploads of unfinished jobs are kept in this directory and restored at start.
  std::string state_dir;
  // A job that was running when the server died: "requeue" (runs again from its stored upload) or "fail"
  // (FAILED, UNAVAILABLE, with the reason).
  std::string restart_running = "requeue";
  // Size cap of the store (results of finished jobs + uploads of unfinished ones, in bytes): above it the oldest
  // finished jobs are evicted (as if their TTL had passed).
  double state_max_bytes = 4.0 * (1 << 30);

  // Bearer token: when non-empty every EvaluationService call needs `authorization: Bearer <token>`
  // (health and reflection stay open for probes). Read from token_file when that is set.
  std::string auth_token;
  std::string auth_token_file;
  // TLS: both PEM files, or neither (plaintext; fine on loopback / behind a mesh).
  std::string tls_cert_file;
  std::string tls_key_file;
  bool enable_reflection = true;

  // Throws d3flow::InvalidArgument "Invalid configuration. ServerOptions::<field> = <v>. Violated constraint: …".
  void Validate() const;
};

}  // namespace server
}  // namespace d3flow
