// Schemas of the d3flow correlation ops, their C++ entry points, and the argument checks of the kernels.
#include "core/ops/correlation.h"

#include <atomic>

#include <torch/library.h>
#include <torch/torch.h>

#include "core/ops/correlation_impl.h"

namespace d3flow {
namespace ops {

TORCH_LIBRARY(d3flow, m) {
  m.def("corr_index(Tensor volume, Tensor coords, int radius) -> Tensor");
  m.def("corr_index_backward(Tensor grad, Tensor coords, int radius, int h2, int w2) -> Tensor");
  m.def("alt_corr(Tensor fmap1, Tensor fmap2, Tensor coords, int radius) -> Tensor");
  m.def("alt_corr_backward(Tensor grad, Tensor fmap1, Tensor fmap2, Tensor coords, int radius) -> (Tensor, Tensor)");
  m.def("alt_corr_levels(Tensor[] levels, Tensor coords, Tensor ii, Tensor jj, int radius) -> Tensor");
}

void EnsureOpsRegistered() {
  // Looking the schema up proves the TORCH_LIBRARY block above ran in this process.
  c10::Dispatcher::singleton().findSchemaOrThrow("d3flow::corr_index", "");
}

at::Tensor CorrIndex(const at::Tensor& volume, const at::Tensor& coords, int64_t radius) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("d3flow::corr_index", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&, int64_t)>();
  return op.call(volume, coords, radius);
}

at::Tensor AltCorr(const at::Tensor& fmap1, const at::Tensor& fmap2, const at::Tensor& coords, int64_t radius) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("d3flow::alt_corr", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&, const at::Tensor&, int64_t)>();
  return op.call(fmap1, fmap2, coords, radius);
}

at::Tensor AltCorrLevels(at::TensorList levels, const at::Tensor& coords, const at::Tensor& ii, const at::Tensor& jj,
                         int64_t radius) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("d3flow::alt_corr_levels", "")
                       .typed<at::Tensor(at::TensorList, const at::Tensor&, const at::Tensor&, const at::Tensor&,
                                         int64_t)>();
  return op.call(levels, coords, ii, jj, radius);
}

namespace {
std::atomic<bool> g_alt_corr_levels_tiled{false};  // SetAltCorrLevelsKernel: "warp" (false, default) | "tiled"
}  // namespace

void SetAltCorrLevelsKernel(const std::string& name) {
  TORCH_CHECK(name == "warp" || name == "tiled", "alt_corr_levels kernel must be warp or tiled, got '", name, "'");
  g_alt_corr_levels_tiled.store(name == "tiled");
}

std::string GetAltCorrLevelsKernel() { return g_alt_corr_levels_tiled.load() ? "tiled" : "warp"; }

namespace detail {
bool AltCorrLevelsTiled() { return g_alt_corr_levels_tiled.load(); }

namespace {
void CheckFloating(const at::Tensor& t, const char* name) {
  TORCH_CHECK(t.defined(), name, " is undefined");
  TORCH_CHECK(t.scalar_type() == at::kFloat || t.scalar_type() == at::kDouble, name,
              " must be float32 or float64, got ", t.scalar_type());
}
void CheckSame(const at::Tensor& a, const char* an, const at::Tensor& b, const char* bn) {
  TORCH_CHECK(a.scalar_type() == b.scalar_type(), an, " and ", bn, " must have the same dtype, got ",
              a.scalar_type(), " and ", b.scalar_type());
  TORCH_CHECK(a.device() == b.device(), an, " and ", bn, " must be on the same device, got ", a.device(),
              " and ", b.device());
}
void CheckCoords(const at::Tensor& coords, int64_t n, int64_t h1, int64_t w1) {
  TORCH_CHECK(coords.dim() == 4 && coords.size(0) == n && coords.size(1) == 2 && coords.size(2) == h1 &&
                  coords.size(3) == w1,
              "coords must be [N, 2, h1, w1] = [", n, ", 2, ", h1, ", ", w1, "], got ", coords.sizes());
}
}  // namespace

void CheckCorrIndexArgs(const at::Tensor& volume, const at::Tensor& coords, int64_t radius) {
  CheckFloating(volume, "volume");
  CheckFloating(coords, "coords");
  CheckSame(volume, "volume", coords, "coords");
  TORCH_CHECK(volume.dim() == 5, "volume must be [N, h1, w1, h2, w2], got ", volume.sizes());
  TORCH_CHECK(radius >= 0 && radius <= 32, "radius must be in [0, 32], got ", radius);
  CheckCoords(coords, volume.size(0), volume.size(1), volume.size(2));
}

void CheckCorrIndexBackwardArgs(const at::Tensor& grad, const at::Tensor& coords, int64_t radius, int64_t h2,
                                int64_t w2) {
  CheckFloating(grad, "grad");
  CheckFloating(coords, "coords");
  CheckSame(grad, "grad", coords, "coords");
  TORCH_CHECK(radius >= 0 && radius <= 32, "radius must be in [0, 32], got ", radius);
  TORCH_CHECK(h2 >= 0 && w2 >= 0, "h2, w2 must be >= 0, got ", h2, ", ", w2);
  TORCH_CHECK(grad.dim() == 5 && grad.size(1) == 2 * radius + 1 && grad.size(2) == 2 * radius + 1,
              "grad must be [N, 2r+1, 2r+1, h1, w1], got ", grad.sizes());
  CheckCoords(coords, grad.size(0), grad.size(3), grad.size(4));
}

void CheckAltCorrArgs(const at::Tensor& fmap1, const at::Tensor& fmap2, const at::Tensor& coords,
                      int64_t radius) {
  CheckFloating(fmap1, "fmap1");
  CheckFloating(fmap2, "fmap2");
  CheckFloating(coords, "coords");
  CheckSame(fmap1, "fmap1", fmap2, "fmap2");
  CheckSame(fmap1, "fmap1", coords, "coords");
  TORCH_CHECK(fmap1.dim() == 4, "fmap1 must be [N, h1, w1, C], got ", fmap1.sizes());
  TORCH_CHECK(fmap2.dim() == 4 && fmap2.size(0) == fmap1.size(0) && fmap2.size(3) == fmap1.size(3),
              "fmap2 must be [N, h2, w2, C] with N, C of fmap1 ", fmap1.sizes(), ", got ", fmap2.sizes());
  TORCH_CHECK(radius >= 0 && radius <= 32, "radius must be in [0, 32], got ", radius);
  CheckCoords(coords, fmap1.size(0), fmap1.size(1), fmap1.size(2));
}

void CheckAltCorrLevelsArgs(at::TensorList levels, const at::Tensor& coords, const at::Tensor& ii,
                            const at::Tensor& jj, int64_t radius) {
  const int64_t nl = static_cast<int64_t>(levels.size());
  TORCH_CHECK(nl >= 1 && nl <= kAltCorrLevelsMaxLevels, "alt_corr_levels: 1 to ", kAltCorrLevelsMaxLevels,
              " levels, got ", nl);
  TORCH_CHECK(radius >= 0 && radius <= kAltCorrLevelsMaxRadius, "alt_corr_levels: radius must be in [0, ",
              kAltCorrLevelsMaxRadius, "], got ", radius);
  const at::Tensor& l0 = levels[0];
  // float16 storage with float32 coords (the half-storage lookup), else float32/float64 throughout.
  const bool half = l0.defined() && l0.scalar_type() == at::kHalf;
  if (!half) CheckFloating(l0, "levels[0]");
  TORCH_CHECK(l0.dim() == 5, "alt_corr_levels: levels[0] must be [B, N, h, w, C], got ", l0.sizes());
  TORCH_CHECK(l0.size(4) <= kAltCorrLevelsMaxChannels, "alt_corr_levels: at most ", kAltCorrLevelsMaxChannels,
              " channels, got ", l0.size(4));
  for (int64_t l = 0; l < nl; ++l) {
    const at::Tensor& lv = levels[l];
    if (!half) CheckFloating(lv, "levels[l]");
    CheckSame(l0, "levels[0]", lv, "levels[l]");
    TORCH_CHECK(lv.dim() == 5 && lv.size(0) == l0.size(0) && lv.size(1) == l0.size(1) && lv.size(4) == l0.size(4),
                "alt_corr_levels: levels[", l, "] must be [B, N, h_l, w_l, C] with B, N, C of levels[0] ",
                l0.sizes(), ", got ", lv.sizes());
    TORCH_CHECK(lv.is_contiguous(), "alt_corr_levels: levels[", l, "] must be contiguous");
  }
  CheckFloating(coords, "coords");
  if (half) {
    TORCH_CHECK(coords.scalar_type() == at::kFloat && coords.device() == l0.device(),
                "alt_corr_levels: float16 levels need float32 coords on their device, got ", coords.scalar_type(),
                " on ", coords.device());
  } else {
    CheckSame(l0, "levels[0]", coords, "coords");
  }
  TORCH_CHECK(ii.dim() == 1 && jj.dim() == 1 && ii.size(0) == jj.size(0) && ii.scalar_type() == at::kLong &&
                  jj.scalar_type() == at::kLong && ii.device() == l0.device() && jj.device() == l0.device(),
              "alt_corr_levels: ii, jj must be [E] int64 on the levels' device");
  TORCH_CHECK(coords.dim() == 5 && coords.size(0) == l0.size(0) && coords.size(1) == ii.size(0) &&
                  coords.size(2) == l0.size(2) && coords.size(3) == l0.size(3) && coords.size(4) == 2,
              "alt_corr_levels: coords must be [B, E, h, w, 2] = [", l0.size(0), ", ", ii.size(0), ", ",
              l0.size(2), ", ", l0.size(3), ", 2], got ", coords.sizes());
}

}  // namespace detail
}  // namespace ops
}  // namespace d3flow
