// SlamOptions::frontend_corr end to end (issue 18): the SLAM with the bundled weights (models/d3flow_h200_run16a.pt)
// on a tiny synthetic sequence, the frontend's correlation from per-edge volume pyramids built once per edge
// ("volume", DROID-SLAM's frontend) against the on-the-fly lookup rebuilt at every update ("alt", the default). Both
// are DROID's correlation (only float summation order differs), so the runs keep the same keyframes and give the
// same trajectory to 1e-4 (relative to the path's scale), and the frontend's edge state holds the volumes (its peak
// size grows by (h w)^2 * 4/3 * 4 bytes per edge: a run that ignored the option would not). Built twice: the CPU run
// (everywhere) and, with D3FLOW_TEST_CUDA, on a GPU (label cuda, skipped without one; there the frame buffer's
// float16 features are converted to float32 on both paths, and the volume is a float32 matmul). "hybrid" (level 0 on
// the fly, levels 1..3 stored per edge) too: the same keyframes and trajectory, its edge state growing by levels
// 1..3 per edge only (and at the same edge count as volume's).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

const char* const kDevice = testing::kTwinDevice;

SequenceRun RunTiny(const std::string& corr, slam::Mode mode, const data::SynthOptions& so) {
  SlamRunOptions o = testing::TinyNetRun(mode, kDevice);
  o.slam.frontend_corr = corr;
  SequenceRun r = testing::RunAndReport(so, "frontend_corr", o, "frontend corr " + corr);
  std::printf("[frontend corr %s] frontend edge state peak %.2f MB\n", corr.c_str(),
              r.result.stats.frontend_state_peak_bytes / 1048576.0);
  return r;
}

void ExpectSameRun(slam::Mode mode) {
#ifdef D3FLOW_TEST_CUDA
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
#endif
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
  const SequenceRun ref = RunTiny("alt", mode, so);
  const SequenceRun got = RunTiny("volume", mode, so);
  ASSERT_TRUE(ref.evaluated) << ref.note;
  ASSERT_TRUE(got.evaluated) << got.note;
  ASSERT_EQ(got.result.poses_cw.size(), ref.result.poses_cw.size());
  EXPECT_EQ(got.result.stats.keyframes, ref.result.stats.keyframes);
  // Poses T_cw: translations relative to the path's scale, quaternions absolute.
  const double diff = testing::MaxRelativePoseDifference(ref, got);
  EXPECT_LT(diff, 1e-4);
  std::printf("[frontend corr] %s: max pose difference %.3g (relative)\n", slam::ToString(mode).c_str(), diff);
  EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 1e-3 * ref.ate_rmse + 1e-6);
  // 160x120: a 20x15 grid, 300 source pixels with 15x20 + 7x10 + 3x5 + 1x2 = 387 target values each (float32).
  const int64_t volume_bytes = 300 * 387 * 4;
  const int64_t extra = got.result.stats.frontend_state_peak_bytes - ref.result.stats.frontend_state_peak_bytes;
  EXPECT_GT(extra, 0);
  EXPECT_EQ(extra % volume_bytes, 0) << extra;
  EXPECT_GE(extra / volume_bytes, 4);  // edges at the frontend's peak
  // Hybrid: levels 1..3 only, 300 x (7x10 + 3x5 + 1x2 = 87) float32 per edge.
  const SequenceRun hyb = RunTiny("hybrid", mode, so);
  ASSERT_TRUE(hyb.evaluated) << hyb.note;
  ASSERT_EQ(hyb.result.poses_cw.size(), ref.result.poses_cw.size());
  EXPECT_EQ(hyb.result.stats.keyframes, ref.result.stats.keyframes);
  const double diff_h = testing::MaxRelativePoseDifference(ref, hyb);
  EXPECT_LT(diff_h, 1e-4);
  EXPECT_LT(testing::MaxRelativePoseDifference(got, hyb), 1e-4);
  std::printf("[frontend corr] %s: hybrid max pose difference %.3g (relative)\n", slam::ToString(mode).c_str(),
              diff_h);
  EXPECT_LE(std::abs(hyb.ate_rmse - ref.ate_rmse), 1e-3 * ref.ate_rmse + 1e-6);
  const int64_t hybrid_bytes = 300 * 87 * 4;
  const int64_t extra_h = hyb.result.stats.frontend_state_peak_bytes - ref.result.stats.frontend_state_peak_bytes;
  EXPECT_GT(extra_h, 0);
  EXPECT_EQ(extra_h % hybrid_bytes, 0) << extra_h;
  EXPECT_EQ(extra_h / hybrid_bytes, extra / volume_bytes);  // the same edges, a quarter-ish of the bytes each
}

TEST(SlamFrontendCorr, VolumeAndHybridGiveTheAltTrajectoryMono) { ExpectSameRun(slam::Mode::kMono); }
TEST(SlamFrontendCorr, VolumeAndHybridGiveTheAltTrajectoryStereo) { ExpectSameRun(slam::Mode::kStereo); }

}  // namespace
}  // namespace eval
}  // namespace d3flow
