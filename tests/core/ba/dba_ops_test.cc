// Dispatcher ops of one DBA step on a SLAM-sized problem (issue 18: the GPU frontend is launch-bound), broken
// down by the step's parts (the "dba::*" RecordFunction user scopes of core/ba/dba.cc), printed, and bounded so
// that a regression fails. On this CPU build the assembly is the ATen one; on CUDA (no grad) it is one kernel, so
// the non-assembly parts are what the GPU pays per step besides that kernel.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>
#include <vector>

#include "core/ba/dba.h"
#include "tests/core/ba/ba_test_problem.h"
#include "tests/core/ba/dba_op_counter.h"

namespace d3flow {
namespace ba {
namespace {

using testing::CountOps;
using testing::Get;

// The SLAM's frontend window: 12 frames, the two oldest fixed, band edges (60), 30 x 40 at 1/8, float32.
testing::Problem SlamProblem() {
  std::vector<int64_t> ii, jj;
  testing::BandGraph(12, 4, 60, &ii, &jj);
  return testing::MakeProblemOnGraph(1, 12, 30, 40, ii, jj, 3).To(torch::kCPU, torch::kFloat32);
}

// Upper bounds of the no-grad path's ops per step on this problem (CPU), a little above what it measured when it
// was written (the printed lines). Before issue 18 the same step counted (CPU, no grad): layout 14, schur 411,
// solve 59, retract 317, disps 155 -- 956 ops besides the assembly (3578, ATen); the differentiable path, which
// is that code unchanged, counts 957 with 344 of them not views.
// Measured for the planned no-grad step: layout 0, schur 334, solve 59, retract 4, disps 150 -- 547, 114 not views.
constexpr int64_t kLayoutBound = 2, kSchurBound = 360, kRetractBound = 8, kDispsBound = 165, kNonAssemblyBound = 600,
                  kComputeBound = 130, kPlanBound = 40;

TEST(DbaOps, CountsPerStep) {
  torch::NoGradGuard ng;
  auto p = SlamProblem();
  Options opts;
  opts.fixedp = 2;
  auto step = [&] { DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts); };
  const StepPlan plan = MakeStepPlan(p.ii, p.jj, 12, opts.fixedp, p.disps.device());
  auto plan_step = [&] { DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, opts); };
  step(), plan_step();  // warm-up (lazy initialisations)
  const std::string what = " ops (N=12, E=" + std::to_string(p.ii.size(0)) + ", 30x40, float32)";
  auto c = CountOps(step);
  testing::PrintOps("no grad, DenseBAStep(ii, jj)" + what, c);
  auto cp = CountOps(plan_step);
  testing::PrintOps("no grad, DenseBAStep(plan)" + what, cp);
  EXPECT_LE(Get(cp, "dba::layout"), kLayoutBound);
  EXPECT_LE(Get(cp, "dba::schur"), kSchurBound);
  EXPECT_LE(Get(cp, "dba::retract"), kRetractBound);
  EXPECT_LE(Get(cp, "dba::disps"), kDispsBound);
  EXPECT_LE(Get(cp, "total") - Get(cp, "dba::assembly"), kNonAssemblyBound);
  EXPECT_LE(Get(cp, "compute"), kComputeBound);
  // Without a plan, the step builds one (edge check, layout, one index copy).
  EXPECT_LE(Get(c, "total") - Get(c, "dba::assembly"), kNonAssemblyBound + kPlanBound);
  // The differentiable path (an input requires grad) is the step as before issue 18, geo::Retr included.
  auto pg = p.poses.clone().requires_grad_();
  auto cg = CountOps([&] {
    torch::AutoGradMode on(true);
    DenseBAStep(plan, p.target, p.weight, p.eta, pg, p.disps, p.intrinsics, opts);
  });
  testing::PrintOps("poses requiring grad, DenseBAStep(plan)" + what, cg);
  EXPECT_GT(Get(cg, "dba::retract"), 10 * (kRetractBound + 1));
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
