// Tensor-facing wrapper of the fused induced-coordinates kernel (compiled only with D3FLOW_WITH_CUDA): checks,
// contiguous inputs, device guard, current stream, dtype dispatch, launch check.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>

#include "core/ba/cuda/induced_coords_kernel.h"
#include "core/ba/induced_coords.h"
#include "core/ba/induced_coords_args.h"

namespace d3flow {
namespace ba {

bool HaveInducedCoordsKernel() { return true; }

at::Tensor InducedCoordsCuda(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                             const at::Tensor& ii, const at::Tensor& jj, const InducedOptions& opts,
                             at::Tensor* valid) {
  detail::CheckInducedArgs(poses, disps, intrinsics, ii, jj, true, "ba::InducedCoordsCuda");
  const int64_t h = disps.size(1), w = disps.size(2), e = ii.size(0);
  c10::cuda::CUDAGuard guard(disps.device());
  auto ps = poses.contiguous(), ds = disps.contiguous(), ks = intrinsics.contiguous();
  auto iic = ii.to(disps.device(), at::kLong).contiguous(), jjc = jj.to(disps.device(), at::kLong).contiguous();
  // No autograd: the outputs are fresh tensors the kernel writes (inference paths only).
  auto coords = at::empty({e, h, w, 2}, disps.options());
  auto vd = at::empty({e, h, w}, disps.options());
  if (valid) *valid = vd;
  if (e == 0 || h * w == 0) return coords;
  TORCH_CHECK(h * w <= int64_t(2147483647) * 256, "ba::InducedCoordsCuda: frame too large (", h, " x ", w, ")");
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream(disps.device().index()).stream();
  AT_DISPATCH_FLOATING_TYPES(disps.scalar_type(), "induced_coords_cuda", [&] {
    const auto a = detail::MakeInducedArgs<scalar_t>(ps, ds, ks, iic, jjc, opts, coords, vd);
    C10_CUDA_CHECK(cuda::LaunchInducedCoords<scalar_t>(a, stream));
  });
  return coords;
}

}  // namespace ba
}  // namespace d3flow
