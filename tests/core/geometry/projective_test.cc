// Tests of DROID's projective ops: proj(iproj(p)) = p, induced flow against an independent Eigen projection
// of a synthetic two-view scene, validity, and the analytic Jacobians Ji, Jj, Jz against finite differences.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <Eigen/Geometry>

#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace geo {
namespace {

using torch::Tensor;

torch::Device TestDevice() {
#ifdef D3FLOW_TEST_CUDA
  return torch::Device(torch::kCUDA);
#else
  return torch::Device(torch::kCPU);
#endif
}

class ProjectiveTest : public testing::Test {
 protected:
  void SetUp() override {
#ifdef D3FLOW_TEST_CUDA
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
#endif
    torch::manual_seed(3);
    opts_ = torch::TensorOptions().dtype(torch::kDouble).device(TestDevice());
  }
  // Two or three cameras looking down +z at a scene 2-6 m away; small relative motions.
  Tensor Poses(int64_t n) {
    auto xi = torch::randn({1, n, 6}, opts_) * 0.1;
    xi.select(1, 0).zero_();
    return Exp(Group::kSE3, xi);
  }
  torch::TensorOptions opts_;
};

TEST_F(ProjectiveTest, ProjOfIprojIsIdentity) {
  const int64_t h = 6, w = 9;
  auto disps = torch::rand({2, 3, h, w}, opts_) + 0.1;
  auto intr = torch::tensor({50.0, 55.0, 4.5, 3.0}, opts_).expand({2, 3, 4});
  auto X = Iproj(disps, intr);
  auto uv = Proj(X, intr);
  auto grid = CoordsGrid(h, w, opts_).expand({2, 3, h, w, 2});
  EXPECT_LT((uv - grid).abs().max().item<double>(), 1e-12);
  EXPECT_LT((X.select(-1, 3) - disps).abs().max().item<double>(), 1e-15);
}

TEST_F(ProjectiveTest, InducedFlowEqualsDirectProjection) {
  const int64_t h = 12, w = 16;
  const double fx = 40, fy = 42, cx = 7.5, cy = 5.5;
  auto depth = torch::rand({1, 2, h, w}, opts_) * 4.0 + 2.0;  // metres
  auto disps = 1.0 / depth;
  auto intr = torch::tensor({fx, fy, cx, cy}, opts_).expand({1, 2, 4});
  auto poses = Poses(2);  // T_cw
  auto ii = torch::tensor({0, 1}, torch::kLong), jj = torch::tensor({1, 0}, torch::kLong);
  auto [flow, valid] = InducedFlow(poses, disps, intr, ii, jj);
  ASSERT_EQ(flow.sizes(), (at::IntArrayRef{1, 2, h, w, 2}));
  // Independent reference: back-project with Eigen, world point, project into the other camera.
  auto pc = poses.to(torch::kCPU).contiguous();
  auto dc = depth.to(torch::kCPU).contiguous();
  auto fc = flow.to(torch::kCPU).contiguous();
  auto pose = [&](int64_t k) {
    auto a = pc[0][k];
    Eigen::Quaterniond q(a[6].item<double>(), a[3].item<double>(), a[4].item<double>(), a[5].item<double>());
    Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
    t.linear() = q.toRotationMatrix();
    t.translation() = Eigen::Vector3d(a[0].item<double>(), a[1].item<double>(), a[2].item<double>());
    return t;
  };
  double max_err = 0;
  for (int e = 0; e < 2; ++e) {
    int i = e == 0 ? 0 : 1, j = e == 0 ? 1 : 0;
    Eigen::Isometry3d t_ci_w = pose(i), t_cj_w = pose(j);
    auto acc = dc.accessor<double, 4>();
    auto facc = fc.accessor<double, 5>();
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u) {
        double z = acc[0][i][v][u];
        Eigen::Vector3d p_ci((u - cx) / fx * z, (v - cy) / fy * z, z);
        Eigen::Vector3d p_cj = t_cj_w * (t_ci_w.inverse() * p_ci);
        double uj = fx * p_cj.x() / p_cj.z() + cx, vj = fy * p_cj.y() / p_cj.z() + cy;
        max_err = std::max(max_err, std::abs(facc[0][e][v][u][0] - (uj - u)));
        max_err = std::max(max_err, std::abs(facc[0][e][v][u][1] - (vj - v)));
      }
  }
  EXPECT_LT(max_err, 1e-9);
  EXPECT_EQ(valid.sum().item<double>(), 2.0 * h * w);
}

TEST_F(ProjectiveTest, PointsBehindTheCameraAreInvalid) {
  auto disps = torch::full({1, 2, 2, 2}, 1.0, opts_);  // 1 m in front of camera 0
  auto intr = torch::tensor({10.0, 10.0, 1.0, 1.0}, opts_).expand({1, 2, 4});
  auto xi = torch::zeros({1, 2, 6}, opts_);
  xi[0][1][2] = -2.0;  // camera 1 origin moves 2 m forward past the points (T_cw translation -2 on z)
  auto poses = Exp(Group::kSE3, xi);
  auto r = ProjectiveTransform(poses, disps, intr, torch::tensor({0}), torch::tensor({1}));
  EXPECT_EQ(r.valid.sum().item<double>(), 0.0);
}

TEST_F(ProjectiveTest, JacobiansMatchFiniteDifferences) {
  const int64_t h = 3, w = 4;
  auto disps = torch::rand({1, 3, h, w}, opts_) * 0.3 + 0.2;
  auto intr = torch::tensor({30.0, 32.0, 1.5, 1.0}, opts_).expand({1, 3, 4}).contiguous();
  auto poses = Poses(3);
  auto ii = torch::tensor({0, 1, 2}, torch::kLong), jj = torch::tensor({1, 2, 0}, torch::kLong);
  auto r = ProjectiveTransform(poses, disps, intr, ii, jj, /*jacobian=*/true);
  ASSERT_EQ(r.Ji.sizes(), (at::IntArrayRef{1, 3, h, w, 2, 6}));
  ASSERT_EQ(r.Jz.sizes(), (at::IntArrayRef{1, 3, h, w, 2, 1}));
  const double eps = 1e-6;
  double err_i = 0, err_j = 0, err_z = 0;
  for (int e = 0; e < 3; ++e) {
    int64_t i = ii[e].item<int64_t>(), j = jj[e].item<int64_t>();
    for (int k = 0; k < 6; ++k) {
      for (int which = 0; which < 2; ++which) {
        int64_t frame = which == 0 ? i : j;
        auto coords_at = [&](double s) {
          auto d = torch::zeros({1, 3, 6}, opts_);
          d[0][frame][k] = s * eps;
          auto p = Retr(Group::kSE3, poses, d);
          return ProjectiveTransform(p, disps, intr, ii, jj).coords.select(1, e);
        };
        auto num = (coords_at(1) - coords_at(-1)) / (2 * eps);  // [1, h, w, 2]
        auto ana = (which == 0 ? r.Ji : r.Jj).select(1, e).select(-1, k);
        (which == 0 ? err_i : err_j) =
            std::max(which == 0 ? err_i : err_j, (num - ana).abs().max().item<double>());
      }
    }
    // Disparity: each pixel's coords depend only on its own disparity.
    auto coords_dz = [&](double s) {
      auto d = disps.clone();
      d.select(1, i).add_(s * eps);
      return ProjectiveTransform(poses, d, intr, ii, jj).coords.select(1, e);
    };
    auto num = (coords_dz(1) - coords_dz(-1)) / (2 * eps);
    err_z = std::max(err_z, (num - r.Jz.select(1, e).squeeze(-1)).abs().max().item<double>());
  }
  EXPECT_LT(err_i, 1e-6);
  EXPECT_LT(err_j, 1e-6);
  EXPECT_LT(err_z, 1e-6);
}

TEST_F(ProjectiveTest, AutogradThroughTransformMatchesJacobian) {
  // The tangent-space autograd of the coords w.r.t. the poses equals the analytic Jacobians.
  auto disps = torch::rand({1, 2, 2, 3}, opts_) * 0.3 + 0.2;
  auto intr = torch::tensor({30.0, 32.0, 1.0, 0.5}, opts_).expand({1, 2, 4}).contiguous();
  auto poses = Poses(2).detach().requires_grad_(true);
  auto ii = torch::tensor({0}), jj = torch::tensor({1});
  auto r = ProjectiveTransform(poses, disps, intr, ii, jj, true);
  auto c = torch::randn_like(r.coords);
  (r.coords * c).sum().backward();
  auto g = TangentGrad(Group::kSE3, poses.grad());  // [1, 2, 6]
  auto ji = (r.Ji * c.unsqueeze(-1)).sum({2, 3, 4}).squeeze(1);
  auto jjg = (r.Jj * c.unsqueeze(-1)).sum({2, 3, 4}).squeeze(1);
  EXPECT_LT((g.select(1, 0) - ji.detach()).abs().max().item<double>(), 1e-10);
  EXPECT_LT((g.select(1, 1) - jjg.detach()).abs().max().item<double>(), 1e-10);
}

TEST_F(ProjectiveTest, FloatWorksToo) {
  auto f = torch::TensorOptions().dtype(torch::kFloat).device(TestDevice());
  auto disps = torch::rand({1, 2, 4, 5}, f) + 0.2;
  auto intr = torch::tensor({20.0f, 20.0f, 2.0f, 1.5f}, f).expand({1, 2, 4});
  auto poses = Poses(2).to(torch::kFloat);
  auto r = ProjectiveTransform(poses, disps, intr, torch::tensor({0, 1}), torch::tensor({1, 0}), true);
  EXPECT_EQ(r.coords.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::isfinite(r.Ji).all().item<bool>());
  auto rd = ProjectiveTransform(poses.to(torch::kDouble), disps.to(torch::kDouble), intr.to(torch::kDouble),
                                torch::tensor({0, 1}), torch::tensor({1, 0}));
  EXPECT_LT((r.coords.to(torch::kDouble) - rd.coords).abs().max().item<double>(), 1e-3);
}

}  // namespace
}  // namespace geo
}  // namespace d3flow
