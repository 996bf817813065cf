// Per-edge linearisation of the DBA energy (dba.h): the blocks every edge contributes to the Gauss-Newton system,
// in DROID-SLAM's sparse layout, from an ATen implementation (any device, differentiable) or a CUDA kernel.
//
// For edge k = (i, j) = (ii[k], jj[k]) with residual r = target - coords and W = diag(s * valid * weight)
// (s = weight_scale), with J_i, J_j = d coords / d (left perturbation of T_i, T_j) and J_z = d coords / d d_i
// (geo::ProjectiveTransform):
//   H[k] = [[J_i^T W J_i, J_i^T W J_j], [J_j^T W J_i, J_j^T W J_j]]     (blocks Hii, Hij, Hji, Hjj, summed over pixels)
//   v[k] = [J_i^T W r, J_j^T W r]                                         (summed over pixels)
//   Ez[k] = [J_i^T W J_z, J_j^T W J_z]   per pixel of frame i: the coupling of pose i / pose j with the depth of
//                                        that pixel (6 x hw each; 2-vectors summed over the (u, v) components)
//   C[k] = J_z^T W J_z,  w[k] = J_z^T W r  per pixel of frame i
// Every block is a sum over the pixels of one edge, so a frame's depth block C is the sum of C[k] over the edges
// leaving it, and the Schur complement couples only poses of edges that share a source frame (dba.cc).
#pragma once

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace ba {

struct EdgeTerms {
  at::Tensor H;   // [B, E, 4, 6, 6]  Hii, Hij, Hji, Hjj
  at::Tensor v;   // [B, E, 2, 6]     vi, vj
  at::Tensor Ez;  // [B, E, 2, 6, hw] Ei, Ej (undefined without depth terms)
  at::Tensor C;   // [B, E, hw]       (undefined without depth terms)
  at::Tensor w;   // [B, E, hw]       (undefined without depth terms)
};

// ATen implementation (CPU or CUDA tensors; autograd flows into target, weight, poses and disps).
// Shapes as in DenseBAStep (dba.h); ii, jj int64 on the data's device; the inputs are not validated here.
EdgeTerms AssembleEdgesATen(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, double weight_scale, bool with_depth);

// True when this build has the CUDA assembly kernel (D3FLOW_WITH_CUDA).
bool HaveAssemblyKernel();

// The CUDA kernel (core/ba/cuda): one thread block per edge, same terms as AssembleEdgesATen to rounding.
// CUDA float32/float64 tensors, no autograd (the results do not require grad). Throws c10::Error when the build has
// no CUDA kernel or the tensors are not CUDA.
EdgeTerms AssembleEdgesCuda(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, double weight_scale, bool with_depth);

// The DBA's pose update without autograd: out = poses with out[b, fixed + p] = Exp(dx[b, p]) * poses[b, fixed + p]
// (geo::Retr's arithmetic to rounding, cuda/se3_retract.cuh). poses [B, N, 7], dx [B, (N - fixed) * 6] or
// [B, N - fixed, 6], same dtype (float32/float64) and device. RetractPosesHost: CPU tensors (a host loop);
// RetractPosesCuda: CUDA tensors, one kernel launch (throws c10::Error in a build without the CUDA kernels).
at::Tensor RetractPosesHost(const at::Tensor& poses, const at::Tensor& dx, int64_t fixed);
at::Tensor RetractPosesCuda(const at::Tensor& poses, const at::Tensor& dx, int64_t fixed);

}  // namespace ba
}  // namespace d3flow
