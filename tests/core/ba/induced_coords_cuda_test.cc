// The fused induced-coordinates kernel (core/ba/induced_coords.h, issue 18) against geo::ProjectiveTransform on
// slam::FactorGraph's stacked layouts, on the same CUDA tensors and against the CPU, float32 and float64, E = 0, 1
// and more, mono and stereo-like (i, i) edges, frames whose size is no multiple of the kernel's 256-thread block.
// Label cuda: built everywhere, skipped without a GPU or without the kernel (a build with D3FLOW_WITH_CUDA=OFF).
#include "core/ba/induced_coords.h"

#include <string>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "tests/core/ba/induced_coords_reference.h"

namespace d3flow {
namespace ba {
namespace {

using testref::DistanceLayout;
using testref::EdgeLists;
using testref::ExpectMatches;
using testref::InducedLayout;
using testref::RandomInputs;

// GTEST_SKIP returns from the test body only when written there, hence a macro.
#define D3FLOW_SKIP_WITHOUT_KERNEL()                                                  \
  do {                                                                                \
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";               \
    if (!HaveInducedCoordsKernel()) GTEST_SKIP() << "built without the CUDA kernels"; \
  } while (0)

TEST(InducedCoordsCuda, MatchesProjectiveTransformOnCudaAndCpu) {
  D3FLOW_SKIP_WITHOUT_KERNEL();
  const int64_t n = 6;
  const torch::Device cuda(torch::kCUDA);
  for (auto dt : {at::kFloat, at::kDouble}) {
    const double rtol = dt == at::kFloat ? 1e-4 : 1e-9;
    for (auto hw : std::vector<std::pair<int64_t, int64_t>>{{30, 40}, {7, 11}, {1, 1}, {17, 263}}) {
      auto in = RandomInputs(n, hw.first, hw.second, dt, cuda, 11 + hw.second);
      auto cpu_p = in.poses.cpu(), cpu_d = in.disps.cpu(), cpu_k = in.intr.cpu();
      for (const auto& el : EdgeLists(n)) {
        const auto& ii = el.first;
        const auto& jj = el.second;
        const std::string what = std::string(dt == at::kFloat ? "float" : "double") + " " +
                                 std::to_string(hw.first) + "x" + std::to_string(hw.second) + " E " +
                                 std::to_string(ii.size());
        auto ti = testref::Index(ii, cuda), tj = testref::Index(jj, cuda);
        at::Tensor v;
        if (ii.empty()) {
          auto c = InducedCoordsCuda(in.poses, in.disps, in.intr, ti, tj, {}, &v);
          EXPECT_EQ(c.sizes(), (std::vector<int64_t>{0, hw.first, hw.second, 2})) << what;
          EXPECT_EQ(v.sizes(), (std::vector<int64_t>{0, hw.first, hw.second})) << what;
          EXPECT_TRUE(c.is_cuda() && v.is_cuda()) << what;
          continue;
        }
        InducedOptions o;
        o.stereo_self_edges = true;
        o.stereo_tx = -0.12;
        auto c = InducedCoordsCuda(in.poses, in.disps, in.intr, ti, tj, o, &v);
        if (ii.size() > 4 && hw.first > 1) {  // the random poses put points behind the target camera
          EXPECT_GT(v.sum().item<double>(), 0) << what;
          EXPECT_LT(v.to(torch::kDouble).mean().item<double>(), 1) << what;
        }
        ASSERT_TRUE(c.is_cuda() && v.is_cuda()) << what;
        EXPECT_FALSE(c.requires_grad()) << what;
        ExpectMatches(InducedLayout(in.poses, in.disps, in.intr, ii, jj, 0.12), c, v, rtol, what + " induced, CUDA");
        ExpectMatches(InducedLayout(cpu_p, cpu_d, cpu_k, ii, jj, 0.12), c, v, rtol, what + " induced, CPU");
        // Without valid the coordinates are the same.
        auto c2 = InducedCoordsCuda(in.poses, in.disps, in.intr, ti, tj, o);
        EXPECT_TRUE(c2.equal(c)) << what;
        for (bool tonly : {false, true}) {
          InducedOptions d;
          d.translation_only = tonly;
          auto cd = InducedCoordsCuda(in.poses, in.disps, in.intr, ti, tj, d, &v);
          const std::string w2 = what + (tonly ? " distance (translation)" : " distance (full)");
          ExpectMatches(DistanceLayout(in.poses, in.disps, in.intr, ii, jj, tonly), cd, v, rtol, w2 + ", CUDA");
          ExpectMatches(DistanceLayout(cpu_p, cpu_d, cpu_k, ii, jj, tonly), cd, v, rtol, w2 + ", CPU");
        }
      }
    }
  }
}

TEST(InducedCoordsCuda, ManyEdgesAndNonContiguousInputs) {
  D3FLOW_SKIP_WITHOUT_KERNEL();
  const torch::Device cuda(torch::kCUDA);
  auto in = RandomInputs(8, 30, 40, at::kFloat, cuda, 5);
  // A non-contiguous poses view and int32 edge lists on the CPU (the wrapper moves and converts them).
  auto poses = torch::cat({in.poses, torch::zeros_like(in.poses)}, 1).narrow(1, 0, 7);
  ASSERT_FALSE(poses.is_contiguous());
  std::vector<int64_t> ii, jj;
  for (int r = 0; r < 40; ++r)
    for (int64_t i = 0; i < 8; ++i) ii.push_back(i), jj.push_back((i + 1 + r) % 8);
  auto c = InducedCoordsCuda(poses, in.disps, in.intr, torch::tensor(ii).to(at::kInt), torch::tensor(jj).to(at::kInt),
                             {}, nullptr);
  at::Tensor v;
  auto ref = InducedCoordsCuda(in.poses, in.disps, in.intr, torch::tensor(ii), torch::tensor(jj), {}, &v);
  EXPECT_TRUE(c.equal(ref));
  ExpectMatches(DistanceLayout(in.poses, in.disps, in.intr, ii, jj, false), ref, v, 1e-4, "320 edges");
}

TEST(InducedCoordsCuda, HostEmulationAgrees) {
  D3FLOW_SKIP_WITHOUT_KERNEL();
  auto in = RandomInputs(4, 9, 13, at::kDouble, torch::kCUDA, 9);
  std::vector<int64_t> ii{0, 1, 2, 3, 2}, jj{1, 2, 3, 0, 2};
  InducedOptions o;
  o.stereo_self_edges = true;
  o.stereo_tx = -0.2;
  at::Tensor vg, vh;
  auto g = InducedCoordsCuda(in.poses, in.disps, in.intr, torch::tensor(ii), torch::tensor(jj), o, &vg);
  auto h = InducedCoordsHost(in.poses.cpu(), in.disps.cpu(), in.intr.cpu(), torch::tensor(ii), torch::tensor(jj), o,
                             &vh);
  EXPECT_TRUE(torch::allclose(g.cpu(), h, 1e-9, 1e-9));
  EXPECT_EQ(vg.cpu().ne(vh).sum().item<int64_t>(), 0);
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
