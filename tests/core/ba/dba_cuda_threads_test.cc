// The first CUDA DBA steps of a process taken by several threads at once (label cuda; its own process, so that no
// earlier test has loaded PyTorch's CUDA linear-algebra library yet). Without geo::EnsureCudaLinalgLoaded two
// `d3flow serve --workers 2` jobs failed here with "lazy wrapper should be called at most once" (H100, session
// 14). Every thread must finish its step, and each result must equal the same step taken afterwards alone.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>
#include <thread>
#include <vector>

#include "core/ba/dba.h"
#include "tests/core/ba/ba_test_problem.h"

namespace d3flow {
namespace ba {
namespace {

TEST(BACudaThreads, FirstStepsOfTheProcessFromEightThreadsAtOnce) {
  ASSERT_TRUE(torch::cuda::is_available());
  const torch::Device cuda(torch::kCUDA, 0);
  auto p = testing::MakeProblem(2, 6, 5, 7, 1).To(cuda, torch::kFloat64);
  (void)torch::zeros({1}, torch::TensorOptions().device(cuda)).sum().item<double>();  // CUDA context, no linalg
  constexpr int kThreads = 8;
  std::vector<std::string> errors(kThreads);
  std::vector<torch::Tensor> poses(kThreads);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      try {
        torch::NoGradGuard ng;
        poses[size_t(t)] =
            DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, Options{}).first.cpu();
      } catch (const std::exception& e) {
        errors[size_t(t)] = e.what();
      }
    });
  }
  for (auto& th : threads) th.join();
  torch::NoGradGuard ng;
  auto alone = DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, Options{}).first.cpu();
  for (int t = 0; t < kThreads; ++t) {
    EXPECT_EQ(errors[size_t(t)], "") << "thread " << t;
    if (errors[size_t(t)].empty()) EXPECT_TRUE(torch::allclose(poses[size_t(t)], alone, 1e-12, 1e-12)) << "thread " << t;
  }
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
