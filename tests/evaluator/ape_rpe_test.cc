// Tests of the metrics: statistics, RPE pair selection, RPE/APE invariances, rotation angle, alignments.
#include "evaluator/ape_rpe.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <random>

#include "common/error.h"

namespace d3flow {
namespace eval {
namespace {

Eigen::Matrix4d Pose(const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
  Eigen::Matrix4d p = Eigen::Matrix4d::Identity();
  p.block<3, 3>(0, 0) = r;
  p.block<3, 1>(0, 3) = t;
  return p;
}

// A curvy synthetic trajectory, n poses.
Trajectory Wiggle(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  Trajectory t;
  Eigen::Matrix4d cur = Eigen::Matrix4d::Identity();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d w(0.05 * g(rng), 0.05 * g(rng), 0.05 * g(rng));
    const Eigen::Matrix3d dr = Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix();
    cur = cur * Pose(dr, Eigen::Vector3d(0.1 * g(rng), 0.1 * g(rng), 0.5 + 0.1 * g(rng)));
    t.timestamps.push_back(i);
    t.poses.push_back(cur);
  }
  return t;
}

TEST(Statistics, MatchNumpyDefinitions) {
  const ErrorStatistics s = ComputeStatistics({4.0, 1.0, 3.0, 2.0});
  EXPECT_EQ(s.count, 4u);
  EXPECT_DOUBLE_EQ(s.rmse, std::sqrt(7.5));
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_DOUBLE_EQ(s.median, 2.5);  // even count: mean of the two middle values
  EXPECT_DOUBLE_EQ(s.std, std::sqrt(1.25));  // population std (ddof 0)
  EXPECT_DOUBLE_EQ(s.min, 1.0);
  EXPECT_DOUBLE_EQ(s.max, 4.0);
  EXPECT_DOUBLE_EQ(s.sse, 30.0);
  EXPECT_DOUBLE_EQ(ComputeStatistics({5.0, 1.0, 3.0}).median, 3.0);
  EXPECT_THROW(ComputeStatistics({}), InvalidArgument);
}

TEST(RpePairs, FramesConsecutiveAndAllPairs) {
  std::vector<Eigen::Matrix4d> poses(10, Eigen::Matrix4d::Identity());
  RpeOptions o;
  o.delta = 3;
  EXPECT_EQ(RpePairs(poses, o), (IdPairs{{0, 3}, {3, 6}, {6, 9}}));
  o.all_pairs = true;
  const IdPairs all = RpePairs(poses, o);
  ASSERT_EQ(all.size(), 7u);
  EXPECT_EQ(all.front(), std::make_pair(size_t{0}, size_t{3}));
  EXPECT_EQ(all.back(), std::make_pair(size_t{6}, size_t{9}));
  o.delta = 10;
  EXPECT_THROW(RpePairs(poses, o), InvalidArgument);
  o.delta = 1.5;
  EXPECT_THROW(RpePairs(poses, o), InvalidArgument);  // frames must be integer
}

TEST(RpePairs, MetresFollowEvosPathRule) {
  std::vector<Eigen::Matrix4d> poses;
  for (int i = 0; i < 10; ++i) poses.push_back(Pose(Eigen::Matrix3d::Identity(), Eigen::Vector3d(i, 0, 0)));
  RpeOptions o;
  o.unit = DeltaUnit::kMeters;
  o.delta = 2.0;
  // Kept indices are where 2 m of path have accumulated since the last kept one: 2, 4, 6, 8 (not 0).
  EXPECT_EQ(RpePairs(poses, o), (IdPairs{{2, 4}, {4, 6}, {6, 8}}));
  o.all_pairs = true;  // every i with a j whose path distance is within 10 % of 2 m
  const IdPairs all = RpePairs(poses, o);
  ASSERT_EQ(all.size(), 8u);
  for (size_t k = 0; k < all.size(); ++k) EXPECT_EQ(all[k], std::make_pair(k, k + 2));
}

TEST(Rpe, InvariantToAGlobalTransformAndZeroForIdenticalTrajectories) {
  const Trajectory gt = Wiggle(60, 1);
  Trajectory est = gt;
  const Eigen::Matrix4d g =
      Pose(Eigen::AngleAxisd(1.0, Eigen::Vector3d(0, 1, 1).normalized()).toRotationMatrix(), {3, -1, 2});
  for (auto& p : est.poses) p = g * p;
  RpeOptions o;
  o.delta = 5;
  const IdPairs pairs = RpePairs(est.poses, o);
  for (double e : RpeErrors(gt, est, pairs, RpeRelation::kTranslation)) EXPECT_LT(e, 1e-12);
  for (double e : RpeErrors(gt, est, pairs, RpeRelation::kRotationAngleDeg)) EXPECT_LT(e, 1e-5);
  // A known relative error: perturb one pose on the right by 2 degrees about z and 0.1 m along x.
  Trajectory bad = gt;
  const Eigen::Matrix4d d = Pose(Eigen::AngleAxisd(2.0 * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix(),
                                 {0.1, 0, 0});
  bad.poses[5] = bad.poses[5] * d;
  const IdPairs one = {{0, 5}};
  EXPECT_NEAR(RpeErrors(gt, bad, one, RpeRelation::kTranslation)[0], 0.1, 1e-12);
  EXPECT_NEAR(RpeErrors(gt, bad, one, RpeRelation::kRotationAngleDeg)[0], 2.0, 1e-10);
}

TEST(RotationAngle, AgreesWithAngleAxisUpToPi) {
  std::mt19937 rng(5);
  std::normal_distribution<double> g(0.0, 1.0);
  for (double angle : {0.0, 1e-7, 1e-3, 0.5, 2.0, 3.0, M_PI - 1e-6, M_PI}) {
    const Eigen::Vector3d axis = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    const Eigen::Matrix3d r = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
    EXPECT_NEAR(RotationAngle(r), angle, 1e-9) << angle;
  }
}

TEST(Alignment, Sim3AndTartanAirUndoAScaledRigidMotion) {
  const Trajectory gt = Wiggle(80, 2);
  const Eigen::Matrix3d r = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(4, 5, -6);
  const double s = 0.2;  // a monocular estimate at 1/5 scale
  Trajectory est = gt;
  for (auto& p : est.poses) p = Pose(r * p.block<3, 3>(0, 0), s * r * p.block<3, 1>(0, 3) + t);

  for (AlignmentMethod m : {AlignmentMethod::kSim3, AlignmentMethod::kTartanAir}) {
    const geo::Sim3Alignment a = ComputeAlignment(gt, est, m);
    EXPECT_NEAR(a.s, 1.0 / s, 1e-9) << ToString(m);
    const Trajectory aligned = ApplyAlignment(est, a);
    EXPECT_LT(ComputeStatistics(ApeTranslationErrors(gt, aligned)).max, 1e-9) << ToString(m);
    EXPECT_LT((aligned.poses[7].block<3, 3>(0, 0) - gt.poses[7].block<3, 3>(0, 0)).norm(), 1e-9);
  }
  const geo::Sim3Alignment se3 = ComputeAlignment(gt, est, AlignmentMethod::kSE3);
  EXPECT_EQ(se3.s, 1.0);
  EXPECT_GT(ComputeStatistics(ApeTranslationErrors(gt, ApplyAlignment(est, se3))).rmse, 0.1);
  const geo::Sim3Alignment none = ComputeAlignment(gt, est, AlignmentMethod::kNone);
  EXPECT_TRUE(none.R.isIdentity());
  EXPECT_THROW(ParseAlignmentMethod("umeyama"), InvalidArgument);
}

TEST(Alignment, TartanAirScaleDiffersFromUmeyamaOnNoisyData) {
  // Same model, different estimators: TartanAir's s = sum|g|^2 / sum(e . R g) vs Umeyama's 1 / (gt->est).
  const Trajectory gt = Wiggle(100, 3);
  Trajectory est = gt;
  std::mt19937 rng(9);
  std::normal_distribution<double> g(0.0, 0.3);
  for (auto& p : est.poses) p.block<3, 1>(0, 3) = 0.5 * p.block<3, 1>(0, 3) + Eigen::Vector3d(g(rng), g(rng), g(rng));
  const double s_umeyama = ComputeAlignment(gt, est, AlignmentMethod::kSim3).s;
  const double s_tartan = ComputeAlignment(gt, est, AlignmentMethod::kTartanAir).s;
  EXPECT_NEAR(s_umeyama, 2.0, 0.2);
  EXPECT_NEAR(s_tartan, 2.0, 0.2);
  EXPECT_GT(std::abs(s_umeyama - s_tartan), 1e-6);
}

TEST(Alignment, PosYawUndoesAYawAndTranslationOnly) {
  // A visual-inertial estimate: roll and pitch right (gravity), yaw and position off. posyaw undoes it exactly;
  // a tilt is left alone (unlike SE(3)), so it shows in the APE.
  const Trajectory gt = Wiggle(80, 4);
  const Eigen::Matrix3d yaw = Eigen::AngleAxisd(2.2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d t(-3, 7, 0.25);
  Trajectory est = gt;
  for (auto& p : est.poses) p = Pose(yaw * p.block<3, 3>(0, 0), yaw * p.block<3, 1>(0, 3) + t);
  EXPECT_EQ(ParseAlignmentMethod("posyaw"), AlignmentMethod::kPosYaw);
  EXPECT_EQ(ToString(AlignmentMethod::kPosYaw), "posyaw");
  const geo::Sim3Alignment a = ComputeAlignment(gt, est, AlignmentMethod::kPosYaw);
  EXPECT_EQ(a.s, 1.0);
  EXPECT_NEAR((a.R - yaw.transpose()).norm(), 0.0, 1e-12);
  const Trajectory aligned = ApplyAlignment(est, a);
  EXPECT_LT(ComputeStatistics(ApeTranslationErrors(gt, aligned)).max, 1e-9);
  EXPECT_LT((aligned.poses[9].block<3, 3>(0, 0) - gt.poses[9].block<3, 3>(0, 0)).norm(), 1e-12);
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  Trajectory tilted = gt;
  for (auto& p : tilted.poses) p = Pose(tilt * p.block<3, 3>(0, 0), tilt * p.block<3, 1>(0, 3));
  const double ape_posyaw =
      ComputeStatistics(ApeTranslationErrors(gt, ApplyAlignment(tilted, ComputeAlignment(gt, tilted, AlignmentMethod::kPosYaw)))).rmse;
  const double ape_se3 =
      ComputeStatistics(ApeTranslationErrors(gt, ApplyAlignment(tilted, ComputeAlignment(gt, tilted, AlignmentMethod::kSE3)))).rmse;
  EXPECT_LT(ape_se3, 1e-9);
  EXPECT_GT(ape_posyaw, 0.05);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
