// CorrPyramid / AltCorrPyramid: DROID's pyramids built from at:: ops around the d3flow correlation ops.
#include "core/ops/corr_pyramid.h"

#include <torch/torch.h>

#include <cstdlib>
#include <string>

#include "core/ops/correlation.h"

namespace d3flow {
namespace ops {
namespace {
// D3FLOW_FUSED_CORR=0 turns the fused lookup off (the per-level path: for side-by-side benchmarks); read once.
bool FusedLookupEnabled() {
  static const bool enabled = [] {
    const char* v = std::getenv("D3FLOW_FUSED_CORR");
    return v == nullptr || std::string(v) != "0";
  }();
  return enabled;
}
void CheckPyramidOptions(int64_t num_levels, int64_t radius) {
  TORCH_CHECK(num_levels >= 1 && num_levels <= 8, "num_levels must be in [1, 8], got ", num_levels);
  TORCH_CHECK(radius >= 0 && radius <= 32, "radius must be in [0, 32], got ", radius);
}
// coords [B, E, h, w, 2] -> [B*E, 2, h, w] scaled by 1/2^level.
at::Tensor LevelCoords(const at::Tensor& coords, int64_t level) {
  const int64_t b = coords.size(0), e = coords.size(1), h = coords.size(2), w = coords.size(3);
  return (coords.permute({0, 1, 4, 2, 3}).reshape({b * e, 2, h, w}) / static_cast<double>(1 << level))
      .contiguous();
}
// 2x2 average pooling of [*, C, H, W]; a map smaller than 2 in H or W pools to an empty one (its lookups are 0).
at::Tensor Pool2(const at::Tensor& x) {
  if (x.size(-1) < 2 || x.size(-2) < 2) {
    auto sizes = x.sizes().vec();
    sizes[sizes.size() - 1] /= 2;
    sizes[sizes.size() - 2] /= 2;
    return at::zeros(sizes, x.options());
  }
  return at::avg_pool2d(x, {2, 2}, {2, 2});
}
}  // namespace

CorrPyramid::CorrPyramid(const at::Tensor& fmap1, const at::Tensor& fmap2, int64_t num_levels, int64_t radius,
                         int64_t first_level)
    : num_levels_(num_levels), radius_(radius), first_level_(first_level) {
  EnsureOpsRegistered();
  CheckPyramidOptions(num_levels, radius);
  TORCH_CHECK(first_level >= 0 && first_level < num_levels, "CorrPyramid: first_level must be in [0, ", num_levels,
              "), got ", first_level);
  TORCH_CHECK(fmap1.dim() == 5 && fmap1.sizes() == fmap2.sizes(),
              "CorrPyramid: fmap1 and fmap2 must both be [B, E, C, h, w], got ", fmap1.sizes(), " and ",
              fmap2.sizes());
  batch_ = fmap1.size(0);
  edges_ = fmap1.size(1);
  ht_ = fmap1.size(3);
  wd_ = fmap1.size(4);
  const int64_t c = fmap1.size(2), be = batch_ * edges_, hw = ht_ * wd_;
  auto f1 = fmap1.reshape({be, c, hw}) * kCorrFeatureScale;
  // first_level > 0: the target features pooled to that level first (pooling the volume over its target dims equals
  // pooling the target features: the dot product is linear), so level 0's volume is never built.
  auto t2 = fmap2.reshape({be, c, ht_, wd_}) * kCorrFeatureScale;
  for (int64_t l = 0; l < first_level_; ++l) t2 = Pool2(t2);
  const int64_t h2 = t2.size(2), w2 = t2.size(3);
  auto corr = at::matmul(f1.transpose(1, 2), t2.reshape({be, c, h2 * w2}));  // [BE, hw, h2 w2]
  corr = corr.reshape({be * hw, 1, h2, w2});
  for (int64_t l = first_level_; l < num_levels_; ++l) {
    levels_.push_back(corr.reshape({be, ht_, wd_, corr.size(2), corr.size(3)}));
    if (l + 1 < num_levels_) corr = Pool2(corr);
  }
}

CorrPyramid CorrPyramid::FromLevels(std::vector<at::Tensor> levels, int64_t radius, int64_t batch,
                                    int64_t first_level) {
  EnsureOpsRegistered();
  const int64_t stored = int64_t(levels.size()), f = first_level;
  TORCH_CHECK(f >= 0 && stored >= 1, "CorrPyramid::FromLevels: at least one level and first_level >= 0, got ",
              stored, " levels, first_level ", f);
  CheckPyramidOptions(f + stored, radius);
  const auto& l0 = levels[0];
  TORCH_CHECK(l0.defined() && l0.dim() == 5 && (l0.size(1) >> f) == l0.size(3) && (l0.size(2) >> f) == l0.size(4),
              "CorrPyramid::FromLevels: levels[0] must be [B*E, h, w, h >> ", f, ", w >> ", f, "], got ",
              l0.defined() ? l0.sizes() : at::IntArrayRef{});
  TORCH_CHECK(l0.scalar_type() == at::kFloat || l0.scalar_type() == at::kDouble,
              "CorrPyramid::FromLevels: levels must be float32/float64, got ", l0.scalar_type());
  TORCH_CHECK(batch >= 1 && l0.size(0) % batch == 0, "CorrPyramid::FromLevels: batch ", batch,
              " must divide the levels' rows ", l0.size(0));
  const int64_t rows = l0.size(0), h = l0.size(1), w = l0.size(2);
  for (int64_t k = 1; k < stored; ++k) {
    const auto& lv = levels[size_t(k)];
    const int64_t l = f + k;
    TORCH_CHECK(lv.defined() && lv.dim() == 5 && lv.size(0) == rows && lv.size(1) == h && lv.size(2) == w &&
                    lv.size(3) == (h >> l) && lv.size(4) == (w >> l),
                "CorrPyramid::FromLevels: levels[", k, "] (level ", l, ") must be [", rows, ", ", h, ", ", w, ", ",
                h >> l, ", ", w >> l, "], got ", lv.defined() ? lv.sizes() : at::IntArrayRef{});
    TORCH_CHECK(lv.scalar_type() == l0.scalar_type() && lv.device() == l0.device(),
                "CorrPyramid::FromLevels: levels must share one dtype and device");
  }
  CorrPyramid p;
  p.num_levels_ = f + stored;
  p.first_level_ = f;
  p.radius_ = radius;
  p.batch_ = batch;
  p.edges_ = rows / batch;
  p.ht_ = h;
  p.wd_ = w;
  p.levels_ = std::move(levels);
  return p;
}

at::Tensor CorrPyramid::Lookup(const at::Tensor& coords) const {
  TORCH_CHECK(coords.dim() == 5 && coords.size(0) == batch_ && coords.size(1) == edges_ && coords.size(2) == ht_ &&
                  coords.size(3) == wd_ && coords.size(4) == 2,
              "CorrPyramid::Lookup: coords must be [", batch_, ", ", edges_, ", ", ht_, ", ", wd_, ", 2], got ",
              coords.sizes());
  // The level-0 coordinates [B*E, 2, h, w] once, each level's divided from them (the same values as LevelCoords
  // per level: division by 2^l is exact; fewer ops per lookup, which the SLAM frontend runs at every update).
  const auto c0 = LevelCoords(coords.to(levels_[0].scalar_type()), 0);
  std::vector<at::Tensor> out;
  for (int64_t l = first_level_; l < num_levels_; ++l) {
    auto c = l == 0 ? c0 : c0 / static_cast<double>(1 << l);
    out.push_back(CorrIndex(levels_[size_t(l - first_level_)], c, radius_).reshape({batch_, edges_, -1, ht_, wd_}));
  }
  return out.size() == 1 ? out[0] : at::cat(out, 2);
}

AltCorrPyramid::AltCorrPyramid(const at::Tensor& fmaps, int64_t num_levels, int64_t radius, bool half_storage)
    : num_levels_(num_levels), radius_(radius), compute_(fmaps.scalar_type()) {
  EnsureOpsRegistered();
  CheckPyramidOptions(num_levels, radius);
  TORCH_CHECK(fmaps.dim() == 5, "AltCorrPyramid: fmaps must be [B, N, C, h, w], got ", fmaps.sizes());
  TORCH_CHECK(!half_storage || fmaps.scalar_type() == at::kFloat,
              "AltCorrPyramid: half storage needs float32 fmaps, got ", fmaps.scalar_type());
  const int64_t b = fmaps.size(0), n = fmaps.size(1), c = fmaps.size(2);
  auto f = fmaps.reshape({b * n, c, fmaps.size(3), fmaps.size(4)}) * kCorrFeatureScale;
  for (int64_t l = 0; l < num_levels_; ++l) {
    // Channels last, contiguous (the fused lookup reads the levels in place).
    auto lv = f.permute({0, 2, 3, 1}).reshape({b, n, f.size(2), f.size(3), c});
    levels_.push_back(half_storage ? lv.to(at::kHalf).contiguous() : lv.contiguous());
    // Pooling the target features equals pooling the volume over its target dims (the dot product is linear).
    if (l + 1 < num_levels_) f = Pool2(f);
  }
}

at::Tensor AltCorrPyramid::Lookup(const at::Tensor& coords, const at::Tensor& ii, const at::Tensor& jj) const {
  const auto& l0 = levels_[0];
  TORCH_CHECK(ii.dim() == 1 && jj.dim() == 1 && ii.size(0) == jj.size(0), "AltCorrPyramid::Lookup: ii, jj must be [E]");
  const int64_t b = l0.size(0), e = ii.size(0), h = l0.size(2), w = l0.size(3), c = l0.size(4);
  TORCH_CHECK(coords.dim() == 5 && coords.size(0) == b && coords.size(1) == e && coords.size(2) == h &&
                  coords.size(3) == w && coords.size(4) == 2,
              "AltCorrPyramid::Lookup: coords must be [", b, ", ", e, ", ", h, ", ", w, ", 2], got ",
              coords.sizes());
  auto iid = ii.to(l0.device(), at::kLong), jjd = jj.to(l0.device(), at::kLong);
  // Without a gradient to carry (the SLAM), one fused kernel over all levels and edges (ops::AltCorrLevels:
  // equal to the per-level path below, bit for bit on the CPU).
  bool needs_grad = false;
  for (const auto& lv : levels_) needs_grad = needs_grad || lv.requires_grad();
  if (!(needs_grad && at::GradMode::is_enabled()) && FusedLookupEnabled() && radius_ <= kAltCorrLevelsMaxRadius &&
      c <= kAltCorrLevelsMaxChannels) {
    return AltCorrLevels(levels_, coords.to(compute_).contiguous(), iid.contiguous(), jjd.contiguous(), radius_);
  }
  // Per level (half storage: the levels back in fmaps' dtype first, the same numbers).
  auto f1 = l0.to(compute_).index_select(1, iid).reshape({b * e, h, w, c});
  std::vector<at::Tensor> out;
  for (int64_t l = 0; l < num_levels_; ++l) {
    const auto lv = levels_[l].to(compute_);
    auto f2 = lv.index_select(1, jjd).reshape({b * e, lv.size(2), lv.size(3), c});
    auto cl = LevelCoords(coords.to(compute_), l);
    out.push_back(AltCorr(f1, f2, cl, radius_).reshape({b, e, -1, h, w}));
  }
  return at::cat(out, 2);
}

}  // namespace ops
}  // namespace d3flow
