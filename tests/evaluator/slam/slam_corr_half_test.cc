// SlamOptions::corr_half end to end (issue 18): the SLAM with the bundled weights (models/d3flow_h200_run16a.pt) on
// a tiny synthetic sequence, the update's correlation lookup on float16 feature levels against float32 levels. Only
// the pooled levels' float16 rounding differs (level 0 holds the frame buffer's values either way on CUDA, where the
// buffer keeps features as float16; on the CPU level 0 is rounded too), so the runs keep the same keyframes and
// their ATE agrees within 2 %. Built twice: the CPU run (everywhere) and, with D3FLOW_TEST_CUDA, on a GPU (label
// cuda, skipped without one).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

const char* const kDevice = testing::kTwinDevice;

SequenceRun RunTiny(bool half, const data::SynthOptions& so) {
  SlamRunOptions o = testing::TinyNetRun(slam::Mode::kMono, kDevice);
  o.slam.corr_half = half;
  return testing::RunAndReport(so, "corr_half", o, half ? "corr half on" : "corr half off");
}

TEST(SlamCorrHalf, EndToEndAgreesWithFloatLevels) {
#ifdef D3FLOW_TEST_CUDA
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
#endif
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
  const SequenceRun ref = RunTiny(false, so);
  const SequenceRun got = RunTiny(true, so);
  ASSERT_TRUE(ref.evaluated) << ref.note;
  ASSERT_TRUE(got.evaluated) << got.note;
  ASSERT_EQ(got.estimate.size(), ref.estimate.size());
  EXPECT_EQ(got.result.stats.keyframes, ref.result.stats.keyframes);
  EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 2e-2 * ref.ate_rmse + 1e-6);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
