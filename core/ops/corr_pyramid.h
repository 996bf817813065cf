// DROID's correlation pyramids over the edges of a frame graph: the stored all-pairs volume (CorrPyramid) and
// the on-the-fly variant that stores only pooled feature maps (AltCorrPyramid). Both return the same features.
//
// Scaling (DROID, modules/corr.py): each feature map is divided by 4 before the dot product, so
// corr = <f_i, f_j> / 16 (not RAFT's 1/sqrt(C): with C = 128 that would be 1/11.3). Level l (l = 0..L-1) pools
// the target dimensions of level 0 by 2^l x 2^l averages (floor for odd sizes, like avg_pool2d) and is looked up
// at coords / 2^l. Channels: level-major, then DROID's window layout (ops/correlation.h): L * (2r+1)^2 = 196 for
// L = 4, r = 3.
#pragma once

#include <cstdint>
#include <vector>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace ops {

constexpr double kCorrFeatureScale = 0.25;  // DROID: fmap / 4.0 on both sides

class CorrPyramid {
 public:
  // fmap1, fmap2: [B, E, C, h, w] float32/float64, same device: source (frame ii) and target (frame jj)
  // features of each edge. Memory: B*E*(h*w)^2 * 4/3 elements.
  // first_level (0 <= first_level < num_levels; SlamOptions::frontend_corr = "hybrid": 1) keeps only levels
  // first_level..num_levels-1 (level 0 is then looked up on the fly: AltCorrPyramid with num_levels = first_level).
  // The first kept level is then the volume of fmap1 against fmap2 pooled 2^first_level x 2^first_level (the dot
  // product is linear: the pooled volume to float rounding) and the finer levels are never built, so that level
  // 0's (h*w)^2 entries are not even held while building.
  CorrPyramid(const at::Tensor& fmap1, const at::Tensor& fmap2, int64_t num_levels = 4, int64_t radius = 3,
              int64_t first_level = 0);

  // coords: [B, E, h, w, 2] (x, y) target pixel coordinates at level 0 (1/8 image resolution).
  // returns [B, E, (num_levels - first_level) * (2r+1)^2, h, w]: the full pyramid's channels from level
  // first_level on.
  at::Tensor Lookup(const at::Tensor& coords) const;

  int64_t num_channels() const { return (num_levels_ - first_level_) * (2 * radius_ + 1) * (2 * radius_ + 1); }
  int64_t first_level() const { return first_level_; }

  // The stored volume levels, [B*E, h, w, h >> l, w >> l] each (l = first_level..L-1; already scaled by
  // kCorrFeatureScale^2), rows edge-major within a batch. Their rows may be kept, index-selected and concatenated
  // per edge (the SLAM frontend keeps one volume per edge, SlamOptions::frontend_corr) and handed to FromLevels.
  const std::vector<at::Tensor>& levels() const { return levels_; }
  // A pyramid over stored levels (levels() of pyramids built with the same grid and first_level, their rows selected
  // or concatenated): levels[k] must be [B*E, h, w, h >> l, w >> l] for l = first_level + k, float32/float64, one
  // dtype and device, first_level + levels.size() <= 8; batch B divides the rows (E = rows / B). Lookup then equals
  // the constructor's pyramid's on those rows. No copy.
  static CorrPyramid FromLevels(std::vector<at::Tensor> levels, int64_t radius = 3, int64_t batch = 1,
                                int64_t first_level = 0);

 private:
  CorrPyramid() = default;
  int64_t num_levels_ = 0, radius_ = 0, first_level_ = 0;
  int64_t batch_ = 0, edges_ = 0, ht_ = 0, wd_ = 0;
  std::vector<at::Tensor> levels_;  // [B*E, h, w, h >> l, w >> l], l = first_level_..num_levels_-1
};

class AltCorrPyramid {
 public:
  // fmaps: [B, N, C, h, w] float32/float64: the features of all frames (not per edge).
  // half_storage (issue 18; no autograd): the levels are pooled in fmaps' dtype, then kept as float16, and Lookup
  // reads them as float16 and computes in float32 (ops::AltCorrLevels' half storage): the float32 lookup on the
  // float16-rounded levels, half the bytes read. fmaps must then be float32.
  AltCorrPyramid(const at::Tensor& fmaps, int64_t num_levels = 4, int64_t radius = 3, bool half_storage = false);

  // coords: [B, E, h, w, 2]; ii, jj: [E] int64 frame indices (source, target). returns [B, E, L*(2r+1)^2, h, w].
  // num_levels = 1 builds and looks up level 0 only (no pooling; the fused kernel with one level): the on-the-fly
  // part of SlamOptions::frontend_corr = "hybrid", whose levels 1.. come from a CorrPyramid with first_level = 1.
  // Without a gradient to carry (grad mode off or no level requiring one) and within AltCorrLevels' limits it is
  // one fused kernel (ops::AltCorrLevels); otherwise the per-level AltCorr ops with autograd. The environment
  // variable D3FLOW_FUSED_CORR=0 forces the per-level path (for side-by-side benchmarks).
  at::Tensor Lookup(const at::Tensor& coords, const at::Tensor& ii, const at::Tensor& jj) const;

  int64_t num_channels() const { return num_levels_ * (2 * radius_ + 1) * (2 * radius_ + 1); }

 private:
  int64_t num_levels_, radius_;
  std::vector<at::Tensor> levels_;  // [B, N, h >> l, w >> l, C], already scaled by kCorrFeatureScale
  at::ScalarType compute_ = at::kFloat;  // fmaps' dtype: the coords' and the result's
};

}  // namespace ops
}  // namespace d3flow
