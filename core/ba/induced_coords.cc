// Host side of the fused induced coordinates (induced_coords.h): argument checks, the host loop over the kernel's
// arithmetic, and the stubs of a build without the CUDA kernel.
#include "core/ba/induced_coords.h"

#include <ATen/ATen.h>
#include <ATen/Dispatch.h>

#include "core/ba/cuda/induced_coords.cuh"
#include "core/ba/induced_coords_args.h"

namespace d3flow {
namespace ba {
namespace detail {

void CheckInducedArgs(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                      const at::Tensor& ii, const at::Tensor& jj, bool want_cuda, const char* fn) {
  TORCH_CHECK(poses.defined() && disps.defined() && intrinsics.defined() && ii.defined() && jj.defined(), fn,
              ": undefined tensor argument");
  const char* where = want_cuda ? "CUDA" : "CPU";
  TORCH_CHECK(poses.is_cuda() == want_cuda, fn, ": poses must be a ", where, " tensor, got ", poses.device());
  TORCH_CHECK(disps.is_cuda() == want_cuda, fn, ": disps must be a ", where, " tensor, got ", disps.device());
  TORCH_CHECK(intrinsics.is_cuda() == want_cuda, fn, ": intrinsics must be a ", where, " tensor, got ",
              intrinsics.device());
  TORCH_CHECK(poses.device() == disps.device() && intrinsics.device() == disps.device(), fn,
              ": poses ", poses.device(), ", disps ", disps.device(), " and intrinsics ", intrinsics.device(),
              " must share one device");
  TORCH_CHECK(disps.scalar_type() == at::kFloat || disps.scalar_type() == at::kDouble, fn,
              ": disps must be float32 or float64, got ", disps.scalar_type());
  TORCH_CHECK(poses.scalar_type() == disps.scalar_type(), fn, ": poses (", poses.scalar_type(),
              ") must have disps' dtype (", disps.scalar_type(), ")");
  TORCH_CHECK(intrinsics.scalar_type() == disps.scalar_type(), fn, ": intrinsics (", intrinsics.scalar_type(),
              ") must have disps' dtype (", disps.scalar_type(), ")");
  TORCH_CHECK(disps.dim() == 3, fn, ": disps must be [N, H, W], got ", disps.sizes());
  const int64_t n = disps.size(0);
  TORCH_CHECK(poses.dim() == 2 && poses.size(0) == n && poses.size(1) == 7, fn, ": poses must be [N = ", n,
              ", 7], got ", poses.sizes());
  TORCH_CHECK(intrinsics.dim() == 2 && intrinsics.size(0) == n && intrinsics.size(1) == 4, fn,
              ": intrinsics must be [N = ", n, ", 4], got ", intrinsics.sizes());
  TORCH_CHECK(ii.dim() == 1 && !at::isFloatingType(ii.scalar_type()) && ii.scalar_type() != at::kBool, fn,
              ": ii must be a 1-D integer tensor, got ", ii.sizes(), " ", ii.scalar_type());
  TORCH_CHECK(jj.dim() == 1 && !at::isFloatingType(jj.scalar_type()) && jj.scalar_type() != at::kBool, fn,
              ": jj must be a 1-D integer tensor, got ", jj.sizes(), " ", jj.scalar_type());
  TORCH_CHECK(ii.size(0) == jj.size(0), fn, ": ii [", ii.size(0), "] and jj [", jj.size(0),
              "] must have the same length");
}

}  // namespace detail

at::Tensor InducedCoordsHost(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                             const at::Tensor& ii, const at::Tensor& jj, const InducedOptions& opts,
                             at::Tensor* valid) {
  detail::CheckInducedArgs(poses, disps, intrinsics, ii, jj, false, "ba::InducedCoordsHost");
  const int64_t n = disps.size(0), h = disps.size(1), w = disps.size(2), e = ii.size(0);
  auto iic = ii.to(at::kLong).contiguous(), jjc = jj.to(at::kLong).contiguous();
  if (e > 0) {
    TORCH_CHECK(iic.min().item<int64_t>() >= 0 && iic.max().item<int64_t>() < n,
                "ba::InducedCoordsHost: ii outside [0, N = ", n, ")");
    TORCH_CHECK(jjc.min().item<int64_t>() >= 0 && jjc.max().item<int64_t>() < n,
                "ba::InducedCoordsHost: jj outside [0, N = ", n, ")");
  }
  auto ps = poses.contiguous(), ds = disps.contiguous(), ks = intrinsics.contiguous();
  auto coords = at::empty({e, h, w, 2}, disps.options());
  auto vd = at::empty({e, h, w}, disps.options());
  AT_DISPATCH_FLOATING_TYPES(disps.scalar_type(), "induced_coords_host", [&] {
    const auto a = detail::MakeInducedArgs<scalar_t>(ps, ds, ks, iic, jjc, opts, coords, vd);
    for (int64_t k = 0; k < e; ++k) {
      const auto s = cuda::MakeInducedEdge(a, k);
      for (int64_t p = 0; p < h * w; ++p) cuda::InducedPixel(a, s, k, p);
    }
  });
  if (valid) *valid = vd;
  return coords;
}

#ifndef D3FLOW_HAVE_CUDA
bool HaveInducedCoordsKernel() { return false; }

at::Tensor InducedCoordsCuda(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                             const at::Tensor& ii, const at::Tensor& jj, const InducedOptions&, at::Tensor*) {
  // The argument checks first, so that a CPU tensor gets the same message in every build.
  detail::CheckInducedArgs(poses, disps, intrinsics, ii, jj, true, "ba::InducedCoordsCuda");
  TORCH_CHECK(false, "ba::InducedCoordsCuda: this build has no CUDA kernels (configure with D3FLOW_WITH_CUDA=ON)");
}
#endif

}  // namespace ba
}  // namespace d3flow
