// The fused no-grad DBA step's CUDA kernels (ba::Options::fused_step, core/ba/cuda/ba_fused_kernel.cu) against
// FastStep on the same CUDA tensors and against the CPU fused step (the host loops over the same functions), float32
// and float64, mono / fixed poses / eta / a non-positive-definite batch / P = 0; and the dispatcher ops per step,
// fused vs default; the parallel kernels' paths (shared-memory / global-memory solve, P = 32, hw 3030) against FastStep
// and their CPU emulation. Label cuda: built everywhere, skipped without a GPU or without the kernels.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include "core/ba/dba.h"
#include "core/ba/fused_step.h"
#include "tests/core/ba/ba_test_problem.h"
#include "tests/core/ba/dba_op_counter.h"

namespace d3flow {
namespace ba {
namespace {

using testing::Problem;

#define D3FLOW_SKIP_WITHOUT_KERNEL()                                                \
  do {                                                                              \
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";             \
    if (!HaveFusedStepKernel()) GTEST_SKIP() << "built without the CUDA kernels"; \
  } while (0)

double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.cpu().to(torch::kFloat64) - b.cpu().to(torch::kFloat64)).abs().max().item<double>();
}

std::pair<torch::Tensor, torch::Tensor> Step(const Problem& p, const torch::Tensor& eta, Options opts, bool fused) {
  torch::NoGradGuard ng;
  opts.fused_step = fused;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, p.disps.size(1), opts.fixedp, p.disps.device());
  return DenseBAStep(plan, p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, opts);
}

TEST(FusedBACuda, MatchesFastStepAndCpu) {
  D3FLOW_SKIP_WITHOUT_KERNEL();
  const torch::Device cuda(torch::kCUDA);
  std::vector<int64_t> ii, jj;
  testing::BandGraph(10, 3, 40, &ii, &jj);
  const std::vector<Problem> problems = {testing::MakeProblem(2, 6, 5, 7, 27),
                                         testing::MakeProblemOnGraph(1, 10, 30, 40, ii, jj, 9),
                                         testing::MakeProblemOnGraph(1, 6, 6, 8, {0, 1, 1, 2, 3, 2, 1, 3, 0},
                                                                     {1, 0, 2, 1, 2, 3, 1, 3, 0}, 5)};
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-3;
    double worst = 0;
    for (size_t k = 0; k < problems.size(); ++k) {
      const Problem g = problems[k].To(cuda, dtype), c = problems[k].To(torch::kCPU, dtype);
      for (int64_t fixedp : {int64_t(0), int64_t(1), int64_t(2), g.disps.size(1)}) {
        for (bool with_eta : {false, true}) {
          SCOPED_TRACE("problem " + std::to_string(k) + " " + c10::toString(dtype) + " fixedp=" +
                       std::to_string(fixedp) + " eta=" + std::to_string(with_eta));
          Options opts;
          opts.fixedp = fixedp;
          const auto ref = Step(g, with_eta ? g.eta : torch::Tensor(), opts, false);
          const auto got = Step(g, with_eta ? g.eta : torch::Tensor(), opts, true);
          const auto host = Step(c, with_eta ? c.eta : torch::Tensor(), opts, true);
          EXPECT_TRUE(got.first.is_cuda() && got.second.is_cuda());
          const double d = std::max({MaxDiff(ref.first, got.first), MaxDiff(ref.second, got.second),
                                     MaxDiff(host.first, got.first), MaxDiff(host.second, got.second)});
          EXPECT_LT(d, tol);
          worst = std::max(worst, d);
        }
      }
    }
    std::cout << "fused CUDA step vs FastStep on CUDA and the CPU fused step (" << c10::toString(dtype)
              << "): max |difference| = " << worst << "\n";
  }
}

TEST(FusedBACuda, NonPositiveDefiniteBatch) {
  D3FLOW_SKIP_WITHOUT_KERNEL();
  Problem p = testing::MakeProblem(2, 5, 5, 7, 3);
  p.weight.select(0, 1).mul_(-100.0);
  const Problem g = p.To(torch::kCUDA, torch::kFloat64);
  Options opts;
  const auto ref = Step(g, g.eta, opts, false);
  const auto got = Step(g, g.eta, opts, true);
  EXPECT_TRUE(got.first.select(0, 1).equal(g.poses.select(0, 1)));
  EXPECT_LT(MaxDiff(ref.first, got.first), 1e-9);
  EXPECT_LT(MaxDiff(ref.second, got.second), 1e-9);
}

TEST(FusedBACuda, ParallelPathsAtFrontendAndLimitSizes) {
  // The parallel kernels at the sizes that exercise their paths: the frontend's 12 frames / 48 edges at 30x40 (P =
  // 10: the solve's matrix in static-sized shared memory, < 48 KB) and 60 edges at 30x101 (hw 3030: many pixels per
  // Schur thread), P = 32 (float32: 147 KB of shared memory through cudaFuncSetAttribute; float64: 295 KB, beyond
  // the opt-in limit: the global-memory fallback), each also with the matrix forced into global memory
  // (FusedSolveMemory::kGlobal). Against FastStep on CUDA and the CPU emulation of the same kernels
  // (FusedStepHost's cuda_order); two runs give the same bits (no float atomics).
  D3FLOW_SKIP_WITHOUT_KERNEL();
  const torch::Device cuda(torch::kCUDA);
  struct Case {
    const char* name;
    Problem p;
    int64_t fixedp;
  };
  std::vector<Case> cases;
  std::vector<int64_t> ii, jj;
  testing::BandGraph(12, 3, 48, &ii, &jj);
  cases.push_back({"12 frames 48 edges 30x40 P=10", testing::MakeProblemOnGraph(1, 12, 30, 40, ii, jj, 31), 2});
  ii.clear(), jj.clear();
  testing::BandGraph(12, 3, 60, &ii, &jj);
  cases.push_back({"12 frames 60 edges 30x101 P=11", testing::MakeProblemOnGraph(1, 12, 30, 101, ii, jj, 32), 1});
  ii.clear(), jj.clear();
  const int64_t n = kFusedMaxFreePoses + 1;
  testing::BandGraph(n, 2, 4 * n, &ii, &jj);
  cases.push_back({"33 frames P=32 6x8", testing::MakeProblemOnGraph(1, n, 6, 8, ii, jj, 33), 1});
  cases.push_back({"batch 2 P=5", testing::MakeProblem(2, 6, 5, 7, 34), 1});
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-3;
    double worst = 0;
    for (const auto& c : cases) {
      const Problem g = c.p.To(cuda, dtype), h = c.p.To(torch::kCPU, dtype);
      Options opts;
      opts.fixedp = c.fixedp;
      const StepPlan hplan = MakeStepPlan(h.ii, h.jj, h.disps.size(1), opts.fixedp, h.disps.device());
      const std::vector<at::Tensor> ix = PlanIndexTensors(hplan);
      const std::vector<int64_t> shape = PlanShape(hplan);
      FusedLayout L;
      L.n = shape[0], L.e = shape[2], L.P = shape[3], L.fixed = shape[4], L.M = shape[5], L.nmax = shape[6];
      L.ii = ix[0], L.jj = ix[1], L.kx = ix[2], L.kk = ix[3], L.ez_slot = ix[4], L.slot_pose = ix[5];
      L.pair_idx = ix[6], L.hidx = ix[7], L.vidx = ix[8];
      torch::NoGradGuard ng;
      const auto emulated = FusedStepHost(L, h.target, h.weight, h.eta, h.poses, h.disps, h.intrinsics, opts,
                                          kFusedMaxFreePoses * 8, true);
      const auto ref = Step(g, g.eta, opts, false);
      for (auto mem : {FusedSolveMemory::kAuto, FusedSolveMemory::kGlobal}) {
        SCOPED_TRACE(std::string(c.name) + " " + c10::toString(dtype) +
                     (mem == FusedSolveMemory::kGlobal ? " global solve" : " auto solve"));
        SetFusedSolveMemory(mem);
        FusedKernelTimes times;
        SetFusedKernelTimer(&times);
        const auto got = Step(g, g.eta, opts, true);
        SetFusedKernelTimer(nullptr);
        const auto again = Step(g, g.eta, opts, true);
        SetFusedSolveMemory(FusedSolveMemory::kAuto);
        EXPECT_EQ(times.steps, 1);
        const int64_t n6 = L.P * 6;
        const bool fits = (n6 * n6 + 3 * n6) * static_cast<int64_t>(torch::elementSize(dtype)) <= 227 * 1024;
        EXPECT_EQ(times.solve_shared, mem == FusedSolveMemory::kAuto && fits);
        EXPECT_TRUE(got.first.equal(again.first) && got.second.equal(again.second));
        const double d = std::max({MaxDiff(ref.first, got.first), MaxDiff(ref.second, got.second),
                                   MaxDiff(emulated.first, got.first), MaxDiff(emulated.second, got.second)});
        EXPECT_LT(d, tol);
        EXPECT_GT(MaxDiff(got.first, g.poses), 1e-6);
        worst = std::max(worst, d);
      }
    }
    std::cout << "parallel fused CUDA step vs FastStep and the CPU emulation (" << c10::toString(dtype)
              << "): max |difference| = " << worst << "\n";
  }
}

TEST(FusedBACuda, OpsPerStep) {
  D3FLOW_SKIP_WITHOUT_KERNEL();
  std::vector<int64_t> ii, jj;
  testing::BandGraph(8, 3, 24, &ii, &jj);
  const Problem p = testing::MakeProblemOnGraph(1, 8, 30, 40, ii, jj, 9).To(torch::kCUDA, torch::kFloat32);
  torch::NoGradGuard ng;
  Options opts, fused;
  opts.fixedp = fused.fixedp = 1;
  fused.fused_step = true;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 8, opts.fixedp, p.disps.device());
  auto run = [&](const Options& o) {
    return testing::CountOps([&] { DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, o); });
  };
  run(fused);  // warm-up
  const auto base = run(opts), f = run(fused);
  testing::PrintOps("FastStep (CUDA)", base);
  testing::PrintOps("fused step (CUDA)", f);
  EXPECT_LE(testing::Get(f, "total"), 20);
  EXPECT_LT(testing::Get(f, "total"), testing::Get(base, "total"));
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
