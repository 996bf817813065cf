// The SLAM end to end on CUDA (label cuda; skipped without a GPU): the oracle operator on the tiny synthetic scenes
// with the device named as the CLI names it ("cuda", no index), so the whole frontend / backend / filler path runs
// the no-grad DBA step's CUDA kernels. The same bounds as slam_oracle_test on the CPU, and the CUDA ATE within a
// small factor of the CPU run's (both are near-exact with ground-truth correspondences).
#include <cstdio>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

using testing::TinyRun;
using testing::TinyScene;

SequenceRun Run(const data::SynthOptions& so, slam::Mode mode, const std::string& device, double damping) {
  data::Sequence seq = SynthSequence(so, "cuda-oracle");
  SlamRunOptions o = TinyRun(mode);
  o.oracle_mask = true;
  o.slam.motion_damping = damping;
  o.slam.device = device;
  SequenceRun r = RunSequence(seq, o);
  std::printf("[%s] %s: frames %zu keyframes %lld  ATE %.3g m  path %.3f m\n", device.c_str(),
              slam::ToString(mode).c_str(), r.estimate.size(), (long long)r.result.stats.keyframes, r.ate_rmse,
              r.path_length);
  return r;
}

void Compare(const data::SynthOptions& so, slam::Mode mode, double bound_of_path, double damping = 0) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  const SequenceRun cpu = Run(so, mode, "cpu", damping);
  const SequenceRun gpu = Run(so, mode, "cuda", damping);
  ASSERT_TRUE(cpu.evaluated) << cpu.note;
  ASSERT_TRUE(gpu.evaluated) << gpu.note;
  EXPECT_EQ(gpu.estimate.size(), cpu.estimate.size());
  EXPECT_LE(gpu.ate_rmse, bound_of_path * gpu.path_length);
  // float32 on both devices, different reduction orders: the same solution to well within the bound.
  EXPECT_LE(gpu.ate_rmse, 10 * cpu.ate_rmse + 1e-4 * gpu.path_length);
}

TEST(SlamCuda, MonoStatic) { Compare(TinyScene(40, 0, 1), slam::Mode::kMono, 1e-3); }

TEST(SlamCuda, StereoStatic) { Compare(TinyScene(40, 0, 2), slam::Mode::kStereo, 1e-3); }

TEST(SlamCuda, StreetStereoConstantVelocity) {
  data::SynthOptions so = TinyScene(24, 0, 902);
  so.scene = data::SynthOptions::Scene::kStreet;
  so.motion_scale = 2.0;
  Compare(so, slam::Mode::kStereo, 0.01, 0.5);
}

TEST(SlamCuda, MonoDynamicWithMasks) { Compare(TinyScene(40, 3, 4), slam::Mode::kMono, 0.01); }

}  // namespace
}  // namespace eval
}  // namespace d3flow
