// Server: builds the grpc::Server (credentials, limits, health, reflection) around the service and job manager.
#include "server/server.h"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>

#include <chrono>
#include <fstream>
#include <sstream>

#include "common/error.h"
#include "common/log.h"
#include "d3flow/version.h"
#include "common/process_metrics.h"
#include "server/job_manager.h"
#include "server/job_store.h"
#include "server/service.h"
#include "server/upload_spool.h"

namespace d3flow {
namespace server {
namespace {

std::string ReadFile(const std::string& path, const std::string& what) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot read " + what);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string Trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  return s;
}

}  // namespace

struct Server::Impl {
  ServerOptions options;
  std::shared_ptr<JobRunner> runner;
  metrics::Registry* registry = nullptr;
  std::string token;
  std::unique_ptr<JobStore> store;  // declared before the manager: destroyed after it
  std::unique_ptr<JobManager> manager;
  std::unique_ptr<EvaluationServiceImpl> service;
  std::unique_ptr<grpc::Server> grpc_server;
  std::unique_ptr<metrics::MetricsServer> metrics_server;
  int port = 0;
  bool stopped = false;
};

Server::Server(const ServerOptions& options, std::shared_ptr<JobRunner> runner, metrics::Registry* registry)
    : impl_(new Impl) {
  options.Validate();
  impl_->options = options;
  impl_->runner = std::move(runner);
  impl_->registry = registry ? registry : &metrics::DefaultRegistry();
  impl_->token = options.auth_token;
  if (!options.auth_token_file.empty()) {
    impl_->token = Trim(ReadFile(options.auth_token_file, "the auth token file"));
    if (impl_->token.empty()) throw InvalidArgument(options.auth_token_file + ": auth token file is empty");
  }
  impl_->registry->GetGauge("d3flow_build_info", "Build of the running server (value 1)", {{"version", D3FLOW_VERSION}})
      ->Set(1);
  metrics::RegisterProcessMetrics(impl_->registry);
  SpecLoader loader;
  if (!options.state_dir.empty()) {
    impl_->store = JobStore::Open(options.state_dir);  // IoError naming the file: no silent empty state
    loader = [options](const std::string& path) { return ReplayUpload(path, options).spec; };
  }
  impl_->manager = std::make_unique<JobManager>(options, impl_->runner, impl_->registry, impl_->store.get(), loader);
  impl_->service = std::make_unique<EvaluationServiceImpl>(options, impl_->token, impl_->manager.get(), impl_->registry);
}

Server::~Server() {
  try {
    Shutdown();
  } catch (...) {
  }
}

void Server::Start() {
  const ServerOptions& o = impl_->options;
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (!o.tls_cert_file.empty()) {
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({ReadFile(o.tls_key_file, "the TLS key"), ReadFile(o.tls_cert_file, "the TLS certificate")});
    creds = grpc::SslServerCredentials(ssl);
  } else {
    creds = grpc::InsecureServerCredentials();
  }
  grpc::EnableDefaultHealthCheckService(true);
  if (o.enable_reflection) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(o.address, creds, &impl_->port);
  builder.RegisterService(impl_->service.get());
  builder.SetMaxReceiveMessageSize(o.max_message_bytes);
  builder.SetMaxSendMessageSize(64 << 20);  // results of long sequences; the client sets the same receive limit
  impl_->grpc_server = builder.BuildAndStart();
  if (!impl_->grpc_server || impl_->port == 0) throw IoError(o.address, "cannot listen (address in use or invalid)");
  impl_->grpc_server->GetHealthCheckService()->SetServingStatus(true);
  impl_->grpc_server->GetHealthCheckService()->SetServingStatus("d3flow.v1.EvaluationService",
                                                                static_cast<bool>(impl_->runner));
  if (o.metrics_port >= 0) {
    impl_->metrics_server = std::make_unique<metrics::MetricsServer>(impl_->registry, o.metrics_host, o.metrics_port);
  }
  D3FLOW_LOG(kInfo) << "d3flow serve: listening on " << address() << (o.tls_cert_file.empty() ? " (plaintext)" : " (TLS)")
                    << (impl_->token.empty() ? "" : ", bearer-token auth")
                    << (impl_->store ? ", job store " + impl_->store->db_path() : std::string(", jobs in memory only"))
                    << ", runner "
                    << (impl_->runner ? impl_->runner->Name() : std::string("none"))
                    << (impl_->metrics_server ? ", metrics on http://" + o.metrics_host + ":" +
                                                    std::to_string(impl_->metrics_server->port()) + "/metrics"
                                              : std::string());
}

int Server::port() const { return impl_->port; }
int Server::metrics_port() const { return impl_->metrics_server ? impl_->metrics_server->port() : -1; }

std::string Server::address() const {
  const std::string& a = impl_->options.address;
  return a.substr(0, a.rfind(':')) + ":" + std::to_string(impl_->port);
}

bool Server::Drain(double grace_s) {
  if (impl_->stopped) return true;
  impl_->manager->BeginDrain();
  if (impl_->grpc_server) impl_->grpc_server->GetHealthCheckService()->SetServingStatus(false);
  const bool idle = impl_->manager->WaitIdle(grace_s);
  if (!idle) {
    D3FLOW_LOG(kWarning) << "drain: grace period of " << grace_s << " s over, cancelling the remaining jobs";
    impl_->manager->CancelAll("server draining: grace period over", 30.0, impl_->store != nullptr);
  }
  Shutdown();
  return idle;
}

void Server::Shutdown() {
  if (impl_->stopped) return;
  impl_->stopped = true;
  impl_->manager->BeginDrain();
  impl_->manager->CancelAll("server shutting down", 30.0, impl_->store != nullptr);
  if (impl_->grpc_server) {
    impl_->grpc_server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(5));
    impl_->grpc_server->Wait();
  }
  impl_->metrics_server.reset();
}

JobManager& Server::jobs() { return *impl_->manager; }
metrics::Registry& Server::registry() { return *impl_->registry; }

}  // namespace server
}  // namespace d3flow
