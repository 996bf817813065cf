// The dense bundle-adjustment (DBA) layer of DROID-SLAM with D3Flow's mask weighting (paper §3.3).
//
// Energy over edges (i, j) of the frame graph and pixels p of frame i (at 1/8 resolution):
//   E(G, d) = sum_ij sum_p || p*_ij - Pi(G_j G_i^-1 Pi^-1(p, d_i)) ||^2_{W_ij},  W_ij = diag(s * valid * w_d),
// with the targets p*_ij = p_ij + r_s (coords + static-flow residual), s = weight_scale (DROID's 0.001) and the
// D3Flow weight w_d = sigmoid(w - (1 - M_d) * eta_mask) (MaskedWeight below; M_d: 1 = static, 0 = dynamic).
// One Gauss-Newton step linearises coords with the analytic Jacobians of geo::ProjectiveTransform (left
// perturbations of T_i, T_j; disparity d_i), and solves
//   [ B   E ] [dxi]   [v]
//   [ E^T C ] [dz ] = [w]    with C diagonal (one entry per pixel of every source frame),
// by the Schur complement S = B - E C^-1 E^T, S dxi = v - E C^-1 w (Cholesky), dz = C^-1 (w - E^T dxi).
// Damping (DROID): B += diag(ep + lm * diag(B)); C += eta (GraphAgg's per-pixel damping) + 1e-7.
// Gauge: the first `fixedp` frames keep their poses. Updates: T <- Exp(dxi) T (geo::Retr), d <- d + dz, then
// DROID's clamps: d > max_disp -> 0, d >= min_disp. Only source frames (unique(ii)) get depth updates.
// A failed Cholesky (not positive definite) leaves that batch's poses unchanged (DROID's CholeskySolver).
//
// Everything is batched torch ops: it runs on CPU or CUDA tensors and autograd flows through H, b and the
// solve into target, weight, eta, disps and poses (tangent-space gradients, core/geometry/lie.h).
#pragma once

#include <string>
#include <utility>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace ba {

struct Options {
  int64_t fixedp = 1;          // number of leading frames whose poses are held fixed (gauge), >= 0
  double lm = 1e-4;            // Levenberg-Marquardt factor on diag(B), >= 0 (frontend 1e-4, global BA 1e-5)
  double ep = 0.1;             // constant pose damping, >= 0 (frontend 0.1, global BA 1e-2)
  double weight_scale = 1e-3;  // DROID's 0.001 * weight, > 0
  double min_disp = 1e-3;      // disparity clamp, >= 0
  double max_disp = 10.0;      // disparities above are reset to 0 (DROID), > min_disp
  // Throws d3flow::InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

// w_d = sigmoid(w - (1 - M_d) * eta_mask). confidence_logits, mask: [..., 2] (same shape, any device).
at::Tensor MaskedWeight(const at::Tensor& confidence_logits, const at::Tensor& mask, double eta_mask = 10.0);

// One full DBA step over poses and depths.
//   target:     [B, E, h, w, 2] target pixel coordinates in frame jj of the pixels of frame ii
//   weight:     [B, E, h, w, 2] per-component weights w_d (>= 0)
//   eta:        [B, N, h, w] per-pixel depth damping (undefined = 0)
//   poses:      [B, N, 7] SE3 T_cw;  disps: [B, N, h, w] inverse depth;  intrinsics: [B, N, 4] (fx fy cx cy, 1/8)
//   ii, jj:     [E] int64 edge lists (any device; moved to the data's device)
// Returns the updated (poses, disps). All float tensors: one dtype (float32/float64), one device.
std::pair<at::Tensor, at::Tensor> DenseBAStep(const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses,
                                              const at::Tensor& disps, const at::Tensor& intrinsics,
                                              const at::Tensor& ii, const at::Tensor& jj, const Options& opts);

// Motion-only step: the same energy with the depths held fixed (poses only; DROID's motion-only BA used by the
// trajectory filler). Returns the updated poses [B, N, 7].
at::Tensor MotionOnlyBAStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, const Options& opts);

}  // namespace ba
}  // namespace d3flow
