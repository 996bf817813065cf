// The no-grad DBA step (issue 18: StepPlan, in-place scatters, the fused pose update) against the differentiable
// sparse step it replaces on the SLAM's path (the same DenseBAStep with an input requiring grad), and the per-pose
// update arithmetic (core/ba/cuda/se3_retract.cuh, which the CUDA kernel runs) against geo::Retr.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <iostream>
#include <utility>
#include <vector>

#include "core/ba/ba_assembly.h"
#include "core/ba/dba.h"
#include "core/geometry/lie.h"
#include "tests/core/ba/ba_test_problem.h"

namespace d3flow {
namespace ba {
namespace {

using geo::Group;
using testing::Problem;

double MaxDiff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

// The differentiable path: poses require grad (GradMode on), results detached.
std::pair<torch::Tensor, torch::Tensor> GradPathStep(const Problem& p, const torch::Tensor& eta, const Options& opts) {
  torch::AutoGradMode on(true);
  auto pg = p.poses.clone().requires_grad_();
  auto r = DenseBAStep(p.target, p.weight, eta, pg, p.disps, p.intrinsics, p.ii, p.jj, opts);
  return {r.first.detach(), r.second.detach()};
}

struct Worst {
  double poses = 0, disps = 0;
};

void Compare(const Problem& p, const Options& opts, bool with_eta, double tol, Worst* worst) {
  auto eta = with_eta ? p.eta : torch::Tensor();
  const auto ref = GradPathStep(p, eta, opts);
  torch::NoGradGuard ng;
  const auto fast = DenseBAStep(p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, p.disps.size(1), opts.fixedp, p.disps.device());
  const auto planned = DenseBAStep(plan, p.target, p.weight, eta, p.poses, p.disps, p.intrinsics, opts);
  EXPECT_FALSE(fast.first.requires_grad());
  const double dp = MaxDiff(ref.first, fast.first), dd = MaxDiff(ref.second, fast.second);
  EXPECT_LT(dp, tol);
  EXPECT_LT(dd, tol);
  worst->poses = std::max(worst->poses, dp), worst->disps = std::max(worst->disps, dd);
  EXPECT_TRUE(planned.first.equal(fast.first) && planned.second.equal(fast.second));
  // Gauge frames keep their poses exactly; the step moves something.
  const int64_t fixed = std::min<int64_t>(opts.fixedp, p.poses.size(1));
  if (fixed > 0) EXPECT_TRUE(fast.first.narrow(1, 0, fixed).equal(p.poses.narrow(1, 0, fixed)));
  EXPECT_GT(MaxDiff(fast.second, p.disps), 1e-6);
}

TEST(FastBA, MatchesDifferentiablePath) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-10 : 1e-5;
    Worst worst;
    int configs = 0;
    for (int64_t n : {4, 6}) {
      // Several edges per source, repeated edges, a self edge (i == j), frames without outgoing edges; batch 2.
      const Problem p = testing::MakeProblem(2, n, 5, 7, 21 + n).To(torch::kCPU, dtype);
      for (int64_t fixedp : {int64_t(0), int64_t(1), int64_t(2), n}) {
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
    // A frame without any edge (5: neither source nor target) and the SLAM's stereo-like self edges on every source.
    const Problem q = testing::MakeProblemOnGraph(1, 6, 6, 8, {0, 1, 1, 2, 3, 2, 1, 3, 0},
                                                  {1, 0, 2, 1, 2, 3, 1, 3, 0}, 5).To(torch::kCPU, dtype);
    for (int64_t fixedp : {0, 1, 2}) {
      SCOPED_TRACE("isolated frame, fixedp=" + std::to_string(fixedp));
      Options opts;
      opts.fixedp = fixedp;
      Compare(q, opts, true, tol, &worst);
      ++configs;
    }
    std::cout << "no-grad step vs differentiable step (" << c10::toString(dtype) << ", " << configs
              << " configurations): max |d poses| = " << worst.poses << ", max |d disps| = " << worst.disps << "\n";
  }
}

TEST(FastBA, PlanReusedOverSteps) {
  // The SLAM's loop: one plan, several steps; equal to building the plan at every step (the same arithmetic).
  std::vector<int64_t> ii, jj;
  testing::BandGraph(8, 3, 30, &ii, &jj);
  const Problem p = testing::MakeProblemOnGraph(1, 8, 6, 8, ii, jj, 9).To(torch::kCPU, torch::kFloat32);
  torch::NoGradGuard ng;
  Options opts;
  opts.fixedp = 2;
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 8, opts.fixedp, p.disps.device());
  EXPECT_EQ(plan.num_edges(), p.ii.size(0));
  auto a = std::make_pair(p.poses, p.disps), b = a;
  for (int s = 0; s < 3; ++s) {
    a = DenseBAStep(plan, p.target, p.weight, p.eta, a.first, a.second, p.intrinsics, opts);
    b = DenseBAStep(p.target, p.weight, p.eta, b.first, b.second, p.intrinsics, p.ii, p.jj, opts);
  }
  EXPECT_TRUE(a.first.equal(b.first) && a.second.equal(b.second));
  // A plan made for other options or sizes is refused.
  Options other = opts;
  other.fixedp = 1;
  EXPECT_THROW(DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, other), c10::Error);
  EXPECT_THROW(MakeStepPlan(p.ii, p.jj + 8, 8, 1, p.disps.device()), c10::Error);
  // An empty edge list: the step returns its inputs.
  const StepPlan none = MakeStepPlan(torch::zeros({0}, torch::kLong), torch::zeros({0}, torch::kLong), 8, 2,
                                     p.disps.device());
  auto tg = p.target.narrow(1, 0, 0), wg = p.weight.narrow(1, 0, 0);
  auto r = DenseBAStep(none, tg, wg, p.eta, p.poses, p.disps, p.intrinsics, opts);
  EXPECT_TRUE(r.first.equal(p.poses) && r.second.equal(p.disps));
}

TEST(FastBA, RetractMatchesGeoRetr) {
  torch::manual_seed(4);
  const int64_t b = 2, n = 40, fixed = 3, P = n - fixed;
  auto xi = torch::randn({b, P, 6}, torch::kFloat64);
  xi.narrow(1, 0, 10) *= 1e-5;                  // Taylor branch (theta < 1e-3)
  xi.narrow(1, 10, 5).narrow(2, 3, 3) *= 1e-3;  // around the branch threshold
  xi.narrow(1, 15, 1).zero_();                  // the identity
  xi.narrow(1, 16, 4) *= 1.7;                   // large rotations (up to ~pi)
  auto poses = geo::Exp(Group::kSE3, torch::randn({b, n, 6}, torch::kFloat64));
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    auto x = poses.to(dtype), d = xi.to(dtype);
    auto full = torch::cat({torch::zeros({b, fixed, 6}, x.options()), d}, 1);
    auto ref = geo::Retr(Group::kSE3, x, full);
    auto got = RetractPosesHost(x, d.reshape({b, P * 6}), fixed);
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 2e-6;
    EXPECT_LT(MaxDiff(ref.narrow(1, fixed, P), got.narrow(1, fixed, P)), tol) << c10::toString(dtype);
    EXPECT_TRUE(got.narrow(1, 0, fixed).equal(x.narrow(1, 0, fixed)));
    std::cout << "Se3Retract vs geo::Retr (" << c10::toString(dtype)
              << "): max |difference| = " << MaxDiff(ref.narrow(1, fixed, P), got.narrow(1, fixed, P)) << "\n";
  }
  EXPECT_THROW(RetractPosesHost(poses, xi, fixed + 1), c10::Error);
  EXPECT_THROW(RetractPosesCuda(poses, xi, fixed), c10::Error);  // CPU tensors (or a build without the kernel)
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
