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

[[noreturn]] void Bad(const std::string& msg) { throw ServiceError(Code::kInvalidArgument, msg); }

template <typename T>
std::string Str(const T& v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

// Encoded frames of one upload; the Sequence's loaders decode them on demand (worker thread).
struct UploadedFrames {
  std::vector<std::string> left, right, depth;
  double depth_scale = 1000;
};

struct ParsedHeader {
  JobSpec spec;
  std::string idempotency_key;
  double deadline_s = 0;
};

ParsedHeader ParseHeader(const v1::SubmitHeader& h, const ServerOptions& o) {
  ParsedHeader out;
  data::Sequence& seq = out.spec.sequence;
  if (h.name().empty() || h.name().size() > 256) Bad("header.name must be 1..256 bytes (got " + Str(h.name().size()) + ")");
  seq.name = h.name();
  const auto& k = h.intrinsics();
  const std::pair<const char*, double> ks[] = {{"fx", k.fx()}, {"fy", k.fy()}, {"cx", k.cx()}, {"cy", k.cy()}};
  for (const auto& kv : ks) {
    if (!(kv.second > 0) || !std::isfinite(kv.second)) {
      Bad(std::string("header.intrinsics.") + kv.first + " = " + Str(kv.second) + " must be finite and > 0");
    }
  }
  switch (h.mode()) {
    case v1::MODE_MONO: out.spec.mode = SensorMode::kMono; break;
    case v1::MODE_STEREO: out.spec.mode = SensorMode::kStereo; break;
    case v1::MODE_RGBD: out.spec.mode = SensorMode::kRgbd; break;
    default: Bad("header.mode = " + Str(int(h.mode())) + " must be MODE_MONO, MODE_STEREO or MODE_RGBD");
  }
  if (h.num_frames() < 1) Bad("header.num_frames = " + Str(h.num_frames()) + " must be >= 1");
  if (h.num_frames() > o.max_frames_per_job) {
    throw ServiceError(Code::kOutOfRange, "header.num_frames = " + Str(h.num_frames()) + " exceeds the server limit " +
                                              Str(o.max_frames_per_job));
  }
  const int n = h.num_frames();
  seq.num_frames = n;
  if (out.spec.mode == SensorMode::kStereo && !(h.baseline() > 0 && std::isfinite(h.baseline()))) {
    Bad("header.baseline = " + Str(h.baseline()) + " must be > 0 for MODE_STEREO");
  }
  seq.baseline = out.spec.mode == SensorMode::kStereo ? h.baseline() : 0.0;
  if (h.depth_scale() < 0 || !std::isfinite(h.depth_scale())) Bad("header.depth_scale = " + Str(h.depth_scale()) + " must be >= 0");
  seq.intrinsics.assign(size_t(n), data::Intrinsics{k.fx(), k.fy(), k.cx(), k.cy()});
  if (h.timestamps_size() != 0 && h.timestamps_size() != n) {
    Bad("header.timestamps has " + Str(h.timestamps_size()) + " entries, expected 0 or header.num_frames = " + Str(n));
  }
  for (int i = 0; i < n; ++i) {
    const double t = h.timestamps_size() ? h.timestamps(i) : i / 10.0;
    if (!std::isfinite(t) || (i > 0 && !(t > seq.timestamps.back()))) {
      Bad("header.timestamps[" + Str(i) + "] = " + Str(t) + " must be finite and increasing");
    }
    seq.timestamps.push_back(t);
  }
  if (h.gt_poses_size() != 0 && h.gt_poses_size() != n) {
    Bad("header.gt_poses has " + Str(h.gt_poses_size()) + " entries, expected 0 or header.num_frames = " + Str(n));
  }
  for (int i = 0; i < h.gt_poses_size(); ++i) {
    Eigen::Matrix4d T_wc;
    try {
      T_wc = FromProtoPose(h.gt_poses(i), "header.gt_poses[" + Str(i) + "]");
    } catch (const InvalidArgument& e) {
      Bad(e.what());
    }
    Eigen::Isometry3d T(T_wc);
    seq.gt_poses.push_back(data::PoseToVec7(T.inverse()));  // T_cw
  }
  for (const auto& kv : h.options()) out.spec.options[kv.first] = kv.second;
  // Evaluation options (evo semantics).
  eval::TrajectoryEvalOptions& e = out.spec.eval;
  try {
    const std::string align = h.eval().alignment().empty()
                                  ? (out.spec.mode == SensorMode::kMono ? "sim3" : "se3")
                                  : h.eval().alignment();
    e.alignment = eval::ParseAlignmentMethod(align);
    e.compute_rpe = true;
    e.rpe.delta = h.eval().rpe_delta() > 0 ? h.eval().rpe_delta() : 1.0;
    if (!h.eval().rpe_unit().empty()) e.rpe.unit = eval::ParseDeltaUnit(h.eval().rpe_unit());
    e.Validate(false);
  } catch (const InvalidArgument& ex) {
    Bad(std::string("header.eval: ") + ex.what());
  }
  if (h.deadline_seconds() < 0 || h.deadline_seconds() > o.max_job_deadline_s || !std::isfinite(h.deadline_seconds())) {
    Bad("header.deadline_seconds = " + Str(h.deadline_seconds()) + " must be in [0, " + Str(o.max_job_deadline_s) + "]");
  }
  out.deadline_s = h.deadline_seconds() > 0 ? h.deadline_seconds() : o.default_job_deadline_s;
  if (h.idempotency_key().size() > 256) Bad("header.idempotency_key must be <= 256 bytes");
  out.idempotency_key = h.idempotency_key();
  return out;
}

}  // namespace

EvaluationServiceImpl::EvaluationServiceImpl(const ServerOptions& options, std::string token, JobManager* manager,
                                             metrics::Registry* registry)
    : options_(options), token_(std::move(token)), manager_(manager), registry_(registry) {}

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
      ~Slot() { n->fetch_sub(1); }
    };
    if (uploads_.fetch_add(1) >= options_.max_concurrent_uploads) {
      uploads_.fetch_sub(1);
      throw ServiceError(Code::kResourceExhausted,
                         "too many concurrent uploads (limit " + Str(options_.max_concurrent_uploads) + ")");
    }
    Slot slot{&uploads_};
    DoSubmit(reader, response);
  });
}

void EvaluationServiceImpl::DoSubmit(grpc::ServerReader<v1::SubmitRequest>* reader, v1::Job* response) {
  v1::SubmitRequest msg;
  if (!reader->Read(&msg)) Bad("empty Submit stream: the first message must be a header");
  if (msg.payload_case() != v1::SubmitRequest::kHeader) {
    throw ServiceError(Code::kFailedPrecondition, "frame before header: the first Submit message must be a header");
  }
  ParsedHeader ph = ParseHeader(msg.header(), options_);
  // A known idempotency key answers at once with the existing job (the rest of the stream is not read).
  const std::string existing_id = manager_->FindByIdempotencyKey(ph.idempotency_key);
  if (!existing_id.empty()) {
    ToProto(manager_->Get(existing_id), response);
    return;
  }
  manager_->CheckAccepting();  // fail before the frames are sent when draining / queue full

  const int n = ph.spec.sequence.num_frames;
  const SensorMode mode = ph.spec.mode;
  auto frames = std::make_shared<UploadedFrames>();
  frames->depth_scale = msg.header().depth_scale() > 0 ? msg.header().depth_scale() : 1000.0;
  int width = 0, height = 0;
  while (reader->Read(&msg)) {
    if (msg.payload_case() != v1::SubmitRequest::kFrame) {
      throw ServiceError(Code::kFailedPrecondition, "a second header after frame " + Str(frames->left.size()));
    }
    v1::Frame* f = msg.mutable_frame();
    const int i = int(frames->left.size());
    if (i >= n) {
      throw ServiceError(Code::kOutOfRange, "frame " + Str(f->index()) + " beyond header.num_frames = " + Str(n));
    }
    if (f->index() != i) Bad("frame.index = " + Str(f->index()) + ", expected " + Str(i));
    int w = 0, h = 0;
    DecodedSize(f->left(), "frame " + Str(i) + " left", &w, &h);
    if (w > options_.max_image_width || h > options_.max_image_height) {
      throw ServiceError(Code::kOutOfRange, "frame " + Str(i) + " left is " + Str(w) + "x" + Str(h) +
                                                ", above the server limit " + Str(options_.max_image_width) + "x" +
                                                Str(options_.max_image_height));
    }
    if (i == 0) {
      width = w;
      height = h;
    } else if (w != width || h != height) {
      Bad("frame " + Str(i) + " left is " + Str(w) + "x" + Str(h) + ", frame 0 was " + Str(width) + "x" + Str(height));
    }
    if (mode == SensorMode::kStereo) {
      if (f->right().empty()) Bad("frame " + Str(i) + ": frame.right is required for MODE_STEREO");
      int rw = 0, rh = 0;
      DecodedSize(f->right(), "frame " + Str(i) + " right", &rw, &rh);
      if (rw != w || rh != h) Bad("frame " + Str(i) + " right is " + Str(rw) + "x" + Str(rh) + ", left " + Str(w) + "x" + Str(h));
      frames->right.push_back(std::move(*f->mutable_right()));
    }
    if (mode == SensorMode::kRgbd) {
      if (f->depth().empty()) Bad("frame " + Str(i) + ": frame.depth is required for MODE_RGBD");
      const data::ImageF32 d = DecodeDepth(f->depth(), frames->depth_scale, "frame " + Str(i) + " depth");
      if (d.width != w || d.height != h) Bad("frame " + Str(i) + " depth is " + Str(d.width) + "x" + Str(d.height) + ", left " + Str(w) + "x" + Str(h));
      frames->depth.push_back(std::move(*f->mutable_depth()));
    }
    frames->left.push_back(std::move(*f->mutable_left()));
  }
  if (int(frames->left.size()) != n) {
    Bad("stream ended after " + Str(frames->left.size()) + " frames, header.num_frames = " + Str(n));
  }
  data::Sequence& seq = ph.spec.sequence;
  seq.width = width;
  seq.height = height;
  seq.source_path = "upload:" + seq.name;
  seq.load_left = [frames](int i) { return DecodeRgb(frames->left[size_t(i)], "frame " + std::to_string(i) + " left"); };
  if (mode == SensorMode::kStereo) {
    seq.load_right = [frames](int i) { return DecodeRgb(frames->right[size_t(i)], "frame " + std::to_string(i) + " right"); };
  }
  if (mode == SensorMode::kRgbd) {
    seq.load_depth = [frames](int i) {
      return DecodeDepth(frames->depth[size_t(i)], frames->depth_scale, "frame " + std::to_string(i) + " depth");
    };
  }
  seq.Validate();
  bool existing = false;
  const std::string id = manager_->Submit(std::move(ph.spec), ph.idempotency_key, ph.deadline_s, &existing);
  ToProto(manager_->Get(id), response);
}

grpc::Status EvaluationServiceImpl::GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req, v1::Job* response) {
  return Handle("GetJob", ctx, [&] { ToProto(manager_->Get(req->id()), response); });
}

grpc::Status EvaluationServiceImpl::WatchJob(grpc::ServerContext* ctx, const v1::WatchJobRequest* req,
                                             grpc::ServerWriter<v1::JobUpdate>* writer) {
  return Handle("WatchJob", ctx, [&] {
    uint64_t version = 0;
    size_t sent_poses = 0;
    eval::Trajectory poses;
    // Bounded: ends when the job is final, the client goes away, or the server shuts down.
    for (;;) {
      if (ctx->IsCancelled()) throw ServiceError(Code::kCancelled, "client cancelled WatchJob");
      const JobSnapshot s = manager_->WaitForChange(req->id(), version, 0.5, req->include_poses() ? &poses : nullptr);
      if (s.version == version && !IsFinal(s.state)) continue;
      version = s.version;
      v1::JobUpdate u;
      ToProto(s, u.mutable_job());
      if (req->include_poses()) {
        // Final update: the whole trajectory; otherwise only what is new (restart when the estimate shrank).
        if (IsFinal(s.state) || poses.size() < sent_poses) sent_poses = 0;
        u.set_first_pose_index(int(sent_poses));
        AppendPoses(poses, sent_poses, u.mutable_poses());
        sent_poses = poses.size();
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
    std::shared_ptr<const JobOutcome> o = manager_->Result(req->id(), &s);
    ToProto(s, response->mutable_job());
    ToProto(*o, response);
  });
}

}  // namespace server
}  // namespace d3flow
