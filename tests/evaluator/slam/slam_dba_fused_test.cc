// SlamOptions::dba_fused end to end (issue 18): the SLAM with the bundled weights (models/d3flow_h200_run16a.pt) on a
// tiny synthetic mono sequence, the DBA's steps through the fused step (ba::Options::fused_step: on the CPU the host
// loops over the CUDA kernels' functions) against the default ATen step. Both solve the same system (only float
// summation order differs), so the runs keep the same keyframes and give the same trajectory to 1e-4 (relative to
// the path's scale); the trajectories are not bit-identical (a run that ignored the option would be). Built twice:
// the CPU run (everywhere) and, with D3FLOW_TEST_CUDA, on a GPU (label cuda, skipped without one).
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

#ifdef D3FLOW_TEST_CUDA
const char* const kDevice = "cuda";
#else
const char* const kDevice = "cpu";
#endif

SequenceRun RunTiny(bool fused, const data::SynthOptions& so) {
  SlamRunOptions o = testing::TinyNetRun(slam::Mode::kMono, kDevice);
  o.slam.dba_fused = fused;
  return testing::RunAndReport(so, "dba_fused", o, fused ? "dba fused on" : "dba fused off");
}

TEST(SlamDbaFused, FusedStepGivesTheDefaultTrajectoryMono) {
#ifdef D3FLOW_TEST_CUDA
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
#endif
  EXPECT_FALSE(slam::SlamOptions().dba_fused);  // off by default
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
  const SequenceRun ref = RunTiny(false, so);
  const SequenceRun got = RunTiny(true, so);
  ASSERT_TRUE(ref.evaluated) << ref.note;
  ASSERT_TRUE(got.evaluated) << got.note;
  ASSERT_EQ(got.result.poses_cw.size(), ref.result.poses_cw.size());
  EXPECT_EQ(got.result.stats.keyframes, ref.result.stats.keyframes);
  // Poses T_cw: translations relative to the path's scale, quaternions absolute.
  const double diff = testing::MaxRelativePoseDifference(ref, got);
  EXPECT_LT(diff, 1e-4);
  std::printf("[dba fused] mono: max pose difference %.3g (relative), ATE %.6g (off) vs %.6g (on)\n", diff,
              ref.ate_rmse, got.ate_rmse);
  EXPECT_GT(diff, 0.0);  // the fused step ran (another summation order)
  EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 1e-3 * ref.ate_rmse + 1e-6);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
