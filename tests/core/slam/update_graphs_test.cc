// CUDA graphs of the update network's per-edge pass (net::UpdateGraphCache, SlamOptions::cuda_graphs; issue 18).
// Built twice:
//   - core/slam/update_graphs_test (CPU): the options (UpdateGraphOptions' bounds, BucketEdges; SlamOptions::cuda_graphs off by
//     default and refused on a CPU device by Validate and NetUpdateOperator::SetCudaGraphs, naming the field), the
//     cache's eager path on CPU tensors (bit for bit ForwardEdges, counted as eager, no graph) and its reasons.
//   - core/slam/update_graphs_cuda_test (D3FLOW_TEST_CUDA, label cuda; skipped without a GPU or in a build without
//     CUDA): graph replay against eager ForwardEdges on the same GPU (random weights; 1, 7 and 48 edges at two grid
//     sizes; a second replay with other inputs must give their eager result, and the first call's result must
//     survive it: inputs copied in, outputs cloned), the edge-count buckets (padded replays against eager), the
//     bounds (more edges than max_edges, a full cache, grad mode, autocast: eager), and NetUpdateOperator::Update with graphs on against off (whole and in edge chunks, two
//     updates in a row).
#include "core/net/update_graphs.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "common/error.h"
#include "core/geometry/projective.h"
#include "core/ops/amp.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/net_operator.h"
#include "core/slam/options.h"

namespace d3flow {
namespace slam {
namespace {

#ifdef D3FLOW_TEST_CUDA
#define D3FLOW_SKIP_WITHOUT_GRAPHS()                                                        \
  do {                                                                                      \
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";     \
    if (!net::HaveUpdateGraphs()) GTEST_SKIP() << "built without CUDA (D3FLOW_WITH_CUDA)";  \
  } while (0)
const torch::Device kDev(torch::kCUDA);
#else
#define D3FLOW_SKIP_WITHOUT_GRAPHS() (void)0
const torch::Device kDev(torch::kCPU);
#endif

template <typename F>
std::string InvalidMessage(F f) {
  try {
    f();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

// The five inputs of ForwardEdges for n edges on an h x w grid (random, contiguous, float32).
struct EdgeInputs {
  at::Tensor net, inp, corr, motion, dyn;
};
EdgeInputs RandomInputs(int64_t n, int64_t h, int64_t w, uint64_t seed, torch::Device dev) {
  torch::manual_seed(seed);
  EdgeInputs x;
  x.net = torch::tanh(torch::randn({1, n, 128, h, w})).to(dev);
  x.inp = torch::relu(torch::randn({1, n, 128, h, w})).to(dev);
  x.corr = torch::randn({1, n, 196, h, w}).to(dev);
  x.motion = (4 * torch::randn({1, n, 4, h, w})).to(dev);
  x.dyn = torch::cat({torch::randn({1, n, 2, h, w}), torch::rand({1, n, 2, h, w})}, 2).to(dev);
  return x;
}

net::UpdateModule RandomModule(torch::Device dev) {
  torch::manual_seed(3);
  net::UpdateModule m;
  m->to(dev);
  m->eval();
  return m;
}

#ifndef D3FLOW_TEST_CUDA
TEST(UpdateGraphOptions, BoundsNameTheField) {
  auto m = RandomModule(kDev);
  net::UpdateGraphOptions o;
  o.max_graphs = -1;
  EXPECT_NE(InvalidMessage([&] { net::UpdateGraphCache c(m, o); }).find("UpdateGraphOptions::max_graphs"),
            std::string::npos);
  o = {};
  o.max_edges = 0;
  EXPECT_NE(InvalidMessage([&] { net::UpdateGraphCache c(m, o); }).find("UpdateGraphOptions::max_edges"),
            std::string::npos);
  o = {};
  o.edge_bucket = 0;
  EXPECT_NE(InvalidMessage([&] { net::UpdateGraphCache c(m, o); }).find("UpdateGraphOptions::edge_bucket"),
            std::string::npos);
  o = {};
  o.max_graphs = 0;  // a cache that never captures is allowed
  EXPECT_NO_THROW(net::UpdateGraphCache c(m, o));
}

// The edge-count buckets: n rounded up to a multiple of edge_bucket, never beyond max_edges; 1 = the exact count.
TEST(UpdateGraphOptions, BucketEdges) {
  net::UpdateGraphOptions o;
  EXPECT_EQ(o.edge_bucket, 16);
  EXPECT_EQ(o.max_edges, 128);
  const std::vector<std::pair<int64_t, int64_t>> want{{1, 16}, {15, 16}, {16, 16}, {17, 32}, {100, 112}, {113, 128},
                                                      {128, 128}};
  for (const auto& [n, b] : want) EXPECT_EQ(net::BucketEdges(n, o), b) << n;
  o.max_edges = 100;
  EXPECT_EQ(net::BucketEdges(90, o), 96);
  EXPECT_EQ(net::BucketEdges(97, o), 100);  // capped: the static buffers hold max_edges edges
  o.edge_bucket = 1;
  for (int64_t n = 1; n <= 100; ++n) EXPECT_EQ(net::BucketEdges(n, o), n);
  // At most ceil(max_edges / edge_bucket) distinct graphs per grid size answer every edge count.
  o = {};
  std::vector<int64_t> seen;
  for (int64_t n = 1; n <= o.max_edges; ++n) seen.push_back(net::BucketEdges(n, o));
  std::sort(seen.begin(), seen.end());
  EXPECT_EQ(std::unique(seen.begin(), seen.end()) - seen.begin(), 8);
}

TEST(SlamOptionsCudaGraphs, OffByDefaultAndRefusedOnTheCpu) {
  SlamOptions o;
  EXPECT_FALSE(o.cuda_graphs);
  o.cuda_graphs = true;
  const std::string msg = InvalidMessage([&] { o.Validate(); });
  EXPECT_NE(msg.find("SlamOptions::cuda_graphs"), std::string::npos) << msg;
  EXPECT_NE(msg.find("--cuda-graphs"), std::string::npos) << msg;
  o.device = "cuda";  // Validate does not look for a GPU
  EXPECT_NO_THROW(o.Validate());
  o.device = "cuda:1";
  EXPECT_NO_THROW(o.Validate());
}

TEST(NetUpdateOperatorCudaGraphs, RefusedOnACpuOperator) {
  torch::manual_seed(5);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  auto op = std::make_shared<NetUpdateOperator>(net::D3FlowNet(no), false, "cpu");
  EXPECT_FALSE(op->cuda_graphs());
  const std::string msg = InvalidMessage([&] { op->SetCudaGraphs(true); });
  EXPECT_NE(msg.find("SlamOptions::cuda_graphs"), std::string::npos) << msg;
  EXPECT_FALSE(op->cuda_graphs());
  EXPECT_NO_THROW(op->SetCudaGraphs(false));
  EXPECT_EQ(op->graph_stats().replays + op->graph_stats().eager + op->graph_stats().graphs, 0);
}

// On CPU tensors the cache is ForwardEdges itself: the same numbers bit for bit, no graph, every call eager.
TEST(UpdateGraphCache, CpuRunsEagerly) {
  torch::NoGradGuard ng;
  auto m = RandomModule(kDev);
  net::UpdateGraphCache cache(m);
  const auto x = RandomInputs(3, 4, 5, 1, kDev);
  EXPECT_EQ(cache.EagerReason(x.net, x.inp, x.corr, x.motion, x.dyn), "cpu");
  for (int k = 0; k < 2; ++k) {
    const auto got = cache.ForwardEdges(x.net, x.inp, x.corr, x.motion, x.dyn);
    const auto ref = m->ForwardEdges(x.net, x.inp, x.corr, x.motion, x.dyn);
    EXPECT_TRUE(got.net.equal(ref.net));
    EXPECT_TRUE(got.delta.equal(ref.delta));
    EXPECT_TRUE(got.weight.equal(ref.weight));
    EXPECT_TRUE(got.dyn_flow.equal(ref.dyn_flow));
    EXPECT_TRUE(got.mask_delta.equal(ref.mask_delta));
  }
  const auto s = cache.stats();
  EXPECT_EQ(s.graphs, 0);
  EXPECT_EQ(s.replays, 0);
  EXPECT_EQ(s.eager, 2);
}
#endif

#ifdef D3FLOW_TEST_CUDA
// max |a - b| / max(1, max |b|) on the CPU.
double RelErr(const at::Tensor& a, const at::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  if (a.sizes() != b.sizes()) return 1e9;
  const auto ac = a.cpu().to(at::kDouble), bc = b.cpu().to(at::kDouble);
  return (ac - bc).abs().max().item<double>() / std::max(1.0, bc.abs().max().item<double>());
}

void ExpectClose(const net::UpdateOutput& got, const net::UpdateOutput& ref, double tol, const std::string& what) {
  EXPECT_LE(RelErr(got.net, ref.net), tol) << what << " net";
  EXPECT_LE(RelErr(got.delta, ref.delta), tol) << what << " delta";
  EXPECT_LE(RelErr(got.weight, ref.weight), tol) << what << " weight";
  EXPECT_LE(RelErr(got.dyn_flow, ref.dyn_flow), tol) << what << " dyn_flow";
  EXPECT_LE(RelErr(got.mask_delta, ref.mask_delta), tol) << what << " mask_delta";
}

// Graph replay against eager ForwardEdges: several shapes, two calls per shape with different inputs.
TEST(UpdateGraphCacheCuda, ReplayMatchesEagerAndOutputsAreCopies) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  torch::NoGradGuard ng;
  auto m = RandomModule(kDev);
  net::UpdateGraphOptions exact;
  exact.edge_bucket = 1;  // one graph per edge count (the buckets: BucketsPadAndReplay)
  net::UpdateGraphCache cache(m, exact);
  int64_t shapes = 0;
  for (const auto& hw : std::vector<std::pair<int64_t, int64_t>>{{6, 8}, {30, 40}}) {
    for (int64_t n : {int64_t(1), int64_t(7), int64_t(48)}) {
      const std::string what = std::to_string(n) + " edges at " + std::to_string(hw.first) + "x" +
                               std::to_string(hw.second);
      SCOPED_TRACE(what);
      const auto a = RandomInputs(n, hw.first, hw.second, 10 + uint64_t(n), kDev);
      const auto b = RandomInputs(n, hw.first, hw.second, 100 + uint64_t(n), kDev);
      EXPECT_EQ(cache.EagerReason(a.net, a.inp, a.corr, a.motion, a.dyn), "");
      const auto ref_a = m->ForwardEdges(a.net, a.inp, a.corr, a.motion, a.dyn);
      const auto ref_b = m->ForwardEdges(b.net, b.inp, b.corr, b.motion, b.dyn);
      const auto got_a = cache.ForwardEdges(a.net, a.inp, a.corr, a.motion, a.dyn);  // capture + first replay
      ++shapes;
      EXPECT_EQ(cache.stats().graphs, shapes);
      ExpectClose(got_a, ref_a, 1e-5, "first call");
      const auto got_b = cache.ForwardEdges(b.net, b.inp, b.corr, b.motion, b.dyn);  // replay with other inputs
      EXPECT_EQ(cache.stats().graphs, shapes);  // the same graph
      ExpectClose(got_b, ref_b, 1e-5, "second call");
      ExpectClose(got_a, ref_a, 1e-5, "first call's result after the second replay");  // a clone, not the statics
      EXPECT_GT(RelErr(got_b.delta, ref_a.delta), 1e-3);  // the inputs matter (not a replay of stale inputs)
      // Non-contiguous inputs (the operator's permuted motion features) are copied into the contiguous statics.
      const auto mt = b.motion.permute({0, 1, 3, 4, 2}).contiguous().permute({0, 1, 4, 2, 3});
      ASSERT_FALSE(mt.is_contiguous());
      ExpectClose(cache.ForwardEdges(b.net, b.inp, b.corr, mt, b.dyn), ref_b, 1e-5, "strided motion");
    }
  }
  const auto s = cache.stats();
  EXPECT_EQ(s.graphs, 6);
  EXPECT_EQ(s.replays, 18);
  EXPECT_EQ(s.eager, 0);
  cache.Clear();
  EXPECT_EQ(cache.stats().graphs, 0);
}

// The bounds: more edges than max_edges, a full cache, grad mode and autocast run eagerly (same numbers as
// ForwardEdges) and capture nothing.
TEST(UpdateGraphCacheCuda, EagerBeyondTheBounds) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  auto m = RandomModule(kDev);
  net::UpdateGraphOptions o;
  o.max_graphs = 1;
  o.max_edges = 8;
  o.edge_bucket = 1;  // 2 and 3 edges: two shapes
  net::UpdateGraphCache cache(m, o);
  torch::NoGradGuard ng;
  const auto big = RandomInputs(9, 6, 8, 1, kDev);
  EXPECT_EQ(cache.EagerReason(big.net, big.inp, big.corr, big.motion, big.dyn), "edges");
  ExpectClose(cache.ForwardEdges(big.net, big.inp, big.corr, big.motion, big.dyn),
              m->ForwardEdges(big.net, big.inp, big.corr, big.motion, big.dyn), 1e-6, "9 edges > max_edges 8");
  EXPECT_EQ(cache.stats().graphs, 0);
  EXPECT_EQ(cache.stats().eager, 1);
  const auto one = RandomInputs(2, 6, 8, 2, kDev), other = RandomInputs(3, 6, 8, 3, kDev);
  cache.ForwardEdges(one.net, one.inp, one.corr, one.motion, one.dyn);
  EXPECT_EQ(cache.stats().graphs, 1);
  // The cache is full: a new shape runs eagerly, the captured one still replays.
  ExpectClose(cache.ForwardEdges(other.net, other.inp, other.corr, other.motion, other.dyn),
              m->ForwardEdges(other.net, other.inp, other.corr, other.motion, other.dyn), 1e-6, "full cache");
  EXPECT_EQ(cache.stats().graphs, 1);
  EXPECT_EQ(cache.stats().eager, 2);
  cache.ForwardEdges(one.net, one.inp, one.corr, one.motion, one.dyn);
  EXPECT_EQ(cache.stats().replays, 2);
  {
    torch::AutoGradMode grad(true);
    EXPECT_EQ(cache.EagerReason(one.net, one.inp, one.corr, one.motion, one.dyn), "grad mode");
  }
  {
    ops::AutocastGuard autocast(c10::DeviceType::CUDA, at::kHalf);
    EXPECT_EQ(cache.EagerReason(one.net, one.inp, one.corr, one.motion, one.dyn), "autocast");
    cache.ForwardEdges(one.net, one.inp, one.corr, one.motion, one.dyn);
  }
  EXPECT_EQ(cache.stats().eager, 3);
  EXPECT_EQ(cache.stats().replays, 2);
  const auto two = RandomInputs(2, 6, 8, 4, kDev);
  EXPECT_EQ(cache.EagerReason(at::cat({two.net, two.net}, 0), at::cat({two.inp, two.inp}, 0),
                              at::cat({two.corr, two.corr}, 0), at::cat({two.motion, two.motion}, 0),
                              at::cat({two.dyn, two.dyn}, 0)),
            "batch");
}

// The edge-count buckets (UpdateGraphOptions::edge_bucket): calls of 3, 5 and 8 edges replay one 8-edge graph, each
// with its own eager result (the padding edges hold zeros or an earlier call's edges: no effect on the first n), and
// 9 edges capture the next bucket; the stats count the calls' edges and the padding.
TEST(UpdateGraphCacheCuda, BucketsPadAndReplay) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  torch::NoGradGuard ng;
  auto m = RandomModule(kDev);
  net::UpdateGraphOptions o;
  o.edge_bucket = 8;
  o.max_edges = 16;
  net::UpdateGraphCache cache(m, o);
  int64_t edges = 0, padded = 0;
  // Two references per call: the eager pass over the call's n edges padded to the bucket with other random edges
  // (the same convolution shapes as the graph: 1e-5 as the exact-shape tests), and the eager pass over the n edges
  // alone, at 1e-4: cuDNN may pick another algorithm for another batch size, and on the first GPU run (session 30,
  // H200) 9 edges against their 16-edge bucket differed by up to 4.5e-5 relative. A stale or misplaced edge gives O(1)
  // differences (ReplayMatchesEagerAndOutputsAreCopies: the inputs matter by 1e-3).
  auto check = [&](const EdgeInputs& x, int64_t bucket, uint64_t seed, const std::string& what) {
    const int64_t n = x.net.size(1);
    const auto pad = RandomInputs(bucket - n, 6, 8, seed, kDev);
    auto cat = [](const at::Tensor& a, const at::Tensor& b) { return at::cat({a, b}, 1); };
    auto first = [n](net::UpdateOutput o) {
      for (at::Tensor* t : {&o.net, &o.delta, &o.weight, &o.dyn_flow, &o.mask_delta}) *t = t->narrow(1, 0, n);
      return o;
    };
    const auto got = cache.ForwardEdges(x.net, x.inp, x.corr, x.motion, x.dyn);
    EXPECT_EQ(got.net.size(1), n);
    EXPECT_EQ(got.delta.size(1), n);
    ExpectClose(got,
                first(m->ForwardEdges(cat(x.net, pad.net), cat(x.inp, pad.inp), cat(x.corr, pad.corr),
                                      cat(x.motion, pad.motion), cat(x.dyn, pad.dyn))),
                1e-5, what + ", against the padded eager pass");
    ExpectClose(got, m->ForwardEdges(x.net, x.inp, x.corr, x.motion, x.dyn), 1e-4, what + ", against n edges eagerly");
  };
  // 8 first (fills the buffers), then fewer: the stale edges 3..7 of the 8-edge call sit in the padding.
  for (int64_t n : {int64_t(8), int64_t(3), int64_t(5), int64_t(3)}) {
    SCOPED_TRACE(std::to_string(n) + " edges");
    const auto x = RandomInputs(n, 6, 8, 40 + uint64_t(n) + uint64_t(edges), kDev);
    if (n < 8) check(x, 8, 70 + uint64_t(n), "bucket 8");
    else ExpectClose(cache.ForwardEdges(x.net, x.inp, x.corr, x.motion, x.dyn),
                     m->ForwardEdges(x.net, x.inp, x.corr, x.motion, x.dyn), 1e-5, "bucket 8, full");
    edges += n;
    padded += 8 - n;
    EXPECT_EQ(cache.stats().graphs, 1);
  }
  check(RandomInputs(9, 6, 8, 90, kDev), 16, 91, "bucket 16");
  const auto s = cache.stats();
  EXPECT_EQ(s.graphs, 2);
  EXPECT_EQ(s.replays, 5);
  EXPECT_EQ(s.eager, 0);
  EXPECT_EQ(s.edges, edges + 9);
  EXPECT_EQ(s.padded, padded + 7);
}

// A random-weight camera frame.
FrameInput Frame(int64_t i, int64_t H, int64_t W) {
  FrameInput f;
  f.index = i;
  f.timestamp = 0.1 * double(i);
  torch::manual_seed(300 + uint64_t(i));
  f.image = (torch::rand({3, H, W}) * 255).to(at::kByte);
  f.fx = f.fy = 40;
  f.cx = W / 2.0;
  f.cy = H / 2.0;
  return f;
}

// NetUpdateOperator::Update with graphs on against off: two updates in a row (the second from the first's state),
// whole and in edge chunks (each chunk shape its own graph), on the same GPU.
TEST(NetUpdateOperatorCudaGraphs, UpdateMatchesEager) {
  D3FLOW_SKIP_WITHOUT_GRAPHS();
  torch::NoGradGuard ng;
  torch::manual_seed(5);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  no.zero_init_dynamic_heads = false;
  net::D3FlowNet model(no);
  const int64_t H = 48, W = 64, h = H / 8, w = W / 8;
  auto op = std::make_shared<NetUpdateOperator>(model, false, "cuda");
  FrameBuffer buf(8, h, w, torch::TensorOptions().device(kDev), at::kHalf);
  for (int64_t i = 0; i < 5; ++i) {
    const FrameInput f = Frame(i, H, W);
    op->Store(op->Encode(f), buf, buf.Append(i, f.timestamp));
  }
  std::vector<int64_t> vi{0, 1, 2, 1, 3, 4, 0, 2, 3}, vj{1, 0, 3, 2, 4, 3, 2, 1, 1};
  auto ii = torch::tensor(vi, torch::kLong), jj = torch::tensor(vj, torch::kLong);
  const int64_t e = ii.size(0);
  torch::manual_seed(6);
  auto coords1 = (geo::CoordsGrid(h, w, torch::TensorOptions()).unsqueeze(0) + torch::randn({e, h, w, 2})).to(kDev);
  auto prev = coords1 + 0.5 * torch::randn({e, h, w, 2}).to(kDev);
  auto run = [&](bool graphs, int64_t chunk) {
    op->SetCudaGraphs(graphs);
    op->SetEdgeChunk(chunk);
    EdgeState st = op->InitEdges(buf, ii, jj, EdgeCorr::kAlt);
    UpdateResult r = op->Update(buf, ii, jj, coords1, prev, st);
    r = op->Update(buf, ii, jj, coords1 + 0.1, r.target, st);
    if (graphs) {
      const auto s = op->graph_stats();
      EXPECT_EQ(s.eager, 0) << "chunk " << chunk;
      // 9 edges by 4: chunks of 4, 4 and 1 edges, all in the default bucket of 16 edges: one graph either way.
      EXPECT_EQ(s.graphs, 1) << "chunk " << chunk;
      EXPECT_EQ(s.replays, chunk == 4 ? 6 : 2) << "chunk " << chunk;
      EXPECT_EQ(s.edges, 18) << "chunk " << chunk;
      EXPECT_EQ(s.padded, chunk == 4 ? 2 * (12 + 12 + 15) : 2 * 7) << "chunk " << chunk;
    }
    return std::make_pair(r, st);
  };
  for (int64_t chunk : {int64_t(0), int64_t(4)}) {
    SCOPED_TRACE("chunk " + std::to_string(chunk));
    const auto ref = run(false, chunk), got = run(true, chunk);
    // Two chained updates through the whole operator (correlation, GRU state, heads) agree to the convolutions'
    // rounding, not bit for bit: on the first GPU run (H200, session 26) the captured pass and the eager one differed
    // by 1.1e-5 (target), 1.7e-5 (mask) and 3.1e-4 (GRU state after the second update) relative -- cuDNN may pick
    // another algorithm inside a capture, and its convolutions use TF32 by default. A stale or misplaced input gives
    // O(1) differences (ReplayMatchesEagerAndOutputsAreCopies checks that the inputs matter by 1e-3).
    EXPECT_LE(RelErr(got.first.target, ref.first.target), 1e-3);
    EXPECT_LE(RelErr(got.first.weight, ref.first.weight), 1e-3);
    EXPECT_LE(RelErr(got.first.eta, ref.first.eta), 1e-3);
    EXPECT_LE(RelErr(got.first.mask, ref.first.mask), 1e-3);
    ASSERT_EQ(got.second.size(), ref.second.size());
    for (size_t k = 0; k < ref.second.size(); ++k) EXPECT_LE(RelErr(got.second[k], ref.second[k]), 3e-3) << k;
  }
  op->SetCudaGraphs(false);
  EXPECT_FALSE(op->cuda_graphs());
}
#endif

}  // namespace
}  // namespace slam
}  // namespace d3flow
