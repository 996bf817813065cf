// Umeyama similarity alignment of two corresponding 3-D point sets (see align.h for the formulas).
#include "core/geometry/align.h"

#include <Eigen/LU>
#include <Eigen/SVD>

#include <cmath>
#include <limits>
#include <string>

#include "common/error.h"

namespace d3flow {
namespace geo {

Eigen::Matrix3Xd Sim3Alignment::Apply(const Eigen::Matrix3Xd& points) const {
  return ((s * R) * points).colwise() + t;
}

Sim3Alignment UmeyamaAlignment(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale) {
  const Eigen::Index n = src.cols();
  if (dst.cols() != n) {
    throw InvalidArgument("UmeyamaAlignment: src has " + std::to_string(n) + " points but dst has " +
                          std::to_string(dst.cols()) + "; they must correspond one to one");
  }
  if (n < 3) {
    throw InvalidArgument("UmeyamaAlignment: " + std::to_string(n) +
                          " point pairs given; at least 3 are needed to determine a rotation");
  }
  if (!src.allFinite() || !dst.allFinite()) {
    throw InvalidArgument("UmeyamaAlignment: the points contain NaN or infinite values");
  }
  const Eigen::Vector3d mean_src = src.rowwise().mean();
  const Eigen::Vector3d mean_dst = dst.rowwise().mean();
  const Eigen::Matrix3Xd src_c = src.colwise() - mean_src;
  const Eigen::Matrix3Xd dst_c = dst.colwise() - mean_dst;
  const double inv_n = 1.0 / static_cast<double>(n);
  const double sigma_src = inv_n * src_c.squaredNorm();
  const Eigen::Matrix3d cov = inv_n * (dst_c * src_c.transpose());

  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d d = svd.singularValues();
  // Same rank test as evo: fewer than m-1 = 2 singular values above machine epsilon => rotation undetermined.
  const int rank = static_cast<int>((d.array() > std::numeric_limits<double>::epsilon()).count());
  if (rank < 2) {
    throw InvalidArgument("UmeyamaAlignment: degenerate input, the cross-covariance has rank " +
                          std::to_string(rank) +
                          " < 2 (points coincide or are collinear), so the rotation is not determined");
  }
  const Eigen::Matrix3d& u = svd.matrixU();
  const Eigen::Matrix3d& v = svd.matrixV();
  Eigen::Vector3d sign = Eigen::Vector3d::Ones();
  if (u.determinant() * v.determinant() < 0.0) sign(2) = -1.0;  // reflection case: flip the smallest axis

  Sim3Alignment a;
  a.R = u * sign.asDiagonal() * v.transpose();
  if (with_scale) {
    if (!(sigma_src > 0.0)) {
      throw InvalidArgument("UmeyamaAlignment: src points have zero spread, the scale is not determined");
    }
    a.s = d.dot(sign) / sigma_src;
  }
  a.t = mean_dst - a.s * (a.R * mean_src);
  return a;
}

Sim3Alignment PosYawAlignment(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst) {
  const Eigen::Index n = src.cols();
  if (dst.cols() != n) {
    throw InvalidArgument("PosYawAlignment: src has " + std::to_string(n) + " points but dst has " +
                          std::to_string(dst.cols()) + "; they must correspond one to one");
  }
  if (n < 2) {
    throw InvalidArgument("PosYawAlignment: " + std::to_string(n) +
                          " point pairs given; at least 2 are needed to determine a yaw");
  }
  if (!src.allFinite() || !dst.allFinite()) {
    throw InvalidArgument("PosYawAlignment: the points contain NaN or infinite values");
  }
  const Eigen::Vector3d mean_src = src.rowwise().mean();
  const Eigen::Vector3d mean_dst = dst.rowwise().mean();
  const Eigen::Matrix3d c = (src.colwise() - mean_src) * (dst.colwise() - mean_dst).transpose();
  const double a = c(0, 1) - c(1, 0), b = c(0, 0) + c(1, 1);
  const double scale = std::sqrt((src.colwise() - mean_src).topRows<2>().squaredNorm() *
                                 (dst.colwise() - mean_dst).topRows<2>().squaredNorm());
  if (!(std::hypot(a, b) > 1e-12 * scale) || !(scale > 0.0)) {
    throw InvalidArgument("PosYawAlignment: degenerate input, the points have no horizontal (x-y) spread, so the "
                          "yaw is not determined");
  }
  const double theta = std::atan2(a, b);
  Sim3Alignment out;
  out.R << std::cos(theta), -std::sin(theta), 0, std::sin(theta), std::cos(theta), 0, 0, 0, 1;
  out.t = mean_dst - out.R * mean_src;
  return out;
}

}  // namespace geo
}  // namespace d3flow
