// The sparse per-edge Schur solve (DenseBAStep) against the dense-E reference (DenseBAStepReference) on random
// problems: several edges per source frame, repeated edges, a self edge, frames without outgoing edges, fixedp
// 0/1/2, eta undefined/defined, batch 2; values and autograd gradients.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/ba/ba_assembly.h"
#include "core/ba/dba.h"
#include "core/geometry/lie.h"
#include "tests/core/ba/ba_test_problem.h"

namespace d3flow {
namespace ba {
namespace {

using geo::Group;
using testing::MakeProblem;
using testing::Problem;
const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

TEST(SparseBA, MatchesDenseReference) {
  double worst = 0;
  for (int64_t n : {4, 6}) {
    Problem p = MakeProblem(2, n, 5, 7, 11 + n);
    for (int64_t fixedp : {0, 1, 2}) {
      for (bool with_eta : {false, true}) {
        Options opts;
        opts.fixedp = fixedp;
        auto eta = with_eta ? p.eta : torch::Tensor();
        auto ref = DenseBAStepReference(p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
        auto sp = DenseBAStep(p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
        auto sa = DenseBAStep(p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts,
                              Backend::kSparseATen);
        const double dp = MaxDiff(ref.first, sp.first), dd = MaxDiff(ref.second, sp.second);
        SCOPED_TRACE("n=" + std::to_string(n) + " fixedp=" + std::to_string(fixedp) + " eta=" + std::to_string(with_eta));
        EXPECT_LT(dp, 1e-9);
        EXPECT_LT(dd, 1e-9);
        worst = std::max({worst, dp, dd});
        EXPECT_TRUE(sa.first.equal(sp.first) && sa.second.equal(sp.second));
        // The step must do something: poses of free frames and the depths of source frames move.
        if (fixedp < n) {
          EXPECT_GT(MaxDiff(sp.first, p.poses), 1e-6);
        }
        EXPECT_GT(MaxDiff(sp.second, p.disps), 1e-6);
        // Frames without outgoing edges keep their depths.
        EXPECT_TRUE(sp.second.select(1, n - 1).equal(p.disps.select(1, n - 1)));
      }
    }
  }
  std::cout << "sparse vs dense reference (float64, 12 configurations): max |difference| = " << worst << "\n";
}

TEST(SparseBA, MotionOnlyMatchesDenseReference) {
  Problem p = MakeProblem(2, 5, 4, 6, 5);
  for (int64_t fixedp : {0, 1, 2}) {
    Options opts;
    opts.fixedp = fixedp;
    auto ref = MotionOnlyBAStep(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts,
                                Backend::kDenseReference);
    auto sp = MotionOnlyBAStep(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
    EXPECT_LT(MaxDiff(ref, sp), 1e-9) << "fixedp=" << fixedp;
  }
}

TEST(SparseBA, GradientsMatchDenseReference) {
  const int64_t n = 5;
  Problem p = MakeProblem(2, n, 4, 5, 3);
  Options opts;
  opts.fixedp = 1;
  auto gp = torch::randn({2, n, 6}, kF64), gd = torch::randn(p.disps.sizes(), kF64);
  auto grads = [&](Backend backend) {
    auto t = p.target.clone().set_requires_grad(true), wt = p.weight.clone().set_requires_grad(true);
    auto et = p.eta.clone().set_requires_grad(true), d = p.disps.clone().set_requires_grad(true);
    auto ps = p.poses.clone().set_requires_grad(true);
    auto out = DenseBAStep(t, wt, et, ps, d, p.intrinsics, p.ii, p.jj, opts, backend);
    ((gp * geo::Log(Group::kSE3, out.first)).sum() + (gd * out.second).sum()).backward();
    return std::vector<torch::Tensor>{t.grad(), wt.grad(), et.grad(), d.grad(), geo::TangentGrad(Group::kSE3, ps.grad())};
  };
  auto ref = grads(Backend::kDenseReference), sp = grads(Backend::kAuto);
  const char* names[] = {"target", "weight", "eta", "disps", "poses"};
  for (size_t k = 0; k < ref.size(); ++k) {
    const double scale = std::max(1.0, ref[k].abs().max().item<double>());
    const double diff = MaxDiff(ref[k], sp[k]);
    std::cout << "grad " << names[k] << ": max |sparse - dense| = " << diff << " (max |grad| " << scale << ")\n";
    EXPECT_LT(diff, 1e-9 * scale) << names[k];
    EXPECT_GT(sp[k].abs().max().item<double>(), 0.0) << names[k];
  }
}

TEST(SparseBA, BatchEntriesAreIndependent) {
  // Batch 2 equals two batch-1 problems (the index layout is shared, the data is not).
  Problem p = MakeProblem(2, 5, 4, 5, 9);
  Options opts;
  auto both = DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
  for (int64_t k = 0; k < 2; ++k) {
    auto sl = [&](const torch::Tensor& t) { return t.slice(0, k, k + 1); };
    auto one = DenseBAStep(sl(p.target), sl(p.weight), sl(p.eta), sl(p.poses), sl(p.disps), sl(p.intrinsics), p.ii,
                           p.jj, opts);
    EXPECT_LT(MaxDiff(one.first, sl(both.first)), 1e-12);
    EXPECT_LT(MaxDiff(one.second, sl(both.second)), 1e-12);
  }
}

TEST(SparseBA, GaugeEdgeCases) {
  // Edges only between fixed frames (free poses untouched: no slots at all), and every pose fixed (P = 0).
  auto p = testing::MakeProblemOnGraph(2, 4, 3, 5, {0, 1, 0}, {1, 0, 1}, 8);
  for (int64_t fixedp : {2, 3, 4, 7}) {
    Options opts;
    opts.fixedp = fixedp;
    auto ref = DenseBAStepReference(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
    auto sp = DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
    EXPECT_LT(MaxDiff(ref.first, sp.first), 1e-12) << "fixedp=" << fixedp;
    EXPECT_LT(MaxDiff(ref.second, sp.second), 1e-12) << "fixedp=" << fixedp;
    EXPECT_TRUE(sp.first.equal(p.poses)) << "fixedp=" << fixedp;
  }
}

TEST(SparseBA, KernelBackendNeedsCudaTensors) {
  Problem p = MakeProblem(1, 3, 3, 4, 1);
  EXPECT_THROW(DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, Options{},
                           Backend::kSparseKernel),
               c10::Error);
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
