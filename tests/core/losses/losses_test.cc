// Tests of the self-supervised losses: SSIM, zero loss on a static pair, M_art, gradients vs finite differences.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "core/losses/losses.h"
#include "core/losses/photometric.h"
#include "core/losses/supervised.h"

namespace d3flow {
namespace losses {
namespace {

// Reflection index for a 1-pixel pad (numpy/torch 'reflect': -1 -> 1, n -> n-2).
int Reflect(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

TEST(Ssim, MatchesPerWindowFormula) {
  torch::manual_seed(1);
  const int H = 5, W = 6;
  at::Tensor a = torch::rand({1, 2, H, W}, torch::kFloat64), b = torch::rand({1, 2, H, W}, torch::kFloat64);
  at::Tensor s = Ssim3x3(a, b);
  const double c1 = 1e-4, c2 = 9e-4;
  auto A = a.accessor<double, 4>(), Bv = b.accessor<double, 4>();
  double max_err = 0;
  for (int c = 0; c < 2; ++c)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        double ma = 0, mb = 0, saa = 0, sbb = 0, sab = 0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const double va = A[0][c][Reflect(y + dy, H)][Reflect(x + dx, W)];
            const double vb = Bv[0][c][Reflect(y + dy, H)][Reflect(x + dx, W)];
            ma += va / 9, mb += vb / 9, saa += va * va / 9, sbb += vb * vb / 9, sab += va * vb / 9;
          }
        const double va = saa - ma * ma, vb = sbb - mb * mb, cov = sab - ma * mb;
        const double ref = (2 * ma * mb + c1) * (2 * cov + c2) / ((ma * ma + mb * mb + c1) * (va + vb + c2));
        max_err = std::max(max_err, std::abs(ref - s[0][c][y][x].item<double>()));
      }
  EXPECT_LT(max_err, 1e-12);
  EXPECT_NEAR(Ssim3x3(a, a).min().item<double>(), 1.0, 1e-12);
}

// A textured two-frame clip: frame 1 = frame 0, identity intrinsics-centred camera.
ClipInputs StaticPair(int H, int W, torch::Dtype dt) {
  ClipInputs c;
  at::Tensor img = torch::rand({1, 1, 3, H, W}, dt) * 255;
  c.images = torch::cat({img, img}, 1);
  c.prior_mask = torch::ones({1, 2, H, W}, dt);
  c.intrinsics = torch::tensor({double(W), double(W), (W - 1) / 2.0, (H - 1) / 2.0}, dt).view({1, 1, 4}).repeat({1, 2, 1});
  c.ii = torch::tensor({0, 1}, torch::kInt64);
  c.jj = torch::tensor({1, 0}, torch::kInt64);
  return c;
}

TEST(GeometricLoss, IdentityPoseOnStaticPairIsZero) {
  torch::manual_seed(2);
  const int H = 12, W = 16;
  ClipInputs c = StaticPair(H, W, torch::kFloat64);
  at::Tensor poses = geo::Identity(geo::Group::kSE3, {1, 2}, torch::dtype(torch::kFloat64));
  at::Tensor disps = 0.5 + torch::rand({1, 2, H, W}, torch::kFloat64);
  const double geo0 = GeometricPhotometricLoss(c, poses, disps, 0.85, true).item<double>();
  EXPECT_NEAR(geo0, 0.0, 1e-9);
  // A real motion on a textured image does not give zero.
  at::Tensor moved = geo::Exp(geo::Group::kSE3, torch::tensor({0.05, 0.0, 0.0, 0.0, 0.0, 0.0}, torch::kFloat64))
                         .view({1, 1, 7});
  at::Tensor poses2 = torch::cat({poses.slice(1, 0, 1), moved}, 1);
  EXPECT_GT(GeometricPhotometricLoss(c, poses2, disps, 0.85, true).item<double>(), 1e-3);
  // The full loss over 3 iterations of exact estimates is zero too (flow = static flow, masks = static).
  std::vector<Estimate> est(3);
  for (auto& e : est) {
    e.poses = poses, e.disps = disps;
    e.optical_flow = torch::zeros({1, 2, H, W, 2}, torch::kFloat64);
    e.mask_logits = torch::full({1, 2, H, W, 2}, 30.0, torch::kFloat64);
  }
  LossResult r = SelfSupervisedLoss(c, est, LossOptions{});
  EXPECT_NEAR(r.total.item<double>(), 0.0, 1e-9);
}

TEST(ArtificialMask, OneWhereFlowsAgreeZeroWhereTheyDisagree) {
  at::Tensor p_cam = torch::zeros({1, 1, 2, 3, 2});
  at::Tensor off = torch::tensor({0.0f, 0.3f, 0.49f, 0.51f, 0.7f, 3.0f}).view({1, 1, 2, 3});
  at::Tensor p_flow = p_cam + torch::stack({off * 0.6, off * 0.8}, -1);  // |offset| = off
  at::Tensor m = ArtificialMask(p_cam, p_flow, 0.5);
  at::Tensor expect = torch::tensor({1.f, 1.f, 1.f, 0.f, 0.f, 0.f}).view({1, 1, 2, 3});
  EXPECT_TRUE(torch::equal(m, expect)) << m;
  EXPECT_FALSE(m.requires_grad());
}

TEST(ArtificialMask, FromInducedFlowAndADynamicRegion) {
  // The mask built inside SelfSupervisedLoss: F_o = F_s except a block moved by 2 px -> M_art 0 only there.
  torch::manual_seed(3);
  const int H = 8, W = 10;
  ClipInputs c = StaticPair(H, W, torch::kFloat64);
  at::Tensor poses = geo::Identity(geo::Group::kSE3, {1, 2}, torch::dtype(torch::kFloat64));
  at::Tensor disps = torch::ones({1, 2, H, W}, torch::kFloat64);
  at::Tensor fs = std::get<0>(geo::InducedFlow(poses, disps, c.intrinsics, c.ii, c.jj));
  at::Tensor fo = fs.clone();
  fo.slice(2, 2, 5).slice(3, 3, 6).select(4, 0).add_(2.0);
  at::Tensor grid = geo::CoordsGrid(H, W, fs.options());
  at::Tensor m = ArtificialMask(grid + fs, grid + fo, 0.5);
  EXPECT_EQ(m.sum().item<double>(), 2 * H * W - 2 * 9);  // the block moved in both edges
  EXPECT_EQ(m.slice(2, 2, 5).slice(3, 3, 6).select(1, 0).sum().item<double>(), 0.0);
}

TEST(ArtificialMask, FromAResidualWithAbsoluteAndMedianThresholds) {
  // Edge 0: small residuals and one large (4 px); edge 1: every residual large (a loose rigid fit), one outlier.
  at::Tensor mag =
      torch::tensor({0.1f, 0.2f, 0.3f, 4.0f, 0.2f, 0.25f, 2.0f, 2.2f, 2.4f, 9.0f, 2.1f, 2.3f}).view({1, 2, 2, 3});
  at::Tensor r = torch::stack({mag * 0.8, mag * -0.6}, -1);  // |r| = mag
  at::Tensor a = ResidualArtificialMask(r, 0.5, 0.0);
  const at::Tensor a_expect =
      torch::tensor({1.f, 1.f, 1.f, 0.f, 1.f, 1.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f}).view({1, 2, 2, 3});
  EXPECT_TRUE(torch::equal(a, a_expect)) << a;
  // Median factor 2: edge 0's median is 0.2 (threshold stays 0.5), edge 1's lower median 2.2 -> 4.4 (torch's median
  // of an even count is the lower of the two middle values): only the outlier stays dynamic there.
  at::Tensor m = ResidualArtificialMask(r, 0.5, 2.0);
  const at::Tensor m_expect =
      torch::tensor({1.f, 1.f, 1.f, 0.f, 1.f, 1.f, 1.f, 1.f, 1.f, 0.f, 1.f, 1.f}).view({1, 2, 2, 3});
  EXPECT_TRUE(torch::equal(m, m_expect)) << m;
  EXPECT_FALSE(m.requires_grad());
  EXPECT_THROW(ResidualArtificialMask(mag, 0.5, 0.0), std::exception);  // not [B, E, H, W, 2]
  EXPECT_EQ(ParseArtSource("target"), LossOptions::ArtSource::kTarget);
  EXPECT_THROW(ParseArtSource("gt"), std::exception);
}

TEST(ArtificialMask, FromTheTargetInsideTheLoss) {
  // --art-source target: M_art is built from |T - F_s| (the 1/8-grid target against the DBA's static flow), not from
  // F_d; the art term is then the BCE of the mask against that M_art. T - F_s = 1 px of the 1/8 grid (8 px) on the
  // left 8x8 cell of edge 0, 0 elsewhere: with logits 0 the BCE is log 2 whatever M_art is, so the logits say
  // "static" (+4) everywhere and the BCE counts the pixels M_art marks dynamic.
  const int H = 8, W = 16;
  ClipInputs c = StaticPair(H, W, torch::kFloat64);
  std::vector<Estimate> est(1);
  est[0].poses = geo::Identity(geo::Group::kSE3, {1, 2}, torch::dtype(torch::kFloat64));
  est[0].disps = torch::ones({1, 2, H, W}, torch::kFloat64);
  est[0].optical_flow = torch::zeros({1, 2, H, W, 2}, torch::kFloat64);
  est[0].dynamic_flow = torch::zeros({1, 2, H, W, 2}, torch::kFloat64);  // F_d = 0: M_art from F_d is all static
  est[0].mask_logits = torch::full({1, 2, H, W, 1}, 4.0, torch::kFloat64);
  est[0].static_flow8 = torch::zeros({1, 2, H / 8, W / 8, 2}, torch::kFloat64);
  est[0].target_flow8 = est[0].static_flow8.clone();
  est[0].target_flow8.select(1, 0).select(2, 0).select(-1, 0).fill_(1.0);  // edge 0, cell column 0
  LossOptions o;
  o.variant = Variant::kDualFlow;
  const double from_fd = SelfSupervisedLoss(c, est, o).terms["art_mask"].item<double>();
  EXPECT_NEAR(from_fd, std::log1p(std::exp(-4.0)), 1e-9);  // every pixel static, logit +4
  o.art_source = LossOptions::ArtSource::kTarget;
  // The residual the loss sees: the bilinear upsampling of that 1/8 field, brute force through the same function.
  const at::Tensor res = UpsampleFlow8(est[0].target_flow8, H, W) - UpsampleFlow8(est[0].static_flow8, H, W);
  const at::Tensor m_art = ResidualArtificialMask(res, o.art_threshold_px, 0.0);  // [1, 2, H, W]
  const double dyn = 1.0 - m_art.mean().item<double>();
  ASSERT_GT(dyn, 0.1);
  ASSERT_LT(dyn, 0.5);
  EXPECT_EQ(m_art.select(1, 1).min().item<double>(), 1.0);  // edge 1 has no residual
  const double from_t = SelfSupervisedLoss(c, est, o).terms["art_mask"].item<double>();
  // BCE(logit 4, target 1) = log(1 + e^-4), BCE(logit 4, target 0) = log(1 + e^4).
  EXPECT_NEAR(from_t, (1.0 - dyn) * std::log1p(std::exp(-4.0)) + dyn * std::log1p(std::exp(4.0)), 1e-9);
  // Without the 1/8 diagnostics the estimate falls back to F_d.
  est[0].target_flow8 = at::Tensor();
  EXPECT_NEAR(SelfSupervisedLoss(c, est, o).terms["art_mask"].item<double>(), from_fd, 1e-12);
  o.art_median_factor = -1;
  EXPECT_THROW(o.Validate(), std::exception);
}

// Central differences of a scalar function of x at a few entries vs autograd (double).
void CheckGradient(const std::function<at::Tensor(const at::Tensor&)>& f, at::Tensor x, int entries) {
  x = x.detach().clone().requires_grad_(true);
  at::Tensor y = f(x);
  at::Tensor g = torch::autograd::grad({y}, {x})[0].reshape({-1});
  at::Tensor flat = x.detach().reshape({-1});
  const double h = 1e-6;
  double max_rel = 0;
  for (int k = 0; k < entries; ++k) {
    const int64_t idx = (k * 7919) % flat.numel();
    at::Tensor xp = flat.clone(), xm = flat.clone();
    xp[idx] += h, xm[idx] -= h;
    const double fd = (f(xp.view(x.sizes())).item<double>() - f(xm.view(x.sizes())).item<double>()) / (2 * h);
    const double an = g[idx].item<double>();
    max_rel = std::max(max_rel, std::abs(fd - an) / std::max(1e-6, std::abs(fd) + std::abs(an)));
  }
  EXPECT_LT(max_rel, 1e-4);
}

TEST(Gradients, GeometricLossMatchesFiniteDifferencesInDepth) {
  torch::manual_seed(4);
  const int H = 6, W = 7;
  ClipInputs c = StaticPair(H, W, torch::kFloat64);
  c.images.select(1, 1).copy_(torch::rand({1, 3, H, W}, torch::kFloat64) * 255);  // a different second frame
  at::Tensor motion = geo::Exp(geo::Group::kSE3, torch::tensor({0.02, -0.01, 0.0, 0.01, 0.0, 0.0}, torch::kFloat64));
  at::Tensor poses = torch::cat({geo::Identity(geo::Group::kSE3, {1, 1}, torch::dtype(torch::kFloat64)),
                                 motion.view({1, 1, 7})}, 1);
  // The prior weights the loss but is a constant; use a non-trivial one.
  c.prior_mask.select(2, 0).zero_();
  auto f = [&](const at::Tensor& d) { return GeometricPhotometricLoss(c, poses, d, 0.85, true).sum(); };
  CheckGradient(f, 0.6 + 0.5 * torch::rand({1, 2, H, W}, torch::kFloat64), 40);
}

TEST(Gradients, FlowLossMatchesFiniteDifferences) {
  torch::manual_seed(5);
  const int H = 6, W = 7;
  ClipInputs c = StaticPair(H, W, torch::kFloat64);
  c.images.select(1, 1).copy_(torch::rand({1, 3, H, W}, torch::kFloat64) * 255);
  auto f = [&](const at::Tensor& fl) { return FlowPhotometricLoss(c, fl).sum(); };
  CheckGradient(f, 0.3 * torch::rand({1, 2, H, W, 2}, torch::kFloat64) + 0.05, 40);
}

TEST(Variants, StaticFlowIgnoresMasksAndDualFlowUsesArtificialMask) {
  torch::manual_seed(6);
  const int H = 8, W = 8;
  ClipInputs c = StaticPair(H, W, torch::kFloat32);
  std::vector<Estimate> est(1);
  est[0].poses = geo::Identity(geo::Group::kSE3, {1, 2}, torch::dtype(torch::kFloat32));
  est[0].disps = torch::ones({1, 2, H, W});
  est[0].optical_flow = torch::zeros({1, 2, H, W, 2});
  est[0].mask_logits = torch::zeros({1, 2, H, W, 2});  // M_d = 0.5 everywhere: BCE = log 2
  LossOptions o;
  o.variant = Variant::kStaticFlow;
  EXPECT_NEAR(SelfSupervisedLoss(c, est, o).total.item<double>(), 0.0, 1e-5);
  o.variant = Variant::kDualFlow;
  EXPECT_NEAR(SelfSupervisedLoss(c, est, o).total.item<double>(), 0.05 * std::log(2.0), 1e-5);
  o.variant = Variant::kDualFlowPrior;
  LossResult r = SelfSupervisedLoss(c, est, o);
  EXPECT_NEAR(r.total.item<double>(), 0.1 * std::log(2.0), 1e-5);
  EXPECT_NEAR(r.terms["prior_mask"].item<double>(), std::log(2.0), 1e-5);
  // gamma weighting: two identical iterations weigh 0.9 + 1.
  est.push_back(est[0]);
  EXPECT_NEAR(SelfSupervisedLoss(c, est, o).total.item<double>(), 1.9 * 0.1 * std::log(2.0), 1e-5);
  o.gamma = 0;
  EXPECT_THROW(o.Validate(), std::exception);
}

TEST(TargetLoss, UpsampledTargetFlowOfAShiftedPairAndItsGradient) {
  // Frame 1 = frame 0 shifted right by 8 px (a smooth image, so the bilinear warp is nearly exact inside):
  // the right target flow (1 px of the 1/8 grid along x for edge 0 -> 1, -1 for 1 -> 0) scores lower than none.
  const int H = 32, W = 48;
  auto xs = torch::arange(W, torch::kFloat64).view({1, W}).expand({H, W});
  auto ys = torch::arange(H, torch::kFloat64).view({H, 1}).expand({H, W});
  auto pattern = [&](double dx) {
    auto v = 127.0 + 60.0 * torch::sin((xs - dx) * 0.21) + 50.0 * torch::cos(ys * 0.17 + (xs - dx) * 0.05);
    return v.unsqueeze(0).expand({3, H, W}).unsqueeze(0);  // [1, 3, H, W]
  };
  ClipInputs c = StaticPair(H, W, torch::kFloat64);
  c.images = torch::stack({pattern(0.0), pattern(8.0)}, 1);  // [1, 2, 3, H, W]
  // UpsampleFlow8: a constant 1/8-grid flow becomes 8x that flow at every pixel.
  auto right = torch::zeros({1, 2, H / 8, W / 8, 2}, torch::kFloat64);
  right.select(-1, 0).select(1, 0).fill_(1.0);
  right.select(-1, 0).select(1, 1).fill_(-1.0);
  auto up = UpsampleFlow8(right, H, W);
  ASSERT_EQ(up.sizes(), (at::IntArrayRef{1, 2, H, W, 2}));
  EXPECT_NEAR(up.select(1, 0).select(-1, 0).min().item<double>(), 8.0, 1e-9);
  EXPECT_NEAR(up.select(1, 1).select(-1, 0).max().item<double>(), -8.0, 1e-9);
  EXPECT_THROW(UpsampleFlow8(right, H, W + 8), std::exception);
  std::vector<Estimate> est(1);
  est[0].poses = geo::Identity(geo::Group::kSE3, {1, 2}, torch::dtype(torch::kFloat64));
  est[0].disps = torch::ones({1, 2, H, W}, torch::kFloat64);
  est[0].optical_flow = torch::zeros({1, 2, H, W, 2}, torch::kFloat64);
  est[0].mask_logits = torch::zeros({1, 2, H, W, 2}, torch::kFloat64);
  LossOptions o;
  const double base = SelfSupervisedLoss(c, est, o).total.item<double>();
  EXPECT_FALSE(SelfSupervisedLoss(c, est, o).terms.count("target"));  // w_target = 0: no term
  auto zero = torch::zeros_like(right).requires_grad_(true);
  est[0].target_flow8 = right;
  EXPECT_NEAR(SelfSupervisedLoss(c, est, o).total.item<double>(), base, 1e-12);  // still off at w_target = 0
  o.w_target = 2.0;
  LossResult good = SelfSupervisedLoss(c, est, o);
  est[0].target_flow8 = zero;
  LossResult none = SelfSupervisedLoss(c, est, o);
  ASSERT_TRUE(good.terms.count("target") && none.terms.count("target"));
  EXPECT_LT(good.terms["target"].item<double>(), 0.25 * none.terms["target"].item<double>());
  EXPECT_NEAR(none.total.item<double>() - base, 2.0 * none.terms["target"].item<double>(), 1e-9);
  none.total.backward();
  ASSERT_TRUE(zero.grad().defined());
  EXPECT_GT(zero.grad().abs().sum().item<double>(), 0.0);  // the gradient reaches the target flow
  o.w_target = -1;
  EXPECT_THROW(o.Validate(), std::exception);
}

TEST(Supervised, ZeroAtGroundTruthPositiveOtherwise) {
  torch::manual_seed(7);
  const int H = 6, W = 8;
  GroundTruth gt;
  at::Tensor xi = 0.05 * torch::randn({1, 3, 6}, torch::kFloat64);
  gt.poses = geo::Exp(geo::Group::kSE3, xi);
  gt.disps = 0.5 + torch::rand({1, 3, H, W}, torch::kFloat64);
  gt.intrinsics = torch::tensor({8.0, 8.0, 3.5, 2.5}, torch::kFloat64).view({1, 1, 4}).repeat({1, 3, 1});
  at::Tensor ii = torch::tensor({0, 1, 1, 2}), jj = torch::tensor({1, 0, 2, 1});
  std::vector<SupervisedEstimate> est{{gt.poses, gt.disps, at::Tensor()}};
  EXPECT_NEAR(SupervisedLoss(gt, est, ii, jj, {}).total.item<double>(), 0.0, 1e-7);
  est[0].poses = geo::Exp(geo::Group::kSE3, xi + 0.02);
  EXPECT_GT(SupervisedLoss(gt, est, ii, jj, {}).total.item<double>(), 1e-3);
}

}  // namespace
}  // namespace losses
}  // namespace d3flow
