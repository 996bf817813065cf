// EvaluationClient over the generated stubs.
#include "server/client.h"

#include <grpcpp/grpcpp.h>

#include <Eigen/Geometry>

#include <algorithm>
#include <chrono>
#include <deque>
#include <fstream>
#include <future>
#include <sstream>
#include <thread>

#include "common/error.h"
#include "d3flow/v1/evaluation.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "server/convert.h"
#include "server/image_codec.h"

namespace d3flow {
namespace server {
namespace {

Code FromGrpc(grpc::StatusCode c) {
  switch (c) {
    case grpc::StatusCode::OK: return Code::kOk;
    case grpc::StatusCode::CANCELLED: return Code::kCancelled;
    case grpc::StatusCode::INVALID_ARGUMENT: return Code::kInvalidArgument;
    case grpc::StatusCode::DEADLINE_EXCEEDED: return Code::kDeadlineExceeded;
    case grpc::StatusCode::NOT_FOUND: return Code::kNotFound;
    case grpc::StatusCode::FAILED_PRECONDITION: return Code::kFailedPrecondition;
    case grpc::StatusCode::OUT_OF_RANGE: return Code::kOutOfRange;
    case grpc::StatusCode::RESOURCE_EXHAUSTED: return Code::kResourceExhausted;
    case grpc::StatusCode::UNAVAILABLE: return Code::kUnavailable;
    case grpc::StatusCode::UNAUTHENTICATED: return Code::kUnauthenticated;
    default: return Code::kInternal;
  }
}

void Check(const grpc::Status& s, const std::string& what) {
  if (!s.ok()) {
    const Code c = FromGrpc(s.error_code());
    throw ServiceError(c, what + ": " + CodeName(c) + ": " + s.error_message());
  }
}

}  // namespace

void ClientOptions::Validate() const {
  D3FLOW_CHECK_OPTION(target.find(':') != std::string::npos, "ClientOptions", "target", target);
  D3FLOW_CHECK_OPTION(timeout_s > 0, "ClientOptions", "timeout_s", std::to_string(timeout_s));
}

const ClientMetric* ClientResult::Find(const std::string& name) const {
  for (const auto& m : metrics) {
    if (m.name == name) return &m;
  }
  return nullptr;
}

struct EvaluationClient::Impl {
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<v1::EvaluationService::Stub> stub;
  std::unique_ptr<grpc::health::v1::Health::Stub> health;

  void Prepare(grpc::ClientContext* ctx, double timeout_s) const {
    if (!options.token.empty()) ctx->AddMetadata("authorization", "Bearer " + options.token);
    ctx->set_deadline(std::chrono::system_clock::now() +
                      std::chrono::milliseconds(int64_t(timeout_s * 1000)));
  }
};

EvaluationClient::EvaluationClient(const ClientOptions& options) : impl_(new Impl) {
  options.Validate();
  impl_->options = options;
  std::shared_ptr<grpc::ChannelCredentials> creds;
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  if (!options.ca_file.empty()) {
    std::ifstream f(options.ca_file, std::ios::binary);
    if (!f) throw IoError(options.ca_file, "cannot read the CA certificate");
    std::ostringstream s;
    s << f.rdbuf();
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = s.str();
    creds = grpc::SslCredentials(ssl);
    if (!options.tls_server_name.empty()) args.SetSslTargetNameOverride(options.tls_server_name);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  impl_->channel = grpc::CreateCustomChannel(options.target, creds, args);
  impl_->stub = v1::EvaluationService::NewStub(impl_->channel);
  impl_->health = grpc::health::v1::Health::NewStub(impl_->channel);
}

EvaluationClient::~EvaluationClient() = default;

std::string EvaluationClient::Health(const std::string& service) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, 10);
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  grpc::health::v1::HealthCheckResponse resp;
  Check(impl_->health->Check(&ctx, req, &resp), "Health.Check");
  return grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status());
}

JobSnapshot EvaluationClient::Submit(const data::Sequence& seq, const SubmitSpec& spec,
                                     const std::function<void(int, int)>& on_frame) {
  seq.Validate();
  const int n = spec.max_frames > 0 ? std::min(spec.max_frames, seq.num_frames) : seq.num_frames;
  if (n < 1) throw InvalidArgument(seq.name + ": no frames to submit");
  if (spec.mode == slam::Mode::kStereo && !seq.has_right()) {
    throw InvalidArgument(seq.source_path + ": --mode stereo needs right images, the sequence has none");
  }
  if (spec.mode == slam::Mode::kRgbd && !seq.has_depth()) {
    throw InvalidArgument(seq.source_path + ": --mode rgbd needs depth maps, the sequence has none");
  }
  v1::SubmitRequest req;
  v1::SubmitHeader* h = req.mutable_header();
  h->set_name(seq.name.empty() ? "sequence" : seq.name);
  const data::Intrinsics& K = seq.intrinsics.front();
  h->mutable_intrinsics()->set_fx(K.fx);
  h->mutable_intrinsics()->set_fy(K.fy);
  h->mutable_intrinsics()->set_cx(K.cx);
  h->mutable_intrinsics()->set_cy(K.cy);
  h->set_mode(ToProto(spec.mode));
  h->set_num_frames(n);
  h->set_baseline(seq.baseline);
  h->set_depth_scale(spec.depth_scale);
  for (int i = 0; i < n; ++i) h->add_timestamps(seq.timestamps[size_t(i)]);
  if (spec.send_ground_truth && seq.has_gt_poses()) {
    for (int i = 0; i < n; ++i) {
      const Eigen::Isometry3d T_cw = geo::PoseFromVec7(seq.gt_poses[size_t(i)]);
      *h->add_gt_poses() = ToProtoPose(seq.timestamps[size_t(i)], T_cw.inverse().matrix());
    }
  }
  h->mutable_eval()->set_alignment(spec.alignment);
  h->mutable_eval()->set_rpe_delta(spec.rpe_delta);
  for (const auto& kv : spec.options) (*h->mutable_options())[kv.first] = kv.second;
  h->set_idempotency_key(spec.idempotency_key);
  h->set_deadline_seconds(spec.deadline_s);

  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, impl_->options.timeout_s);
  v1::Job job;
  auto writer = impl_->stub->Submit(&ctx, &job);
  // A Write that fails means the server already answered (error, or a known idempotency key): Finish says which.
  // Each frame is read, decoded and PNG-encoded by one of up to 8 threads, a few frames ahead of the stream, and
  // written in order: done on the calling thread, this was the upload's speed limit (22 frames/s for 640x480
  // TUM frames with the stb codec; 14 s of a 73 s GPU job, H100, session 14).
  auto encode = [&seq, &spec](int i) {
    v1::SubmitRequest fr;
    v1::Frame* f = fr.mutable_frame();
    f->set_index(i);
    f->set_left(EncodePngRgb(seq.Left(i)));
    if (spec.mode == slam::Mode::kStereo) f->set_right(EncodePngRgb(seq.Right(i)));
    if (spec.mode == slam::Mode::kRgbd) f->set_depth(EncodePngDepth(seq.Depth(i), spec.depth_scale));
    return fr;
  };
  const int ahead_max = int(std::max(1u, std::min(8u, std::thread::hardware_concurrency())));
  std::deque<std::future<v1::SubmitRequest>> ahead;
  int queued = 0;
  bool open = writer->Write(req);
  for (int i = 0; open && i < n; ++i) {
    while (queued < n && int(ahead.size()) < ahead_max) ahead.push_back(std::async(std::launch::async, encode, queued++));
    v1::SubmitRequest fr = ahead.front().get();  // a reader's error (file, decode) is thrown here, in frame order
    ahead.pop_front();
    open = writer->Write(fr);
    if (on_frame) on_frame(i + 1, n);
  }
  for (auto& f : ahead) f.wait();  // frames encoded for a stream the server already closed
  if (open) writer->WritesDone();
  Check(writer->Finish(), "Submit");
  return FromProto(job);
}

JobSnapshot EvaluationClient::Watch(const std::string& id, bool include_poses,
                                    const std::function<void(const JobSnapshot&, const eval::Trajectory&)>& on_update) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, impl_->options.timeout_s);
  v1::WatchJobRequest req;
  req.set_id(id);
  req.set_include_poses(include_poses);
  auto reader = impl_->stub->WatchJob(&ctx, req);
  v1::JobUpdate u;
  JobSnapshot last;
  eval::Trajectory poses;
  bool any = false;
  while (reader->Read(&u)) {
    last = FromProto(u.job());
    any = true;
    if (include_poses) {
      const size_t first = size_t(std::max(0, u.first_pose_index()));
      if (first < poses.size()) {
        poses.poses.resize(first);
        poses.timestamps.resize(first);
      }
      for (int i = 0; i < u.poses_size(); ++i) {
        poses.timestamps.push_back(u.poses(i).timestamp());
        poses.poses.push_back(FromProtoPose(u.poses(i), "WatchJob pose"));
      }
    }
    if (on_update) on_update(last, poses);
  }
  Check(reader->Finish(), "WatchJob");
  if (!any) throw ServiceError(Code::kInternal, "WatchJob: stream ended without an update");
  return last;
}

JobSnapshot EvaluationClient::Get(const std::string& id) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, 30);
  v1::GetJobRequest req;
  req.set_id(id);
  v1::Job job;
  Check(impl_->stub->GetJob(&ctx, req, &job), "GetJob");
  return FromProto(job);
}

JobSnapshot EvaluationClient::Cancel(const std::string& id) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, 30);
  v1::CancelJobRequest req;
  req.set_id(id);
  v1::Job job;
  Check(impl_->stub->CancelJob(&ctx, req, &job), "CancelJob");
  return FromProto(job);
}

std::vector<JobSnapshot> EvaluationClient::List(int page_size) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, 30);
  v1::ListJobsRequest req;
  req.set_page_size(page_size);
  v1::ListJobsResponse resp;
  Check(impl_->stub->ListJobs(&ctx, req, &resp), "ListJobs");
  std::vector<JobSnapshot> out;
  for (const auto& j : resp.jobs()) out.push_back(FromProto(j));
  return out;
}

ClientResult EvaluationClient::Result(const std::string& id) {
  grpc::ClientContext ctx;
  impl_->Prepare(&ctx, 60);
  v1::GetResultRequest req;
  req.set_id(id);
  v1::Result r;
  Check(impl_->stub->GetResult(&ctx, req, &r), "GetResult");
  ClientResult out;
  out.job = FromProto(r.job());
  for (const auto& p : r.trajectory()) {
    out.trajectory.timestamps.push_back(p.timestamp());
    out.trajectory.poses.push_back(FromProtoPose(p, "GetResult trajectory"));
  }
  out.evaluated = r.evaluated();
  for (const auto& m : r.metrics()) {
    ClientMetric c;
    c.name = m.name();
    c.title = m.title();
    c.unit = m.unit();
    c.count = size_t(m.stats().count());
    c.rmse = m.stats().rmse();
    c.mean = m.stats().mean();
    c.median = m.stats().median();
    c.std = m.stats().std();
    c.min = m.stats().min();
    c.max = m.stats().max();
    out.metrics.push_back(c);
  }
  const auto& a = r.alignment();
  out.alignment_method = a.method();
  if (a.qw() != 0 || a.qx() != 0 || a.qy() != 0 || a.qz() != 0) {
    out.alignment.R = Eigen::Quaterniond(a.qw(), a.qx(), a.qy(), a.qz()).normalized().toRotationMatrix();
  }
  out.alignment.t = Eigen::Vector3d(a.tx(), a.ty(), a.tz());
  out.alignment.s = a.scale() > 0 ? a.scale() : 1.0;
  out.associated_poses = r.associated_poses();
  out.report_markdown = r.report_markdown();
  out.run_seconds = r.run_seconds();
  out.point_cloud_ply = r.point_cloud_ply();
  out.evaluation_note = r.evaluation_note();
  return out;
}

}  // namespace server
}  // namespace d3flow
