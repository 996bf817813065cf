// Bouguet's stereo rectification, undistortion maps and remaps, step for step as OpenCV 4 computes them
// (modules/calib3d/src/calibration.cpp cvStereoRectify + icvGetRectangles, undistort.dispatch.cpp
// cvUndistortPointsInternal + initUndistortRectifyMap, imgproc/src/imgwarp.cpp remapBilinear): the same operation
// order in double, the same float roundings where OpenCV keeps points in float, the same fixed-point remap.
#include "dataloader/rectify.h"

#include <Eigen/SVD>

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <stdexcept>
#include <string>

namespace d3flow {
namespace data {
namespace {

using Mat3 = Eigen::Matrix3d;

// Row-by-column products in OpenCV's summation order (k = 0, 1, 2).
Mat3 Mul(const Mat3& a, const Mat3& b) {
  Mat3 c;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) c(i, j) = a(i, 0) * b(0, j) + a(i, 1) * b(1, j) + a(i, 2) * b(2, j);
  return c;
}
Eigen::Vector3d Mul(const Mat3& a, const Eigen::Vector3d& v) {
  return {a(0, 0) * v(0) + a(0, 1) * v(1) + a(0, 2) * v(2), a(1, 0) * v(0) + a(1, 1) * v(1) + a(1, 2) * v(2),
          a(2, 0) * v(0) + a(2, 1) * v(1) + a(2, 2) * v(2)};
}

// cv::invert(DECOMP_LU) of a 3x3 matrix: OpenCV's closed form (determinant and cofactors).
Mat3 Inverse3(const Mat3& m) {
  const double det = m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) -
                     m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0)) +
                     m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
  if (det == 0) throw std::invalid_argument("rectify: singular 3x3 matrix");
  const double d = 1. / det;
  Mat3 t;
  t(0, 0) = (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1)) * d;
  t(0, 1) = (m(0, 2) * m(2, 1) - m(0, 1) * m(2, 2)) * d;
  t(0, 2) = (m(0, 1) * m(1, 2) - m(0, 2) * m(1, 1)) * d;
  t(1, 0) = (m(1, 2) * m(2, 0) - m(1, 0) * m(2, 2)) * d;
  t(1, 1) = (m(0, 0) * m(2, 2) - m(0, 2) * m(2, 0)) * d;
  t(1, 2) = (m(0, 2) * m(1, 0) - m(0, 0) * m(1, 2)) * d;
  t(2, 0) = (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0)) * d;
  t(2, 1) = (m(0, 1) * m(2, 0) - m(0, 0) * m(2, 1)) * d;
  t(2, 2) = (m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0)) * d;
  return t;
}

// cvUndistortPoints of one pixel: normalise, undistort (5 iterations), then RR (R, or P * R) and the
// homogeneous divide; RR = null: the normalised point.
Eigen::Vector2d UndistortPixel(const Intrinsics& K, const RadTan& d, const Mat3* RR, double u, double v) {
  const double ifx = 1. / K.fx, ify = 1. / K.fy;
  Eigen::Vector2d p = UndistortRadTan(d, {(u - K.cx) * ifx, (v - K.cy) * ify});
  if (!RR) return p;
  const Mat3& r = *RR;
  const double xx = r(0, 0) * p(0) + r(0, 1) * p(1) + r(0, 2);
  const double yy = r(1, 0) * p(0) + r(1, 1) * p(1) + r(1, 2);
  const double ww = 1. / (r(2, 0) * p(0) + r(2, 1) * p(1) + r(2, 2));
  return {xx * ww, yy * ww};
}

struct RectF {
  float x, y, width, height;
};

// icvGetRectangles: the inscribed (inner) and bounding (outer) rectangles of the rectified image of a 9x9 grid
// over the source image (0 .. size, in float as OpenCV keeps the points).
void GetRectangles(const Intrinsics& K, const RadTan& d, const Mat3& R, const Mat3& P, int W, int H, RectF* inner,
                   RectF* outer) {
  constexpr int N = 9;
  const Mat3 RR = Mul(P, R);
  float iX0 = -FLT_MAX, iX1 = FLT_MAX, iY0 = -FLT_MAX, iY1 = FLT_MAX;
  float oX0 = FLT_MAX, oX1 = -FLT_MAX, oY0 = FLT_MAX, oY1 = -FLT_MAX;
  for (int y = 0; y < N; ++y)
    for (int x = 0; x < N; ++x) {
      const float sx = float(x) * float(W) / float(N - 1), sy = float(y) * float(H) / float(N - 1);
      const Eigen::Vector2d q = UndistortPixel(K, d, &RR, sx, sy);
      const float px = float(q(0)), py = float(q(1));
      oX0 = std::min(oX0, px);
      oX1 = std::max(oX1, px);
      oY0 = std::min(oY0, py);
      oY1 = std::max(oY1, py);
      if (x == 0) iX0 = std::max(iX0, px);
      if (x == N - 1) iX1 = std::min(iX1, px);
      if (y == 0) iY0 = std::max(iY0, py);
      if (y == N - 1) iY1 = std::min(iY1, py);
    }
  *inner = {iX0, iY0, iX1 - iX0, iY1 - iY0};
  *outer = {oX0, oY0, oX1 - oX0, oY1 - oY0};
}

}  // namespace

Eigen::Vector2d DistortRadTan(const RadTan& k, const Eigen::Vector2d& p) {
  const double x = p(0), y = p(1);
  const double x2 = x * x, y2 = y * y;
  const double r2 = x2 + y2, _2xy = 2 * x * y;
  const double kr = 1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2;
  return {x * kr + k[2] * _2xy + k[3] * (r2 + 2 * x2), y * kr + k[2] * (r2 + 2 * y2) + k[3] * _2xy};
}

Eigen::Vector2d UndistortRadTan(const RadTan& k, const Eigen::Vector2d& pd, int iterations) {
  const double x0 = pd(0), y0 = pd(1);
  double x = x0, y = y0;
  for (int j = 0; j < iterations; ++j) {
    const double r2 = x * x + y * y;
    const double icdist = 1 / (1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2);
    if (icdist < 0) return {x0, y0};  // OpenCV's guard (undistortPoints.regression_14583)
    const double deltaX = 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x);
    const double deltaY = k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y;
    x = (x0 - deltaX) * icdist;
    y = (y0 - deltaY) * icdist;
  }
  return {x, y};
}

Eigen::Vector3d RotationToRodrigues(const Eigen::Matrix3d& R_in) {
  const Eigen::JacobiSVD<Mat3> svd(R_in, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Mat3 R = svd.matrixU() * svd.matrixV().transpose();
  Eigen::Vector3d r(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double s = std::sqrt((r(0) * r(0) + r(1) * r(1) + r(2) * r(2)) * 0.25);
  double c = (R(0, 0) + R(1, 1) + R(2, 2) - 1) * 0.5;
  c = c > 1. ? 1. : c < -1. ? -1. : c;
  double theta = std::acos(c);
  if (s < 1e-5) {
    if (c > 0) return Eigen::Vector3d::Zero();
    double t = (R(0, 0) + 1) * 0.5;
    r(0) = std::sqrt(std::max(t, 0.));
    t = (R(1, 1) + 1) * 0.5;
    r(1) = std::sqrt(std::max(t, 0.)) * (R(0, 1) < 0 ? -1. : 1.);
    t = (R(2, 2) + 1) * 0.5;
    r(2) = std::sqrt(std::max(t, 0.)) * (R(0, 2) < 0 ? -1. : 1.);
    if (std::fabs(r(0)) < std::fabs(r(1)) && std::fabs(r(0)) < std::fabs(r(2)) && (R(1, 2) > 0) != (r(1) * r(2) > 0))
      r(2) = -r(2);
    theta /= r.norm();
    return r * theta;
  }
  const double vth = 1 / (2 * s) * theta;
  return r * vth;
}

Eigen::Matrix3d RodriguesToRotation(const Eigen::Vector3d& r_in) {
  const double theta = std::sqrt(r_in(0) * r_in(0) + r_in(1) * r_in(1) + r_in(2) * r_in(2));
  if (theta < DBL_EPSILON) return Mat3::Identity();
  const double c = std::cos(theta), s = std::sin(theta), c1 = 1. - c;
  const Eigen::Vector3d r = r_in * (1. / theta);
  const double x = r(0), y = r(1), z = r(2);
  Mat3 rrt, r_x;
  rrt << x * x, x * y, x * z, x * y, y * y, y * z, x * z, y * z, z * z;
  r_x << 0, -z, y, z, 0, -x, -y, x, 0;
  Mat3 R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R(i, j) = c * (i == j ? 1. : 0.) + c1 * rrt(i, j) + s * r_x(i, j);
  return R;
}

StereoRectification StereoRectify(const Intrinsics& K1, const RadTan& D1, const Intrinsics& K2, const RadTan& D2,
                                  int width, int height, const Eigen::Matrix3d& R, const Eigen::Vector3d& T,
                                  double alpha) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("StereoRectify: image size " + std::to_string(width) + "x" + std::to_string(height));
  const double nx = width, ny = height;
  // Half the relative rotation on each camera, then the rotation taking the baseline onto the x (or y) axis.
  const Mat3 r_r = RodriguesToRotation(RotationToRodrigues(R) * -0.5);
  Eigen::Vector3d t = Mul(r_r, T);
  const int idx = std::fabs(t(0)) > std::fabs(t(1)) ? 0 : 1;
  const double c = t(idx), nt = t.norm();
  if (!(nt > 0)) throw std::invalid_argument("StereoRectify: zero baseline");
  Eigen::Vector3d uu = Eigen::Vector3d::Zero();
  uu(idx) = c > 0 ? 1 : -1;
  Eigen::Vector3d ww(t(1) * uu(2) - t(2) * uu(1), t(2) * uu(0) - t(0) * uu(2), t(0) * uu(1) - t(1) * uu(0));
  const double nw = ww.norm();
  if (nw > 0.0) ww *= std::acos(std::fabs(c) / nt) / nw;
  const Mat3 wR = RodriguesToRotation(ww);
  StereoRectification out;
  out.R1 = Mul(wR, Mat3(r_r.transpose()));
  out.R2 = Mul(wR, r_r);
  t = Mul(out.R2, T);

  // Common focal length and the principal points that centre the (undistorted, rotated) image corners.
  const double ratio = 0.5;  // new size = image size
  double fc_new = (idx == 0 ? K1.fy + K2.fy : K1.fx + K2.fx) * ratio;
  double cc_new[2][2];
  for (int k = 0; k < 2; ++k) {
    const Intrinsics& A = k == 0 ? K1 : K2;
    const RadTan& Dk = k == 0 ? D1 : D2;
    const Mat3& Rk = k == 0 ? out.R1 : out.R2;
    double sum_x = 0, sum_y = 0;
    for (int i = 0; i < 4; ++i) {
      const float u = float((i % 2) * (nx - 1)), v = float((i < 2 ? 0 : 1) * (ny - 1));
      const Eigen::Vector2d q = UndistortPixel(A, Dk, nullptr, u, v);
      const Eigen::Vector3d X(double(float(q(0))), double(float(q(1))), 1.0);
      const double x = Rk(0, 0) * X(0) + Rk(0, 1) * X(1) + Rk(0, 2) * X(2);
      const double y = Rk(1, 0) * X(0) + Rk(1, 1) * X(1) + Rk(1, 2) * X(2);
      double z = Rk(2, 0) * X(0) + Rk(2, 1) * X(1) + Rk(2, 2) * X(2);
      z = z ? 1. / z : 1;
      sum_x += double(float(x * z * fc_new));
      sum_y += double(float(y * z * fc_new));
    }
    cc_new[k][0] = (nx - 1) / 2 - sum_x * 0.25;
    cc_new[k][1] = (ny - 1) / 2 - sum_y * 0.25;
  }
  // CALIB_ZERO_DISPARITY: one principal point for both.
  cc_new[0][0] = cc_new[1][0] = (cc_new[0][0] + cc_new[1][0]) * 0.5;
  cc_new[0][1] = cc_new[1][1] = (cc_new[0][1] + cc_new[1][1]) * 0.5;

  auto projection = [&](int k, double f) {
    Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
    P(0, 0) = P(1, 1) = f;
    P(0, 2) = cc_new[k][0];
    P(1, 2) = cc_new[k][1];
    P(2, 2) = 1;
    return P;
  };
  out.P1 = projection(0, fc_new);
  out.P2 = projection(1, fc_new);
  out.P2(idx, 3) = t(idx) * fc_new;

  // alpha: scale between "only valid pixels" (s0) and "every source pixel" (s1). The right / bottom bounds are
  // size - c (OpenCV 4.6; later versions use size - 1 - c and a grid over 0 .. size - 1).
  alpha = std::min(alpha, 1.);
  RectF inner1, outer1, inner2, outer2;
  GetRectangles(K1, D1, out.R1, out.P1.leftCols<3>(), width, height, &inner1, &outer1);
  GetRectangles(K2, D2, out.R2, out.P2.leftCols<3>(), width, height, &inner2, &outer2);
  const double cx1_0 = cc_new[0][0], cy1_0 = cc_new[0][1], cx2_0 = cc_new[1][0], cy2_0 = cc_new[1][1];
  const double cx1 = width * cx1_0 / width, cy1 = height * cy1_0 / height;
  const double cx2 = width * cx2_0 / width, cy2 = height * cy2_0 / height;
  double s = 1.;
  if (alpha >= 0) {
    double s0 = std::max(std::max(std::max(cx1 / (cx1_0 - inner1.x), cy1 / (cy1_0 - inner1.y)),
                                  (width - cx1) / (inner1.x + inner1.width - cx1_0)),
                         (height - cy1) / (inner1.y + inner1.height - cy1_0));
    s0 = std::max(std::max(std::max(std::max(cx2 / (cx2_0 - inner2.x), cy2 / (cy2_0 - inner2.y)),
                                    (width - cx2) / (inner2.x + inner2.width - cx2_0)),
                           (height - cy2) / (inner2.y + inner2.height - cy2_0)),
                  s0);
    double s1 = std::min(std::min(std::min(cx1 / (cx1_0 - outer1.x), cy1 / (cy1_0 - outer1.y)),
                                  (width - cx1) / (outer1.x + outer1.width - cx1_0)),
                         (height - cy1) / (outer1.y + outer1.height - cy1_0));
    s1 = std::min(std::min(std::min(std::min(cx2 / (cx2_0 - outer2.x), cy2 / (cy2_0 - outer2.y)),
                                    (width - cx2) / (outer2.x + outer2.width - cx2_0)),
                           (height - cy2) / (outer2.y + outer2.height - cy2_0)),
                  s1);
    s = s0 * (1 - alpha) + s1 * alpha;
  }
  fc_new *= s;
  out.P1(0, 0) = out.P1(1, 1) = fc_new;
  out.P1(0, 2) = cx1;
  out.P1(1, 2) = cy1;
  out.P2(0, 0) = out.P2(1, 1) = fc_new;
  out.P2(0, 2) = cx2;
  out.P2(1, 2) = cy2;
  out.P2(idx, 3) = s * out.P2(idx, 3);

  out.Q << 1, 0, 0, -cx1, 0, 1, 0, -cy1, 0, 0, 0, fc_new, 0, 0, -1. / t(idx),
      (idx == 0 ? cx1 - cx2 : cy1 - cy2) / t(idx);
  return out;
}

RemapTable UndistortRectifyMap(const Intrinsics& K, const RadTan& D, const Eigen::Matrix3d& R,
                               const Eigen::Matrix3d& P, int width, int height) {
  const Mat3 iR = Inverse3(Mul(P, R));
  RemapTable m;
  m.width = width;
  m.height = height;
  m.x.resize(size_t(width) * size_t(height));
  m.y.resize(m.x.size());
  for (int i = 0; i < height; ++i) {
    double _x = i * iR(0, 1) + iR(0, 2), _y = i * iR(1, 1) + iR(1, 2), _w = i * iR(2, 1) + iR(2, 2);
    for (int j = 0; j < width; ++j, _x += iR(0, 0), _y += iR(1, 0), _w += iR(2, 0)) {
      const double w = 1. / _w;
      const Eigen::Vector2d d = DistortRadTan(D, {_x * w, _y * w});
      const size_t o = size_t(i) * size_t(width) + size_t(j);
      m.x[o] = float(K.fx * d(0) + K.cx);
      m.y[o] = float(K.fy * d(1) + K.cy);
    }
  }
  return m;
}

ImageU8 RemapBilinear(const ImageU8& in, const RemapTable& m) {
  constexpr int kBits = 5, kTab = 1 << kBits;  // INTER_BITS: source positions in 1/32 pixel
  const int C = in.channels;
  ImageU8 out(m.width, m.height, C);
  for (int v = 0; v < m.height; ++v)
    for (int u = 0; u < m.width; ++u) {
      const size_t o = size_t(v) * size_t(m.width) + size_t(u);
      const int X = int(std::lrint(m.x[o] * float(kTab))), Y = int(std::lrint(m.y[o] * float(kTab)));
      const int sx = X >> kBits, sy = Y >> kBits, ax = X & (kTab - 1), ay = Y & (kTab - 1);
      // 15-bit weights; exact products of the 1/32 steps (OpenCV's table; at ax = ay = 0 its 32767 + 1 split
      // gives the same values).
      const int w[4] = {(kTab - ax) * (kTab - ay) * 32, ax * (kTab - ay) * 32, (kTab - ax) * ay * 32, ax * ay * 32};
      const bool x0in = sx >= 0 && sx < in.width, x1in = sx + 1 >= 0 && sx + 1 < in.width;
      const bool y0in = sy >= 0 && sy < in.height, y1in = sy + 1 >= 0 && sy + 1 < in.height;
      for (int c = 0; c < C; ++c) {
        const int p00 = x0in && y0in ? in.at(sy, sx, c) : 0, p01 = x1in && y0in ? in.at(sy, sx + 1, c) : 0;
        const int p10 = x0in && y1in ? in.at(sy + 1, sx, c) : 0, p11 = x1in && y1in ? in.at(sy + 1, sx + 1, c) : 0;
        const int val = (p00 * w[0] + p01 * w[1] + p10 * w[2] + p11 * w[3] + (1 << 14)) >> 15;
        out.at(v, u, c) = uint8_t(std::clamp(val, 0, 255));
      }
    }
  return out;
}

ImageF32 RemapNearest(const ImageF32& in, const RemapTable& m) {
  ImageF32 out(m.width, m.height, 1);
  for (int v = 0; v < m.height; ++v)
    for (int u = 0; u < m.width; ++u) {
      const size_t o = size_t(v) * size_t(m.width) + size_t(u);
      const int x = int(std::lrint(m.x[o])), y = int(std::lrint(m.y[o]));
      out.at(v, u) = x >= 0 && y >= 0 && x < in.width && y < in.height ? in.at(y, x) : 0.f;
    }
  return out;
}

}  // namespace data
}  // namespace d3flow
