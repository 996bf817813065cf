// FactorGraph's per-edge-set index caches (issue 18, session 27: PassIndex, BaIndex, InactiveRows; the
// NetUpdateOperator's EdgeIndex is covered by the SLAM tests): a graph that keeps them across its update calls
// against the same graph made to rebuild them before every call (FactorGraph::DropIndexCaches), through edge
// additions, ageing into inactive edges, keyframe removal, a motion-only BA and a partial (backend-style) pass.
// Mono, stereo (virtual frames) and RGB-D (prior frames): the buffers must be equal bit for bit on the CPU.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>
#include <vector>

#include "core/slam/factor_graph.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/options.h"
#include "core/slam/update_operator.h"

namespace d3flow {
namespace slam {
namespace {

// Targets shifted by a call-dependent amount from the previous ones and the induced coordinates, weights and masks
// that depend on the edge state, which is replaced (never written in place) every call: the results depend on every
// input the graph passes, so a stale row or index would show.
class DriftOperator : public UpdateOperator {
 public:
  std::string name() const override { return "drift"; }
  EncodedFrame Encode(const FrameInput& f) override { return {f.index, {}}; }
  void Store(const EncodedFrame&, FrameBuffer&, int64_t) override {}
  double MotionMagnitude(const FrameBuffer&, int64_t, const EncodedFrame&) override { return 100.0; }
  EdgeState InitEdges(const FrameBuffer& b, const at::Tensor& ii, const at::Tensor& jj, EdgeCorr) override {
    auto s = (ii.to(at::kFloat) * 0.1 + jj.to(at::kFloat) * 0.03).view({-1, 1, 1}).expand({ii.size(0), b.ht(), b.wd()});
    return {s.contiguous()};
  }
  UpdateResult Update(const FrameBuffer& b, const at::Tensor& ii, const at::Tensor&, const at::Tensor& coords1,
                      const at::Tensor& prev, EdgeState& state) override {
    ++calls_;
    auto t = 0.5 * (coords1 + prev);
    t.select(-1, 0).add_(0.2 + 0.01 * calls_);
    t.select(-1, 1).sub_(0.05 * state[0]);
    auto w = at::sigmoid(state[0]).unsqueeze(-1).expand({-1, -1, -1, 2}).contiguous();
    state[0] = state[0] * 0.9 + 0.05;
    auto eta = at::full({b.capacity(), b.ht(), b.wd()}, 1e-3, coords1.options());
    eta.index_copy_(0, ii, at::full({ii.size(0), b.ht(), b.wd()}, 2e-3, coords1.options()));
    return {t, w, eta, at::sigmoid(state[0] - 0.3)};
  }

 private:
  int64_t calls_ = 0;
};

struct Result {
  at::Tensor poses, disps, masks, depth_info;
};

Result Run(Mode mode, bool drop_caches) {
  FrameBuffer b(12, 6, 8, torch::TensorOptions().dtype(torch::kFloat), at::kFloat);
  torch::manual_seed(5);
  for (int k = 0; k < 9; ++k) {
    const int64_t s = b.Append(k, k);
    b.intrinsics[s].copy_(torch::tensor({7.0, 7.0, 4.0, 3.0}));
    b.poses[s][0] = 0.05 * k;
    b.poses[s][1] = 0.01 * (k % 3);
  }
  b.disps.slice(0, 0, 9).copy_(0.3 + 0.7 * torch::rand({9, 6, 8}));
  if (mode == Mode::kRgbd) b.disps_sens.slice(0, 2, 6).copy_(0.3 + 0.7 * torch::rand({4, 6, 8}));
  DriftOperator op;
  GraphConfig c;
  c.mode = mode;
  c.baseline = 0.1;
  FactorGraph g(&b, &op, c);
  auto update = [&](int64_t t0, bool use_inactive, bool motion_only) {
    if (drop_caches) g.DropIndexCaches();
    g.Update(t0, -1, use_inactive, motion_only, 1e-4, 0.1, 2);
  };
  torch::NoGradGuard ng;
  g.AddNeighborhood(0, 7, 2);
  if (mode == Mode::kStereo) g.AddFactors({2, 5}, {2, 5});
  for (int u = 0; u < 3; ++u) update(1, true, false);  // the same edges: the caches are reused
  g.RemoveOlderThan(1);                                 // every edge ages into the inactive ones
  g.AddFactors({6, 7, 8, 8, 7}, {7, 6, 7, 6, 8});
  for (int u = 0; u < 2; ++u) update(-1, true, false);  // with inactive rows
  g.AddFactors({5, 8}, {8, 5});
  for (int u = 0; u < 2; ++u) update(-1, true, false);
  g.RemoveKeyframe(3);  // no active edge touches slot 3: the same number of edges, renumbered
  for (int u = 0; u < 2; ++u) update(-1, true, false);
  g.RemoveKeyframe(6);  // drops edges too
  for (int u = 0; u < 2; ++u) update(-1, true, false);
  update(3, false, true);  // motion-only
  update(-1, false, false);
  // A backend-style partial pass (UpdateLowMem's chunks) and its BA over all edges.
  if (drop_caches) g.DropIndexCaches();
  g.UpdateLowMem(2, 3, 1e-4, 0.1, 2);
  update(-1, true, false);
  return {b.poses.clone(), b.disps.clone(), b.masks.clone(), b.depth_info.clone()};
}

void ExpectSame(Mode mode) {
  const Result a = Run(mode, false), b = Run(mode, true);
  EXPECT_TRUE(a.poses.equal(b.poses)) << (a.poses - b.poses).abs().max().item<double>();
  EXPECT_TRUE(a.disps.equal(b.disps)) << (a.disps - b.disps).abs().max().item<double>();
  EXPECT_TRUE(a.masks.equal(b.masks));
  EXPECT_TRUE(a.depth_info.equal(b.depth_info));
  // The BA moved something (the comparison is not of untouched buffers).
  EXPECT_GT((a.poses.slice(0, 1, 8).select(1, 0) - 0.05 * torch::arange(1, 8).to(torch::kFloat)).abs().max().item<double>(), 1e-5);
}

TEST(FactorGraphIndexCache, MonoSameAsRebuilt) { ExpectSame(Mode::kMono); }
TEST(FactorGraphIndexCache, StereoSameAsRebuilt) { ExpectSame(Mode::kStereo); }
TEST(FactorGraphIndexCache, RgbdSameAsRebuilt) { ExpectSame(Mode::kRgbd); }

}  // namespace
}  // namespace slam
}  // namespace d3flow
