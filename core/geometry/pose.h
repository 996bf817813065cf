// The one pose type: the 7-vector tx ty tz qx qy qz qw (Hamilton, w last) of the dataloader (ground truth,
// shards), the SLAM (results, keyframes) and the evaluator, and its conversion to / from Eigen rigid transforms.
// Header-only, Eigen only (torch-free layers use it). Internal convention (docs/architecture.md §3): poses are
// T_cw = world -> camera, OpenCV camera axes (x right, y down, z fwd); trajectories are camera -> world
// (eval::TrajectoryFromPosesCw).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>

#include <Eigen/Geometry>

namespace d3flow {
namespace geo {

using Pose7 = std::array<double, 7>;  // tx ty tz qx qy qz qw

// Builds the transform from a 7-vector; the quaternion is normalised (a zero quaternion gives identity).
inline Eigen::Isometry3d PoseFromVec7(const Pose7& v) {
  Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
  if (q.norm() < 1e-12) q = Eigen::Quaterniond::Identity();
  q.normalize();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.toRotationMatrix();
  T.translation() = Eigen::Vector3d(v[0], v[1], v[2]);
  return T;
}

// The 7-vector of T with qw >= 0 (a canonical sign, so files are byte-stable).
inline Pose7 PoseToVec7(const Eigen::Isometry3d& T) {
  Eigen::Quaterniond q(T.rotation());
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1.0;
  const Eigen::Vector3d t = T.translation();
  return {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()};
}

// Rotation angle of R in degrees (0..180).
inline double RotationAngleDeg(const Eigen::Matrix3d& R) {
  double c = std::max(-1.0, std::min(1.0, (R.trace() - 1.0) / 2.0));
  return std::acos(c) * 180.0 / 3.14159265358979323846;
}

// NED (x forward, y right, z down; TartanAir) <-> OpenCV axes: p_cv = P p_ned, P = [[0,1,0],[0,0,1],[1,0,0]].
inline Eigen::Matrix3d NedToCv() {
  Eigen::Matrix3d P;
  P << 0, 1, 0, 0, 0, 1, 1, 0, 0;
  return P;
}

}  // namespace geo
}  // namespace d3flow
