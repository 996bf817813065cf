// `d3flow serve`: the gRPC evaluation service (EvaluationService + health + reflection, /metrics) until SIGTERM.
// d3flow-cli-requires: d3flow_server
#include <CLI/CLI.hpp>

#include <cstdlib>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "cli/commands.h"
#include "common/error.h"
#include "common/log.h"
#include "common/metrics.h"
#ifdef D3FLOW_OPS_AVAILABLE
#include "core/ops/device_memory.h"
#endif
#include "server/serve.h"

namespace d3flow {
namespace cli {
namespace {

struct ServeArgs {
  server::ServeOptions serve;
  std::vector<std::string> runner_settings;  // key=value
  std::string weights, device, preset, variant, net_dtype;
  bool verbose = false;
  bool memory_only = false;
};

// $D3FLOW_STATE_DIR, else $XDG_STATE_HOME/d3flow/serve, else ~/.local/state/d3flow/serve (the container sets
// D3FLOW_STATE_DIR=/var/lib/d3flow, a volume).
std::string DefaultStateDir() {
  if (const char* d = std::getenv("D3FLOW_STATE_DIR"); d && *d) return d;
  if (const char* x = std::getenv("XDG_STATE_HOME"); x && *x) return std::string(x) + "/d3flow/serve";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.local/state/d3flow/serve";
  return "d3flow-state";
}

int RunServe(ServeArgs a) {
  if (a.verbose) SetLogLevel(LogLevel::kDebug);
  if (a.memory_only) a.serve.server.state_dir.clear();
  std::map<std::string, std::string> settings;
  for (const std::string& kv : a.runner_settings) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) throw InvalidArgument(OptionError("serve", "--runner-option", kv, "key=value"));
    settings[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  if (!a.weights.empty()) settings["weights"] = a.weights;
  if (!a.device.empty()) settings["device"] = a.device;
  if (!a.variant.empty()) settings["variant"] = a.variant;
  if (!a.net_dtype.empty()) settings["net_dtype"] = a.net_dtype;
  if (!a.preset.empty()) settings["preset"] = a.preset;
  a.serve.server.Validate();
  std::string why;
  std::shared_ptr<server::JobRunner> runner = server::MakeSlamJobRunner(settings, &why);
  if (!runner) {
    D3FLOW_LOG(kWarning) << "d3flow serve: no job runner: " << why << " -- Submit answers UNAVAILABLE";
  }
  // On a CUDA device: d3flow_gpu_memory_* and d3flow_gpu_info beside the process_* series on /metrics.
  const std::string dev = settings.count("device") ? settings["device"] : "";
#ifdef D3FLOW_OPS_AVAILABLE  // a build without the core parts (-DD3FLOW_CORE_PARTS=) has no SLAM and no GPU metrics
  if (dev.rfind("cuda", 0) == 0) {
    const c10::Device d(dev);  // "cuda" | "cuda:N" (checked by the runner before this point)
    const int index = d.has_index() ? d.index() : 0;
    if (!ops::RegisterGpuMetrics(&metrics::DefaultRegistry(), index)) {
      D3FLOW_LOG(kWarning) << "d3flow serve: --device " << dev << ": no such CUDA device in this build/machine; "
                           << "no d3flow_gpu_* metrics";
    }
  }
#endif
  return server::RunServeUntilSignal(a.serve, runner);
}

Registrar reg{"serve", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<ServeArgs>();
                auto& o = a->serve.server;
                auto* sub = app.add_subcommand("serve", "Run the gRPC evaluation service (docs/service.md)");
                sub->add_option("--address", o.address, "Listen address host:port (port 0 = any free port)")
                    ->capture_default_str();
                sub->add_option("--metrics-host", o.metrics_host, "Host of the /metrics HTTP exposer")->capture_default_str();
                sub->add_option("--metrics-port", o.metrics_port, "Port of /metrics (0 = free port, -1 = off)")
                    ->capture_default_str();
                sub->add_option("--workers", o.workers, "Jobs run at once")->capture_default_str();
                sub->add_option("--queue", o.queue_capacity, "Jobs waiting at most (then RESOURCE_EXHAUSTED)")
                    ->capture_default_str();
                sub->add_option("--max-uploads", o.max_concurrent_uploads, "Concurrent Submit streams")->capture_default_str();
                sub->add_option("--max-frames", o.max_frames_per_job, "Frames per job")->capture_default_str();
                sub->add_option("--max-width", o.max_image_width, "Image width limit (px)")->capture_default_str();
                sub->add_option("--max-height", o.max_image_height, "Image height limit (px)")->capture_default_str();
                sub->add_option("--max-message-bytes", o.max_message_bytes, "gRPC receive limit per message")
                    ->capture_default_str();
                sub->add_option("--job-deadline", o.default_job_deadline_s, "Default run-time limit of a job (s)")
                    ->capture_default_str();
                sub->add_option("--max-job-deadline", o.max_job_deadline_s, "Largest deadline a header may ask (s)")
                    ->capture_default_str();
                sub->add_option("--result-ttl", o.result_ttl_s, "Keep finished jobs and results this long (s)")
                    ->capture_default_str();
                sub->add_option("--drain-grace", o.drain_grace_s, "On SIGTERM, let jobs finish this long (s)")
                    ->capture_default_str();
                o.state_dir = DefaultStateDir();
                sub->add_option("--state-dir", o.state_dir,
                                "Durable job store (jobs, results, pending uploads; SQLite) kept across restarts")
                    ->capture_default_str();
                sub->add_flag("--memory-only", a->memory_only, "No job store: jobs are lost when the process ends");
                sub->add_option("--restart-running", o.restart_running,
                                "A job running when the server died: requeue | fail")
                    ->capture_default_str();
                sub->add_option("--state-max-bytes", o.state_max_bytes,
                                "Store size cap: the oldest finished jobs are evicted above it")
                    ->capture_default_str();
                sub->add_option("--token", o.auth_token, "Require 'authorization: Bearer <token>'");
                sub->add_option("--token-file", o.auth_token_file, "Read the bearer token from this file");
                sub->add_option("--tls-cert", o.tls_cert_file, "TLS certificate chain (PEM)");
                sub->add_option("--tls-key", o.tls_key_file, "TLS private key (PEM)");
                sub->add_flag("!--no-reflection", o.enable_reflection, "Disable gRPC server reflection");
                sub->add_option("--port-file", a->serve.port_file, "Write the bound host:port here once serving");
                sub->add_option("--weights", a->weights, "Model weights for the SLAM runner (default: the runner's)");
                sub->add_option("--device", a->device, "Compute device for the SLAM runner (cpu | cuda | cuda:N); "
                                "checked at start: no visible GPU is an error naming what to check");
                sub->add_option("--variant", a->variant,
                                "What --weights must be: auto (default: as the checkpoint says) | full | df | sf; "
                                "a mismatch stops the server at start");
                sub->add_option("--net-dtype", a->net_dtype,
                                "The SLAM network's dtype: auto (default: float16 on CUDA, float32 on the CPU) | "
                                "float32 | float16 (CUDA) | bfloat16 (~1.9x faster on a CPU with AVX512-BF16; "
                                "SlamOptions::net_dtype)")
                    ->check(CLI::IsMember({"auto", "float32", "float16", "bfloat16"}));
                sub->add_option("--preset", a->preset, "Default SLAM preset (demo | tum | euroc | tartanair | eth3d)");
                sub->add_option("--runner-option", a->runner_settings, "Extra runner setting key=value (repeatable)");
                sub->add_flag("--verbose", a->verbose, "Debug logging (every failed call)");
                sub->callback([fn, a] { *fn = [a] { return RunServe(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
