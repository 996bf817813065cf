// Umeyama (1991) least-squares similarity alignment of corresponding 3-D point sets (Eigen only, torch-free).
//
// Given src and dst, 3xN, column i of src corresponding to column i of dst, UmeyamaAlignment finds
//   (R, t, s) = argmin sum_i | dst_i - (s R src_i + t) |^2,   R in SO(3), s > 0 (s = 1 unless with_scale),
// with exactly the formulas of Umeyama, "Least-squares estimation of transformation parameters between two
// point patterns", PAMI 13(4), 1991, eqs. 38-42, as evo's geometry.umeyama_alignment writes them:
//   mu_x, mu_y       the means of src and dst
//   sigma_x^2        = 1/N sum |src_i - mu_x|^2
//   Sigma_xy         = 1/N sum (dst_i - mu_y)(src_i - mu_x)^T = U D V^T (SVD)
//   S                = diag(1, 1, -1) if det(U) det(V) < 0 (reflection case) else I
//   R                = U S V^T
//   s                = tr(D S) / sigma_x^2   (with_scale) else 1
//   t                = mu_y - s R mu_x
// Frames: src is typically the estimate, dst the reference (ground truth); the result maps src into dst's frame.
#pragma once

#include <Eigen/Core>

namespace d3flow {
namespace geo {

// A similarity transform p -> s R p + t. R: 3x3 rotation (det +1), t: in dst's units, s > 0.
struct Sim3Alignment {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  double s = 1.0;

  // Applies the transform to points (3xN).
  Eigen::Matrix3Xd Apply(const Eigen::Matrix3Xd& points) const;
};

// src, dst: 3xN, N >= 3, metres (any common unit). Throws d3flow::InvalidArgument when the sizes differ,
// N < 3, a value is not finite, or the input is degenerate (the covariance has rank < 2: all points equal
// or collinear, so the rotation is not determined), and when with_scale and src has zero spread.
Sim3Alignment UmeyamaAlignment(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale);

// rpg_trajectory_evaluation's `posyaw` alignment (Zhang & Scaramuzza 2018) for visual-inertial estimates, whose
// roll and pitch are observable from gravity: a rotation about the z axis (the gravity axis of the world frame,
// z up as in EuRoC / VIO worlds) and a translation, no scale (4 DoF),
//   (theta, t) = argmin sum_i | dst_i - (Rz(theta) src_i + t) |^2,
// in closed form over all points (rpg's align_umeyama(model = dst, data = src, known_scale, yaw_only) with
// align_num_frames = -1): with C = sum_i (src_i - mu_src)(dst_i - mu_dst)^T,
//   theta = atan2(C01 - C10, C00 + C11)   (rpg's get_best_yaw: pi/2 - atan2(B, A), the same angle),
//   t = mu_dst - Rz(theta) mu_src,  s = 1.
// src, dst: 3xN, N >= 2. Throws d3flow::InvalidArgument when the sizes differ, N < 2, a value is not finite, or
// the points have no horizontal (x-y) spread, so the yaw is not determined.
Sim3Alignment PosYawAlignment(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst);

}  // namespace geo
}  // namespace d3flow
