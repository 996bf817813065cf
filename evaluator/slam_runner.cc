// SLAM runner: Sequence -> FrameInput, operator construction, the run, and its evaluation.
#include "evaluator/slam_runner.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include <torch/torch.h>

#include "common/error.h"
#include "core/net/weights.h"
#include "core/slam/net_operator.h"
#include "core/geometry/pose.h"
#include "evaluator/oracle_source.h"

namespace d3flow {
namespace eval {

void SlamRunOptions::Validate() const {
  slam.Validate();
  D3FLOW_CHECK_OPTION(height >= 0 && height % 8 == 0, "SlamRunOptions", "height", std::to_string(height));
  D3FLOW_CHECK_OPTION(width >= 0 && width % 8 == 0, "SlamRunOptions", "width", std::to_string(width));
  D3FLOW_CHECK_OPTION(max_frames >= 0, "SlamRunOptions", "max_frames", std::to_string(max_frames));
  D3FLOW_CHECK_OPTION(stride >= 1, "SlamRunOptions", "stride", std::to_string(stride));
  D3FLOW_CHECK_OPTION(rpe_delta >= 1, "SlamRunOptions", "rpe_delta", std::to_string(rpe_delta));
  D3FLOW_CHECK_OPTION(eta_mask == -1 || eta_mask >= 0, "SlamRunOptions", "eta_mask", std::to_string(eta_mask));
  D3FLOW_CHECK_OPTION(variant == "auto" || variant == "full" || variant == "df" || variant == "sf", "SlamRunOptions",
                      "variant", variant);
}

void CheckVariant(const std::string& weights, const std::string& variant, bool has_dynamic) {
  if (variant == "sf" && has_dynamic)
    throw InvalidArgument(weights + ": weights with the dynamic branch (__d3flow_dynamic_branch = 1: a full or df "
                          "model), but --variant sf asks for static-flow-only weights: use --variant auto, or weights "
                          "exported with `d3flow export --variant sf`");
  if ((variant == "full" || variant == "df") && !has_dynamic)
    throw InvalidArgument(weights + ": static-flow-only (sf) weights (__d3flow_dynamic_branch = 0: no dynamic flow "
                          "or mask heads trained), but --variant " + variant + " asks for the dynamic branch: use "
                          "--variant sf (or auto), or weights exported with `d3flow export --variant " + variant + "`");
}

void CheckWeights(const std::string& weights, const std::string& variant) {
  if (weights.empty() || variant == "auto") return;
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  net::D3FlowNet model(no);
  net::LoadCheckpoint(model, weights);
  CheckVariant(weights, variant, model->options().dynamic_branch);
}

void CheckDevice(const std::string& device) {
  if (device == "cpu") return;
  const bool cuda = device == "cuda" || device.rfind("cuda:", 0) == 0;
  int index = 0;
  if (cuda && device != "cuda") {
    const std::string n = device.substr(5);
    if (n.empty() || n.find_first_not_of("0123456789") != std::string::npos || n.size() > 3)
      throw InvalidArgument("--device " + device + ": expected cpu, cuda or cuda:N");
    index = std::stoi(n);
  }
  if (!cuda) throw InvalidArgument("--device " + device + ": expected cpu, cuda or cuda:N");
  if (!torch::cuda::is_available()) {
    if (!at::hasCUDA())
      throw InvalidArgument("--device " + device + ": this build's LibTorch (" + TORCH_VERSION +
                            ") has no CUDA: use --device cpu, or build with PyTorch's CUDA LibTorch "
                            "(scripts/gpu_build.sh)");
    const char* vis = std::getenv("CUDA_VISIBLE_DEVICES");
    throw InvalidArgument("--device " + device + ": no CUDA GPU is visible (torch::cuda::device_count() = 0, "
                          "CUDA_VISIBLE_DEVICES=" + (vis ? "'" + std::string(vis) + "'" : std::string("unset")) +
                          "): check nvidia-smi, the driver and the container's GPU request, or use --device cpu");
  }
  const int64_t n = int64_t(torch::cuda::device_count());
  if (index >= n)
    throw InvalidArgument("--device " + device + ": only " + std::to_string(n) + " CUDA GPU" + (n == 1 ? "" : "s") +
                          " visible (cuda:0" + (n > 1 ? "..cuda:" + std::to_string(n - 1) : std::string()) + ")");
}

void WorkingResolution(const data::Sequence& seq, const SlamRunOptions& o, int64_t* h, int64_t* w) {
  *h = o.height ? o.height : (seq.height / 8) * 8;
  *w = o.width ? o.width : (seq.width / 8) * 8;
}

namespace {
at::Tensor ToTensor(const data::ImageU8& im, int64_t h, int64_t w) {
  auto t = torch::from_blob(const_cast<uint8_t*>(im.data.data()), {im.height, im.width, im.channels}, torch::kByte)
               .permute({2, 0, 1});
  if (im.channels == 1) t = t.expand({3, im.height, im.width});
  if (im.height == h && im.width == w) return t.clone();
  auto f = at::upsample_bilinear2d(t.to(at::kFloat).unsqueeze(0), {h, w}, false);
  return f[0].round().clamp(0, 255).to(at::kByte);
}
}  // namespace

slam::FrameInput LoadFrame(const data::Sequence& seq, int64_t i, int64_t h, int64_t w, slam::Mode mode) {
  const data::ImageU8 left = seq.Left(int(i));
  if (left.width != seq.width || left.height != seq.height || (left.channels != 3 && left.channels != 1))
    throw InvalidArgument("sequence " + seq.name + ", frame " + std::to_string(i) + ": image is " +
                          std::to_string(left.width) + "x" + std::to_string(left.height) + "x" +
                          std::to_string(left.channels) + " (WxHxC) but the sequence is " + std::to_string(seq.width) +
                          "x" + std::to_string(seq.height) + "x3: images of different sizes");
  slam::FrameInput f;
  f.index = i;
  f.timestamp = seq.timestamps[size_t(i)];
  const double sx = double(w) / seq.width, sy = double(h) / seq.height;
  const auto& K = seq.intrinsics[size_t(i)];
  f.fx = K.fx * sx;
  f.fy = K.fy * sy;
  f.cx = K.cx * sx;
  f.cy = K.cy * sy;
  f.image = ToTensor(left, h, w);
  if (mode == slam::Mode::kStereo) {
    if (!seq.has_right()) throw InvalidArgument("sequence " + seq.name + ": stereo mode needs right images");
    const data::ImageU8 r = seq.Right(int(i));
    if (r.width != left.width || r.height != left.height)
      throw InvalidArgument("sequence " + seq.name + ", frame " + std::to_string(i) +
                            ": right image size differs from the left");
    f.image_right = ToTensor(r, h, w);
  }
  if (mode == slam::Mode::kRgbd) {
    if (!seq.has_depth()) throw InvalidArgument("sequence " + seq.name + ": rgbd mode needs depth");
    const data::ImageF32 d = seq.Depth(int(i));
    auto t = torch::from_blob(const_cast<float*>(d.data.data()), {d.height, d.width}, torch::kFloat).clone();
    if (d.height != h || d.width != w)  // nearest: never blend depths across edges
      t = at::upsample_nearest2d(t.view({1, 1, d.height, d.width}), {h, w})[0][0];
    f.depth = t;
  }
  return f;
}

std::string ApplyRecordedSettings(const net::CheckpointMeta& meta, SlamRunOptions* o) {
  std::string d;
  auto one = [&](const char* name, bool allowed, bool recorded, double value, double* field) {
    const char* from = allowed ? "default" : "given";
    if (allowed && recorded) {
      *field = value;
      from = "weights";
    }
    char b[96];
    std::snprintf(b, sizeof(b), "%s%s %g (%s)", d.empty() ? "" : ", ", name, *field, from);
    d += b;
  };
  one("filter", o->weights_filter_thresh, meta.filter_thresh > 0, meta.filter_thresh, &o->slam.filter_thresh);
  one("keyframe_thresh", o->weights_keyframe_thresh, meta.keyframe_thresh >= 0, meta.keyframe_thresh,
      &o->slam.keyframe_thresh);
  one("motion_damping", o->weights_motion_damping, meta.motion_damping >= 0, meta.motion_damping,
      &o->slam.motion_damping);
  return d;
}

std::shared_ptr<slam::UpdateOperator> MakeOperator(const data::Sequence& seq, const SlamRunOptions& o, int64_t h,
                                                   int64_t w, net::CheckpointMeta* meta) {
  if (o.oracle) {
    slam::OracleOptions oo;
    oo.use_gt_mask = o.oracle_mask && seq.has_dynamic_mask();
    return std::make_shared<slam::OracleUpdateOperator>(std::make_shared<SequenceGtSource>(seq, h, w), oo);
  }
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  torch::manual_seed(o.init_seed);  // random initialisation (no weights, or heads DROID lacks) is reproducible
  net::D3FlowNet model(no);
  if (!o.weights.empty()) {
    if (o.droid_weights) {
      net::LoadDroidStateDict(model, o.weights);
    } else {
      const net::CheckpointMeta m = net::LoadCheckpoint(model, o.weights);
      if (meta) *meta = m;
      CheckVariant(o.weights, o.variant, model->options().dynamic_branch);
    }
  }
  auto op = std::make_shared<slam::NetUpdateOperator>(model, o.slam.mode == slam::Mode::kStereo, o.slam.device,
                                                      o.eta_mask);
  op->SetMotionIterations(o.slam.filter_iters);
  op->SetEdgeChunk(o.slam.operator_edge_chunk);
  op->SetEdgePixels(o.slam.operator_edge_pixels);
  op->SetAmp(o.slam.amp);
  op->SetCudaGraphs(o.slam.cuda_graphs);
  op->SetEncoderGraphs(o.slam.ResolvedEncoderGraphs());  // "auto": on for CUDA without amp
  op->SetCorrHalf(o.slam.corr_half);
  op->SetNetDtype(o.slam.ResolvedNetDtype(), o.slam.channels_last);  // "auto": float16 on CUDA
  // SlamOptions::cudnn_benchmark: process-wide, for a CUDA device (SlamOptions::Validate refuses it on the CPU).
  if (o.slam.cudnn_benchmark && o.slam.device.rfind("cuda", 0) == 0) at::globalContext().setBenchmarkCuDNN(true);
  return op;
}

Trajectory EstimateTrajectory(const slam::SlamResult& result) {
  return TrajectoryFromPosesCw(result.poses_cw, result.timestamps);
}

Trajectory GroundTruthTrajectory(const data::Sequence& seq, const std::vector<int64_t>& ids) {
  if (!seq.has_gt_poses()) return {};
  std::vector<geo::Pose7> poses;
  std::vector<double> timestamps;
  for (int64_t i : ids) {
    poses.push_back(seq.gt_poses[size_t(i)]);
    timestamps.push_back(seq.timestamps[size_t(i)]);
  }
  return TrajectoryFromPosesCw(poses, timestamps);
}

void WriteTumTrajectory(const std::string& path, const Trajectory& t) { WriteTrajectory(path, t, TrajectoryFormat::kTum); }

void WriteMotionFilterCsv(const std::string& path, const slam::SlamResult& r) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw IoError(path, "cannot write the motion-filter log");
  std::fprintf(f, "frame_index,timestamp,motion_px,passed_filter,keyframe\n");
  for (size_t k = 0; k < r.frame_index.size(); ++k) {
    const double m = k < r.motion.size() ? r.motion[k] : std::numeric_limits<double>::quiet_NaN();
    std::fprintf(f, "%lld,%.6f,", (long long)r.frame_index[k], k < r.timestamps.size() ? r.timestamps[k] : 0.0);
    if (std::isfinite(m)) std::fprintf(f, "%.6g", m);
    std::fprintf(f, ",%d,%d\n", k < r.passed_filter.size() && r.passed_filter[k] ? 1 : 0,
                 k < r.is_keyframe.size() && r.is_keyframe[k] ? 1 : 0);
  }
  if (std::fclose(f) != 0) throw IoError(path, "cannot write the motion-filter log");
}

void EvaluateRun(SequenceRun* run, slam::Mode mode, double rpe_delta) {
  const Trajectory& gt = run->ground_truth;
  if (gt.size() < 3 || run->estimate.size() < 3) {
    run->note = gt.empty() ? "no ground truth" : "fewer than 3 poses: not evaluated";
    return;
  }
  for (size_t k = 1; k < gt.size(); ++k) run->path_length += (gt.Position(k) - gt.Position(k - 1)).norm();
  EstimateEvaluation e = EvaluateEstimate(gt, run->estimate, SlamEvalOptions(mode, rpe_delta));
  if (!e.evaluated) {
    run->note = e.note;
    return;
  }
  run->evaluated = true;
  run->report = std::move(e.report);
  run->ate_rmse = run->report.Get("ape_trans").stats.rmse;
  run->rpe_trans = run->report.Get("rpe_trans").stats.rmse;
  run->rpe_rot_deg = run->report.Get("rpe_rot").stats.rmse;
}

SequenceRun RunSequence(const data::Sequence& seq, const SlamRunOptions& options, const RunProgressFn& progress,
                        const std::atomic<bool>* stop) {
  if (seq.num_frames <= 0)
    throw InvalidArgument("sequence " + seq.name + ": no frames (Sequence::num_frames = " +
                          std::to_string(seq.num_frames) + ")");
  seq.Validate();
  SlamRunOptions o = options;
  if (o.slam.mode == slam::Mode::kStereo && o.slam.baseline <= 0) o.slam.baseline = seq.baseline;
  if (o.slam.mode == slam::Mode::kStereo && !(o.slam.baseline > 0))
    throw InvalidArgument("sequence " + seq.name + ": stereo mode needs a baseline > 0 (Sequence::baseline = " +
                          std::to_string(seq.baseline) + ")");
  o.Validate();
  CheckDevice(o.slam.device);
  int64_t h = 0, w = 0;
  WorkingResolution(seq, o, &h, &w);
  if (h < 16 || w < 16)
    throw InvalidArgument("sequence " + seq.name + ": image size " + std::to_string(seq.width) + "x" +
                          std::to_string(seq.height) + " is too small (>= 16x16 after rounding to 8)");
  // The network's all-pairs correlation volume of one edge has (H/8 * W/8)^2 entries, and PyTorch's pooling
  // kernels index it with int32: above 2^31 - 1 the run would fail deep inside torch ("integer out of range" at
  // 3200x2400 on an H200, session 14) -- long before that it would not fit any GPU. Refused here, with the limit.
  const int64_t cells = (h / 8) * (w / 8);
  if (!o.oracle && cells * cells > int64_t(std::numeric_limits<int32_t>::max())) {
    throw InvalidArgument("sequence " + seq.name + ": working size " + std::to_string(h) + "x" + std::to_string(w) +
                          " (HxW) is too large for the network: one edge's correlation volume would have " +
                          std::to_string(cells * cells) + " entries, above 2^31-1 (PyTorch indexes it with int32); " +
                          "the 1/8 grid may have at most 46340 cells, e.g. 1488x1984 -- choose a smaller height/width");
  }
  std::vector<int64_t> ids;
  const int64_t n = o.max_frames > 0 ? std::min<int64_t>(seq.num_frames, o.max_frames * o.stride) : seq.num_frames;
  for (int64_t i = 0; i < n; i += o.stride) ids.push_back(i);
  SequenceRun run;
  run.name = seq.name;
  net::CheckpointMeta meta;
  auto op = MakeOperator(seq, o, h, w, &meta);
  ApplyRecordedSettings(meta, &o);
  run.filter_thresh = o.slam.filter_thresh;
  run.keyframe_thresh = o.slam.keyframe_thresh;
  run.motion_damping = o.slam.motion_damping;
  run.method = op->name();
  // Frame numbers given to the SLAM are the sequence indices (increasing, not necessarily consecutive).
  slam::FrameProvider provider = [&](int64_t idx) { return LoadFrame(seq, idx, h, w, o.slam.mode); };
  const auto t0 = std::chrono::steady_clock::now();
  slam::Slam s(o.slam, op);
  s.SetStopFlag(stop);
  if (progress) s.SetProgressCallback(progress);
  for (size_t k = 0; k < ids.size(); ++k) {
    s.Track(provider(ids[k]));
    if (progress) progress({"track", int64_t(k + 1), int64_t(ids.size()), s.num_keyframes()});
  }
  run.result = s.Finish(provider);
  run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  run.fps = run.seconds > 0 ? double(ids.size()) / run.seconds : 0;
  run.estimate = EstimateTrajectory(run.result);
  run.ground_truth = GroundTruthTrajectory(seq, run.result.frame_index);
  EvaluateRun(&run, o.slam.mode, o.rpe_delta);
  return run;
}

}  // namespace eval
}  // namespace d3flow
