// Slam: DROID's motion filter, frontend, backend and trajectory filler over the frame buffer and factor graph.
#include "core/slam/slam.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/geometry/pose.h"
#include "core/ops/device_memory.h"
#include "core/slam/factor_graph.h"
#include "core/slam/profile.h"
#include "core/slam/frame_buffer.h"

namespace d3flow {
namespace slam {

namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::string Sz(const at::Tensor& t) {
  std::ostringstream s;
  s << t.sizes();
  return s.str();
}

geo::Pose7 ToPose7(const at::Tensor& p) {
  auto c = p.to(at::kCPU, at::kDouble).contiguous();
  geo::Pose7 o;
  for (int k = 0; k < 7; ++k) o[size_t(k)] = c.data_ptr<double>()[k];
  return o;
}

at::Tensor FromPose7(const geo::Pose7& p) { return torch::tensor(std::vector<double>(p.begin(), p.end()), torch::kDouble); }

// Samples a full-resolution [C, H, W] tensor at the grid pixels (8x, 8y).
at::Tensor Subsample(const at::Tensor& t) { return t.slice(-2, 0, c10::nullopt, 8).slice(-1, 0, c10::nullopt, 8); }

// The [4] float32 intrinsics fx fy cx cy at 1/8 resolution on `device`, through pinned memory on a GPU (no host
// synchronisation; a torch::tensor made on a CUDA device is a blocking copy).
at::Tensor Intrinsics8(double fx, double fy, double cx, double cy, const c10::Device& device) {
  return ops::HostToDevice(torch::tensor({fx / 8, fy / 8, cx / 8, cy / 8}, torch::kFloat), device);
}

// a b (SE3 7-vectors), the formulas of geo::Mul (core/geometry/lie.cc) on the host.
geo::Pose7 MulPose7(const geo::Pose7& a, const geo::Pose7& b) {
  const Eigen::Quaterniond qa(a[6], a[3], a[4], a[5]), qb(b[6], b[3], b[4], b[5]);
  const Eigen::Vector3d tb(b[0], b[1], b[2]), u = 2.0 * qa.vec().cross(tb);
  const Eigen::Vector3d t = Eigen::Vector3d(a[0], a[1], a[2]) + (tb + qa.w() * u + qa.vec().cross(u));
  const Eigen::Quaterniond q = qa * qb;
  return {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()};
}

// p^-1 (SE3 7-vector), geo::Inv's formulas on the host.
geo::Pose7 InvPose7(const geo::Pose7& p) {
  const Eigen::Quaterniond qi = Eigen::Quaterniond(p[6], p[3], p[4], p[5]).conjugate();
  const Eigen::Vector3d v(p[0], p[1], p[2]), u = 2.0 * qi.vec().cross(v);
  const Eigen::Vector3d t = -(v + qi.w() * u + qi.vec().cross(u));
  return {t.x(), t.y(), t.z(), qi.x(), qi.y(), qi.z(), qi.w()};
}

}  // namespace

Slam::Slam(const SlamOptions& options, std::shared_ptr<UpdateOperator> op) : opt_(options), op_(std::move(op)) {
  opt_.Validate();
  if (!op_) throw InvalidArgument("Slam: no update operator");
}

Slam::~Slam() = default;

int64_t Slam::num_keyframes() const { return (buf_ ? buf_->size() : 0) + int64_t(archive_.size()); }

void Slam::CheckStop() const {
  if (stop_ && stop_->load()) throw Cancelled();
}

void Slam::CheckFrame(const FrameInput& f) {
  const std::string at = "frame " + std::to_string(f.index) + ": ";
  if (!f.image.defined() || f.image.dim() != 3 || f.image.size(0) != 3)
    throw InvalidArgument(at + "FrameInput::image must be [3, H, W] RGB, got " +
                          (f.image.defined() ? Sz(f.image) : std::string("none")));
  const int64_t h = f.image.size(1), w = f.image.size(2);
  const int64_t eh = H_ ? H_ : opt_.height, ew = W_ ? W_ : opt_.width;
  if ((eh && h != eh) || (ew && w != ew))
    throw InvalidArgument(at + "FrameInput::image is " + std::to_string(h) + "x" + std::to_string(w) +
                          " (HxW) but the sequence is " + std::to_string(eh) + "x" + std::to_string(ew) +
                          ": all images must have the same size");
  if (h % 8 || w % 8 || h < 16 || w < 16)
    throw InvalidArgument(at + "FrameInput::image size " + std::to_string(h) + "x" + std::to_string(w) +
                          " must be multiples of 8 and at least 16x16");
  for (double v : {f.fx, f.fy, f.cx, f.cy})
    if (!std::isfinite(v))
      throw InvalidArgument(at + "FrameInput intrinsics (fx fy cx cy) must be finite, got " + std::to_string(f.fx) +
                            " " + std::to_string(f.fy) + " " + std::to_string(f.cx) + " " + std::to_string(f.cy));
  if (f.fx <= 0 || f.fy <= 0)
    throw InvalidArgument(at + "FrameInput::fx/fy must be > 0, got " + std::to_string(f.fx) + " " +
                          std::to_string(f.fy));
  if (f.index <= last_index_)
    throw InvalidArgument(at + "FrameInput::index must increase (previous " + std::to_string(last_index_) + ")");
  if (!std::isfinite(f.timestamp) || (last_index_ >= 0 && f.timestamp <= last_time_))
    throw InvalidArgument(at + "FrameInput::timestamp " + std::to_string(f.timestamp) +
                          " must be finite and after the previous frame's " + std::to_string(last_time_) +
                          " (timestamps out of order)");
  if (opt_.mode == Mode::kStereo &&
      (!f.image_right.defined() || f.image_right.sizes() != f.image.sizes()))
    throw InvalidArgument(at + "FrameInput::image_right must be given in stereo mode with the left image's size " +
                          Sz(f.image));
  if (opt_.mode == Mode::kRgbd && (!f.depth.defined() || f.depth.dim() != 2 || f.depth.size(0) != h ||
                                   f.depth.size(1) != w))
    throw InvalidArgument(at + "FrameInput::depth must be [H, W] metres in rgbd mode");
}

void Slam::Setup(const FrameInput& f) {
  H_ = f.image.size(1);
  W_ = f.image.size(2);
  const torch::Device dev(opt_.device);
  const auto fopts = torch::TensorOptions().dtype(torch::kFloat).device(dev);
  const auto fdt = dev.is_cuda() ? at::kHalf : at::kFloat;
  buf_ = std::make_unique<FrameBuffer>(opt_.max_keyframes + opt_.filler_batch, H_ / 8, W_ / 8, fopts, fdt);
  GraphConfig c;
  c.mode = opt_.mode;
  c.baseline = opt_.baseline;
  c.depth_weight = opt_.depth_weight;
  c.fused_projection = opt_.fused_projection;
  c.ba_graphs = opt_.ba_graphs;
  c.dba_fused = opt_.dba_fused;
  // The frontend's graph only (backend, filler: alt).
  const std::string corr = opt_.ResolvedFrontendCorr(H_ / 8, W_ / 8);
  c.corr = corr == "volume" ? EdgeCorr::kVolume : corr == "hybrid" ? EdgeCorr::kHybrid : EdgeCorr::kAlt;
  graph_ = std::make_unique<FactorGraph>(buf_.get(), op_.get(), c);
}

bool Slam::Track(const FrameInput& f) {
  CheckStop();
  CheckFrame(f);
  if (!buf_) Setup(f);
  torch::NoGradGuard ng;
  const auto t0 = Clock::now();
  D3FLOW_PROFILE("track");
  EncodedFrame enc = [&] {
    D3FLOW_PROFILE("encode");
    return op_->Encode(f);
  }();
  bool kf = buf_->size() == 0;
  double motion = std::numeric_limits<double>::quiet_NaN();
  if (!kf) {
    D3FLOW_PROFILE("motion_filter");
    motion = op_->MotionMagnitude(*buf_, buf_->size() - 1, enc);
    kf = motion > opt_.filter_thresh;
  }
  motion_.push_back(motion);
  passed_.push_back(kf);
  CacheForFiller(f, enc);
  last_index_ = f.index;
  last_time_ = f.timestamp;
  frames_.push_back(f.index);
  times_.push_back(f.timestamp);
  if (kf) {
    std::optional<profile::Scope> store(std::in_place, "keyframe_store");
    if (buf_->size() >= opt_.max_keyframes) EvictOldest();
    const int64_t k = buf_->Append(f.index, f.timestamp);
    op_->Store(enc, *buf_, k);
    const auto o = buf_->options();
    // No host synchronisation on a GPU: the intrinsics and the 1/8 colours go through pinned memory, the new
    // disparity is the device mean (fill_ with a 0-dim tensor), PredictPose reads the two poses once.
    buf_->intrinsics[k].copy_(Intrinsics8(f.fx, f.fy, f.cx, f.cy, o.device()));
    auto color = Subsample(f.image);  // the grid pixels first (elementwise below), uint8 as it is
    if (color.scalar_type() != at::kByte) color = color.to(at::kFloat).clamp(0, 255).to(at::kByte);
    buf_->colors[k].copy_(ops::HostToDevice(color, o.device()));
    if (initialized_ && k > 0) {
      buf_->poses[k].copy_(PredictPose(k));
      buf_->disps[k].fill_(buf_->disps.slice(0, std::max<int64_t>(0, k - 4), k).mean());
    }
    if (opt_.mode == Mode::kRgbd) {
      auto d = Subsample(f.depth.to(at::kFloat)).to(o.device());
      auto ok = at::isfinite(d) & (d > 0);
      auto inv = at::where(ok, 1.0 / d.clamp_min(1e-6), at::zeros_like(d));
      buf_->disps_sens[k].copy_(inv);
      buf_->disps[k].copy_(at::where(inv > 0, inv, buf_->disps[k]));
    }
    store.reset();
    if (!initialized_) {
      if (buf_->size() >= opt_.warmup) {
        D3FLOW_PROFILE("initialize");
        Initialize();
      }
    } else {
      D3FLOW_PROFILE("frontend");
      FrontendStep();
    }
  }
  stats_.seconds_track += Since(t0);
  stats_.frames = int64_t(frames_.size());
  if (opt_.on_track) ReportTrack();
  return kf;
}

at::Tensor PredictKeyframePose(const at::Tensor& pose_prev2, const at::Tensor& pose_prev1, double gap_prev,
                              double gap_new, double damping) {
  if (!(damping > 0) || !(gap_prev > 0) || !(gap_new > 0)) return pose_prev1.clone();
  const double a = damping * std::min(2.0, gap_new / gap_prev);
  // T_{k-1} = D T_{k-2} with D = T_{k-1} T_{k-2}^-1 (poses are T_cw); the prediction is Exp(a Log D) T_{k-1}.
  const auto p = pose_prev1.to(at::kDouble), q = pose_prev2.to(at::kDouble);
  const auto d = geo::Log(geo::Group::kSE3, geo::Mul(geo::Group::kSE3, p, geo::Inv(geo::Group::kSE3, q)));
  return geo::Mul(geo::Group::kSE3, geo::Exp(geo::Group::kSE3, a * d), p).to(pose_prev1.scalar_type());
}

geo::Pose7 PredictKeyframePose(const geo::Pose7& pose_prev2, const geo::Pose7& pose_prev1, double gap_prev,
                              double gap_new, double damping) {
  if (!(damping > 0) || !(gap_prev > 0) || !(gap_new > 0)) return pose_prev1;
  const double a = damping * std::min(2.0, gap_new / gap_prev);
  // Exp(a Log D) = InterpolatePose(identity, D, a) exactly (the identity's terms are exact zeros and ones).
  const geo::Pose7 d = MulPose7(pose_prev1, InvPose7(pose_prev2)), id{0, 0, 0, 0, 0, 0, 1};
  return MulPose7(geo::InterpolatePose(id, d, a), pose_prev1);
}

at::Tensor Slam::PredictPose(int64_t k) const {
  if (opt_.motion_damping <= 0 || k < 2) return buf_->poses[k - 1];
  // On the host (the tensor PredictKeyframePose is dozens of tiny device ops): one device-to-host copy of the two
  // poses, the result back through pinned memory; float64 arithmetic, rounded to the buffer's float32 as before.
  const auto two = buf_->poses.slice(0, k - 2, k).to(at::kCPU, at::kDouble).contiguous();
  const double* v = two.data_ptr<double>();
  geo::Pose7 p2, p1;
  for (int j = 0; j < 7; ++j) p2[size_t(j)] = v[j], p1[size_t(j)] = v[7 + j];
  const auto p = PredictKeyframePose(p2, p1,
                                     double(buf_->frame_index[size_t(k - 1)] - buf_->frame_index[size_t(k - 2)]),
                                     double(buf_->frame_index[size_t(k)] - buf_->frame_index[size_t(k - 1)]),
                                     opt_.motion_damping);
  return ops::HostToDevice(FromPose7(p).to(buf_->poses.scalar_type()), buf_->poses.device());
}

void Slam::ReportTrack() const {
  TrackedKeyframes t;
  t.frames_tracked = int64_t(frames_.size());
  t.last_frame_index = last_index_;
  t.initialized = initialized_;
  if (initialized_) {
    for (const auto& a : archive_) {
      t.frame_index.push_back(a.frame_index);
      t.timestamps.push_back(a.timestamp);
      t.poses_cw.push_back(a.pose_cw);
    }
    const int64_t n = buf_->size();
    const auto p = buf_->poses.slice(0, 0, n).to(at::kCPU, at::kDouble).contiguous();  // one copy for all slots
    const double* d = p.data_ptr<double>();
    for (int64_t s = 0; s < n; ++s) {
      t.frame_index.push_back(buf_->frame_index[size_t(s)]);
      t.timestamps.push_back(buf_->timestamp[size_t(s)]);
      geo::Pose7 q;
      for (int k = 0; k < 7; ++k) q[size_t(k)] = d[s * 7 + k];
      t.poses_cw.push_back(q);
    }
  }
  opt_.on_track(t);
}

void Slam::Initialize() {
  const int64_t t1 = buf_->size();
  const int64_t it = 8;
  graph_->AddNeighborhood(0, t1, 3);
  for (int64_t k = 0; k < it; ++k) graph_->Update(1, -1, true, false, opt_.frontend_lm, opt_.frontend_ep, opt_.ba_steps);
  graph_->AddProximity(0, 0, 2, 2, opt_.frontend_thresh, opt_.beta, false);
  for (int64_t k = 0; k < it; ++k) graph_->Update(1, -1, true, false, opt_.frontend_lm, opt_.frontend_ep, opt_.ba_steps);
  graph_->RemoveSourcesBelow(opt_.warmup - 4, true);
  initialized_ = true;
}

void Slam::FrontendStep() {
  const int64_t t1 = buf_->size();
  graph_->RemoveOlderThan(opt_.frontend_max_age);
  graph_->AddProximity(t1 - 5, std::max<int64_t>(t1 - opt_.frontend_window, 0), opt_.frontend_radius,
                       opt_.frontend_nms, opt_.frontend_thresh, opt_.beta, true);
  for (int64_t k = 0; k < opt_.frontend_iters1; ++k)
    graph_->Update(-1, -1, true, false, opt_.frontend_lm, opt_.frontend_ep, opt_.ba_steps);
  bool removed = false;
  if (t1 >= 4) {
    D3FLOW_PROFILE("keyframe_check");
    const double d = graph_->Distance({t1 - 3}, {t1 - 2}, opt_.beta, true)[0];
    if (d < opt_.keyframe_thresh) {
      graph_->RemoveKeyframe(t1 - 2);
      removed = true;
    }
  }
  if (!removed)
    for (int64_t k = 0; k < opt_.frontend_iters2; ++k)
      graph_->Update(-1, -1, true, false, opt_.frontend_lm, opt_.frontend_ep, opt_.ba_steps);
}

KeyframeOutput Slam::Snapshot(int64_t s) const {
  KeyframeOutput k;
  k.frame_index = buf_->frame_index[size_t(s)];
  k.timestamp = buf_->timestamp[size_t(s)];
  // The pose and the intrinsics in one device-to-host copy.
  const auto pi = at::cat({buf_->poses[s], buf_->intrinsics[s]}).to(at::kCPU, at::kDouble).contiguous();
  const double* v = pi.data_ptr<double>();
  for (int j = 0; j < 7; ++j) k.pose_cw[size_t(j)] = v[j];
  for (int j = 0; j < 4; ++j) k.intrinsics[size_t(j)] = v[7 + j];
  if (opt_.keep_keyframe_depths) {
    k.disps = buf_->disps[s].to(at::kCPU).clone();
    k.mask = buf_->masks[s].to(at::kCPU).clone();
    k.color = buf_->colors[s].to(at::kCPU).clone();
  }
  return k;
}

void Slam::EvictOldest() {
  archive_.push_back(Snapshot(0));
  graph_->RemoveKeyframe(0);
  ++stats_.evicted;
}

void Slam::Backend(int64_t steps) {
  const int64_t n = buf_->size();
  if (n < 2 || steps <= 0) return;
  GraphConfig c;
  c.mode = opt_.mode;
  c.baseline = opt_.baseline;
  c.depth_weight = opt_.depth_weight;
  c.fused_projection = opt_.fused_projection;
  c.dba_fused = opt_.dba_fused;
  c.max_factors = 16 * n;
  FactorGraph g(buf_.get(), op_.get(), c);
  g.AddProximity(0, 0, opt_.backend_radius, opt_.backend_nms, opt_.backend_thresh, opt_.beta, false);
  for (int64_t s = 0; s < steps; ++s) {
    CheckStop();
    g.UpdateLowMem(1, opt_.backend_chunk, opt_.backend_lm, opt_.backend_ep, opt_.ba_steps);
    if (progress_) progress_({"backend", s + 1, steps, num_keyframes()});
  }
}

void Slam::CacheForFiller(const FrameInput& f, const EncodedFrame& enc) {
  if (!opt_.filler || opt_.filler_cache_mb <= 0) return;
  EncodedFrame keep = op_->ForFiller(enc);
  const auto dt = buf_->feature_dtype();
  int64_t bytes = 0;
  for (const auto& t : keep.tensors)
    if (t.defined()) bytes += t.numel() * int64_t(c10::elementSize(t.is_floating_point() ? dt : t.scalar_type()));
  if (filler_cache_bytes_ + bytes > (opt_.filler_cache_mb << 20)) return;  // the provider's job then
  for (auto& t : keep.tensors) {
    if (!t.defined()) continue;
    // The buffer's dtype (what Store would keep of it anyway), on the host: through pinned memory without a host
    // synchronisation on a GPU; Store later copies it back, ordered on the same stream.
    auto src = t.is_floating_point() ? t.to(dt) : t;
    if (src.is_cuda()) {
      auto h = at::empty(src.sizes(), src.options().device(at::kCPU).pinned_memory(true));
      h.copy_(src, /*non_blocking=*/true);
      t = h;
    } else {
      t = src.data_ptr() == t.data_ptr() ? src.clone() : src;  // never alias the operator's own tensors
    }
  }
  filler_cache_[f.index] = {std::move(keep), f.fx, f.fy, f.cx, f.cy};
  filler_cache_bytes_ += bytes;
}

void Slam::Fill(const FrameProvider& provider, SlamResult* r) {
  // All keyframes (archived + in the buffer), by frame index.
  struct Kf {
    geo::Pose7 pose;
    double t;
    int64_t slot;
  };
  std::map<int64_t, Kf> kfs;
  for (const auto& a : archive_) kfs[a.frame_index] = {a.pose_cw, a.timestamp, -1};
  for (int64_t s = 0; s < buf_->size(); ++s)
    kfs[buf_->frame_index[size_t(s)]] = {ToPose7(buf_->poses[s]), buf_->timestamp[size_t(s)], s};
  const size_t n = frames_.size();
  r->frame_index = frames_;
  r->timestamps = times_;
  r->motion = motion_;
  r->passed_filter = passed_;
  r->poses_cw.assign(n, geo::Pose7{0, 0, 0, 0, 0, 0, 1});
  r->is_keyframe.assign(n, false);
  struct Todo {
    size_t k;
    int64_t s0, s1;
    at::Tensor pose;
  };
  std::vector<Todo> todo;
  for (size_t k = 0; k < n; ++k) {
    auto it = kfs.find(frames_[k]);
    if (it != kfs.end()) {
      r->poses_cw[k] = it->second.pose;
      r->is_keyframe[k] = true;
      continue;
    }
    auto hi = kfs.upper_bound(frames_[k]);
    if (hi == kfs.begin()) continue;  // cannot happen: the first frame is a keyframe
    auto lo = std::prev(hi);
    if (hi == kfs.end()) hi = lo;
    r->poses_cw[k] = geo::InterpolatePoseAt(lo->second.pose, lo->second.t, hi->second.pose, hi->second.t, times_[k]);
    if ((provider || filler_cache_.count(frames_[k])) && opt_.filler && lo->second.slot >= 0 && hi->second.slot >= 0)
      todo.push_back({k, lo->second.slot, hi->second.slot, FromPose7(r->poses_cw[k])});
  }
  const int64_t M = buf_->size();
  GraphConfig c;
  c.mode = opt_.mode == Mode::kStereo ? Mode::kMono : opt_.mode;
  c.depth_info_thresh = opt_.filler_info_thresh;
  c.fused_projection = opt_.fused_projection;
  for (size_t b = 0; b < todo.size(); b += size_t(opt_.filler_batch)) {
    CheckStop();
    const size_t e = std::min(todo.size(), b + size_t(opt_.filler_batch));
    std::vector<int64_t> ii, jj;
    for (size_t q = b; q < e; ++q) {
      const auto& t = todo[q];
      const int64_t s = buf_->Append(frames_[t.k], times_[t.k]);
      buf_->poses[s].copy_(ops::HostToDevice(t.pose.to(at::kFloat), buf_->poses.device()));
      auto cached = filler_cache_.find(frames_[t.k]);
      if (cached != filler_cache_.end()) {
        const FillerFrame& c = cached->second;
        buf_->intrinsics[s].copy_(Intrinsics8(c.fx, c.fy, c.cx, c.cy, buf_->options().device()));
        op_->Store(c.enc, *buf_, s);
        ++stats_.filler_cached;
      } else {
        FrameInput f = provider(frames_[t.k]);
        buf_->intrinsics[s].copy_(Intrinsics8(f.fx, f.fy, f.cx, f.cy, buf_->options().device()));
        op_->Store(op_->Encode(f), *buf_, s);
        ++stats_.filler_reread;
      }
      ii.insert(ii.end(), {t.s0, t.s1});
      jj.insert(jj.end(), {s, s});
    }
    FactorGraph g(buf_.get(), op_.get(), c);
    g.AddFactors(ii, jj, false);
    for (int64_t it = 0; it < opt_.filler_iters; ++it)
      g.Update(M, M + int64_t(e - b), false, true, opt_.frontend_lm, opt_.frontend_ep, opt_.ba_steps);
    for (size_t q = b; q < e; ++q) r->poses_cw[todo[q].k] = ToPose7(buf_->poses[M + int64_t(q - b)]);
    buf_->Truncate(M);
    if (progress_) progress_({"filler", int64_t(e), int64_t(todo.size()), num_keyframes()});
  }
  filler_cache_.clear();
  filler_cache_bytes_ = 0;
}

SlamResult Slam::Finish(const FrameProvider& provider) {
  SlamResult r;
  if (!buf_) {
    r.initialized = false;
    return r;
  }
  torch::NoGradGuard ng;
  CheckStop();
  if (!initialized_ && buf_->size() >= 2) Initialize();
  auto t0 = Clock::now();
  if (initialized_ && opt_.backend) {
    if (opt_.mode == Mode::kMono) {
      // DROID's normalize(): mean inverse depth 1 (translations scale inversely with the inverse depth).
      const int64_t n = buf_->size();
      const double s = buf_->disps.slice(0, 0, n).mean().item<double>();
      if (std::isfinite(s) && s > 0) {
        buf_->disps.slice(0, 0, n).div_(s);
        buf_->poses.slice(0, 0, n).slice(1, 0, 3).mul_(s);
        for (auto& a : archive_) {
          for (int j = 0; j < 3; ++j) a.pose_cw[size_t(j)] *= s;
          if (a.disps.defined()) a.disps.div_(s);
        }
      }
    }
    D3FLOW_PROFILE("backend");
    Backend(opt_.backend_steps1);
    Backend(opt_.backend_steps2);
  }
  stats_.seconds_backend = Since(t0);
  t0 = Clock::now();
  {
    D3FLOW_PROFILE("filler");
    Fill(provider, &r);
  }
  stats_.seconds_filler = Since(t0);
  r.keyframes = archive_;
  for (int64_t s = 0; s < buf_->size(); ++s) r.keyframes.push_back(Snapshot(s));
  r.ht = buf_->ht();
  r.wd = buf_->wd();
  r.initialized = initialized_;
  stats_.keyframes = int64_t(r.keyframes.size());
  stats_.buffer_bytes = buf_->MemoryBytes();
  const torch::Device dev(opt_.device);
  stats_.peak_device_bytes = ops::PeakMemoryBytes(dev.is_cuda() ? dev : c10::Device(c10::kCPU));
  if (graph_) stats_.frontend_state_peak_bytes = graph_->peak_state_bytes();
  if (graph_ && graph_->ba_graphs()) {
    const ba::StepGraphStats g = graph_->ba_graphs()->stats();
    stats_.ba_graphs = g.graphs, stats_.ba_graph_replays = g.replays, stats_.ba_graph_eager = g.eager;
    stats_.ba_graph_failures = g.failures;
  }
  r.stats = stats_;
  if (progress_) progress_({"done", int64_t(frames_.size()), int64_t(frames_.size()), stats_.keyframes});
  return r;
}

SlamResult RunSlam(const SlamOptions& options, std::shared_ptr<UpdateOperator> op, int64_t num_frames,
                   const FrameProvider& provider, const ProgressFn& progress, const std::atomic<bool>* stop) {
  Slam slam(options, std::move(op));
  slam.SetStopFlag(stop);
  if (progress) slam.SetProgressCallback(progress);
  for (int64_t i = 0; i < num_frames; ++i) {
    slam.Track(provider(i));
    if (progress) progress({"track", i + 1, num_frames, slam.num_keyframes()});
  }
  return slam.Finish(provider);
}

}  // namespace slam
}  // namespace d3flow
