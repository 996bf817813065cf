// Per-edge DBA terms in batched ATen ops (the reference for the CUDA kernel; differentiable).
#include "core/ba/ba_assembly.h"

#include <torch/torch.h>

#include <ATen/Dispatch.h>

#include "core/ba/cuda/se3_retract.cuh"
#include "core/geometry/projective.h"

namespace d3flow {
namespace ba {

EdgeTerms AssembleEdgesATen(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, double weight_scale, bool with_depth) {
  constexpr int64_t kD = 6;
  const int64_t b = disps.size(0), hw = disps.size(2) * disps.size(3), e = ii.size(0);
  auto pt = geo::ProjectiveTransform(poses, disps, intrinsics, ii, jj, /*jacobian=*/true);
  auto r = (target - pt.coords).reshape({b, e, hw * 2, 1});
  auto wt = (weight_scale * pt.valid * weight).reshape({b, e, hw * 2, 1});
  auto Ji = pt.Ji.reshape({b, e, hw * 2, kD});
  auto Jj = pt.Jj.reshape({b, e, hw * 2, kD});
  auto wJiT = (wt * Ji).transpose(2, 3);  // [B, E, D, 2hw]
  auto wJjT = (wt * Jj).transpose(2, 3);
  EdgeTerms t;
  auto hij = at::matmul(wJiT, Jj);
  t.H = at::stack({at::matmul(wJiT, Ji), hij, hij.transpose(-1, -2), at::matmul(wJjT, Jj)}, 2);
  t.v = at::stack({at::matmul(wJiT, r).squeeze(-1), at::matmul(wJjT, r).squeeze(-1)}, 2);
  if (!with_depth) return t;
  auto Jz = pt.Jz.reshape({b, e, 1, hw, 2});
  auto wv = wt.reshape({b, e, hw, 2});
  auto rv = r.reshape({b, e, hw, 2});
  auto Ei = (wJiT.reshape({b, e, kD, hw, 2}) * Jz).sum(-1);  // [B, E, D, hw]
  auto Ej = (wJjT.reshape({b, e, kD, hw, 2}) * Jz).sum(-1);
  t.Ez = at::stack({Ei, Ej}, 2);
  auto jz = Jz.squeeze(2);
  t.C = (wv * jz * jz).sum(-1);
  t.w = (wv * rv * jz).sum(-1);
  return t;
}

#ifndef D3FLOW_HAVE_CUDA
bool HaveAssemblyKernel() { return false; }

EdgeTerms AssembleEdgesCuda(const at::Tensor&, const at::Tensor&, const at::Tensor&, const at::Tensor&,
                            const at::Tensor&, const at::Tensor&, const at::Tensor&, double, bool) {
  TORCH_CHECK(false, "ba::AssembleEdgesCuda: this build has no CUDA kernels (configure with D3FLOW_WITH_CUDA=ON)");
}

at::Tensor RetractPosesCuda(const at::Tensor&, const at::Tensor&, int64_t) {
  TORCH_CHECK(false, "ba::RetractPosesCuda: this build has no CUDA kernels (configure with D3FLOW_WITH_CUDA=ON)");
}
#endif

namespace {
void CheckRetractArgs(const at::Tensor& poses, const at::Tensor& dx, int64_t fixed, const char* fn) {
  TORCH_CHECK(poses.dim() == 3 && poses.size(2) == 7, fn, ": poses must be [B, N, 7], got ", poses.sizes());
  const int64_t b = poses.size(0), n = poses.size(1);
  TORCH_CHECK(fixed >= 0 && fixed <= n, fn, ": fixed = ", fixed, " outside [0, N = ", n, "]");
  TORCH_CHECK(dx.numel() == b * (n - fixed) * 6 && dx.dim() >= 1 && dx.size(0) == b, fn, ": dx must hold [B, ",
              n - fixed, ", 6], got ", dx.sizes());
  TORCH_CHECK(dx.scalar_type() == poses.scalar_type() && dx.device() == poses.device(), fn,
              ": poses and dx must share dtype and device");
  TORCH_CHECK(poses.scalar_type() == at::kFloat || poses.scalar_type() == at::kDouble, fn,
              ": float32 or float64 expected, got ", poses.scalar_type());
}
}  // namespace

at::Tensor RetractPosesHost(const at::Tensor& poses, const at::Tensor& dx, int64_t fixed) {
  CheckRetractArgs(poses, dx, fixed, "ba::RetractPosesHost");
  TORCH_CHECK(poses.device().is_cpu(), "ba::RetractPosesHost: CPU tensors expected, got ", poses.device());
  const int64_t b = poses.size(0), n = poses.size(1), P = n - fixed;
  auto out = poses.clone(at::MemoryFormat::Contiguous);
  if (b * P == 0) return out;
  auto dxc = dx.contiguous();
  AT_DISPATCH_FLOATING_TYPES(poses.scalar_type(), "ba_retract_host", [&] {
    const scalar_t* d = dxc.data_ptr<scalar_t>();
    scalar_t* o = out.data_ptr<scalar_t>();
    for (int64_t bt = 0; bt < b; ++bt)
      for (int64_t p = 0; p < P; ++p) {
        scalar_t* row = o + (bt * n + fixed + p) * 7;
        cuda::Se3Retract(d + (bt * P + p) * 6, row, row);  // reads the row before it writes it
      }
  });
  return out;
}

}  // namespace ba
}  // namespace d3flow
