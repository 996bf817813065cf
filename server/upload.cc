// Submit stream validation and assembly (moved out of the gRPC handler so the fuzz target runs the same code).
#include "server/upload.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <thread>
#include <vector>

#include "common/error.h"
#include "core/geometry/pose.h"
#include "server/convert.h"
#include "server/image_codec.h"
#include "server/status.h"

namespace d3flow {
namespace server {
namespace {

// Header size (PNG IHDR / JPEG SOF) -> INVALID_ARGUMENT when unreadable, OUT_OF_RANGE above the limits. The full
// decode that must then succeed with the same size is FullDecodeCheck, run off the stream's thread.
void CheckImageHeader(const std::string& bytes, const std::string& what, const ServerOptions& o, int* w, int* h) {
  try {
    ProbeImageSize(bytes, what, w, h);
  } catch (const InvalidArgument& e) {
    Bad(e.what());
  }
  if (*w > o.max_image_width || *h > o.max_image_height) {
    throw ServiceError(Code::kOutOfRange, what + " is " + Str(*w) + "x" + Str(*h) + ", above the server limit " +
                                              Str(o.max_image_width) + "x" + Str(o.max_image_height));
  }
}

// The frame is decoded here once to prove it decodes (and again, lazily, by the runner).
void FullDecodeCheck(const std::string& bytes, const std::string& what, int w, int h) {
  int dw = 0, dh = 0;
  try {
    DecodedSize(bytes, what, &dw, &dh);
  } catch (const InvalidArgument& e) {
    Bad(e.what());
  }
  if (dw != w || dh != h) {
    Bad(what + ": header says " + Str(w) + "x" + Str(h) + " but the image decodes to " + Str(dw) + "x" + Str(dh));
  }
}

}  // namespace

struct UploadAssembler::Frames {
  std::vector<std::string> left, right, depth;
  double depth_scale = 1000;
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
    case v1::MODE_MONO: out.spec.mode = slam::Mode::kMono; break;
    case v1::MODE_STEREO: out.spec.mode = slam::Mode::kStereo; break;
    case v1::MODE_RGBD: out.spec.mode = slam::Mode::kRgbd; break;
    default: Bad("header.mode = " + Str(int(h.mode())) + " must be MODE_MONO, MODE_STEREO or MODE_RGBD");
  }
  if (h.num_frames() < 1) Bad("header.num_frames = " + Str(h.num_frames()) + " must be >= 1");
  if (h.num_frames() > o.max_frames_per_job) {
    throw ServiceError(Code::kOutOfRange, "header.num_frames = " + Str(h.num_frames()) + " exceeds the server limit " +
                                              Str(o.max_frames_per_job));
  }
  const int n = h.num_frames();
  seq.num_frames = n;
  if (out.spec.mode == slam::Mode::kStereo && !(h.baseline() > 0 && std::isfinite(h.baseline()))) {
    Bad("header.baseline = " + Str(h.baseline()) + " must be > 0 for MODE_STEREO");
  }
  seq.baseline = out.spec.mode == slam::Mode::kStereo ? h.baseline() : 0.0;
  if (h.depth_scale() < 0 || !std::isfinite(h.depth_scale())) Bad("header.depth_scale = " + Str(h.depth_scale()) + " must be >= 0");
  out.depth_scale = h.depth_scale() > 0 ? h.depth_scale() : 1000.0;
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
    seq.gt_poses.push_back(geo::PoseToVec7(T.inverse()));  // T_cw
  }
  for (const auto& kv : h.options()) out.spec.options[kv.first] = kv.second;
  // Evaluation options (evo semantics).
  eval::TrajectoryEvalOptions& e = out.spec.eval;
  try {
    const std::string align = h.eval().alignment().empty()
                                  ? (out.spec.mode == slam::Mode::kMono ? "sim3" : "se3")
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

UploadAssembler::UploadAssembler(const v1::SubmitRequest& first, const ServerOptions& options)
    : options_(options), frames_(std::make_shared<Frames>()) {
  if (first.payload_case() != v1::SubmitRequest::kHeader) {
    throw ServiceError(Code::kFailedPrecondition, "frame before header: the first Submit message must be a header");
  }
  header_ = ParseHeader(first.header(), options_);
  frames_->depth_scale = header_.depth_scale;
}

int UploadAssembler::frames_received() const { return frames_ ? int(frames_->left.size()) : 0; }

void UploadAssembler::Add(v1::SubmitRequest* msg) {
  try {
    AddChecked(msg);
  } catch (...) {
    WaitDecodeChecks(0);  // an earlier frame that does not decode is the error to report, if there is one
    throw;
  }
}

void UploadAssembler::AddChecked(v1::SubmitRequest* msg) {
  if (!frames_) throw ServiceError(Code::kFailedPrecondition, "upload already finished");
  Frames& fr = *frames_;
  if (msg->payload_case() != v1::SubmitRequest::kFrame) {
    throw ServiceError(Code::kFailedPrecondition, "a second header after frame " + Str(fr.left.size()));
  }
  v1::Frame* f = msg->mutable_frame();
  const int n = header_.spec.sequence.num_frames;
  const slam::Mode mode = header_.spec.mode;
  const int i = int(fr.left.size());
  if (i >= n) {
    throw ServiceError(Code::kOutOfRange, "frame " + Str(f->index()) + " beyond header.num_frames = " + Str(n));
  }
  if (f->index() != i) Bad("frame.index = " + Str(f->index()) + ", expected " + Str(i));
  int w = 0, h = 0;
  CheckImageHeader(f->left(), "frame " + Str(i) + " left", options_, &w, &h);
  if (i == 0) {
    width_ = w;
    height_ = h;
  } else if (w != width_ || h != height_) {
    Bad("frame " + Str(i) + " left is " + Str(w) + "x" + Str(h) + ", frame 0 was " + Str(width_) + "x" + Str(height_));
  }
  if (mode == slam::Mode::kStereo) {
    if (f->right().empty()) Bad("frame " + Str(i) + ": frame.right is required for MODE_STEREO");
    int rw = 0, rh = 0;
    CheckImageHeader(f->right(), "frame " + Str(i) + " right", options_, &rw, &rh);
    if (rw != w || rh != h) Bad("frame " + Str(i) + " right is " + Str(rw) + "x" + Str(rh) + ", left " + Str(w) + "x" + Str(h));
  }
  if (mode == slam::Mode::kRgbd) {
    if (f->depth().empty()) Bad("frame " + Str(i) + ": frame.depth is required for MODE_RGBD");
    int dw = 0, dh = 0;
    const std::string what = "frame " + Str(i) + " depth";
    try {
      ProbeImageSize(f->depth(), what, &dw, &dh);
    } catch (const InvalidArgument& e) {
      Bad(e.what());
    }
    if (dw != w || dh != h) Bad(what + " is " + Str(dw) + "x" + Str(dh) + ", left " + Str(w) + "x" + Str(h));
    try {
      const data::ImageF32 d = DecodeDepth(f->depth(), fr.depth_scale, what);
      if (d.width != w || d.height != h) Bad(what + " is " + Str(d.width) + "x" + Str(d.height) + ", left " + Str(w) + "x" + Str(h));
    } catch (const InvalidArgument& e) {
      Bad(e.what());
    }
  }
  // The full decodes of the left/right images run on up to 8 threads while the next frames arrive (one decode of
  // a 640x480 PNG takes ~15 ms with the stb codec: done here, it capped uploads near 60 frames/s). The first
  // failure, in frame order, is thrown by a later Add (once more than 8 are pending) or by Finish: the upload is
  // refused before a job exists, as before.
  WaitDecodeChecks(DecodeCheckWindow());
  {
    std::string left = f->left(), right = mode == slam::Mode::kStereo ? f->right() : std::string();
    decode_checks_.push_back(std::async(std::launch::async, [i, w, h, left = std::move(left), right = std::move(right)] {
      FullDecodeCheck(left, "frame " + Str(i) + " left", w, h);
      if (!right.empty()) FullDecodeCheck(right, "frame " + Str(i) + " right", w, h);
    }));
  }
  if (mode == slam::Mode::kStereo) fr.right.push_back(std::move(*f->mutable_right()));
  if (mode == slam::Mode::kRgbd) fr.depth.push_back(std::move(*f->mutable_depth()));
  fr.left.push_back(std::move(*f->mutable_left()));
}

size_t UploadAssembler::DecodeCheckWindow() {
  return size_t(std::max(1u, std::min(8u, std::thread::hardware_concurrency())));
}

void UploadAssembler::WaitDecodeChecks(size_t keep) {
  while (decode_checks_.size() > keep) {
    std::future<void> f = std::move(decode_checks_.front());
    decode_checks_.pop_front();
    f.get();  // rethrows the frame's ServiceError
  }
}

UploadAssembler::~UploadAssembler() {
  for (auto& f : decode_checks_) f.wait();  // a cancelled upload: let the pending checks end, ignore their result
}

ParsedHeader UploadAssembler::Finish() {
  if (!frames_) throw ServiceError(Code::kFailedPrecondition, "upload already finished");
  WaitDecodeChecks(0);
  std::shared_ptr<Frames> frames = std::move(frames_);
  const int n = header_.spec.sequence.num_frames;
  if (int(frames->left.size()) != n) {
    Bad("stream ended after " + Str(frames->left.size()) + " frames, header.num_frames = " + Str(n));
  }
  ParsedHeader out = std::move(header_);
  data::Sequence& seq = out.spec.sequence;
  const slam::Mode mode = out.spec.mode;
  seq.width = width_;
  seq.height = height_;
  seq.source_path = "upload:" + seq.name;
  seq.load_left = [frames](int i) { return DecodeRgb(frames->left[size_t(i)], "frame " + std::to_string(i) + " left"); };
  if (mode == slam::Mode::kStereo) {
    seq.load_right = [frames](int i) { return DecodeRgb(frames->right[size_t(i)], "frame " + std::to_string(i) + " right"); };
  }
  if (mode == slam::Mode::kRgbd) {
    seq.load_depth = [frames](int i) {
      return DecodeDepth(frames->depth[size_t(i)], frames->depth_scale, "frame " + std::to_string(i) + " depth");
    };
  }
  seq.Validate();
  return out;
}

}  // namespace server
}  // namespace d3flow
