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

// SE(3) geodesic interpolation of T_cw poses, the one definition of the SLAM filler's first guess for a frame
// between keyframes and of the service's streamed poses of tracked frames: Exp(alpha Log(T1 T0^-1)) T0 (the
// relative pose on the left, like geo::Interpolate(kSE3, ...) on tensors, which it reproduces to rounding: the same
// formulas and Taylor branches, |theta| < 1e-3). So not linear translation + slerp: the translation follows the
// screw motion. alpha = 0 gives p0 exactly, alpha = 1 gives p1 to rounding (its quaternion possibly negated);
// quaternions are taken as given (unit), not renormalised. ~0.1 us a call.
inline Pose7 InterpolatePose(const Pose7& p0, const Pose7& p1, double alpha) {
  using Eigen::Vector3d;
  constexpr double kSmall = 1e-3;  // = lie.cc kSmallAngle
  const Vector3d t0(p0[0], p0[1], p0[2]), t1(p1[0], p1[1], p1[2]);
  const Eigen::Quaterniond q0(p0[6], p0[3], p0[4], p0[5]), q1(p1[6], p1[3], p1[4], p1[5]);
  auto rotate = [](const Eigen::Quaterniond& q, const Vector3d& v) {
    const Vector3d u = 2.0 * q.vec().cross(v);
    return Vector3d(v + q.w() * u + q.vec().cross(u));
  };
  // Relative pose D = T1 T0^-1.
  const Eigen::Quaterniond q0i = q0.conjugate();
  const Eigen::Quaterniond qd = q1 * q0i;
  const Vector3d td = t1 + rotate(q1, -rotate(q0i, t0));
  // so(3) log of qd (w >= 0), then tau = V^-1 t.
  const double sgn = qd.w() < 0 ? -1.0 : 1.0;
  const Vector3d v = sgn * qd.vec();
  const double w = sgn * qd.w();
  const double n2 = v.squaredNorm(), n = std::sqrt(n2);
  double k;
  if (n < kSmall) {
    const double x2 = n2 / (w * w);
    k = (2.0 / w) * (1.0 - x2 / 3.0 + x2 * x2 / 5.0 - x2 * x2 * x2 / 7.0);
  } else {
    k = 2.0 * std::atan2(n, w) / n;
  }
  const Vector3d om = k * v;
  double th2 = om.squaredNorm(), th = std::sqrt(th2);
  const double d = th < kSmall ? 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0
                               : (1.0 - 0.5 * th * std::cos(0.5 * th) / std::sin(0.5 * th)) / th2;
  Vector3d wt = om.cross(td);
  const Vector3d tau = td - 0.5 * wt + d * om.cross(wt);
  // Exp(alpha (tau, omega)).
  const Vector3d at = alpha * tau, aw = alpha * om;
  th2 = aw.squaredNorm();
  th = std::sqrt(th2);
  double imag, real, b, c;
  if (th < kSmall) {
    imag = 0.5 - th2 / 48.0 + th2 * th2 / 3840.0;
    real = 1.0 - th2 / 8.0 + th2 * th2 / 384.0;
    b = 0.5 - th2 / 24.0 + th2 * th2 / 720.0;
    c = 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0;
  } else {
    const double hs = std::sin(0.5 * th);
    imag = hs / th;
    real = std::cos(0.5 * th);
    b = 2.0 * hs * hs / th2;
    c = (th - std::sin(th)) / (th2 * th);
  }
  const Eigen::Quaterniond qe(real, imag * aw.x(), imag * aw.y(), imag * aw.z());
  wt = aw.cross(at);
  const Vector3d te = at + b * wt + c * aw.cross(wt);
  // Exp(...) T0.
  const Eigen::Quaterniond q = qe * q0;
  const Vector3d t = te + rotate(qe, t0);
  return {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()};
}

// The pose at time t between p0 (at t0) and p1 (at t1): InterpolatePose at alpha = clamp((t - t0) / (t1 - t0), 0,
// 1), alpha = 0 (p0) when t1 <= t0.
inline Pose7 InterpolatePoseAt(const Pose7& p0, double t0, const Pose7& p1, double t1, double t) {
  const double dt = t1 - t0;
  return InterpolatePose(p0, p1, dt > 0 ? std::clamp((t - t0) / dt, 0.0, 1.0) : 0.0);
}

// NED (x forward, y right, z down; TartanAir) <-> OpenCV axes: p_cv = P p_ned, P = [[0,1,0],[0,0,1],[1,0,0]].
inline Eigen::Matrix3d NedToCv() {
  Eigen::Matrix3d P;
  P << 0, 1, 0, 0, 0, 1, 1, 0, 0;
  return P;
}

}  // namespace geo
}  // namespace d3flow
