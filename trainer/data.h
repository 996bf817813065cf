// Training data: clips of N frames sampled from shards' pair lists, a deterministic sampler over a weighted mix of
// shards, augmentation, batching into tensors, and a prefetching loader thread.
//
// Sampling (paper appendix "Training Initialization"): a clip starts with a selected pair (f0, f1) of the shard
// -- the pair whose epipolar pose T_f1_from_f0 (unit translation) initialises frames 0-1 -- and walks on along
// the pair graph: frame k+1 is drawn among the pairs (f_k, j) that leave room for the rest of the clip (else
// f_k + 1). Every random choice is a counter hash of (seed, global sample index), so a clip depends only on its
// index -- not on the rank, the world size, the thread or what was sampled before.
//
// Global sample index of clip i of rank r at step t (resumed at step t0 with sampler position S0):
//   G = S0 + (t - t0) * world * batch + r * batch + i.
// With a fixed world this is step * world * batch + rank * batch + i; after a restart with another world size
// the run continues at the saved position S0, so no clip is skipped or repeated. Epoch e = G / L covers a
// permutation (seeded by (seed, e)) of L = epoch_size sample slots, in which shard s holds a share w_s / sum(w)
// of the slots filled from a per-epoch permutation of its clip starts.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <ATen/core/Tensor.h>

#include "core/losses/losses.h"

namespace d3flow {
namespace data {
class ShardReader;
}
namespace train {

// A 64-bit counter hash (splitmix64 finaliser) and a tiny generator on it: platform-independent streams.
uint64_t HashMix(uint64_t a, uint64_t b);
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t Next();
  double Uniform();                       // [0, 1)
  double Uniform(double lo, double hi);   // [lo, hi)
  int64_t Int(int64_t n);                 // [0, n)
 private:
  uint64_t state_;
};

// "path[:weight]" (weight > 0, default 1).
struct ShardSpec {
  std::string path;
  double weight = 1.0;
  static ShardSpec Parse(const std::string& s);  // InvalidArgument naming the value
};

struct AugmentOptions {
  bool enabled = true;
  double brightness = 0.2, contrast = 0.2, saturation = 0.2;  // jitter factors drawn in [1 - x, 1 + x], x in [0, 1)
  double grey_probability = 0.1;                              // in [0, 1]
  // The clip is resized by s drawn in [min_scale, max_scale] before the crop (never below the crop size):
  // s > 1 upscales; min_scale < 1 also shows smaller pixel scales (flow and parallax shrink with the image).
  double min_scale = 1.0;   // in (0, max_scale]
  double max_scale = 1.25;  // >= min_scale
  void Validate() const;
};

struct ClipOptions {
  int frames = 6;       // N, >= 2 (the paper's 6-frame clips)
  int width = 0;        // crop size, multiple of 8 (0: the shard's size rounded down to a multiple of 8)
  int height = 0;
  int edge_radius = 2;  // frame graph: edges (i, j), 0 < |i - j| <= edge_radius, both directions, >= 1
  int64_t epoch_size = 0;  // sample slots per epoch (0: all clip starts of all shards)
  // Length of frame 1's initial translation (the epipolar pose has |t| = 1):
  //   kPairFlow: |t| = pair_flow / fx (the pair's mean sparse LK flow over the focal length, both in stored px),
  //              so the initial depth 1 induces about the flow the images show -- the gauge the SLAM uses at
  //              inference (depth initialised to 1). With |t| = 1 the initial static flow was 5-10x too large
  //              (`d3flow overfit`: 27 px EPE on a 128x96 clip).
  //   kUnit:     |t| = 1 (the paper's text; kept for comparison).
  //   kIdentity: no epipolar pose at all: every frame starts at frame 0's pose (zero motion), the way the SLAM
  //              starts a map; only meaningful with the DBA holding frame 0 alone (ba_fixed_frames = 1).
  enum class InitTranslation { kPairFlow, kUnit, kIdentity };
  InitTranslation init_translation = InitTranslation::kPairFlow;
  AugmentOptions augment;
  void Validate() const;
};

// Identity of one clip.
struct ClipRef {
  int shard = -1, sequence = -1, pair = -1;
  std::vector<int> frames;  // [N] strictly increasing frame indices
};

struct Batch {
  losses::ClipInputs clip;  // images [B,N,3,H,W] 0..255, prior_mask [B,N,H,W], intrinsics [B,N,4] (H x W), ii, jj
  at::Tensor init_poses;    // [B, N, 7] T_cw: frame 0 identity, frames >= 1 the epipolar T_f1_from_f0 (translation
                            // length per ClipOptions::init_translation)
  at::Tensor gt_poses;      // [B, N, 7] only when the loader reads ground truth (supervised baseline)
  at::Tensor gt_disps;      // [B, N, H, W] 1/depth, 0 invalid (idem)
  at::Tensor gt_dynamic;    // [B, N, H, W] 1 = dynamic pixel (GT mask), only with ground truth and when every
                            // clip's shard has gt/dynamic_mask (measurements of `d3flow overfit`)
  std::vector<ClipRef> refs;
  std::vector<int64_t> indices;  // global sample indices
};

// Edges of a clip: all (i, j) with 0 < |i - j| <= radius, ordered by i then j. Returns {ii, jj} int64 [E].
std::pair<at::Tensor, at::Tensor> ClipEdges(int frames, int radius);

// Reads clips from several shards. Thread-compatible: Load() may run on one thread at a time per loader (the
// shard readers themselves serialise HDF5).
class ClipLoader {
 public:
  // Throws IoError / InvalidArgument naming the shard when it cannot be used (no pairs long enough, etc.).
  ClipLoader(const std::vector<ShardSpec>& shards, const ClipOptions& options, uint64_t seed,
             bool read_ground_truth = false);
  ~ClipLoader();

  int64_t epoch_size() const { return epoch_size_; }
  ClipRef Sample(int64_t global_index) const;
  Batch Load(const std::vector<int64_t>& global_indices) const;
  int width() const { return width_; }
  int height() const { return height_; }
  const std::vector<std::shared_ptr<data::ShardReader>>& readers() const { return readers_; }

 private:
  struct Start {
    int sequence, pair;
  };
  std::vector<int64_t> EpochSlots(int64_t epoch) const;  // slot -> encoded (shard, start)
  ClipOptions options_;
  uint64_t seed_;
  bool read_gt_;
  std::vector<ShardSpec> specs_;
  std::vector<std::shared_ptr<data::ShardReader>> readers_;
  std::vector<std::vector<Start>> starts_;  // per shard
  int64_t epoch_size_ = 0;
  int width_ = 0, height_ = 0;
  mutable std::mutex epoch_mu_;
  mutable int64_t cached_epoch_ = -1;
  mutable std::vector<int64_t> cached_slots_;
};

// Loads the batches of steps first_step, first_step + 1, ... on a background thread, `depth` ahead. indices(step)
// gives the global sample indices of a step. Exceptions of the thread are rethrown by Next().
class Prefetcher {
 public:
  Prefetcher(const ClipLoader* loader, std::function<std::vector<int64_t>(int64_t)> indices, int64_t first_step,
             int depth);
  ~Prefetcher();
  // The batch of the next step; *wait_seconds (if given) receives how long the caller waited.
  Batch Next(double* wait_seconds = nullptr);

 private:
  void Loop();
  const ClipLoader* loader_;
  std::function<std::vector<int64_t>(int64_t)> indices_;
  int64_t next_step_;
  int depth_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Batch> queue_;
  std::exception_ptr error_;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace train
}  // namespace d3flow
