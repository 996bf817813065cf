// Correlation lookup ops (DROID's CorrSampler and altcorr) as dispatcher ops `d3flow::corr_index` and
// `d3flow::alt_corr`, with CPU and CUDA kernels and autograd.
//
// Window layout (DROID's, kept so that DROID's corr_encoder weights apply unchanged): for radius r the output
// has (2r+1) x (2r+1) channels indexed [i][j], i = x offset + r (column), j = y offset + r (row); entry [i][j]
// is the bilinear sample of the target map at (x0 - r + i, y0 - r + j), where (x0, y0) = coords[n, :, y, x] is
// (column, row) in target pixels. Each of the four bilinear corners that falls outside the target contributes 0
// (zero padding). Non-finite coordinates give an all-zero window.
//
// Gradients flow to the volume / feature maps only; the coordinates are treated as constants (as in DROID,
// whose update loop detaches them). Throws c10::Error on bad shapes, dtypes or devices.
#pragma once

#include <cstdint>
#include <string>

#include <ATen/core/ATen_fwd.h>
#include <ATen/core/Tensor.h>

namespace d3flow {
namespace ops {

// Forces the registrations of libd3flow_ops to be linked and loaded; cheap, call it from users' constructors.
void EnsureOpsRegistered();

// Window lookup in a correlation volume.
//   volume: [N, h1, w1, h2, w2] float32/float64, any device; one h2 x w2 target map per source pixel.
//   coords: [N, 2, h1, w1] same dtype/device: (x, y) target coordinates of each source pixel.
//   returns [N, 2r+1, 2r+1, h1, w1] (layout above).
at::Tensor CorrIndex(const at::Tensor& volume, const at::Tensor& coords, int64_t radius);

// On-the-fly correlation: dot products of fmap1[n, y, x, :] with bilinearly sampled fmap2[n, :, :, :]
// (equal to CorrIndex on the volume fmap1 . fmap2^T, without storing it).
//   fmap1: [N, h1, w1, C] float32/float64 (channels last), fmap2: [N, h2, w2, C] same dtype/device,
//   coords: [N, 2, h1, w1] same dtype/device.  returns [N, 2r+1, 2r+1, h1, w1].
at::Tensor AltCorr(const at::Tensor& fmap1, const at::Tensor& fmap2, const at::Tensor& coords, int64_t radius);

// AltCorr over every level of a pyramid and every edge of a frame graph in one kernel (inference: no autograd
// kernel, so callers use it only when no gradient is needed; AltCorrPyramid::Lookup does). Equal to, for each
// level l, AltCorr(levels[0][b, ii[e]], levels[l][b, jj[e]], coords / 2^l, radius) stacked level-major -- without
// gathering the per-edge feature maps, the per-level coordinate copies and the concatenation.
//   levels: L tensors [B, N, h_l, w_l, C] float32/float64, same dtype/device, contiguous (channels last), h_0 x w_0
//           the source grid; coords: [B, E, h_0, w_0, 2] (x, y) at level 0, same dtype; ii, jj: [E] int64 frame
//           indices in [0, N). Limits: 1 <= L <= kAltCorrLevelsMaxLevels, radius <= kAltCorrLevelsMaxRadius,
//           C <= kAltCorrLevelsMaxChannels.  returns [B, E, L * (2r+1)^2, h_0, w_0].
//   Half storage (issue 18): float16 levels with float32 coords read each feature as float16 and compute in float32
//           (returns float32): exactly the float32 result on the levels converted to float32, with half the feature
//           bytes read (the lookup is bound by those reads on a GPU).
constexpr int64_t kAltCorrLevelsMaxLevels = 8;
constexpr int64_t kAltCorrLevelsMaxRadius = 4;
constexpr int64_t kAltCorrLevelsMaxChannels = 256;
at::Tensor AltCorrLevels(at::TensorList levels, const at::Tensor& coords, const at::Tensor& ii, const at::Tensor& jj,
                         int64_t radius);

// Which CUDA kernel AltCorrLevels runs (process-wide; the CPU kernel, the reference, ignores it):
//   "warp" (default): one warp per (edge, source pixel), the lanes splitting the channels, a shuffle reduction per tap.
//   "tiled": one block per (edge, 4x8 tile of source pixels); per level, the target features of the union of the
//           tile's windows are staged through shared memory in chunks of 16 channels (each read once per tile) and
//           each thread accumulates its own taps (no reductions); a tile whose union of windows exceeds the staging
//           capacity (incoherent flow) reads its taps from global memory instead. float32 arithmetic only: float64
//           levels keep the warp kernel. Equal to the warp kernel to float rounding (another summation order).
// SetAltCorrLevelsKernel throws c10::Error for any other name. Thread-safe (an atomic); meant to be set once, from a
// command's flags (--alt-corr-kernel), before the lookups run.
void SetAltCorrLevelsKernel(const std::string& name);
std::string GetAltCorrLevelsKernel();

}  // namespace ops
}  // namespace d3flow
