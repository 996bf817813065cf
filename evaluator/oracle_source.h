// Ground-truth correspondences for the SLAM's oracle update operator, computed from a data::Sequence's
// ground truth (depth, poses T_cw, forward flow, dynamic masks). Lives in the evaluator, away from training.
//
// For frame i's grid pixel (8x, 8y) of the working resolution (sequence pixel (8x / sx, 8y / sy), nearest):
//   static pixels (mask 1, or no mask): rigid reprojection of the GT depth with the GT poses into frame j;
//   dynamic pixels (mask 0) with GT flow: j > i chains the forward flows i -> j (bilinear); j < i inverts the
//     chained flow j -> i by nearest-pixel splatting (front-most source by GT depth); unresolved pixels: invalid;
//   right image (stereo): u_r = u - fx * baseline / z.
// Targets outside the target image ([-0.5, W - 0.5] x [-0.5, H - 0.5] sequence pixels) are invalid (out of view).
// Per-frame GT is cached (at most `cache_frames` frames). Thread-compatible (one user at a time).
#pragma once

#include <cstdint>
#include <list>
#include <map>
#include <memory>

#include "core/slam/oracle.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace eval {

class SequenceGtSource : public slam::GroundTruthSource {
 public:
  // work_h, work_w: the SLAM's working resolution (the sequence's images resized to it). Throws InvalidArgument
  // when the sequence lacks GT depth or GT poses.
  SequenceGtSource(const data::Sequence& seq, int64_t work_h, int64_t work_w, int cache_frames = 96);

  at::Tensor Correspondences(int64_t i, int64_t j, bool right, int64_t h, int64_t w) override;
  bool has_dynamic_mask() const override { return seq_.has_dynamic_mask(); }
  at::Tensor DynamicMask(int64_t i, int64_t h, int64_t w) override;

 private:
  struct FrameGt {
    data::ImageF32 depth, flow;
    data::ImageU8 mask;
  };
  const FrameGt& Get(int64_t i);
  // Chains forward flows: positions (u, v) in frame a (sequence pixels) -> positions in frame b > a; false = lost.
  bool Chain(int64_t a, int64_t b, double* u, double* v);

  data::Sequence seq_;
  double sx_, sy_;
  int cache_frames_;
  std::map<int64_t, FrameGt> cache_;
  std::list<int64_t> lru_;
};

}  // namespace eval
}  // namespace d3flow
