// geo::InterpolatePose (core/geometry/pose.h, Eigen) against the tensor SE3 interpolation geo::Interpolate (the
// filler's former path) on random poses, small and near-pi relative rotations; endpoints, the half-angle rotation
// of a pure rotation, the screw-motion midpoint (D_half^2 = D), and InterpolatePoseAt's clamping.
#include "core/geometry/pose.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <random>

#include "core/geometry/lie.h"

namespace d3flow {
namespace geo {
namespace {

constexpr double kPi = 3.14159265358979323846;

Pose7 FromRotTrans(const Eigen::Quaterniond& q, const Eigen::Vector3d& t) {
  return {t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()};
}

Pose7 RandomPose(std::mt19937& rng, double max_t = 3.0) {
  std::normal_distribution<double> n(0.0, 1.0);
  std::uniform_real_distribution<double> u(-max_t, max_t);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  q.normalize();
  return FromRotTrans(q, Eigen::Vector3d(u(rng), u(rng), u(rng)));
}

// p0 composed on the left with a rotation of `angle` about a random axis and a random translation.
Pose7 Perturbed(std::mt19937& rng, const Pose7& p0, double angle) {
  std::normal_distribution<double> n(0.0, 1.0);
  const Eigen::Vector3d axis = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
  Eigen::Isometry3d D = Eigen::Isometry3d::Identity();
  D.linear() = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  D.translation() = Eigen::Vector3d(n(rng), n(rng), n(rng));
  return PoseToVec7(D * PoseFromVec7(p0));
}

Pose7 TorchInterpolate(const Pose7& p0, const Pose7& p1, double alpha) {
  auto x = torch::tensor(std::vector<double>(p0.begin(), p0.end()), torch::kDouble);
  auto y = torch::tensor(std::vector<double>(p1.begin(), p1.end()), torch::kDouble);
  auto r = Interpolate(Group::kSE3, x, y, torch::tensor(alpha, torch::kDouble)).contiguous();
  Pose7 o;
  for (int k = 0; k < 7; ++k) o[size_t(k)] = r.data_ptr<double>()[k];
  return o;
}

double MaxDiff(const Pose7& a, const Pose7& b) {
  double m = 0;
  for (size_t k = 0; k < 7; ++k) m = std::max(m, std::abs(a[k] - b[k]));
  return m;
}

// As transforms (quaternion sign free).
double TransformDiff(const Pose7& a, const Pose7& b) {
  return (PoseFromVec7(a).matrix() - PoseFromVec7(b).matrix()).cwiseAbs().maxCoeff();
}

TEST(InterpolatePose, MatchesTensorInterpolateOnRandomPoses) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ua(0.0, 1.0);
  double worst = 0;
  int n = 0;
  // Random pairs (relative rotations up to pi), small relative rotations (the Taylor branches, both sides of the
  // 1e-3 threshold), near-pi ones, and alpha at 0, 1 and random.
  for (int i = 0; i < 300; ++i) {
    const Pose7 p0 = RandomPose(rng);
    Pose7 p1;
    if (i < 100)
      p1 = RandomPose(rng);
    else if (i < 150)
      p1 = Perturbed(rng, p0, std::pow(10.0, -1.0 - 8.0 * ua(rng)));  // 1e-9 .. 1e-1 rad
    else if (i < 200)
      p1 = Perturbed(rng, p0, 1e-3 * (0.5 + ua(rng)));  // around the branch threshold
    else if (i < 250)
      p1 = Perturbed(rng, p0, kPi - std::pow(10.0, -2.0 - 4.0 * ua(rng)));
    else
      p1 = Perturbed(rng, p0, 0.0);
    for (const double a : {0.0, 1.0, ua(rng), ua(rng), 1e-5 * ua(rng)}) {
      const Pose7 e = InterpolatePose(p0, p1, a), r = TorchInterpolate(p0, p1, a);
      const double d = MaxDiff(e, r);
      worst = std::max(worst, d);
      ++n;
      EXPECT_LT(d, 1e-9) << "pair " << i << " alpha " << a;
    }
  }
  std::printf("InterpolatePose vs geo::Interpolate: %d cases, max |diff| %.3g\n", n, worst);
}

TEST(InterpolatePose, Endpoints) {
  std::mt19937 rng(11);
  for (int i = 0; i < 100; ++i) {
    const Pose7 p0 = RandomPose(rng), p1 = i % 2 ? RandomPose(rng) : Perturbed(rng, p0, 1e-4);
    EXPECT_EQ(InterpolatePose(p0, p1, 0.0), p0);
    EXPECT_LT(TransformDiff(InterpolatePose(p0, p1, 1.0), p1), 1e-12);
    EXPECT_LT(MaxDiff(InterpolatePose(p0, p0, 0.37), p0), 1e-14) << "a pose with itself (to rounding)";
  }
}

TEST(InterpolatePose, PureRotationHalfAngle) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 1.0);
  for (const double angle : {1e-8, 1e-4, 1e-3, 0.3, 1.0, 2.5, 3.1}) {
    const Eigen::Vector3d axis = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
    const Pose7 id = FromRotTrans(Eigen::Quaterniond::Identity(), Eigen::Vector3d::Zero());
    const Pose7 r = FromRotTrans(Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis)), Eigen::Vector3d::Zero());
    const Pose7 half = FromRotTrans(Eigen::Quaterniond(Eigen::AngleAxisd(angle / 2, axis)), Eigen::Vector3d::Zero());
    EXPECT_LT(MaxDiff(InterpolatePose(id, r, 0.5), half), 1e-12) << angle;
    // About a common camera centre c (T_cw = R, t = -R c for both): the rotation halves, the centre stays.
    const Eigen::Vector3d c(1, -2, 0.5);
    const Eigen::Quaterniond q0(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitX()));
    const Eigen::Quaterniond q1 = Eigen::Quaterniond(Eigen::AngleAxisd(angle, axis)) * q0;
    const Eigen::Quaterniond qh = Eigen::Quaterniond(Eigen::AngleAxisd(angle / 2, axis)) * q0;
    const Pose7 m = InterpolatePose(FromRotTrans(q0, -(q0 * c)), FromRotTrans(q1, -(q1 * c)), 0.5);
    EXPECT_LT(TransformDiff(m, FromRotTrans(qh, -(qh * c))), 1e-12) << angle;
  }
}

TEST(InterpolatePose, PureTranslationIsLinear) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  const Pose7 a = FromRotTrans(q, {1, 2, 3}), b = FromRotTrans(q, {-3, 0, 5});
  EXPECT_LT(MaxDiff(InterpolatePose(a, b, 0.25), FromRotTrans(q, {0, 1.5, 3.5})), 1e-12);
}

// A screw motion, not lerp + slerp: the relative pose to the midpoint, applied twice, is the whole relative pose.
TEST(InterpolatePose, MidpointIsHalfTheScrew) {
  std::mt19937 rng(5);
  for (int i = 0; i < 50; ++i) {
    const Pose7 p0 = RandomPose(rng), p1 = Perturbed(rng, p0, 0.05 * i);
    const Eigen::Isometry3d T0 = PoseFromVec7(p0), T1 = PoseFromVec7(p1);
    const Eigen::Isometry3d Dh = PoseFromVec7(InterpolatePose(p0, p1, 0.5)) * T0.inverse();
    EXPECT_LT(((Dh * Dh).matrix() - (T1 * T0.inverse()).matrix()).cwiseAbs().maxCoeff(), 1e-10);
  }
  // And it differs from lerp + slerp for a rotation with translation (the centre moves on an arc).
  const Pose7 a = FromRotTrans(Eigen::Quaterniond::Identity(), {0, 0, 0});
  const Pose7 b = FromRotTrans(Eigen::Quaterniond(Eigen::AngleAxisd(kPi / 2, Eigen::Vector3d::UnitZ())), {1, 0, 0});
  const Pose7 m = InterpolatePose(a, b, 0.5);
  EXPECT_GT(std::abs(m[1]), 0.1);  // lerp would give y = 0
}

TEST(InterpolatePose, AtTimeClampsAndHandlesEqualTimes) {
  std::mt19937 rng(9);
  const Pose7 p0 = RandomPose(rng), p1 = RandomPose(rng);
  EXPECT_EQ(InterpolatePoseAt(p0, 1.0, p1, 3.0, 1.5), InterpolatePose(p0, p1, 0.25));
  EXPECT_EQ(InterpolatePoseAt(p0, 1.0, p1, 3.0, 0.0), p0);
  EXPECT_EQ(InterpolatePoseAt(p0, 1.0, p1, 3.0, 9.0), InterpolatePose(p0, p1, 1.0));
  EXPECT_EQ(InterpolatePoseAt(p0, 2.0, p1, 2.0, 2.0), p0);
  EXPECT_EQ(InterpolatePoseAt(p0, 3.0, p1, 2.0, 2.5), p0);
}

// Not a pass/fail test: the cost of one call, Eigen vs the tensor path it replaces (printed).
TEST(InterpolatePose, Timing) {
  std::mt19937 rng(1);
  const Pose7 p0 = RandomPose(rng), p1 = RandomPose(rng);
  auto time_us = [](int n, auto&& f) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) f(i);
    return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count() / n;
  };
  volatile double sink = 0;
  const double eigen_us = time_us(100000, [&](int i) { sink = sink + InterpolatePose(p0, p1, (i % 97) / 97.0)[0]; });
  const double torch_us = time_us(200, [&](int i) { sink = sink + TorchInterpolate(p0, p1, (i % 97) / 97.0)[0]; });
  std::printf("InterpolatePose: %.3f us a call; geo::Interpolate on [7] tensors: %.1f us a call\n", eigen_us,
              torch_us);
}

}  // namespace
}  // namespace geo
}  // namespace d3flow
