// The fused no-grad DBA step (ba::Options::fused_step, core/ba/fused_step.h) on the CPU: the host loops over the
// kernels' functions (core/ba/cuda/ba_fused_terms.cuh) against FastStep (the default no-grad planned step), on mono
// / fixed-pose / eta / non-positive-definite / multi-batch / P = 0 problems; a perturbed option must differ (the
// comparison can fail); the dispatcher ops per step, fused vs default.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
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

double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

std::pair<torch::Tensor, torch::Tensor> Step(const Problem& p, const torch::Tensor& eta, Options opts, bool fused) {
  torch::NoGradGuard ng;
  opts.fused_step = fused;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, p.disps.size(1), opts.fixedp, p.disps.device());
  return DenseBAStep(plan, p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, opts);
}

struct Worst {
  double poses = 0, disps = 0;
};

void Compare(const Problem& p, const Options& opts, bool with_eta, double tol, Worst* worst) {
  auto eta = with_eta ? p.eta : torch::Tensor();
  const auto ref = Step(p, eta, opts, false);
  const auto got = Step(p, eta, opts, true);
  ASSERT_EQ(got.first.sizes(), ref.first.sizes());
  ASSERT_EQ(got.second.sizes(), ref.second.sizes());
  const double dp = MaxDiff(ref.first, got.first), dd = MaxDiff(ref.second, got.second);
  EXPECT_LT(dp, tol);
  EXPECT_LT(dd, tol);
  worst->poses = std::max(worst->poses, dp), worst->disps = std::max(worst->disps, dd);
  const int64_t fixed = std::min<int64_t>(opts.fixedp, p.poses.size(1));
  if (fixed > 0) EXPECT_TRUE(got.first.narrow(1, 0, fixed).equal(p.poses.narrow(1, 0, fixed)));
  EXPECT_GT(MaxDiff(got.second, p.disps), 1e-6);  // the step moves something
}

TEST(FusedBA, OffByDefault) { EXPECT_FALSE(Options().fused_step); }

TEST(FusedBA, MatchesFastStep) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-10 : 2e-5;
    Worst worst;
    int configs = 0;
    for (int64_t n : {4, 6}) {
      // Several edges per source, repeated edges, a self edge, frames without outgoing edges; batch 2.
      const Problem p = testing::MakeProblem(2, n, 5, 7, 21 + n).To(torch::kCPU, dtype);
      for (int64_t fixedp : {int64_t(0), int64_t(1), int64_t(2), n}) {  // fixedp = n: P = 0
        for (bool with_eta : {false, true}) {
          SCOPED_TRACE("dtype=" + std::string(c10::toString(dtype)) + " n=" + std::to_string(n) +
                       " fixedp=" + std::to_string(fixedp) + " eta=" + std::to_string(with_eta));
          Options opts;
          opts.fixedp = fixedp;
          Compare(p, opts, with_eta, tol, &worst);
          ++configs;
        }
      }
    }
    // Mono, one batch: the SLAM's band graph; a frame with no edge and self edges.
    std::vector<int64_t> ii, jj;
    testing::BandGraph(8, 3, 30, &ii, &jj);
    const Problem band = testing::MakeProblemOnGraph(1, 8, 6, 8, ii, jj, 9).To(torch::kCPU, dtype);
    const Problem q = testing::MakeProblemOnGraph(1, 6, 6, 8, {0, 1, 1, 2, 3, 2, 1, 3, 0},
                                                  {1, 0, 2, 1, 2, 3, 1, 3, 0}, 5).To(torch::kCPU, dtype);
    for (int64_t fixedp : {0, 1, 2}) {
      SCOPED_TRACE("band / isolated frame, fixedp=" + std::to_string(fixedp));
      Options opts;
      opts.fixedp = fixedp;
      opts.lm = 1e-5, opts.ep = 1e-2;  // the global BA's damping
      Compare(band, opts, true, tol, &worst);
      Compare(q, opts, true, tol, &worst);
      configs += 2;
    }
    std::cout << "fused step vs FastStep (" << c10::toString(dtype) << ", " << configs
              << " configurations): max |d poses| = " << worst.poses << ", max |d disps| = " << worst.disps << "\n";
  }
}

TEST(FusedBA, NonPositiveDefiniteBatchKeepsPoses) {
  // Batch 1 with strongly negative weights: its S is not positive definite, CholeskySolve gives dx = 0 (poses
  // unchanged); batch 0 is a normal problem. Both paths agree, including the disparities.
  Problem p = testing::MakeProblem(2, 5, 5, 7, 3);
  p.weight.select(0, 1).mul_(-100.0);
  Options opts;
  const auto ref = Step(p, p.eta, opts, false);
  const auto got = Step(p, p.eta, opts, true);
  EXPECT_TRUE(ref.first.select(0, 1).equal(p.poses.select(0, 1)));  // the premise: FastStep rejected batch 1
  EXPECT_TRUE(got.first.select(0, 1).equal(p.poses.select(0, 1)));
  EXPECT_GT(MaxDiff(got.first.select(0, 0), p.poses.select(0, 0)), 1e-6);
  EXPECT_LT(MaxDiff(ref.first, got.first), 1e-10);
  EXPECT_LT(MaxDiff(ref.second, got.second), 1e-10);
}

TEST(FusedBA, ClampsApplied) {
  // Disparities pushed past max_disp are reset to 0 then clamped to min_disp on every frame, as FastStep does.
  Problem p = testing::MakeProblem(1, 5, 5, 7, 8);
  p.disps.select(1, 4).fill_(20.0);  // frame 4 has no outgoing edge: clamped, not updated
  Options opts;
  opts.max_disp = 1.0, opts.min_disp = 0.4;
  const auto ref = Step(p, p.eta, opts, false);
  const auto got = Step(p, p.eta, opts, true);
  EXPECT_LT(MaxDiff(ref.second, got.second), 1e-10);
  EXPECT_LT(MaxDiff(ref.first, got.first), 1e-10);
  EXPECT_GE(got.second.min().item<double>(), 0.4);
  EXPECT_TRUE((got.second.select(1, 4) == 0.4).all().item<bool>());
}

TEST(FusedBA, ComparisonDetectsAChange) {
  // The tests above can fail: a different lm (or ep, or no eta) on one side gives a visible difference.
  const Problem p = testing::MakeProblem(1, 6, 5, 7, 11);
  Options a;
  a.fixedp = 1;
  Options wrong_lm = a, wrong_ep = a;
  wrong_lm.lm = 1e-2, wrong_ep.ep = 0.2;
  const auto ref = Step(p, p.eta, a, false);
  for (const auto& bad : {wrong_lm, wrong_ep}) {
    const auto got = Step(p, p.eta, bad, true);
    EXPECT_GT(MaxDiff(ref.first, got.first), 1e-8);
  }
  const auto no_eta = Step(p, torch::Tensor(), a, true);
  EXPECT_GT(MaxDiff(ref.second, no_eta.second), 1e-8);
}

TEST(FusedBA, PlanReusedOverSteps) {
  // Several steps over one plan (the SLAM's Ba loop), fused vs default.
  std::vector<int64_t> ii, jj;
  testing::BandGraph(8, 3, 30, &ii, &jj);
  const Problem p = testing::MakeProblemOnGraph(1, 8, 6, 8, ii, jj, 9);
  torch::NoGradGuard ng;
  Options opts, fused;
  opts.fixedp = fused.fixedp = 2;
  fused.fused_step = true;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 8, opts.fixedp, p.disps.device());
  auto a = std::make_pair(p.poses, p.disps), b = a;
  for (int s = 0; s < 3; ++s) {
    a = DenseBAStep(plan, p.target, p.weight, p.eta, a.first, a.second, p.intrinsics, opts);
    b = DenseBAStep(plan, p.target, p.weight, p.eta, b.first, b.second, p.intrinsics, fused);
  }
  EXPECT_LT(MaxDiff(a.first, b.first), 1e-10);
  EXPECT_LT(MaxDiff(a.second, b.second), 1e-10);
  // The unplanned no-grad entry point dispatches the same way.
  const auto c = DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, fused);
  const auto d = DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, fused);
  EXPECT_TRUE(c.first.equal(d.first) && c.second.equal(d.second));
}

TEST(FusedBA, GradientPathIgnoresTheFlag) {
  // With gradients the differentiable step runs (the flag only selects the no-grad implementation).
  const Problem p = testing::MakeProblem(1, 5, 5, 7, 2);
  Options opts;
  opts.fused_step = true;
  torch::AutoGradMode on(true);
  auto pg = p.poses.clone().requires_grad_();
  auto r = DenseBAStep(p.target, p.weight, p.eta, pg, p.disps, p.intrinsics, p.ii, p.jj, opts);
  EXPECT_TRUE(r.first.requires_grad());
}

TEST(FusedBA, LargeSystemsTakeTheDefaultStep) {
  // Beyond kFusedMaxFreePoses free poses the flag is ignored: the same ops as the default step, the same result.
  const int64_t n = kFusedMaxFreePoses + 2;
  std::vector<int64_t> ii, jj;
  testing::BandGraph(n, 1, 2 * n, &ii, &jj);
  const Problem p = testing::MakeProblemOnGraph(1, n, 2, 3, ii, jj, 4);
  Options opts;
  opts.fixedp = 1;  // P = n - 1 > kFusedMaxFreePoses
  const auto ref = Step(p, p.eta, opts, false);
  const auto got = Step(p, p.eta, opts, true);
  EXPECT_TRUE(ref.first.equal(got.first) && ref.second.equal(got.second));
  opts.fixedp = 2;  // P = kFusedMaxFreePoses: fused
  const auto ref2 = Step(p, p.eta, opts, false);
  const auto got2 = Step(p, p.eta, opts, true);
  EXPECT_LT(MaxDiff(ref2.first, got2.first), 1e-10);
  EXPECT_LT(MaxDiff(ref2.second, got2.second), 1e-10);
  EXPECT_FALSE(ref2.first.equal(got2.first) && ref2.second.equal(got2.second));  // another implementation ran
}

TEST(FusedBA, OpsPerStep) {
  std::vector<int64_t> ii, jj;
  testing::BandGraph(8, 3, 24, &ii, &jj);
  const Problem p = testing::MakeProblemOnGraph(1, 8, 6, 8, ii, jj, 9).To(torch::kCPU, torch::kFloat32);
  torch::NoGradGuard ng;
  Options opts, fused;
  opts.fixedp = fused.fixedp = 1;
  fused.fused_step = true;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 8, opts.fixedp, p.disps.device());
  auto run = [&](const Options& o) {
    return testing::CountOps([&] { DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, o); });
  };
  const auto base = run(opts), f = run(fused);
  testing::PrintOps("FastStep (CPU)", base);
  testing::PrintOps("fused step (CPU)", f);
  EXPECT_LE(testing::Get(f, "total"), 20);
  EXPECT_LT(testing::Get(f, "total"), testing::Get(base, "total"));
}

// The fused step's layout of problem p (the plan's index tensors and shape).
FusedLayout LayoutOf(const Problem& p, const Options& opts) {
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, p.disps.size(1), opts.fixedp, p.disps.device());
  const std::vector<at::Tensor> ix = PlanIndexTensors(plan);
  const std::vector<int64_t> shape = PlanShape(plan);  // {n, fixedp, e, P, fixed, M, nmax}
  FusedLayout L;
  L.n = shape[0], L.e = shape[2], L.P = shape[3], L.fixed = shape[4], L.M = shape[5], L.nmax = shape[6];
  L.ii = ix[0], L.jj = ix[1], L.kx = ix[2], L.kk = ix[3], L.ez_slot = ix[4], L.slot_pose = ix[5];
  L.pair_idx = ix[6], L.hidx = ix[7], L.vidx = ix[8];
  return L;
}

TEST(FusedBA, KernelThreadSplitCoversEveryEntryOnce) {
  // The solve kernel's strided split (thread t of nt owns entries t, t + nt, ...; the Cholesky's rows below the pivot
  // likewise), emulated on the host with 2, 7, 36, 256 threads: bit for bit the single-thread result (every entry's
  // sum keeps its order), so the split writes every entry exactly once.
  const Problem p = testing::MakeProblem(2, 6, 5, 7, 31);
  torch::NoGradGuard ng;
  Options opts;
  const FusedLayout L = LayoutOf(p, opts);
  const auto one = FusedStepHost(L, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts, 1);
  const auto via_plan = Step(p, p.eta, opts, true);
  EXPECT_TRUE(one.first.equal(via_plan.first) && one.second.equal(via_plan.second));
  for (int nt : {2, 7, 36, 256}) {
    const auto r = FusedStepHost(L, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts, nt);
    EXPECT_TRUE(r.first.equal(one.first) && r.second.equal(one.second)) << nt << " threads";
  }
}

TEST(FusedBA, CudaOrderMatchesFastStep) {
  // The CUDA kernels' parallel form (FusedStepHost's cuda_order: the Schur blocks' block-wide pixel reduction in the
  // kernel's shuffle order, the chained scatters, the right-looking Cholesky, the one-warp substitutions), emulated
  // phase by phase on the host: FastStep to rounding on mono / batch-2 / fixed-pose / eta / P = 0 / P = 32 /
  // frontend-sized problems, and the same bits for any solve thread count (every entry owned by one thread).
  torch::NoGradGuard ng;
  struct Case {
    const char* name;
    Problem p;
    int64_t fixedp;
  };
  std::vector<Case> cases;
  for (int64_t fixedp : {0, 1, 2, 6}) cases.push_back({"batch 2, repeated / self edges", testing::MakeProblem(2, 6, 5, 7, 27), fixedp});
  {
    std::vector<int64_t> ii, jj;
    testing::BandGraph(12, 3, 48, &ii, &jj);  // the frontend: 12 frames, 48 edges, P = 10
    cases.push_back({"frontend 12 frames 48 edges 30x40", testing::MakeProblemOnGraph(1, 12, 30, 40, ii, jj, 13), 2});
    ii.clear(), jj.clear();
    testing::BandGraph(12, 4, 60, &ii, &jj);
    cases.push_back({"frontend 12 frames 60 edges 6x101", testing::MakeProblemOnGraph(1, 12, 6, 101, ii, jj, 14), 1});
    ii.clear(), jj.clear();
    const int64_t n = kFusedMaxFreePoses + 1;
    testing::BandGraph(n, 2, 4 * n, &ii, &jj);  // P = 32
    cases.push_back({"P = 32", testing::MakeProblemOnGraph(1, n, 3, 4, ii, jj, 15), 1});
  }
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-10 : 2e-5;
    double worst_p = 0, worst_d = 0;
    for (const auto& c : cases) {
      SCOPED_TRACE(std::string(c.name) + " fixedp=" + std::to_string(c.fixedp) + " " + c10::toString(dtype));
      const Problem p = c.p.To(torch::kCPU, dtype);
      Options opts;
      opts.fixedp = c.fixedp;
      const FusedLayout L = LayoutOf(p, opts);
      const auto ref = Step(p, p.eta, opts, false);
      const auto got = FusedStepHost(L, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts,
                                     256, true);
      const double dp = MaxDiff(ref.first, got.first), dd = MaxDiff(ref.second, got.second);
      EXPECT_LT(dp, tol);
      EXPECT_LT(dd, tol);
      worst_p = std::max(worst_p, dp), worst_d = std::max(worst_d, dd);
      if (L.P > 0) {
        EXPECT_GT(MaxDiff(got.first, p.poses), 1e-6);
      }
      for (int nt : {1, 7, 64}) {
        const auto r = FusedStepHost(L, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts, nt, true);
        EXPECT_TRUE(r.first.equal(got.first) && r.second.equal(got.second)) << nt << " threads";
      }
    }
    std::cout << "CUDA-order fused step (host emulation) vs FastStep (" << c10::toString(dtype) << ", "
              << cases.size() << " problems): max |d poses| = " << worst_p << ", max |d disps| = " << worst_d
              << "\n";
  }
}

TEST(FusedBA, CudaOrderNonPositiveDefinite) {
  // The parallel Cholesky's uniform break: batch 1 not positive definite -> dx = 0 there, as FastStep.
  Problem p = testing::MakeProblem(2, 5, 5, 7, 3);
  p.weight.select(0, 1).mul_(-100.0);
  torch::NoGradGuard ng;
  Options opts;
  const auto ref = Step(p, p.eta, opts, false);
  const auto got = FusedStepHost(LayoutOf(p, opts), p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts,
                                 256, true);
  EXPECT_TRUE(got.first.select(0, 1).equal(p.poses.select(0, 1)));
  EXPECT_LT(MaxDiff(ref.first, got.first), 1e-10);
  EXPECT_LT(MaxDiff(ref.second, got.second), 1e-10);
}

TEST(FusedBA, CpuTimePrinted) {
  // Not asserted: the CPU time of one step at the frontend's 240x320 (30x40 at 1/8), 10 frames, 40 edges, float32.
  std::vector<int64_t> ii, jj;
  testing::BandGraph(10, 3, 40, &ii, &jj);
  const Problem p = testing::MakeProblemOnGraph(1, 10, 30, 40, ii, jj, 9).To(torch::kCPU, torch::kFloat32);
  torch::NoGradGuard ng;
  Options opts, fused;
  opts.fixedp = fused.fixedp = 1;
  fused.fused_step = true;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 10, opts.fixedp, p.disps.device());
  auto time = [&](const Options& o) {
    std::vector<double> ms;
    for (int r = 0; r < 7; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, o);
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(ms.begin(), ms.end());
    return ms[ms.size() / 2];
  };
  const double a = time(opts), b = time(fused);
  std::cout << "CPU step at 30x40, 10 frames, 40 edges (median of 7): FastStep " << a << " ms, fused " << b
            << " ms\n";
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
