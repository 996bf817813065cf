// Per-edge DBA terms in batched ATen ops (the reference for the CUDA kernel; differentiable).
#include "core/ba/ba_assembly.h"

#include <torch/torch.h>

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
#endif

}  // namespace ba
}  // namespace d3flow
