// Tests of the Umeyama alignment: synthetic Sim(3) recovery, reflection case, errors, and evo's KITTI 00 numbers;
// rpg's posyaw (4-DoF) alignment against a known yaw + translation and a brute-force search over the yaw.
#include "core/geometry/align.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include "common/error.h"
#include "tests/shared_data.h"

namespace d3flow {
namespace geo {
namespace {

// KITTI poses file -> 3xN translations (the last column of each row-major 3x4 matrix).
Eigen::Matrix3Xd ReadKittiPositions(const std::string& path) {
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << "cannot open " << path;
  std::vector<Eigen::Vector3d> pts;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream s(line);
    double v[12];
    int n = 0;
    while (n < 12 && s >> v[n]) ++n;
    if (n == 12) pts.emplace_back(v[3], v[7], v[11]);
  }
  Eigen::Matrix3Xd m(3, static_cast<Eigen::Index>(pts.size()));
  for (size_t i = 0; i < pts.size(); ++i) m.col(static_cast<Eigen::Index>(i)) = pts[i];
  return m;
}

double Rmse(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
  return std::sqrt((a - b).colwise().squaredNorm().mean());
}

Eigen::Matrix3d RandomRotation(std::mt19937* rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Quaterniond q(n(*rng), n(*rng), n(*rng), n(*rng));
  return q.normalized().toRotationMatrix();
}

double AngleBetween(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle();
}

TEST(UmeyamaAlignment, RecoversExactSim3) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  Eigen::Matrix3Xd src(3, 50);
  for (int i = 0; i < src.cols(); ++i) src.col(i) = Eigen::Vector3d(u(rng), u(rng), u(rng));
  Sim3Alignment truth;
  truth.R = RandomRotation(&rng);
  truth.t = Eigen::Vector3d(1.5, -2.0, 0.25);
  truth.s = 2.7;
  const Eigen::Matrix3Xd dst = truth.Apply(src);
  const Sim3Alignment a = UmeyamaAlignment(src, dst, true);
  EXPECT_LT(AngleBetween(a.R, truth.R), 1e-12);
  EXPECT_NEAR(a.s, truth.s, 1e-12);
  EXPECT_LT((a.t - truth.t).norm(), 1e-11);
  // Without scale the rotation is still exact (it does not depend on s) and s stays 1.
  const Sim3Alignment b = UmeyamaAlignment(src, dst, false);
  EXPECT_LT(AngleBetween(b.R, truth.R), 1e-12);
  EXPECT_EQ(b.s, 1.0);
}

TEST(UmeyamaAlignment, RecoversSim3FromNoisyPoints) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-10.0, 10.0);
  std::normal_distribution<double> noise(0.0, 0.01);  // 1 cm on a 20 m cube
  const int n = 2000;
  Eigen::Matrix3Xd src(3, n);
  for (int i = 0; i < n; ++i) src.col(i) = Eigen::Vector3d(u(rng), u(rng), u(rng));
  Sim3Alignment truth;
  truth.R = RandomRotation(&rng);
  truth.t = Eigen::Vector3d(-3.0, 4.0, 12.0);
  truth.s = 0.35;
  Eigen::Matrix3Xd dst = truth.Apply(src);
  for (int i = 0; i < n; ++i) dst.col(i) += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
  const Sim3Alignment a = UmeyamaAlignment(src, dst, true);
  // Expected errors: rotation ~ sigma / (s * spread * sqrt(N)) ~ 1e-5 rad; bounds are 10x that.
  EXPECT_LT(AngleBetween(a.R, truth.R), 2e-4);
  EXPECT_NEAR(a.s, truth.s, 1e-4);
  EXPECT_LT((a.t - truth.t).norm(), 2e-3);
  EXPECT_NEAR(Rmse(a.Apply(src), dst), 0.01 * std::sqrt(3.0), 1e-3);
}

TEST(UmeyamaAlignment, ReflectionCaseGivesAProperRotation) {
  // dst is a mirror image of src: the unconstrained optimum is a reflection; Umeyama's sign matrix must
  // return the best proper rotation instead (det +1).
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3Xd src(3, 30);
  for (int i = 0; i < src.cols(); ++i) src.col(i) = Eigen::Vector3d(u(rng), u(rng), 0.1 * u(rng));
  Eigen::Matrix3Xd dst = src;
  dst.row(2) *= -1.0;
  for (bool with_scale : {false, true}) {
    const Sim3Alignment a = UmeyamaAlignment(src, dst, with_scale);
    EXPECT_NEAR(a.R.determinant(), 1.0, 1e-12);
    EXPECT_LT((a.R.transpose() * a.R - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_GT(a.s, 0.0);
    // The flat axis (z) is the one given up: R stays near the identity and fits at least as well as it.
    EXPECT_LT(AngleBetween(a.R, Eigen::Matrix3d::Identity()), 0.05);
    Sim3Alignment identity;
    identity.s = a.s;
    identity.t = dst.rowwise().mean() - a.s * src.rowwise().mean();
    EXPECT_LE(Rmse(a.Apply(src), dst), Rmse(identity.Apply(src), dst) + 1e-12);
  }
}

TEST(UmeyamaAlignment, RejectsTooFewAndDegeneratePoints) {
  Eigen::Matrix3Xd two(3, 2);
  two << 0, 1, 0, 0, 0, 1;
  EXPECT_THROW(UmeyamaAlignment(two, two, false), InvalidArgument);
  Eigen::Matrix3Xd a(3, 4), b(3, 5);
  a.setRandom();
  b.setRandom();
  EXPECT_THROW(UmeyamaAlignment(a, b, false), InvalidArgument);
  Eigen::Matrix3Xd same = Eigen::Matrix3Xd::Ones(3, 10);
  EXPECT_THROW(UmeyamaAlignment(same, same, true), InvalidArgument);
  Eigen::Matrix3Xd line(3, 10);
  for (int i = 0; i < 10; ++i) line.col(i) = Eigen::Vector3d(i, 2.0 * i, -i);
  try {
    UmeyamaAlignment(line, line, false);
    FAIL() << "collinear points must be rejected";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("degenerate"), std::string::npos) << e.what();
  }
  Eigen::Matrix3Xd nan = a;
  nan(1, 2) = std::nan("");
  EXPECT_THROW(UmeyamaAlignment(nan, a, false), InvalidArgument);
}

// REFERENCE_VALUES.txt: evo_ape kitti KITTI_00_gt.txt KITTI_00_ORB.txt -a (-s). Associated by index.
Eigen::Matrix3d Rz(double theta) { return Eigen::AngleAxisd(theta, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

// A non-planar 3-D path (n points).
Eigen::Matrix3Xd Path(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Matrix3Xd p(3, n);
  Eigen::Vector3d cur(0, 0, 0);
  for (int i = 0; i < n; ++i) {
    cur += Eigen::Vector3d(0.3 + 0.1 * g(rng), 0.2 * std::sin(0.1 * i) + 0.1 * g(rng), 0.05 * g(rng));
    p.col(i) = cur;
  }
  return p;
}

// sum |dst - (Rz(theta) src + t)|^2 with the best t for this theta (mu_dst - Rz mu_src).
double YawCost(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, double theta) {
  const Eigen::Matrix3d r = Rz(theta);
  const Eigen::Vector3d t = dst.rowwise().mean() - r * src.rowwise().mean();
  return ((dst - r * src).colwise() - t).squaredNorm();
}

TEST(PosYawAlignment, RecoversAKnownYawAndTranslation) {
  const Eigen::Matrix3Xd src = Path(200, 3);
  for (double theta : {0.7, -2.9, 3.1, 0.0}) {
    const Eigen::Vector3d t(1.5, -2.0, 0.4);
    const Eigen::Matrix3Xd dst = (Rz(theta) * src).colwise() + t;
    const Sim3Alignment a = PosYawAlignment(src, dst);
    EXPECT_NEAR((a.R - Rz(theta)).norm(), 0.0, 1e-12) << theta;
    EXPECT_NEAR((a.t - t).norm(), 0.0, 1e-11) << theta;
    EXPECT_EQ(a.s, 1.0);
    EXPECT_NEAR((a.Apply(src) - dst).norm(), 0.0, 1e-10);
    // Only yaw: the z row and column of R stay the axis.
    EXPECT_DOUBLE_EQ(a.R(2, 2), 1.0);
    EXPECT_DOUBLE_EQ(a.R(0, 2), 0.0);
  }
}

TEST(PosYawAlignment, MatchesABruteForceSearchWhenTheModelIsNotExact) {
  // The estimate is off by yaw + translation plus a roll/pitch tilt, a scale error and noise, which 4 DoF cannot
  // undo: the closed form must still be the yaw of least squares (brute force over the angle, t optimal per angle).
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 0.05);
  const Eigen::Matrix3Xd src = Path(300, 5);
  const Eigen::Matrix3d tilt = (Eigen::AngleAxisd(0.03, Eigen::Vector3d::UnitX()) *
                                Eigen::AngleAxisd(-0.02, Eigen::Vector3d::UnitY())).toRotationMatrix();
  Eigen::Matrix3Xd dst = ((1.03 * Rz(-1.2) * tilt) * src).colwise() + Eigen::Vector3d(4, 1, -0.3);
  for (Eigen::Index i = 0; i < dst.cols(); ++i) dst.col(i) += Eigen::Vector3d(g(rng), g(rng), g(rng));
  const Sim3Alignment a = PosYawAlignment(src, dst);
  const double theta = std::atan2(a.R(1, 0), a.R(0, 0));
  double best = 0, best_cost = std::numeric_limits<double>::infinity();
  const int n = 200000;
  for (int k = 0; k < n; ++k) {
    const double th = -M_PI + 2 * M_PI * k / n;
    const double c = YawCost(src, dst, th);
    if (c < best_cost) {
      best_cost = c;
      best = th;
    }
  }
  for (double h = 2 * M_PI / n; h > 1e-13; h *= 0.5) {  // refine around the grid minimum
    for (double th : {best - h, best + h}) {
      const double c = YawCost(src, dst, th);
      if (c < best_cost) {
        best_cost = c;
        best = th;
      }
    }
  }
  EXPECT_NEAR(theta, best, 1e-7);
  EXPECT_LE(YawCost(src, dst, theta), best_cost * (1 + 1e-12));
  EXPECT_NEAR((a.t - (dst.rowwise().mean() - a.R * src.rowwise().mean())).norm(), 0.0, 1e-12);
  // rpg's get_best_yaw writes the same angle as pi/2 - atan2(B, A).
  const Eigen::Matrix3d c = (src.colwise() - src.rowwise().mean()) * (dst.colwise() - dst.rowwise().mean()).transpose();
  const double rpg = M_PI / 2 - std::atan2(c(0, 0) + c(1, 1), c(0, 1) - c(1, 0));
  EXPECT_NEAR((Rz(rpg) - a.R).norm(), 0.0, 1e-12);
}

TEST(PosYawAlignment, RejectsTooFewAndDegeneratePoints) {
  Eigen::Matrix3Xd one(3, 1);
  one << 1, 2, 3;
  EXPECT_THROW(PosYawAlignment(one, one), InvalidArgument);
  Eigen::Matrix3Xd vertical(3, 4);  // a purely vertical path: the yaw is not determined
  vertical << 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3;
  EXPECT_THROW(PosYawAlignment(vertical, vertical), InvalidArgument);
  EXPECT_THROW(PosYawAlignment(Path(5, 1), Path(6, 1)), InvalidArgument);
  Eigen::Matrix3Xd nan = Path(5, 1);
  nan(0, 2) = std::nan("");
  EXPECT_THROW(PosYawAlignment(nan, Path(5, 1)), InvalidArgument);
}

TEST(UmeyamaAlignment, ReproducesEvoOnKitti00Orb) {
  D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo/KITTI_00_gt.txt", "trajectories_evo/KITTI_00_ORB.txt");
  const std::string dir = shared_data::Path("trajectories_evo/");
  const Eigen::Matrix3Xd gt = ReadKittiPositions(dir + "KITTI_00_gt.txt");
  const Eigen::Matrix3Xd est = ReadKittiPositions(dir + "KITTI_00_ORB.txt");
  ASSERT_EQ(gt.cols(), 4541);
  ASSERT_EQ(est.cols(), gt.cols());
  const Sim3Alignment se3 = UmeyamaAlignment(est, gt, false);
  EXPECT_NEAR(Rmse(se3.Apply(est), gt), 1.303450, 1e-5);
  const Sim3Alignment sim3 = UmeyamaAlignment(est, gt, true);
  EXPECT_NEAR(Rmse(sim3.Apply(est), gt), 0.937709, 1e-5);
  EXPECT_NEAR(Rmse(est, gt), 7.790289, 1e-5);  // not aligned, for completeness
}

}  // namespace
}  // namespace geo
}  // namespace d3flow
