// Projective operations of DROID-SLAM on batched tensors: pinhole projection with inverse depth,
// the relative pose of edges (ii, jj), induced (static) flow, validity, and the analytic Jacobians the
// dense bundle adjustment needs.
//
// Conventions: OpenCV camera axes (x right, y down, z forward); poses are world->camera T_cw as SE3 tensors
// (core/geometry/lie.h); intrinsics [fx fy cx cy] in pixels of the image the disparities live on; disparity
// = inverse depth (1/m up to the scene scale). Pixel (u, v) is column u, row v, pixel centres at integers.
#pragma once

#include <tuple>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace geo {

// DROID's minimum depth for valid correspondences, in scene units.
constexpr double kMinDepth = 0.2;

// Pixel grid: [H, W, 2] with (u, v) = (column, row).
at::Tensor CoordsGrid(int64_t ht, int64_t wd, const c10::TensorOptions& opts);

// Inverse projection. disps: [B, N, H, W]; intrinsics: [B, N, 4]. Returns [B, N, H, W, 4] homogeneous points
// (X, Y, 1, d) with X = (u - cx) / fx, Y = (v - cy) / fy, i.e. the 3-D point (X/d, Y/d, 1/d).
at::Tensor Iproj(const at::Tensor& disps, const at::Tensor& intrinsics);

// Projection of homogeneous points X [B, E, H, W, 4] = (X, Y, Z, D) with intrinsics [B, E, 4]:
// (fx X / Z + cx, fy Y / Z + cy) -> [B, E, H, W, 2]. Z < kMinDepth/2 is replaced by 1 (as DROID does) so the
// result stays finite; such points are flagged invalid by ProjectiveTransform. If jp is given it receives
// d(u,v)/d(X,Y,Z,D) [B, E, H, W, 2, 4].
at::Tensor Proj(const at::Tensor& X, const at::Tensor& intrinsics, at::Tensor* jp = nullptr);

// Relative poses G_ij = T_j * T_i^-1 (frame i -> frame j) for edge lists ii, jj [E] (int64):
// poses [B, N, 7] -> [B, E, 7].
at::Tensor RelativePoses(const at::Tensor& poses, const at::Tensor& ii, const at::Tensor& jj);

struct ProjectiveResult {
  at::Tensor coords;  // [B, E, H, W, 2] pixel coordinates of frame-i pixels in frame j
  at::Tensor valid;   // [B, E, H, W, 1] 1 where both depths exceed kMinDepth (float, same dtype)
  at::Tensor Ji;      // [B, E, H, W, 2, 6] d coords / d (left perturbation of T_i)   (only with jacobian)
  at::Tensor Jj;      // [B, E, H, W, 2, 6] d coords / d (left perturbation of T_j)
  at::Tensor Jz;      // [B, E, H, W, 2, 1] d coords / d disparity of the frame-i pixel
};

// Map every pixel of frame ii[e] into frame jj[e]. poses [B, N, 7] (T_cw), disps [B, N, H, W],
// intrinsics [B, N, 4] (the intrinsics of frame ii are used for both views, as in DROID).
ProjectiveResult ProjectiveTransform(const at::Tensor& poses, const at::Tensor& disps,
                                     const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj,
                                     bool jacobian = false);

// Induced (static) flow coords - grid [B, E, H, W, 2] and the validity mask [B, E, H, W, 1].
std::tuple<at::Tensor, at::Tensor> InducedFlow(const at::Tensor& poses, const at::Tensor& disps,
                                               const at::Tensor& intrinsics, const at::Tensor& ii,
                                               const at::Tensor& jj);

}  // namespace geo
}  // namespace d3flow
