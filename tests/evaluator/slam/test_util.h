// Shared helpers of the SLAM end-to-end tests: tiny synthetic scenes and SLAM options tuned for them.
#pragma once

#include "core/slam/options.h"
#include "dataloader/synth.h"
#include "evaluator/dataset_source.h"
#include "evaluator/slam_runner.h"

namespace d3flow {
namespace eval {
namespace testing {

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

}  // namespace testing
}  // namespace eval
}  // namespace d3flow
