// SlamOptions::cuda_graphs end to end (issue 18): the SLAM with the bundled weights (models/d3flow_h200_run16a.pt)
// on a tiny synthetic sequence on a GPU, the update network's per-edge pass through CUDA graphs against the eager
// pass: the same ATE and camera centres up to float rounding. Label cuda: built everywhere, skipped without a GPU or
// in a build without CUDA (net::HaveUpdateGraphs()).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "core/geometry/pose.h"
#include "core/net/update_graphs.h"
#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

SequenceRun RunTiny(bool graphs, slam::Mode mode, const data::SynthOptions& so) {
  SlamRunOptions o = testing::TinyNetRun(mode, "cuda");
  o.slam.cuda_graphs = graphs;
  return testing::RunAndReport(so, "graphs", o, graphs ? "cuda graphs on" : "cuda graphs off");
}


TEST(SlamCudaGraphs, EndToEndMatchesEager) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
  if (!net::HaveUpdateGraphs()) GTEST_SKIP() << "built without CUDA (D3FLOW_WITH_CUDA)";
  // 12 frames of 160x120 (a 20x15 grid), 6 keyframes: motion filter, warm-up, frontend, backend and filler run.
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
  for (slam::Mode mode : {slam::Mode::kMono, slam::Mode::kStereo}) {
    SCOPED_TRACE(slam::ToString(mode));
    const SequenceRun ref = RunTiny(false, mode, so);
    const SequenceRun got = RunTiny(true, mode, so);
    ASSERT_TRUE(ref.evaluated) << ref.note;
    ASSERT_TRUE(got.evaluated) << got.note;
    ASSERT_EQ(got.estimate.size(), ref.estimate.size());
    EXPECT_EQ(got.result.stats.keyframes, ref.result.stats.keyframes);
    const double moved = testing::MaxCentreDistance(got.result, ref.result);
    std::printf("[cuda graphs] %s: ATE %.6f m vs eager %.6f m, camera centres up to %.3g m apart (path %.3f m)\n",
                slam::ToString(mode).c_str(), got.ate_rmse, ref.ate_rmse, moved, ref.path_length);
    // A replay runs the captured kernels on copies of the same inputs: only rounding may differ (the eager pass
    // convolves the strided motion features in place, the graph their contiguous copy).
    EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 1e-3 * ref.ate_rmse + 1e-9);
    EXPECT_LE(moved, 1e-3 * ref.path_length);
  }
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
