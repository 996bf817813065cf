// Shared fixtures of the trainer tests: tiny synthetic shards (64x48 by default) written with the real shard
// writer, scratch folders, and the options of a fast CPU run.
#pragma once

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "dataloader/shard.h"
#include "dataloader/synth.h"
#include "trainer/trainer.h"

#include "common/dir.h"

namespace d3flow {
namespace train {
namespace testing {

struct ScratchDir {
  std::string path;
  explicit ScratchDir(const std::string& tag) {
    path = (std::filesystem::temp_directory_path() / ("d3flow_tr_" + tag + "_" + std::to_string(::getpid())))
               .string();
    RemoveAll(path);
    std::filesystem::create_directories(path);
  }
  ~ScratchDir() {
    try {
      RemoveAll(path);
    } catch (const std::exception&) {  // a destructor must not throw; a leftover scratch folder is harmless
    }
  }
};

struct ShardFixtureOptions {
  int width = 64, height = 48, frames = 12;
  int dynamic_objects = 1;
  uint64_t seed = 7;
  bool garbage_ground_truth = false;  // gt/ filled with deterministic noise instead of the truth
};

// Renders a synthetic sequence and writes it as a shard: images, prior masks ("object": 1 on the environment,
// 0 on objects), pairs (i, i+1) and (i, i+2), and init poses. The init poses stand in for prepare's
// epipolar estimate (which needs OpenCV): the relative pose scaled to unit translation -- a property of the
// shard, which the trainer reads as it would read prepare's. Ground truth goes under gt/.
inline void WriteSynthShard(const std::string& path, const ShardFixtureOptions& f) {
  data::SynthOptions so;
  so.width = f.width, so.height = f.height, so.num_frames = f.frames;
  so.num_dynamic_objects = f.dynamic_objects, so.num_static_objects = 2;
  so.seed = f.seed, so.stereo = false, so.motion_scale = 1.0;
  data::SynthScene scene(so);
  data::ShardWriter w(path, "synthetic-test");
  data::ShardSequenceMeta meta;
  meta.name = "synth_" + std::to_string(f.seed);
  meta.num_frames = f.frames, meta.width = f.width, meta.height = f.height;
  meta.prior = "object";
  meta.gt_poses = meta.gt_depth = meta.gt_dynamic_mask = true;
  const int seq = w.BeginSequence(meta);
  uint64_t noise = 12345;
  auto next = [&]() {
    noise = noise * 6364136223846793005ull + 1442695040888963407ull;
    return double(noise >> 11) / 9007199254740992.0;
  };
  std::vector<double> mean_flow(size_t(f.frames), 0.0);  // px per frame step, for the pairs' flow below
  for (int t = 0; t < f.frames; ++t) {
    data::SynthFrame fr = scene.Render(t);
    if (!fr.flow.data.empty()) {
      double sum = 0;
      for (size_t k = 0; k + 1 < fr.flow.data.size(); k += 2) sum += std::hypot(fr.flow.data[k], fr.flow.data[k + 1]);
      mean_flow[size_t(t)] = sum / double(fr.flow.data.size() / 2);
    }
    data::ImageU8 prior(f.width, f.height, 1, 0);
    for (size_t k = 0; k < prior.data.size(); ++k) prior.data[k] = fr.instance.data[k] == 0 ? 1 : 0;
    if (f.garbage_ground_truth) {
      for (auto& d : fr.depth.data) d = float(100.0 * next());
      for (auto& m : fr.dynamic_mask.data) m = uint8_t(next() * 2);
    }
    data::ShardGtFrame gt;
    gt.depth = &fr.depth;
    gt.dynamic_mask = &fr.dynamic_mask;
    w.WriteFrame(seq, t, fr.left, nullptr, prior, gt);
  }
  std::vector<data::Intrinsics> K(size_t(f.frames), scene.intrinsics());
  std::vector<double> ts;
  std::vector<geo::Pose7> gt_poses;
  for (int t = 0; t < f.frames; ++t) {
    ts.push_back(t / 10.0);
    geo::Pose7 p = geo::PoseToVec7(scene.CameraPose(t));
    if (f.garbage_ground_truth) {
      for (int k = 0; k < 3; ++k) p[size_t(k)] = 50.0 * next();
    }
    gt_poses.push_back(p);
  }
  data::ShardPairs pairs;
  for (int i = 0; i < f.frames; ++i)
    for (int d = 1; d <= 2; ++d) {
      if (i + d >= f.frames) continue;
      pairs.pairs.push_back({i, i + d});
      double fl = 0;  // what prepare stores: the pair's mean flow (here the GT flow's, summed over the steps)
      for (int k = i; k < i + d; ++k) fl += mean_flow[size_t(k)];
      pairs.flow.push_back(float(fl));
      Eigen::Isometry3d T = scene.CameraPose(i + d) * scene.CameraPose(i).inverse();
      const double n = T.translation().norm();
      if (n > 1e-9) T.translation() /= n;
      pairs.init_pose.push_back(geo::PoseToVec7(T));
    }
  w.EndSequence(seq, K, ts, pairs, gt_poses);
  w.Commit();
}

// A fast CPU configuration: the tiny model, 1 iteration, 4-frame clips, no progress bar, 1 thread.
inline TrainOptions FastOptions(const std::string& shard, const std::string& out) {
  TrainOptions o;
  o.shards = {ShardSpec{shard, 1.0}};
  o.output_dir = out;
  o.model.kind = "tiny";
  o.model.iters = 1;
  o.clip.frames = 4;
  o.steps = 6;
  o.lr = 1e-3;
  o.pct_start = 0.2;
  o.checkpoint_every = 1000;
  o.progress = false;
  o.threads = 1;
  o.prefetch = 2;
  return o;
}

// The loss of one training step (step 0: before any update, so only the forward's precision differs) with
// --amp off and with --amp bf16, same seed and clip, on `device` ("cpu" | "cuda"), model `model` with 2 update
// iterations. Returns {fp32 loss, bf16 loss}.
inline std::pair<double, double> OneStepLossFp32VsBf16(const std::string& shard, const std::string& dir,
                                                       const std::string& device, const std::string& model) {
  double loss[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    TrainOptions o = FastOptions(shard, dir + (k ? "/bf16" : "/fp32"));
    o.device = device;
    o.model.kind = model;
    o.model.iters = 2;
    o.steps = 1;
    o.threads = 2;
    o.clip.augment.enabled = false;
    o.amp = k ? "bf16" : "off";
    TrainResult r = RunTraining(o, Distributed::Local().get());
    loss[k] = r.losses.at(0);
  }
  return {loss[0], loss[1]};
}

}  // namespace testing
}  // namespace train
}  // namespace d3flow
