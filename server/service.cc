// EvaluationService handlers: validation of uploads (field-naming INVALID_ARGUMENT), limits, auth, metrics.
#include "server/service.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>
#include <thread>

#include "common/error.h"
#include "common/log.h"
#include "server/convert.h"
#include "server/image_codec.h"
#include "server/job_store.h"
#include "server/status.h"
#include "server/upload.h"
#include "server/upload_spool.h"

namespace d3flow {
namespace server {
namespace {

grpc::StatusCode ToGrpc(Code c) {
  switch (c) {
    case Code::kOk: return grpc::StatusCode::OK;
    case Code::kCancelled: return grpc::StatusCode::CANCELLED;
    case Code::kInvalidArgument: return grpc::StatusCode::INVALID_ARGUMENT;
    case Code::kDeadlineExceeded: return grpc::StatusCode::DEADLINE_EXCEEDED;
    case Code::kNotFound: return grpc::StatusCode::NOT_FOUND;
    case Code::kFailedPrecondition: return grpc::StatusCode::FAILED_PRECONDITION;
    case Code::kOutOfRange: return grpc::StatusCode::OUT_OF_RANGE;
    case Code::kResourceExhausted: return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case Code::kUnavailable: return grpc::StatusCode::UNAVAILABLE;
    case Code::kUnauthenticated: return grpc::StatusCode::UNAUTHENTICATED;
    case Code::kInternal: return grpc::StatusCode::INTERNAL;
  }
  return grpc::StatusCode::UNKNOWN;
}

const char* GrpcCodeName(grpc::StatusCode c) {
  switch (c) {
    case grpc::StatusCode::OK: return "OK";
    case grpc::StatusCode::CANCELLED: return "CANCELLED";
    case grpc::StatusCode::INVALID_ARGUMENT: return "INVALID_ARGUMENT";
    case grpc::StatusCode::DEADLINE_EXCEEDED: return "DEADLINE_EXCEEDED";
    case grpc::StatusCode::NOT_FOUND: return "NOT_FOUND";
    case grpc::StatusCode::FAILED_PRECONDITION: return "FAILED_PRECONDITION";
    case grpc::StatusCode::OUT_OF_RANGE: return "OUT_OF_RANGE";
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return "RESOURCE_EXHAUSTED";
    case grpc::StatusCode::UNAVAILABLE: return "UNAVAILABLE";
    case grpc::StatusCode::UNAUTHENTICATED: return "UNAUTHENTICATED";
    case grpc::StatusCode::INTERNAL: return "INTERNAL";
    default: return "UNKNOWN";
  }
}

}  // namespace

EvaluationServiceImpl::EvaluationServiceImpl(const ServerOptions& options, std::string token, JobManager* manager,
                                             metrics::Registry* registry)
    : options_(options), token_(std::move(token)), manager_(manager), registry_(registry) {
  uploads_gauge_ = registry_->GetGauge("d3flow_eval_uploads_active", "Submit streams being received now");
}

void EvaluationServiceImpl::Authenticate(grpc::ServerContext* ctx) const {
  if (token_.empty()) return;
  const auto& md = ctx->client_metadata();
  auto it = md.find("authorization");
  if (it == md.end()) throw ServiceError(Code::kUnauthenticated, "missing 'authorization: Bearer <token>' metadata");
  const std::string value(it->second.data(), it->second.size());
  const std::string expected = "Bearer " + token_;
  // Constant-time comparison (length leaks, content does not).
  unsigned diff = value.size() == expected.size() ? 0u : 1u;
  for (size_t i = 0; i < std::min(value.size(), expected.size()); ++i) diff |= unsigned(value[i] ^ expected[i]);
  if (diff != 0) throw ServiceError(Code::kUnauthenticated, "invalid bearer token");
}

template <typename Fn>
grpc::Status EvaluationServiceImpl::Handle(const char* method, grpc::ServerContext* ctx, Fn&& fn) {
  grpc::Status status;
  try {
    Authenticate(ctx);
    fn();
  } catch (const ServiceError& e) {
    status = grpc::Status(ToGrpc(e.code()), e.what());
  } catch (const InvalidArgument& e) {
    status = grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, e.what());
  } catch (const std::exception& e) {
    D3FLOW_LOG(kError) << method << ": internal error: " << e.what();
    status = grpc::Status(grpc::StatusCode::INTERNAL, std::string("internal error: ") + e.what());
  } catch (...) {
    status = grpc::Status(grpc::StatusCode::INTERNAL, "internal error: unknown exception");
  }
  // A client that went away (cancelled, disconnected) mid-call: whatever the handler saw (e.g. a short upload)
  // is the consequence, not the cause.
  if (!status.ok() && ctx->IsCancelled()) {
    status = grpc::Status(grpc::StatusCode::CANCELLED, "client cancelled or disconnected: " + status.error_message());
  }
  try {
    registry_
        ->GetCounter("d3flow_eval_requests_total", "EvaluationService calls by method and status code",
                     {{"method", method}, {"code", GrpcCodeName(status.error_code())}})
        ->Inc();
  } catch (...) {
  }
  if (!status.ok()) {
    D3FLOW_LOG(kDebug) << method << " -> " << GrpcCodeName(status.error_code()) << ": " << status.error_message();
  }
  return status;
}

grpc::Status EvaluationServiceImpl::Submit(grpc::ServerContext* ctx, grpc::ServerReader<v1::SubmitRequest>* reader,
                                           v1::Job* response) {
  return Handle("Submit", ctx, [&] {
    struct Slot {
      std::atomic<int>* n;
      metrics::Gauge* gauge;
      ~Slot() {
        n->fetch_sub(1);
        gauge->Add(-1);
      }
    };
    if (uploads_.fetch_add(1) >= options_.max_concurrent_uploads) {
      uploads_.fetch_sub(1);
      throw ServiceError(Code::kResourceExhausted,
                         "too many concurrent uploads (limit " + Str(options_.max_concurrent_uploads) + ")");
    }
    uploads_gauge_->Add(1);
    Slot slot{&uploads_, uploads_gauge_};
    DoSubmit(reader, response);
  });
}

void EvaluationServiceImpl::DoSubmit(grpc::ServerReader<v1::SubmitRequest>* reader, v1::Job* response) {
  v1::SubmitRequest msg;
  if (!reader->Read(&msg)) Bad("empty Submit stream: the first message must be a header");
  UploadAssembler upload(msg, options_);
  // A known idempotency key answers at once with the existing job (the rest of the stream is not read).
  const std::string existing_id = manager_->FindByIdempotencyKey(upload.header().idempotency_key);
  if (!existing_id.empty()) {
    ToProto(manager_->Get(existing_id), response);
    return;
  }
  manager_->CheckAccepting();  // fail before the frames are sent when draining / queue full
  // Durable store: the stream is spooled to disk as it arrives (a cut-off stream leaves only a tmp file, deleted
  // by the spool's destructor or at the next start), fsynced before the job is recorded.
  std::unique_ptr<UploadSpool> spool;
  if (JobStore* store = manager_->store()) {
    spool = std::make_unique<UploadSpool>(store->NewUploadPath());
    spool->Append(msg);
  }
  const std::string header_bytes = msg.header().SerializeAsString();
  while (reader->Read(&msg)) {
    if (spool) spool->Append(msg);
    upload.Add(&msg);
  }
  ParsedHeader ph = upload.Finish();
  SpooledUpload spooled;
  if (spool) {
    spool->Commit();
    spooled.path = spool->path();
    spooled.bytes = spool->bytes();
    spooled.header = header_bytes;
  }
  bool existing = false;
  const std::string id = manager_->Submit(std::move(ph.spec), ph.idempotency_key, ph.deadline_s, &existing,
                                          spool ? &spooled : nullptr);
  if (spool && spooled.taken) spool->Release();
  ToProto(manager_->Get(id), response);
}

grpc::Status EvaluationServiceImpl::GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req, v1::Job* response) {
  return Handle("GetJob", ctx, [&] { ToProto(manager_->Get(req->id()), response); });
}

grpc::Status EvaluationServiceImpl::WatchJob(grpc::ServerContext* ctx, const v1::WatchJobRequest* req,
                                             grpc::ServerWriter<v1::JobUpdate>* writer) {
  return Handle("WatchJob", ctx, [&] {
    uint64_t version = 0;
    eval::Trajectory poses, sent;  // the estimate now, and what the client holds
    // Bounded: ends when the job is final, the client goes away, or the server shuts down.
    for (;;) {
      if (ctx->IsCancelled()) throw ServiceError(Code::kCancelled, "client cancelled WatchJob");
      const JobSnapshot s = manager_->WaitForChange(req->id(), version, 0.5, req->include_poses() ? &poses : nullptr);
      if (s.version == version && !IsFinal(s.state)) continue;
      version = s.version;
      v1::JobUpdate u;
      ToProto(s, u.mutable_job());
      if (req->include_poses()) {
        // Final update: the whole trajectory; otherwise from the first pose that is new or has moved.
        size_t first = 0;
        if (!IsFinal(s.state)) {
          first = std::min(sent.size(), poses.size());
          for (size_t k = 0; k < first; ++k) {
            if (poses.timestamps[k] != sent.timestamps[k] || poses.poses[k] != sent.poses[k]) {
              first = k;
              break;
            }
          }
        }
        u.set_first_pose_index(int(first));
        AppendPoses(poses, first, u.mutable_poses());
        sent = poses;
      }
      if (!writer->Write(u)) throw ServiceError(Code::kCancelled, "client went away");
      if (IsFinal(s.state)) return;
    }
  });
}

grpc::Status EvaluationServiceImpl::CancelJob(grpc::ServerContext* ctx, const v1::CancelJobRequest* req,
                                              v1::Job* response) {
  return Handle("CancelJob", ctx, [&] { ToProto(manager_->Cancel(req->id()), response); });
}

grpc::Status EvaluationServiceImpl::ListJobs(grpc::ServerContext* ctx, const v1::ListJobsRequest* req,
                                             v1::ListJobsResponse* response) {
  return Handle("ListJobs", ctx, [&] {
    if (req->page_size() < 0) Bad("page_size = " + Str(req->page_size()) + " must be >= 0");
    const size_t limit = req->page_size() == 0 ? 100 : size_t(std::min(req->page_size(), 1000));
    JobState filter = FromProto(req->state());
    const auto jobs = manager_->List(limit, req->state() == v1::JOB_STATE_UNSPECIFIED ? nullptr : &filter);
    for (const JobSnapshot& s : jobs) ToProto(s, response->add_jobs());
  });
}

grpc::Status EvaluationServiceImpl::GetResult(grpc::ServerContext* ctx, const v1::GetResultRequest* req,
                                              v1::Result* response) {
  return Handle("GetResult", ctx, [&] {
    JobSnapshot s;
    const JobResult r = manager_->Result(req->id(), &s);
    if (r.encoded) {
      if (!response->ParseFromString(*r.encoded)) {
        throw ServiceError(Code::kInternal, "the stored result of job '" + req->id() + "' does not parse");
      }
    } else {
      ToProto(*r.outcome, response);
    }
    ToProto(s, response->mutable_job());
  });
}

}  // namespace server
}  // namespace d3flow
