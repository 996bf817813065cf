// With the oracle (ground-truth flow) in place of the network, the SLAM recovers synthetic trajectories: ATE <= 1%
// of the path in mono and stereo, static and dynamic scenes (static mono / stereo and street mono: far tighter bounds,
// which the trajectory filler without SlamOptions::filler_info_thresh fails); on dynamic scenes GT masks keep the
// ATE low and no masks raise it.
#include <cstdio>

#include <gtest/gtest.h>

#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

using testing::TinyRun;
using testing::TinyScene;

SequenceRun RunScene(const data::SynthOptions& so, slam::Mode mode, bool mask, const char* label,
                     double motion_damping = 0) {
  data::Sequence seq = SynthSequence(so, label);
  SlamRunOptions o = TinyRun(mode);
  o.oracle_mask = mask;
  o.slam.motion_damping = motion_damping;
  SequenceRun r = RunSequence(seq, o);
  std::printf("[%s] %s %s: frames %zu keyframes %lld  ATE %.3g m  path %.3f m  (%.3g%%)  RPE %.3g m %.3g deg  "
              "%.1f fps\n",
              label, slam::ToString(mode).c_str(), r.method.c_str(), r.estimate.size(),
              (long long)r.result.stats.keyframes, r.ate_rmse, r.path_length,
              r.path_length > 0 ? 100 * r.ate_rmse / r.path_length : 0.0, r.rpe_trans, r.rpe_rot_deg, r.fps);
  return r;
}

TEST(SlamOracle, MonoStatic) {
  auto r = RunScene(TinyScene(40, 0, 1), slam::Mode::kMono, true, "mono-static");
  ASSERT_TRUE(r.evaluated) << r.note;
  EXPECT_GT(r.result.stats.keyframes, 4);
  // Exact correspondences: 1.5e-5 m measured (4.0 m path). 2.3e-3 m without SlamOptions::filler_info_thresh:
  // pixels of keyframe 0 that no keyframe edge sees in view kept their initial depth and pulled the filler.
  EXPECT_LE(r.ate_rmse, 2.5e-5 * r.path_length);
}

TEST(SlamOracle, StereoStatic) {
  auto r = RunScene(TinyScene(40, 0, 2), slam::Mode::kStereo, true, "stereo-static");
  ASSERT_TRUE(r.evaluated) << r.note;
  // 6.3e-8 m measured (2.6 m path); 4.8e-3 m without SlamOptions::filler_info_thresh.
  EXPECT_LE(r.ate_rmse, 2e-6 * r.path_length);
}

TEST(SlamOracle, RgbdStatic) {
  auto r = RunScene(TinyScene(30, 0, 3), slam::Mode::kRgbd, true, "rgbd-static");
  ASSERT_TRUE(r.evaluated) << r.note;
  EXPECT_LE(r.ate_rmse, 0.01 * r.path_length);
}

// Forward motion along the synthetic street (depths ~1.6-70 m): pixels that leave the view (the ground just ahead
// of the camera) must not get targets; their exact out-of-image targets used to derail the DBA when a new keyframe
// got long edges (before the fix: stereo 196 % / 2850 % ATE at motion 1.5 / 2, mono 20.8 %).
data::SynthOptions TinyStreet(int frames, uint64_t seed) {
  data::SynthOptions o = TinyScene(frames, 0, seed);
  o.scene = data::SynthOptions::Scene::kStreet;
  return o;
}

TEST(SlamOracle, StreetStereo) {
  for (double m : {1.5, 2.0}) {  // faster camera: more motion between keyframes, longer edges
    auto so = TinyStreet(24, 902);
    so.motion_scale = m;
    auto r = RunScene(so, slam::Mode::kStereo, true, "street-stereo");
    ASSERT_TRUE(r.evaluated) << r.note;
    EXPECT_LE(r.ate_rmse, 0.01 * r.path_length);
  }
}

// The damped constant-velocity start of new keyframes (SlamOptions::motion_damping, DPVO's 0.5) keeps the exact
// solution on the fast street.
TEST(SlamOracle, StreetStereoConstantVelocity) {
  auto so = TinyStreet(24, 902);
  so.motion_scale = 2.0;
  auto r = RunScene(so, slam::Mode::kStereo, true, "street-stereo-cv", 0.5);
  ASSERT_TRUE(r.evaluated) << r.note;
  EXPECT_LE(r.ate_rmse, 0.01 * r.path_length);
}

TEST(SlamOracle, StreetMono) {
  auto r = RunScene(TinyStreet(32, 902), slam::Mode::kMono, true, "street-mono");
  ASSERT_TRUE(r.evaluated) << r.note;
  // 2.0e-7 m measured (4.9 m path); 4.0e-3 m without SlamOptions::filler_info_thresh (the filler again).
  EXPECT_LE(r.ate_rmse, 2e-6 * r.path_length);
}

TEST(SlamOracle, DynamicMasksMatter) {
  for (slam::Mode mode : {slam::Mode::kMono, slam::Mode::kStereo}) {
    const auto so = TinyScene(40, 6, 5);
    auto with = RunScene(so, mode, true, "dynamic+gt-mask");
    auto without = RunScene(so, mode, false, "dynamic-no-mask");
    ASSERT_TRUE(with.evaluated && without.evaluated);
    EXPECT_LE(with.ate_rmse, 0.01 * with.path_length) << slam::ToString(mode);
    EXPECT_GT(without.ate_rmse, 10 * with.ate_rmse) << slam::ToString(mode);
  }
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
