// The fused induced coordinates' arithmetic (core/ba/cuda/induced_coords.cuh) run on the host (ba::InducedCoordsHost)
// against geo::ProjectiveTransform on slam::FactorGraph's stacked layouts, and the argument checks of
// ba::InducedCoordsCuda (every build; the kernel itself: induced_coords_cuda_test.cc, label cuda).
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

TEST(InducedCoordsHost, MatchesProjectiveTransformOnFactorGraphLayouts) {
  const int64_t n = 5;
  for (auto dt : {at::kFloat, at::kDouble}) {
    const double rtol = dt == at::kFloat ? 1e-4 : 1e-9;
    for (auto hw : std::vector<std::pair<int64_t, int64_t>>{{7, 11}, {1, 1}, {30, 40}, {17, 263}}) {
      auto in = RandomInputs(n, hw.first, hw.second, dt, torch::kCPU, 7 + hw.first);
      for (const auto& el : EdgeLists(n)) {
        const auto& ii = el.first;
        const auto& jj = el.second;
        const std::string what = std::string(dt == at::kFloat ? "float" : "double") + " " +
                                 std::to_string(hw.first) + "x" + std::to_string(hw.second) + " E " +
                                 std::to_string(ii.size());
        auto ti = testref::Index(ii, torch::kCPU), tj = testref::Index(jj, torch::kCPU);
        at::Tensor v;
        if (ii.empty()) {  // FactorGraph returns before the transform; the function gives empty tensors
          auto c = InducedCoordsHost(in.poses, in.disps, in.intr, ti, tj, {}, &v);
          EXPECT_EQ(c.sizes(), (std::vector<int64_t>{0, hw.first, hw.second, 2})) << what;
          EXPECT_EQ(v.sizes(), (std::vector<int64_t>{0, hw.first, hw.second})) << what;
          continue;
        }
        InducedOptions o;
        o.stereo_self_edges = true;
        o.stereo_tx = -0.12;
        auto c = InducedCoordsHost(in.poses, in.disps, in.intr, ti, tj, o, &v);
        if (ii.size() > 4 && hw.first > 1) {  // the random poses put points behind the target camera
          EXPECT_GT(v.sum().item<double>(), 0) << what;
          EXPECT_LT(v.to(torch::kDouble).mean().item<double>(), 1) << what;
        }
        ExpectMatches(InducedLayout(in.poses, in.disps, in.intr, ii, jj, 0.12), c, v, rtol, what + " induced");
        for (bool tonly : {false, true}) {
          InducedOptions d;
          d.translation_only = tonly;
          auto cd = InducedCoordsHost(in.poses, in.disps, in.intr, ti, tj, d, &v);
          ExpectMatches(DistanceLayout(in.poses, in.disps, in.intr, ii, jj, tonly), cd, v, rtol,
                        what + (tonly ? " distance (translation)" : " distance (full)"));
        }
      }
    }
  }
}

TEST(InducedCoordsHost, IdentityEdgeIsThePixelGrid) {
  auto in = RandomInputs(2, 5, 9, at::kDouble, torch::kCPU, 3);
  in.disps.abs_().add_(0.1);  // in front of the camera
  at::Tensor v;
  auto c = InducedCoordsHost(in.poses, in.disps, in.intr, torch::tensor({1}), torch::tensor({1}), {}, &v);
  auto grid = geo::CoordsGrid(5, 9, in.disps.options());
  EXPECT_TRUE(torch::allclose(c[0], grid, 1e-9, 1e-9));
  EXPECT_TRUE(v.eq(1).all().item<bool>());
}

template <typename F>
std::string ErrorOf(F f) {
  try {
    f();
  } catch (const c10::Error& e) {
    return e.what_without_backtrace();
  }
  return "";
}

TEST(InducedCoordsCuda, RefusesCpuTensorsNamingTheArgument) {
  auto in = RandomInputs(3, 4, 6, at::kFloat, torch::kCPU, 1);
  auto ii = torch::tensor({0, 1}), jj = torch::tensor({1, 2});
  const auto msg = ErrorOf([&] { InducedCoordsCuda(in.poses, in.disps, in.intr, ii, jj, {}); });
  EXPECT_NE(msg.find("ba::InducedCoordsCuda: poses must be a CUDA tensor"), std::string::npos) << msg;
  if (torch::cuda::is_available()) {
    const auto m2 = ErrorOf([&] { InducedCoordsCuda(in.poses.cuda(), in.disps, in.intr, ii, jj, {}); });
    EXPECT_NE(m2.find("disps must be a CUDA tensor"), std::string::npos) << m2;
  }
}

TEST(InducedCoordsHost, ChecksNameTheArgument) {
  auto in = RandomInputs(3, 4, 6, at::kFloat, torch::kCPU, 1);
  auto ii = torch::tensor({0, 1}), jj = torch::tensor({1, 2});
  auto msg = ErrorOf([&] { InducedCoordsHost(in.poses.narrow(1, 0, 6), in.disps, in.intr, ii, jj, {}); });
  EXPECT_NE(msg.find("poses must be [N = 3, 7]"), std::string::npos) << msg;
  msg = ErrorOf([&] { InducedCoordsHost(in.poses, in.disps, in.intr.to(at::kDouble), ii, jj, {}); });
  EXPECT_NE(msg.find("intrinsics (Double) must have disps' dtype (Float)"), std::string::npos) << msg;
  msg = ErrorOf([&] { InducedCoordsHost(in.poses, in.disps, in.intr, ii, torch::tensor({1}), {}); });
  EXPECT_NE(msg.find("ii [2] and jj [1] must have the same length"), std::string::npos) << msg;
  msg = ErrorOf([&] { InducedCoordsHost(in.poses, in.disps, in.intr, ii.to(at::kFloat), jj, {}); });
  EXPECT_NE(msg.find("ii must be a 1-D integer tensor"), std::string::npos) << msg;
  msg = ErrorOf([&] { InducedCoordsHost(in.poses, in.disps, in.intr, ii, torch::tensor({1, 3}), {}); });
  EXPECT_NE(msg.find("jj outside [0, N = 3)"), std::string::npos) << msg;
  msg = ErrorOf([&] { InducedCoordsHost(in.poses, in.disps.unsqueeze(0), in.intr, ii, jj, {}); });
  EXPECT_NE(msg.find("disps must be [N, H, W]"), std::string::npos) << msg;
}

TEST(InducedCoordsKernel, AvailabilityMatchesTheBuild) {
#ifdef D3FLOW_HAVE_CUDA
  EXPECT_TRUE(HaveInducedCoordsKernel());
#else
  EXPECT_FALSE(HaveInducedCoordsKernel());
#endif
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
