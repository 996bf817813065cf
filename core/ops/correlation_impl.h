// Internal to core/ops: argument checks shared by the CPU and CUDA kernels of the correlation ops.
#pragma once

#include <cstdint>

#include <ATen/core/Tensor.h>
#include <ATen/core/ATen_fwd.h>

namespace d3flow {
namespace ops {
namespace detail {

// TORCH_CHECKs shapes, dtypes (float32/float64, all equal) and devices (all equal) of corr_index's inputs.
void CheckCorrIndexArgs(const at::Tensor& volume, const at::Tensor& coords, int64_t radius);
void CheckCorrIndexBackwardArgs(const at::Tensor& grad, const at::Tensor& coords, int64_t radius, int64_t h2,
                                int64_t w2);
void CheckAltCorrArgs(const at::Tensor& fmap1, const at::Tensor& fmap2, const at::Tensor& coords,
                      int64_t radius);
// True when SetAltCorrLevelsKernel("tiled") is in effect (read by the CUDA kernel file at each launch).
bool AltCorrLevelsTiled();

void CheckAltCorrLevelsArgs(at::TensorList levels, const at::Tensor& coords, const at::Tensor& ii,
                            const at::Tensor& jj, int64_t radius);

}  // namespace detail
}  // namespace ops
}  // namespace d3flow
