// Shared helpers of the SLAM end-to-end tests: tiny synthetic scenes and SLAM options tuned for them.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "core/geometry/pose.h"
#include "core/slam/options.h"
#include "dataloader/synth.h"
#include "evaluator/dataset_source.h"
#include "evaluator/slam_runner.h"

namespace d3flow {
namespace eval {
namespace testing {

// The device of a test source built twice: the plain test (CPU) and its `_cuda` twin (D3FLOW_TEST_CUDA, ctest label
// cuda).
#ifdef D3FLOW_TEST_CUDA
constexpr const char* kTwinDevice = "cuda";
#else
constexpr const char* kTwinDevice = "cpu";
#endif

// The largest difference between the keyframe poses T_cw of two runs of the same frames: translations relative to
// the reference's path length (at least 1), quaternion components absolute. The runs must have as many poses.
inline double MaxRelativePoseDifference(const SequenceRun& ref, const SequenceRun& got) {
  const double scale = std::max(1.0, ref.path_length);
  double diff = 0;
  for (size_t k = 0; k < ref.result.poses_cw.size() && k < got.result.poses_cw.size(); ++k)
    for (size_t j = 0; j < 7; ++j)
      diff = std::max(diff, std::abs(got.result.poses_cw[k][j] - ref.result.poses_cw[k][j]) / (j < 3 ? scale : 1.0));
  return diff;
}

// The largest distance between the camera positions of two runs of the same frames (T_cw -> centre -R^T t).
inline double MaxCentreDistance(const slam::SlamResult& a, const slam::SlamResult& b) {
  double worst = 0;
  for (size_t k = 0; k < a.poses_cw.size() && k < b.poses_cw.size(); ++k) {
    const Eigen::Vector3d ca = geo::PoseFromVec7(a.poses_cw[k]).inverse().translation();
    const Eigen::Vector3d cb = geo::PoseFromVec7(b.poses_cw[k]).inverse().translation();
    worst = std::max(worst, (ca - cb).norm());
  }
  return worst;
}

inline data::SynthOptions TinyScene(int frames, int dynamic, uint64_t seed) {
  data::SynthOptions o;
  o.width = 160;
  o.height = 120;
  o.num_frames = frames;
  o.num_dynamic_objects = dynamic;
  o.num_static_objects = 3;
  o.seed = seed;
  o.stereo = true;
  o.baseline = 0.25;
  o.threads = 2;
  return o;
}

// Thresholds scaled to the 20x15 grid of 160x120 images (DROID's are for ~64x48).
inline SlamRunOptions TinyRun(slam::Mode mode) {
  SlamRunOptions r;
  r.oracle = true;
  slam::SlamOptions& s = r.slam;
  s.mode = mode;
  s.filter_thresh = 0.6;
  s.warmup = 6;
  s.keyframe_thresh = 1.0;
  s.frontend_thresh = 6.0;
  s.frontend_window = 16;
  s.backend_thresh = 8.0;
  s.max_keyframes = 64;
  return r;
}

// TinyRun(mode) with the bundled network weights (models/d3flow_h200_run16a.pt) instead of the oracle, on `device`.
inline SlamRunOptions TinyNetRun(slam::Mode mode, const std::string& device) {
  SlamRunOptions r = TinyRun(mode);
  r.oracle = false;
  r.weights = std::string(D3FLOW_SOURCE_DIR) + "/models/d3flow_h200_run16a.pt";
  r.slam.device = device;
  // The A/B tests built on this compare one lever at a time against the float32 network and the on-the-fly
  // correlation and eager encoders, as before the "auto" defaults (float16 on CUDA, stored volumes at small sizes)
  // of session 28 and the encoder graphs on CUDA of session 29; the defaults have their own tests
  // (slam_net_dtype_test, slam_frontend_corr_test, slam_encoder_graphs_test, core/slam/slam_test).
  r.slam.net_dtype = "float32";
  r.slam.frontend_corr = "alt";
  r.slam.encoder_graphs = "off";
  return r;
}

// Runs `o` on the synthetic scene `so` (sequence name `name`) and prints one line tagged `what`: frames, keyframes,
// ATE, path length and seconds (the A/B tests' log).
inline SequenceRun RunAndReport(const data::SynthOptions& so, const std::string& name, const SlamRunOptions& o,
                                const std::string& what) {
  data::Sequence seq = SynthSequence(so, name);
  SequenceRun r = RunSequence(seq, o);
  std::printf("[%s] %s on %s: frames %zu keyframes %lld  ATE %.5g m  path %.3f m  %.1f s\n", what.c_str(),
              slam::ToString(o.slam.mode).c_str(), o.slam.device.c_str(), r.estimate.size(),
              (long long)r.result.stats.keyframes, r.ate_rmse, r.path_length, r.seconds);
  return r;
}

}  // namespace testing
}  // namespace eval
}  // namespace d3flow
