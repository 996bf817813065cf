// Induced (static) coordinates of the SLAM's edges without autograd, in one CUDA kernel (issue 18): what
// geo::ProjectiveTransform(poses, disps, intrinsics, src, dst, /*jacobian=*/false) returns for the layouts of
// slam::FactorGraph::InducedCoords and DistanceOneWay, without building those layouts (there the stacked
// ProjectiveTransform costs ~700 ATen ops per call on the GPU; the kernel is one launch plus a few checks).
//
// Edge k = (i, j) = (ii[k], jj[k]) maps every pixel of frame i, with frame i's disparities and intrinsics (for both
// views, as DROID), into frame j: G = T_j T_i^-1, X1 = G ((u - cx) / fx, (v - cy) / fy, 1, d),
// coords = (fx X1 / Z + cx, fy Y1 / Z + cy) with DROID's clamp (Z < geo::kMinDepth / 2 -> 1), valid = Z > kMinDepth.
// Arithmetic: core/ba/cuda/induced_coords.cuh (the same code runs on the host in InducedCoordsHost).
#pragma once

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace ba {

struct InducedOptions {
  // Edges with ii == jj use TranslationX(stereo_tx) * T_i as the target pose (FactorGraph::InducedCoords' stereo
  // edges into the right camera: stereo_tx = -baseline). Off: an (i, i) edge is the identity.
  bool stereo_self_edges = false;
  double stereo_tx = 0;
  // Keep only the translation of G (the translation-only flow of FactorGraph::DistanceOneWay).
  bool translation_only = false;
};

// poses [N, 7] SE3 T_cw, disps [N, H, W], intrinsics [N, 4] (fx fy cx cy), same dtype (float32/float64) and device;
// ii, jj [E] integer in [0, N) (any device; not range-checked on the GPU). Returns coords [E, H, W, 2] and, if valid
// is given, sets *valid [E, H, W] (1 / 0, disps' dtype). No autograd: the results never require grad.
// InducedCoordsCuda: CUDA tensors, one kernel launch; throws c10::Error naming the argument for CPU tensors or wrong
// shapes, and in a build without the CUDA kernels (D3FLOW_WITH_CUDA=OFF).
// InducedCoordsHost: CPU tensors, the kernel's arithmetic in a host loop (tests; the SLAM's CPU path keeps
// geo::ProjectiveTransform).
at::Tensor InducedCoordsCuda(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                             const at::Tensor& ii, const at::Tensor& jj, const InducedOptions& opts,
                             at::Tensor* valid = nullptr);
at::Tensor InducedCoordsHost(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                             const at::Tensor& ii, const at::Tensor& jj, const InducedOptions& opts,
                             at::Tensor* valid = nullptr);

// True when this build has the CUDA kernel (D3FLOW_WITH_CUDA).
bool HaveInducedCoordsKernel();

namespace detail {
// Shape / dtype / device checks shared by both entry points (fn names the caller in the message).
void CheckInducedArgs(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& intrinsics,
                      const at::Tensor& ii, const at::Tensor& jj, bool want_cuda, const char* fn);
}  // namespace detail

}  // namespace ba
}  // namespace d3flow
