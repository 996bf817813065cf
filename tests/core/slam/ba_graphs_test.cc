// CUDA graphs of the SLAM's DBA steps (ba::StepGraphCache, GraphConfig / SlamOptions::ba_graphs; issue 18).
// Built twice:
//   - core/slam/ba_graphs_test (CPU): the options (StepGraphOptions' bounds; SlamOptions::ba_graphs off by default
//     and refused on a CPU device by Validate, naming the field and the flag), the cache's eager path on CPU tensors
//     (bit for bit the factor graph's loop, with and without virtual frames, counted as eager, no graph), the
//     static index buffers a replay reads (another plan of the same shape copied in runs that plan bit for bit), and
//     FactorGraph::Update with GraphConfig::ba_graphs on against off (mono and stereo: bit for bit on the CPU).
//   - core/slam/ba_graphs_cuda_test (D3FLOW_TEST_CUDA, label cuda; skipped without a GPU or in a build without
//     CUDA): graph replay against the eager loop on the same GPU (float32, with and without virtual frames), a second
//     call with other values and a rebuilt plan of the same shape (edges permuted: other index values) reusing the
//     graph, a call of another shape capturing a second one, the bounds (max_edges, a full cache, grad mode: eager),
//     and FactorGraph::Update with ba_graphs on against off on CUDA.
// Tolerance on CUDA: 1e-5 relative to max(1, |value|). The replay runs the eager loop's kernels with the same launch
// parameters, but the float32 scatter-adds (index_add_ with atomics) sum in any order, so even two eager runs are not
// bit-equal (6e-8 measured on an H100, tests/core/ba/dba_fast_cuda_test.cc); the DBA does not use TF32 (no
// matmul of the solve runs in reduced precision: at::globalContext().allowTF32CuBLAS() is off by default in
// LibTorch), so 1e-5 leaves two orders of magnitude for the reordering through two Gauss-Newton steps.
#include "core/ba/step_graphs.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <functional>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "common/error.h"
#include "core/ba/dba.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "core/slam/factor_graph.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/options.h"
#include "core/slam/update_operator.h"

namespace d3flow {
namespace slam {
namespace {

#ifdef D3FLOW_TEST_CUDA
#define D3FLOW_SKIP_WITHOUT_GRAPHS()                                                      \
  do {                                                                                    \
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";   \
    if (!ba::HaveStepGraphs()) GTEST_SKIP() << "built without CUDA (D3FLOW_WITH_CUDA)";   \
  } while (0)
const torch::Device kDev(torch::kCUDA, 0);
#else
#define D3FLOW_SKIP_WITHOUT_GRAPHS() \
  do {                               \
  } while (0)
const torch::Device kDev(torch::kCPU);
#endif

[[maybe_unused]] std::string InvalidMessage(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

[[maybe_unused]] double RelDiff(const at::Tensor& a, const at::Tensor& b) {
  auto x = a.to(torch::kCPU, torch::kFloat64), y = b.to(torch::kCPU, torch::kFloat64);
  return ((x - y).abs() / y.abs().clamp_min(1.0)).max().item<double>();
}

// A DBA problem like the SLAM's frontend one (b = 1): n frames at h x w, the band graph of radius 3 (both
// directions, `edges` at most) in the given edge order, the first nv frames virtual (tied to frames nv + tie_of[k]
// by a translation along x, as FactorGraph's virtual frames; their self edges k -> nv + tie_of[k]).
struct Problem {
  at::Tensor target, weight, eta, poses, disps, intrinsics;
  std::vector<int64_t> ii, jj;
  ba::Options opts;
  ba::VirtualTie tie;
};

Problem MakeProblem(int64_t n, int64_t h, int64_t w, int64_t nv, int64_t edges, uint64_t seed, bool reverse_edges,
                    torch::Dtype dtype) {
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  torch::manual_seed(seed);
  Problem p;
  for (int64_t d = 1; d <= 3; ++d)
    for (int64_t i = nv; i + d < n; ++i)
      for (int s = 0; s < 2; ++s)
        if (int64_t(p.ii.size()) < edges) p.ii.push_back(s ? i + d : i), p.jj.push_back(s ? i : i + d);
  std::vector<int64_t> tie_of;
  for (int64_t k = 0; k < nv; ++k) {
    tie_of.push_back(k % (n - nv));
    p.ii.push_back(nv + tie_of.back()), p.jj.push_back(k);  // the keyframe -> its virtual frame
  }
  if (reverse_edges) std::reverse(p.ii.begin(), p.ii.end()), std::reverse(p.jj.begin(), p.jj.end());
  auto xi = 0.05 * torch::randn({1, n, 6}, f64);
  xi.select(2, 0) += 0.1 * torch::arange(n, f64);
  auto poses = geo::Exp(geo::Group::kSE3, xi);
  auto tx = -0.2 * torch::ones({nv}, f64);
  for (int64_t k = 0; k < nv; ++k) {
    poses[0][k].copy_(poses[0][nv + tie_of[k]]);
    poses[0][k][0] += tx[k];
  }
  auto disps = 0.3 + 0.8 * torch::rand({1, n, h, w}, f64);
  auto K = torch::tensor({w * 0.9, w * 0.9, w / 2.0, h / 2.0}, f64).view({1, 1, 4}).repeat({1, n, 1});
  auto ii = torch::tensor(p.ii, torch::kLong), jj = torch::tensor(p.jj, torch::kLong);
  const int64_t e = ii.size(0);
  auto coords = geo::ProjectiveTransform(poses, disps, K, ii, jj).coords;
  auto opt = torch::TensorOptions().dtype(dtype).device(kDev);
  p.target = (coords + 0.5 * torch::randn({1, e, h, w, 2}, f64)).to(opt);
  p.weight = torch::rand({1, e, h, w, 2}, f64).to(opt);
  p.eta = (1e-3 + 1e-2 * torch::rand({1, n, h, w}, f64)).to(opt);
  p.poses = poses.to(opt);
  p.disps = disps.to(opt);
  p.intrinsics = K.to(opt);
  p.opts.fixedp = nv + 1;
  if (nv > 0) {
    p.tie.index = torch::tensor(tie_of, torch::kLong).to(kDev);
    p.tie.tx = tx.to(opt);
  }
  return p;
}

ba::StepPlan PlanOf(const Problem& p) {
  return ba::MakeStepPlan(torch::tensor(p.ii, torch::kLong), torch::tensor(p.jj, torch::kLong), p.poses.size(1),
                          p.opts.fixedp, p.poses.device());
}

// FactorGraph::Ba's loop before issue 18's graphs, written out (the reference of the eager path).
std::pair<at::Tensor, at::Tensor> FactorGraphLoop(const Problem& p, const ba::StepPlan& plan, int64_t steps) {
  at::Tensor poses = p.poses.clone(), disps = p.disps.clone();
  const int64_t nv = p.tie.nv();
  for (int64_t s = 0; s < steps; ++s) {
    std::tie(poses, disps) = ba::DenseBAStep(plan, p.target, p.weight, p.eta, poses, disps, p.intrinsics, p.opts);
    if (nv > 0) {
      auto p0 = poses[0];
      auto tied = p0.narrow(0, nv, p0.size(0) - nv).index_select(0, p.tie.index);
      tied.select(1, 0).add_(p.tie.tx);
      p0.narrow(0, 0, nv).copy_(tied);
    }
  }
  return {poses, disps};
}

std::pair<at::Tensor, at::Tensor> RunCache(ba::StepGraphCache& cache, const Problem& p, const ba::StepPlan& plan,
                                           int64_t steps) {
  return cache.Run(plan, p.target, p.weight, p.eta, p.poses.clone(), p.disps.clone(), p.intrinsics, p.opts, steps,
                   p.tie);
}

// An operator that returns the induced coordinates shifted by 0.3 px (x) on every edge, weight 1, eta 1e-3, on the
// buffer's device: a BA that moves poses and depths.
class ShiftOperator : public UpdateOperator {
 public:
  std::string name() const override { return "shift"; }
  EncodedFrame Encode(const FrameInput& f) override { return {f.index, {}}; }
  void Store(const EncodedFrame&, FrameBuffer&, int64_t) override {}
  double MotionMagnitude(const FrameBuffer&, int64_t, const EncodedFrame&) override { return 100.0; }
  EdgeState InitEdges(const FrameBuffer&, const at::Tensor&, const at::Tensor&, EdgeCorr) override { return {}; }
  UpdateResult Update(const FrameBuffer& b, const at::Tensor&, const at::Tensor&, const at::Tensor& coords1,
                      const at::Tensor&, EdgeState&) override {
    auto t = coords1.clone();
    t.select(-1, 0).add_(0.3);
    return {t, at::ones_like(coords1), at::full({b.capacity(), b.ht(), b.wd()}, 1e-3, coords1.options()), {}};
  }
};

// Poses and disparities of FactorGraph::Update (two updates of 2 DBA steps each) on a translating camera, with
// GraphConfig::ba_graphs on or off; stereo adds self edges (virtual frames). Stats of the graphs when on.
std::pair<at::Tensor, at::Tensor> GraphUpdate(bool graphs, Mode mode, ba::StepGraphStats* stats) {
  FrameBuffer b(12, 6, 8, torch::TensorOptions().device(kDev), at::kFloat);
  torch::manual_seed(11);
  for (int k = 0; k < 8; ++k) {
    const int64_t s = b.Append(k, k);
    b.intrinsics[s].copy_(torch::tensor({7.0, 7.0, 4.0, 3.0}));
    b.poses[s][0] = 0.05 * k;
  }
  b.disps.slice(0, 0, 8).copy_(0.3 + 0.7 * torch::rand({8, 6, 8}));
  ShiftOperator op;
  GraphConfig c;
  c.mode = mode;
  c.baseline = 0.1;
  c.ba_graphs = graphs;
  FactorGraph g(&b, &op, c);
  EXPECT_EQ(g.ba_graphs() != nullptr, graphs);
  g.AddNeighborhood(0, 8, 2);
  if (mode == Mode::kStereo) g.AddFactors({2, 5}, {2, 5});
  for (int u = 0; u < 2; ++u) g.Update(1, -1, false, false, 1e-4, 0.1, 2);
  if (stats && g.ba_graphs()) *stats = g.ba_graphs()->stats();
  return {b.poses.slice(0, 0, 8).clone(), b.disps.slice(0, 0, 8).clone()};
}

#ifndef D3FLOW_TEST_CUDA

TEST(StepGraphOptions, BoundsNameTheField) {
  ba::StepGraphOptions o;
  EXPECT_EQ(o.max_graphs, 64);
  EXPECT_EQ(o.max_edges, 256);
  o.max_graphs = -1;
  EXPECT_NE(InvalidMessage([&] { ba::StepGraphCache c(o); }).find("StepGraphOptions::max_graphs"),
            std::string::npos);
  o = {};
  o.max_edges = 0;
  EXPECT_NE(InvalidMessage([&] { ba::StepGraphCache c(o); }).find("StepGraphOptions::max_edges"), std::string::npos);
}

TEST(SlamOptionsBaGraphs, OffByDefaultAndRefusedOnTheCpu) {
  SlamOptions o;
  EXPECT_FALSE(o.ba_graphs);
  o.ba_graphs = true;
  const std::string msg = InvalidMessage([&] { o.Validate(); });
  EXPECT_NE(msg.find("SlamOptions::ba_graphs"), std::string::npos) << msg;
  EXPECT_NE(msg.find("--ba-graphs off"), std::string::npos) << msg;
  o.device = "cuda";
  EXPECT_NO_THROW(o.Validate());  // the option check itself needs no GPU
}

TEST(StepGraphCache, CpuRunsTheLoopBitForBit) {
  torch::NoGradGuard ng;
  for (int64_t nv : {0, 2}) {
    for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
      const Problem p = MakeProblem(9, 6, 8, nv, 30, 3 + nv, false, dtype);
      const ba::StepPlan plan = PlanOf(p);
      ba::StepGraphCache cache;
      EXPECT_EQ(cache.EagerReason(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, 2, p.tie), "cpu");
      const auto ref = FactorGraphLoop(p, plan, 2);
      const auto got = RunCache(cache, p, plan, 2);
      EXPECT_TRUE(got.first.equal(ref.first)) << nv;
      EXPECT_TRUE(got.second.equal(ref.second)) << nv;
      EXPECT_GT((got.first - p.poses).abs().max().item<double>(), 1e-6);  // the BA moved the poses
      if (nv > 0) {  // the virtual frames follow their keyframes
        auto x = got.first[0];
        auto tied = x.narrow(0, nv, x.size(0) - nv).index_select(0, p.tie.index);
        tied.select(1, 0).add_(p.tie.tx);
        EXPECT_TRUE(x.narrow(0, 0, nv).equal(tied));
      }
      const ba::StepGraphStats s = cache.stats();
      EXPECT_EQ(s.graphs, 0);
      EXPECT_EQ(s.replays, 0);
      EXPECT_EQ(s.eager, 1);
      EXPECT_EQ(s.failures, 0);
      EXPECT_FALSE(cache.disabled());
    }
  }
}

// What a replay relies on, on the CPU: a plan whose index tensors are static buffers (ba::PlanWithIndexTensors),
// with the index tensors of ANOTHER plan of the same shape copied in, runs that other plan's step bit for bit (the
// next frame's plan has other index values, the same PlanShape); buffers of the wrong size are refused.
TEST(StepGraphCache, StaticIndexBuffersTakeAnotherPlanOfTheSameShape) {
  torch::NoGradGuard ng;
  for (int64_t nv : {0, 2}) {
    const Problem p = MakeProblem(9, 6, 8, nv, 30, 21 + nv, false, torch::kFloat32);
    const Problem q = MakeProblem(9, 6, 8, nv, 30, 31 + nv, true, torch::kFloat32);  // edges reversed
    const ba::StepPlan pp = PlanOf(p), qp = PlanOf(q);
    ASSERT_EQ(ba::PlanShape(pp), ba::PlanShape(qp));
    const std::vector<int64_t> shape = ba::PlanShape(pp);  // {n, fixedp, e, P, fixed, M, nmax}
    EXPECT_EQ(shape[0], 9);
    EXPECT_EQ(shape[1], nv + 1);
    EXPECT_EQ(shape[2], int64_t(p.ii.size()));
    std::vector<at::Tensor> bufs;
    bool differ = false;
    const auto pi = ba::PlanIndexTensors(pp), qi = ba::PlanIndexTensors(qp);
    ASSERT_EQ(pi.size(), 9u);
    for (size_t k = 0; k < pi.size(); ++k) {
      bufs.push_back(pi[k].clone());
      differ = differ || !pi[k].equal(qi[k]);
    }
    EXPECT_TRUE(differ);  // the two plans' index values differ
    const ba::StepPlan bound = ba::PlanWithIndexTensors(pp, bufs);
    for (size_t k = 0; k < bufs.size(); ++k) bufs[k].copy_(qi[k]);  // the next frame's copy-in
    const auto ref = FactorGraphLoop(q, qp, 2);
    const auto got = FactorGraphLoop(q, bound, 2);
    EXPECT_TRUE(got.first.equal(ref.first)) << nv;
    EXPECT_TRUE(got.second.equal(ref.second)) << nv;
    auto wrong = bufs;
    wrong[3] = wrong[3].narrow(0, 0, wrong[3].size(0) - 1);
    EXPECT_THROW(ba::PlanWithIndexTensors(pp, wrong), c10::Error);
    EXPECT_THROW(ba::PlanWithIndexTensors(pp, {}), c10::Error);
  }
}

TEST(FactorGraphBaGraphs, OnEqualsOffOnTheCpu) {
  torch::NoGradGuard ng;
  for (Mode mode : {Mode::kMono, Mode::kStereo}) {
    ba::StepGraphStats s;
    const auto off = GraphUpdate(false, mode, nullptr);
    const auto on = GraphUpdate(true, mode, &s);
    torch::manual_seed(11);
    const auto disps0 = 0.3 + 0.7 * torch::rand({8, 6, 8});  // GraphUpdate's initial disparities
    EXPECT_GT((off.second - disps0).abs().max().item<double>(), 1e-4);  // the BA moved the depths
    EXPECT_GT(off.first.narrow(1, 1, 5).abs().max().item<double>(), 1e-6);  // and the poses (t_y .. q_z != 0)
    EXPECT_TRUE(on.first.equal(off.first));
    EXPECT_TRUE(on.second.equal(off.second));
    EXPECT_EQ(s.eager, 2);  // one per Update (the CPU: never a graph)
    EXPECT_EQ(s.replays, 0);
    EXPECT_EQ(s.graphs, 0);
  }
}

#else  // D3FLOW_TEST_CUDA

TEST(StepGraphCacheCuda, ReplayMatchesTheLoopAndIsReusedAcrossFrames) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  torch::NoGradGuard ng;
  for (int64_t nv : {0, 2}) {
    ba::StepGraphCache cache;
    const Problem p = MakeProblem(10, 30, 40, nv, 40, 5 + nv, false, torch::kFloat32);
    const ba::StepPlan plan = PlanOf(p);
    EXPECT_EQ(cache.EagerReason(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, 2, p.tie), "");
    const auto ref = FactorGraphLoop(p, plan, 2);
    const auto got = RunCache(cache, p, plan, 2);
    EXPECT_LT(RelDiff(got.first, ref.first), 1e-5) << nv;
    EXPECT_LT(RelDiff(got.second, ref.second), 1e-5) << nv;
    EXPECT_GT(RelDiff(got.first, p.poses), 1e-6);  // the BA moved the poses
    ba::StepGraphStats s = cache.stats();
    EXPECT_EQ(s.graphs, 1);
    EXPECT_EQ(s.replays, 1);
    EXPECT_EQ(s.eager, 0);
    EXPECT_EQ(s.failures, 0);
    const auto first = got.first.clone();

    // The next frame: other values, a rebuilt plan of the same shape with other index values (edges reversed).
    const Problem q = MakeProblem(10, 30, 40, nv, 40, 50 + nv, true, torch::kFloat32);
    const ba::StepPlan qplan = PlanOf(q);
    ASSERT_EQ(ba::PlanShape(qplan), ba::PlanShape(plan));
    const auto qref = FactorGraphLoop(q, qplan, 2);
    const auto qgot = RunCache(cache, q, qplan, 2);
    EXPECT_LT(RelDiff(qgot.first, qref.first), 1e-5) << nv;
    EXPECT_LT(RelDiff(qgot.second, qref.second), 1e-5) << nv;
    EXPECT_TRUE(got.first.equal(first));  // the first call's result is the caller's (a clone)
    s = cache.stats();
    EXPECT_EQ(s.graphs, 1);  // reused
    EXPECT_EQ(s.replays, 2);

    // Another shape (fewer edges): a second graph.
    const Problem r = MakeProblem(10, 30, 40, nv, 30, 7 + nv, false, torch::kFloat32);
    const ba::StepPlan rplan = PlanOf(r);
    const auto rref = FactorGraphLoop(r, rplan, 2);
    const auto rgot = RunCache(cache, r, rplan, 2);
    EXPECT_LT(RelDiff(rgot.first, rref.first), 1e-5) << nv;
    EXPECT_LT(RelDiff(rgot.second, rref.second), 1e-5) << nv;
    s = cache.stats();
    EXPECT_EQ(s.graphs, 2);
    EXPECT_EQ(s.replays, 3);
    // Other steps or another lm: other kernels' scalars, a third graph.
    auto r2 = r;
    r2.opts.lm = 1e-3;
    const auto r2ref = FactorGraphLoop(r2, rplan, 2);
    const auto r2got = RunCache(cache, r2, rplan, 2);
    EXPECT_LT(RelDiff(r2got.first, r2ref.first), 1e-5) << nv;
    EXPECT_EQ(cache.stats().graphs, 3);
    cache.Clear();
    EXPECT_EQ(cache.stats().graphs, 0);
  }
}

TEST(StepGraphCacheCuda, BoundsRunEagerly) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  torch::NoGradGuard ng;
  const Problem p = MakeProblem(10, 30, 40, 0, 40, 9, false, torch::kFloat32);
  const ba::StepPlan plan = PlanOf(p);
  const auto ref = FactorGraphLoop(p, plan, 2);
  {
    ba::StepGraphOptions o;
    o.max_edges = 20;
    ba::StepGraphCache cache(o);
    EXPECT_EQ(cache.EagerReason(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, 2, p.tie), "edges");
    const auto got = RunCache(cache, p, plan, 2);
    EXPECT_LT(RelDiff(got.first, ref.first), 1e-5);
    EXPECT_EQ(cache.stats().eager, 1);
    EXPECT_EQ(cache.stats().graphs, 0);
  }
  {
    ba::StepGraphOptions o;
    o.max_graphs = 0;
    ba::StepGraphCache cache(o);
    const auto got = RunCache(cache, p, plan, 2);
    EXPECT_LT(RelDiff(got.second, ref.second), 1e-5);
    EXPECT_EQ(cache.stats().eager, 1);
    EXPECT_EQ(cache.stats().graphs, 0);
  }
  {
    ba::StepGraphCache cache;
    torch::AutoGradMode on(true);
    EXPECT_EQ(cache.EagerReason(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, 2, p.tie),
              "grad mode");
    EXPECT_EQ(cache.EagerReason(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, 0, p.tie), "grad mode");
  }
  ba::StepGraphCache cache;
  EXPECT_EQ(cache.EagerReason(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, 0, p.tie), "steps");
}

TEST(FactorGraphBaGraphsCuda, OnMatchesOff) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  torch::NoGradGuard ng;
  for (Mode mode : {Mode::kMono, Mode::kStereo}) {
    ba::StepGraphStats s;
    const auto off = GraphUpdate(false, mode, nullptr);
    const auto on = GraphUpdate(true, mode, &s);
    EXPECT_LT(RelDiff(on.first, off.first), 1e-5);
    EXPECT_LT(RelDiff(on.second, off.second), 1e-5);
    EXPECT_EQ(s.replays, 2);  // the two updates have the same shapes: one capture, two replays
    EXPECT_EQ(s.graphs, 1);
    EXPECT_EQ(s.eager, 0);
    EXPECT_EQ(s.failures, 0);
  }
}

#endif

}  // namespace
}  // namespace slam
}  // namespace d3flow
