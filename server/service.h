// EvaluationServiceImpl: the d3flow.v1.EvaluationService handlers (sync gRPC API) on top of JobManager:
// upload assembly and validation, bearer-token auth, status-code mapping, d3flow_eval_requests_total.
// Every handler catches every exception (a handler never throws into gRPC).
#pragma once

#include <atomic>
#include <string>

#include "common/metrics.h"
#include "d3flow/v1/evaluation.grpc.pb.h"
#include "server/job_manager.h"
#include "server/options.h"

namespace d3flow {
namespace server {

class EvaluationServiceImpl final : public v1::EvaluationService::Service {
 public:
  // token: "" = no auth. manager and registry outlive the service.
  EvaluationServiceImpl(const ServerOptions& options, std::string token, JobManager* manager,
                        metrics::Registry* registry);

  grpc::Status Submit(grpc::ServerContext* ctx, grpc::ServerReader<v1::SubmitRequest>* reader,
                      v1::Job* response) override;
  grpc::Status GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req, v1::Job* response) override;
  grpc::Status WatchJob(grpc::ServerContext* ctx, const v1::WatchJobRequest* req,
                        grpc::ServerWriter<v1::JobUpdate>* writer) override;
  grpc::Status CancelJob(grpc::ServerContext* ctx, const v1::CancelJobRequest* req, v1::Job* response) override;
  grpc::Status ListJobs(grpc::ServerContext* ctx, const v1::ListJobsRequest* req,
                        v1::ListJobsResponse* response) override;
  grpc::Status GetResult(grpc::ServerContext* ctx, const v1::GetResultRequest* req, v1::Result* response) override;

 private:
  template <typename Fn>
  grpc::Status Handle(const char* method, grpc::ServerContext* ctx, Fn&& fn);
  void Authenticate(grpc::ServerContext* ctx) const;
  void DoSubmit(grpc::ServerReader<v1::SubmitRequest>* reader, v1::Job* response);

  const ServerOptions options_;
  const std::string token_;
  JobManager* manager_;
  metrics::Registry* registry_;
  std::atomic<int> uploads_{0};
  metrics::Gauge* uploads_gauge_ = nullptr;  // d3flow_eval_uploads_active
};

}  // namespace server
}  // namespace d3flow
