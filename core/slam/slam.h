// The D3FlowSLAM system (DROID-SLAM's design): motion filter -> keyframe buffer -> warm-up initialisation ->
// frontend (sliding-window factor graph, keyframe removal) -> backend global BA -> trajectory filler, around an
// UpdateOperator (D3FlowNet, or the ground-truth oracle for tests). Modes: mono, stereo ((i, i) edges with the
// right image and the real baseline), RGB-D (sensor depth prior). Memory is bounded by max_keyframes: the oldest
// keyframes are evicted to a CPU archive (pose frozen) when the buffer is full.
//
// Outputs: T_cw (world -> camera) for every tracked frame with its timestamp, keyframe inverse depths, dynamic
// masks M_d (1 = static) and colours at 1/8 resolution, and a scale note: monocular results are in the SLAM's
// own scale (normalised to mean inverse depth 1 before the backend); stereo / RGB-D in metres.
//
// Threading: one Slam per thread. The stop flag and the progress callback are polled/called from the thread that
// runs Track/Finish; a set stop flag makes them throw slam::Cancelled.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "core/geometry/pose.h"
#include "core/slam/options.h"
#include "core/slam/update_operator.h"

namespace d3flow {
namespace slam {

class FrameBuffer;
class FactorGraph;

// Thrown by Track/Finish/RunSlam when the stop flag is set.
class Cancelled : public std::runtime_error {
 public:
  Cancelled() : std::runtime_error("SLAM run cancelled") {}
};

struct SlamProgress {
  std::string stage;   // "track" | "backend" | "filler" | "done"
  int64_t done = 0;    // frames tracked / backend steps / frames filled
  int64_t total = 0;   // 0 = unknown
  int64_t keyframes = 0;
};
using ProgressFn = std::function<void(const SlamProgress&)>;
using FrameProvider = std::function<FrameInput(int64_t frame_index)>;

struct KeyframeOutput {
  int64_t frame_index = 0;
  double timestamp = 0;
  geo::Pose7 pose_cw{};             // world -> camera
  std::array<double, 4> intrinsics{};  // fx fy cx cy at 1/8 resolution
  at::Tensor disps;                 // [h, w] float32 CPU inverse depth (undefined if not kept)
  at::Tensor mask;                  // [h, w] float32 CPU M_d, 1 = static
  at::Tensor color;                 // [3, h, w] uint8 CPU
};

struct SlamStats {
  int64_t frames = 0, keyframes = 0, evicted = 0;
  double seconds_track = 0, seconds_backend = 0, seconds_filler = 0;
  int64_t filler_cached = 0, filler_reread = 0;  // filler frames taken from the cache / re-read via the provider
  int64_t buffer_bytes = 0;       // frame buffer tensors (fixed after the first frame)
  int64_t peak_device_bytes = 0;  // CUDA: peak allocated by the caching allocator; CPU: peak RSS of the process
  // SlamOptions::ba_graphs: the frontend's ba::StepGraphCache at the end of the run (all 0 when off).
  int64_t ba_graphs = 0, ba_graph_replays = 0, ba_graph_eager = 0, ba_graph_failures = 0;
  // The frontend graph's per-edge operator state at its largest (FactorGraph::peak_state_bytes): the GRU state, and
  // under SlamOptions::frontend_corr = "volume" the edges' correlation volumes ("hybrid": their levels 1..3).
  int64_t frontend_state_peak_bytes = 0;
};

struct SlamResult {
  std::vector<int64_t> frame_index;  // every tracked frame, increasing
  std::vector<double> timestamps;    // seconds
  std::vector<geo::Pose7> poses_cw;  // T_cw per tracked frame
  std::vector<bool> is_keyframe;
  // Per tracked frame: the motion filter's statistic (mean |flow| at 1/8 resolution of one update from rest against
  // the last keyframe, UpdateOperator::MotionMagnitude) and whether the frame passed it (> filter_thresh; the first
  // frame always passes and has NaN). A frame that passed may be removed later (is_keyframe is the final state).
  std::vector<double> motion;
  std::vector<bool> passed_filter;
  std::vector<KeyframeOutput> keyframes;
  int64_t ht = 0, wd = 0;            // 1/8-resolution grid
  bool initialized = false;          // false: too few keyframes for a map (poses are then identity)
  SlamStats stats;
};

// SlamOptions::motion_damping's prediction of a new keyframe's T_cw (tx ty tz qx qy qz qw, [7]) from the two
// keyframes before it (k-2, k-1) and the frame-index gaps k-2 -> k-1 (gap_prev) and k-1 -> k (gap_new): with
// D = T_{k-1} T_{k-2}^-1, Exp(a Log D) T_{k-1}, a = damping * min(2, gap_new / gap_prev). damping <= 0 (or a gap
// <= 0): T_{k-1}. The result has pose_prev1's dtype (the arithmetic is float64).
at::Tensor PredictKeyframePose(const at::Tensor& pose_prev2, const at::Tensor& pose_prev1, double gap_prev,
                              double gap_new, double damping);
// The same on the host in float64 (what Slam uses: no device ops), equal to the tensor version to rounding.
geo::Pose7 PredictKeyframePose(const geo::Pose7& pose_prev2, const geo::Pose7& pose_prev1, double gap_prev,
                              double gap_new, double damping);

class Slam {
 public:
  // Throws InvalidArgument (options) naming the field.
  Slam(const SlamOptions& options, std::shared_ptr<UpdateOperator> op);
  ~Slam();
  void SetProgressCallback(ProgressFn fn) { progress_ = std::move(fn); }
  void SetStopFlag(const std::atomic<bool>* stop) { stop_ = stop; }

  // Processes one frame; returns whether it became a keyframe. Throws InvalidArgument naming the FrameInput field
  // (sizes differ from the first frame, bad intrinsics, timestamps / indices not increasing, missing right image
  // or depth for the mode). A rejected frame leaves the state unchanged.
  bool Track(const FrameInput& f);
  // Backend + filler; the filler's motion-only refinement takes each non-keyframe's features from the host cache
  // (SlamOptions::filler_cache_mb) and re-reads only the others through `provider` (null: those are interpolated).
  SlamResult Finish(const FrameProvider& provider = nullptr);

  int64_t num_keyframes() const;
  const SlamOptions& options() const { return opt_; }

 private:
  void CheckFrame(const FrameInput& f);
  void CheckStop() const;
  void ReportTrack() const;  // opt_.on_track with the keyframe poses so far
  void Setup(const FrameInput& f);
  void Initialize();
  void FrontendStep();
  at::Tensor PredictPose(int64_t k) const;  // initial pose of new keyframe slot k (SlamOptions::motion_damping)
  void EvictOldest();
  void Backend(int64_t steps);
  void Fill(const FrameProvider& provider, SlamResult* r);
  KeyframeOutput Snapshot(int64_t slot) const;

  SlamOptions opt_;
  std::shared_ptr<UpdateOperator> op_;
  std::unique_ptr<FrameBuffer> buf_;
  std::unique_ptr<FactorGraph> graph_;
  ProgressFn progress_;
  const std::atomic<bool>* stop_ = nullptr;
  bool initialized_ = false;
  int64_t H_ = 0, W_ = 0;
  int64_t last_index_ = -1;
  double last_time_ = 0;
  std::vector<int64_t> frames_;
  std::vector<double> times_;
  std::vector<double> motion_;  // SlamResult::motion / passed_filter of frames_
  std::vector<bool> passed_;
  std::vector<KeyframeOutput> archive_;
  // The filler's per-frame data (SlamOptions::filler_cache_mb), by frame index, on the host.
  struct FillerFrame {
    EncodedFrame enc;
    double fx = 0, fy = 0, cx = 0, cy = 0;
  };
  std::map<int64_t, FillerFrame> filler_cache_;
  int64_t filler_cache_bytes_ = 0;
  void CacheForFiller(const FrameInput& f, const EncodedFrame& enc);
  SlamStats stats_;
};

// Track every frame 0..num_frames-1 from `provider`, then Finish(provider) (stats in the result's SlamStats).
SlamResult RunSlam(const SlamOptions& options, std::shared_ptr<UpdateOperator> op, int64_t num_frames,
                   const FrameProvider& provider, const ProgressFn& progress = nullptr,
                   const std::atomic<bool>* stop = nullptr);

}  // namespace slam
}  // namespace d3flow
