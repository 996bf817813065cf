// The no-grad DBA step on CUDA (issue 18): the pose-update kernel (RetractPosesCuda) against its host twin and
// geo::Retr, the planned CUDA step against the CPU differentiable step, and the dispatcher ops per step on the SLAM's
// frontend problem (printed; the no-grad path must need less than half the ops of the path before, besides the
// assembly kernel). Label cuda: built with D3FLOW_WITH_CUDA, run on the GPU machine (`ctest -L cuda`, no skips).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <iostream>
#include <string>
#include <vector>

#include "core/ba/ba_assembly.h"
#include "core/ba/dba.h"
#include "core/geometry/lie.h"
#include "tests/core/ba/ba_test_problem.h"
#include "tests/core/ba/dba_op_counter.h"

namespace d3flow {
namespace ba {
namespace {

using testing::CountOps;
using testing::Get;

const torch::Device kCuda(torch::kCUDA, 0);

double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kCPU, torch::kFloat64) - b.to(torch::kCPU, torch::kFloat64)).abs().max().item<double>();
}

TEST(FastBACuda, RetractKernelMatchesHost) {
  ASSERT_TRUE(torch::cuda::is_available());
  torch::manual_seed(7);
  const int64_t b = 2, n = 300, fixed = 2, P = n - fixed;  // more poses than one thread block
  auto xi = torch::randn({b, P, 6}, torch::kFloat64);
  xi.narrow(1, 0, 50) *= 1e-5;
  xi.narrow(1, 50, 1).zero_();
  auto poses = geo::Exp(geo::Group::kSE3, torch::randn({b, n, 6}, torch::kFloat64));
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    auto x = poses.to(dtype), d = xi.to(dtype).reshape({b, P * 6});
    auto host = RetractPosesHost(x, d, fixed);
    auto dev = RetractPosesCuda(x.to(kCuda), d.to(kCuda), fixed);
    auto ref = geo::Retr(geo::Group::kSE3, x, torch::cat({torch::zeros({b, fixed, 6}, x.options()),
                                                          d.view({b, P, 6})}, 1));
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 2e-6;
    EXPECT_TRUE(dev.is_cuda());
    EXPECT_LT(MaxDiff(dev, host), tol);
    EXPECT_LT(MaxDiff(dev, ref), tol);
    EXPECT_TRUE(dev.narrow(1, 0, fixed).cpu().equal(x.narrow(1, 0, fixed)));
    std::cout << "RetractPosesCuda vs host (" << dtype << "): " << MaxDiff(dev, host) << ", vs geo::Retr "
              << MaxDiff(dev, ref) << "\n";
  }
}

TEST(FastBACuda, PlannedStepMatchesCpuDifferentiableStep) {
  std::vector<int64_t> ii, jj;
  testing::BandGraph(12, 4, 60, &ii, &jj);
  ii.push_back(3), jj.push_back(3);  // a self edge (the SLAM's stereo rows reach the DBA as i -> virtual frame)
  for (int64_t fixedp : {0, 1, 2}) {
    const auto p64 = testing::MakeProblemOnGraph(1, 12, 30, 40, ii, jj, 4 + fixedp);
    Options opts;
    opts.fixedp = fixedp;
    torch::AutoGradMode on(true);
    auto pg = p64.poses.clone().requires_grad_();
    auto ref = DenseBAStep(p64.target, p64.weight, p64.eta, pg, p64.disps, p64.intrinsics, p64.ii, p64.jj, opts);
    torch::NoGradGuard ng;
    for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
      const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-3;  // as StepOnCudaMatchesCpu (kernel assembly)
      auto p = p64.To(kCuda, dtype);
      const StepPlan plan = MakeStepPlan(p.ii, p.jj, 12, fixedp, kCuda);
      auto g = DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts);
      const double dp = MaxDiff(g.first, ref.first.detach()), dd = MaxDiff(g.second, ref.second.detach());
      std::cout << "planned CUDA step fixedp " << fixedp << " " << dtype << ": poses " << dp << ", disps " << dd
                << "\n";
      EXPECT_LT(dp, tol);
      EXPECT_LT(dd, tol);
    }
  }
}

// The SLAM names its device "cuda" (no index) while its tensors are on cuda:0: a plan made for the one must take
// the other (session 24's first GPU run of the SLAM stopped at "the plan was made for N = 12 on cuda, got ... cuda:0").
// The 12-frame, 60-edge band problem at 30x40 on cuda:0 in float32.
testing::Problem BandProblemOnCuda(uint64_t seed) {
  std::vector<int64_t> ii, jj;
  testing::BandGraph(12, 4, 60, &ii, &jj);
  return testing::MakeProblemOnGraph(1, 12, 30, 40, ii, jj, seed).To(kCuda, torch::kFloat32);
}

TEST(FastBACuda, PlanForUnindexedCudaTakesIndexedTensors) {
  const auto p = BandProblemOnCuda(5);
  Options opts;
  opts.fixedp = 1;
  torch::NoGradGuard ng;
  const StepPlan unindexed = MakeStepPlan(p.ii, p.jj, 12, opts.fixedp, torch::Device(torch::kCUDA));
  const StepPlan indexed = MakeStepPlan(p.ii, p.jj, 12, opts.fixedp, kCuda);
  auto a = DenseBAStep(unindexed, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts);
  auto b = DenseBAStep(indexed, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts);
  // Not bit-equal: the CUDA scatter-adds' float32 sums land in any order (6e-8 measured on an H100).
  EXPECT_LT(MaxDiff(a.first, b.first), 1e-5);
  EXPECT_LT(MaxDiff(a.second, b.second), 1e-5);
  // A plan for the CPU still refuses CUDA tensors.
  const StepPlan cpu = MakeStepPlan(p.ii, p.jj, 12, opts.fixedp, torch::Device(torch::kCPU));
  EXPECT_THROW(DenseBAStep(cpu, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts), c10::Error);
}

TEST(FastBACuda, OpsPerStep) {
  const auto p = BandProblemOnCuda(3);
  Options opts;
  opts.fixedp = 2;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 12, opts.fixedp, kCuda);
  auto ii_host = p.ii.cpu(), jj_host = p.jj.cpu();  // the SLAM passes host edge lists
  torch::NoGradGuard ng;
  auto fast = [&] { DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts); };
  auto unplanned = [&] {
    DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, ii_host, jj_host, opts);
  };
  // The step before issue 18: kernel assembly, then the differentiable Schur/solve/geo::Retr ops (taken here by
  // making the poses require grad with the kernel backend forced).
  auto pg = p.poses.clone().requires_grad_();
  auto before = [&] {
    torch::AutoGradMode on(true);
    DenseBAStep(plan, p.target, p.weight, p.eta, pg, p.disps, p.intrinsics, opts, Backend::kSparseKernel);
  };
  fast(), unplanned(), before();
  torch::cuda::synchronize();
  auto cf = CountOps(fast), cu = CountOps(unplanned), cb = CountOps(before);
  testing::PrintOps("CUDA no grad, DenseBAStep(plan)", cf);
  testing::PrintOps("CUDA no grad, DenseBAStep(ii, jj)", cu);
  testing::PrintOps("CUDA, the step before issue 18", cb);
  EXPECT_LT(2 * Get(cf, "total"), Get(cb, "total"));
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
