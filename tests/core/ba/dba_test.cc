// DBA layer on synthetic scenes with exact correspondences (convergence, moving object vs mask), plus a
// finite-difference check of one differentiable step.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/ba/dba.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace ba {
namespace {

using geo::Group;
const auto kD = torch::TensorOptions().dtype(torch::kFloat64);

struct Scene {
  torch::Tensor poses, disps, intrinsics, ii, jj;
};

// N frames looking at a smooth surface (depth 1.2-3 units) from small translations/rotations.
Scene MakeScene(int64_t n, int64_t h, int64_t w) {
  Scene s;
  auto xi = torch::zeros({1, n, 6}, kD);
  for (int64_t k = 0; k < n; ++k) {
    xi[0][k][0] = 0.12 * k;
    xi[0][k][1] = -0.04 * k;
    xi[0][k][2] = 0.03 * k;
    xi[0][k][3] = 0.02 * k;
    xi[0][k][4] = -0.03 * k;
    xi[0][k][5] = 0.01 * k;
  }
  s.poses = geo::Exp(Group::kSE3, xi);
  auto grid = geo::CoordsGrid(h, w, kD);
  auto u = grid.select(-1, 0) / w, v = grid.select(-1, 1) / h;
  auto base = 0.55 + 0.2 * torch::sin(3.0 * u) * torch::cos(2.0 * v) + 0.1 * u;
  s.disps = base.unsqueeze(0).unsqueeze(0).repeat({1, n, 1, 1}).clone();
  for (int64_t k = 0; k < n; ++k) s.disps[0][k] *= (1.0 + 0.05 * k);
  s.intrinsics = torch::tensor({w * 1.0, w * 1.0, w / 2.0, h / 2.0}, kD).view({1, 1, 4}).repeat({1, n, 1});
  std::vector<int64_t> ii, jj;
  for (int64_t a = 0; a < n; ++a)
    for (int64_t b = 0; b < n; ++b)
      if (a != b) {
        ii.push_back(a);
        jj.push_back(b);
      }
  s.ii = torch::tensor(ii, torch::kLong);
  s.jj = torch::tensor(jj, torch::kLong);
  return s;
}

double PoseError(const torch::Tensor& est, const torch::Tensor& gt) {
  auto rel = geo::Log(Group::kSE3, geo::Mul(Group::kSE3, est, geo::Inv(Group::kSE3, gt)));
  return rel.abs().max().item<double>();
}

struct Result {
  double pose_err, depth_err;
};

// Runs `steps` DBA steps from perturbed poses/depths; depth error over pixels where `measure` is 1.
Result Solve(const Scene& s, const torch::Tensor& target, const torch::Tensor& weight, const torch::Tensor& measure,
             int steps, const Options& opts) {
  torch::manual_seed(7);
  const int64_t n = s.poses.size(1);
  auto noise = 0.02 * torch::randn({1, n, 6}, kD);
  noise.slice(1, 0, opts.fixedp).zero_();
  auto poses = geo::Retr(Group::kSE3, s.poses, noise);
  auto disps = s.disps * (1.0 + 0.1 * torch::randn(s.disps.sizes(), kD)).clamp(0.7, 1.3);
  auto eta = torch::full(s.disps.sizes(), 1e-9, kD);
  for (int k = 0; k < steps; ++k) std::tie(poses, disps) = DenseBAStep(target, weight, eta, poses, disps, s.intrinsics, s.ii, s.jj, opts);
  auto rel = ((disps - s.disps).abs() / s.disps) * measure;
  return {PoseError(poses, s.poses), rel.max().item<double>()};
}

TEST(DenseBA, ConvergesToGroundTruthWithExactCorrespondences) {
  const int64_t n = 4, h = 12, w = 16;
  Scene s = MakeScene(n, h, w);
  auto target = geo::ProjectiveTransform(s.poses, s.disps, s.intrinsics, s.ii, s.jj).coords;
  auto weight = torch::ones_like(target);
  Options opts;
  opts.fixedp = 2;  // monocular: two fixed frames fix gauge and scale
  for (int steps : {1, 2, 4, 6}) {
    auto r = Solve(s, target, weight, torch::ones_like(s.disps), steps, opts);
    std::cout << "DBA steps " << steps << ": pose error " << r.pose_err << ", relative depth error " << r.depth_err
              << "\n";
    if (steps == 6) {
      EXPECT_LT(r.pose_err, 1e-4);
      EXPECT_LT(r.depth_err, 1e-3);
    }
  }
}

TEST(DenseBA, DynamicMaskRemovesMovingObject) {
  const int64_t n = 4, h = 12, w = 16;
  Scene s = MakeScene(n, h, w);
  auto target = geo::ProjectiveTransform(s.poses, s.disps, s.intrinsics, s.ii, s.jj).coords.clone();
  // A third of every frame (left columns) moves: its flow disagrees with the camera by (1.5, -1.0) px per edge.
  auto object = torch::zeros({1, n, h, w}, kD);
  object.slice(3, 0, w / 3).fill_(1.0);
  auto obj_e = object.index_select(1, s.ii).unsqueeze(-1);  // [1, E, h, w, 1]
  target = target + obj_e * torch::tensor({1.5, -1.0}, kD);
  auto logits = torch::zeros_like(target);
  Options opts;
  opts.fixedp = 2;
  opts.ep = 1e-3;  // DROID's 0.1 is tuned for ~3000-pixel maps; these have 192
  auto static_px = 1.0 - object;
  auto all_static = MaskedWeight(logits, torch::ones_like(target));
  auto masked = MaskedWeight(logits, 1.0 - obj_e.expand_as(target));
  auto bad = Solve(s, target, all_static, static_px, 10, opts);
  auto good = Solve(s, target, masked, static_px, 10, opts);
  std::cout << "moving object, M_d = 1 everywhere: pose error " << bad.pose_err << ", relative depth error (static px) "
            << bad.depth_err << "\n";
  std::cout << "moving object, M_d = 0 on the object: pose error " << good.pose_err
            << ", relative depth error (static px) " << good.depth_err << "\n";
  EXPECT_LT(good.pose_err, 1e-4);
  EXPECT_LT(good.depth_err, 1e-3);
  EXPECT_GT(bad.pose_err, 1e-3);
}

TEST(MotionOnlyBA, RecoversPosesWithKnownDepth) {
  Scene s = MakeScene(3, 10, 12);
  auto target = geo::ProjectiveTransform(s.poses, s.disps, s.intrinsics, s.ii, s.jj).coords;
  Options opts;
  opts.fixedp = 1;
  opts.ep = 1e-3;
  auto noise = 0.02 * torch::randn({1, 3, 6}, kD);
  noise.slice(1, 0, 1).zero_();
  auto poses = geo::Retr(Group::kSE3, s.poses, noise);
  for (int k = 0; k < 5; ++k) poses = MotionOnlyBAStep(target, torch::ones_like(target), poses, s.disps, s.intrinsics, s.ii, s.jj, opts);
  EXPECT_LT(PoseError(poses, s.poses), 1e-6);
}

// A batch whose pose system is not positive definite (no weight, no damping: S = 0) gets no step (DROID), and its
// failed factorisation does not leak into the other batch, which still converges (the Cholesky solve is two
// triangular solves after a checked-free factorisation; the failed batch's factor is replaced by the identity).
TEST(MotionOnlyBA, SingularBatchGetsNoStepAndTheOtherStillConverges) {
  Scene s = MakeScene(3, 10, 12);
  auto target = geo::ProjectiveTransform(s.poses, s.disps, s.intrinsics, s.ii, s.jj).coords;
  Options opts;
  opts.fixedp = 1;
  opts.ep = 0;
  opts.lm = 0;
  torch::manual_seed(3);
  auto noise = 0.02 * torch::randn({1, 3, 6}, kD);
  noise.slice(1, 0, 1).zero_();
  auto start = geo::Retr(Group::kSE3, s.poses, noise);
  auto two = [](const torch::Tensor& t) { return torch::cat({t, t}, 0); };
  auto weight = torch::cat({torch::zeros_like(target), torch::ones_like(target)}, 0);  // batch 0: S = 0
  auto poses = two(start);
  for (int k = 0; k < 5; ++k)
    poses = MotionOnlyBAStep(two(target), weight, poses, two(s.disps), two(s.intrinsics), s.ii, s.jj, opts);
  EXPECT_TRUE(torch::isfinite(poses).all().item<bool>());
  EXPECT_EQ((poses[0] - start[0]).abs().max().item<double>(), 0.0);
  EXPECT_LT(PoseError(poses.slice(0, 1, 2), s.poses), 1e-6);
}

TEST(DenseBA, OneStepMatchesFiniteDifferences) {
  const int64_t n = 3, h = 4, w = 5;
  Scene s = MakeScene(n, h, w);
  torch::manual_seed(3);
  auto target = (geo::ProjectiveTransform(s.poses, s.disps, s.intrinsics, s.ii, s.jj).coords +
                 0.3 * torch::randn({1, s.ii.size(0), h, w, 2}, kD)).detach();
  auto weight = (0.5 + 0.5 * torch::rand(target.sizes(), kD)).detach();
  auto eta = (1e-3 + 1e-3 * torch::rand(s.disps.sizes(), kD)).detach();
  Options opts;
  opts.fixedp = 1;
  auto gp = torch::randn({1, n, 6}, kD), gd = torch::randn(s.disps.sizes(), kD);
  auto loss = [&](const torch::Tensor& t, const torch::Tensor& wt, const torch::Tensor& et, const torch::Tensor& d,
                  const torch::Tensor& p) {
    auto out = DenseBAStep(t, wt, et, p, d, s.intrinsics, s.ii, s.jj, opts);
    return (gp * geo::Log(Group::kSE3, out.first)).sum() + (gd * out.second).sum();
  };
  auto t = target.clone().set_requires_grad(true), wt = weight.clone().set_requires_grad(true);
  auto et = eta.clone().set_requires_grad(true), d = s.disps.clone().set_requires_grad(true);
  auto p = s.poses.clone().set_requires_grad(true);
  loss(t, wt, et, d, p).backward();
  const double step = 1e-6;
  auto check = [&](const char* name, const torch::Tensor& x, const torch::Tensor& grad,
                   const std::function<double(const torch::Tensor&)>& f) {
    auto flat = x.detach().reshape(-1);
    double max_err = 0, max_g = 0;
    for (int64_t idx = 0; idx < flat.numel(); idx += std::max<int64_t>(1, flat.numel() / 25)) {
      auto xp = flat.clone(), xm = flat.clone();
      xp[idx] += step;
      xm[idx] -= step;
      const double num = (f(xp.view(x.sizes())) - f(xm.view(x.sizes()))) / (2 * step);
      max_err = std::max(max_err, std::abs(num - grad.reshape(-1)[idx].item<double>()));
      max_g = std::max(max_g, std::abs(num));
    }
    std::cout << "d loss / d " << name << ": max |numeric - autograd| = " << max_err << " (max |grad| " << max_g << ")\n";
    EXPECT_LT(max_err, 1e-5 * std::max(1.0, max_g)) << name;
  };
  torch::NoGradGuard ng;
  check("target", target, t.grad(), [&](const torch::Tensor& x) { return loss(x, weight, eta, s.disps, s.poses).item<double>(); });
  check("weight", weight, wt.grad(), [&](const torch::Tensor& x) { return loss(target, x, eta, s.disps, s.poses).item<double>(); });
  check("eta", eta, et.grad(), [&](const torch::Tensor& x) { return loss(target, weight, x, s.disps, s.poses).item<double>(); });
  check("disps", s.disps, d.grad(), [&](const torch::Tensor& x) { return loss(target, weight, eta, x, s.poses).item<double>(); });
  // Poses: tangent-space gradient vs differences along left perturbations Exp(+-h e_k) * T.
  auto tg = geo::TangentGrad(Group::kSE3, p.grad());
  check("poses (tangent)", torch::zeros({1, n, 6}, kD), tg, [&](const torch::Tensor& x) {
    return loss(target, weight, eta, s.disps, geo::Retr(Group::kSE3, s.poses, x)).item<double>();
  });
}

TEST(DenseBA, ValidatesOptionsAndShapes) {
  Scene s = MakeScene(2, 4, 5);
  auto target = torch::zeros({1, 2, 4, 5, 2}, kD);
  Options bad;
  bad.lm = -1;
  EXPECT_THROW(bad.Validate(), std::exception);
  EXPECT_THROW(DenseBAStep(target.slice(2, 0, 3), target, {}, s.poses, s.disps, s.intrinsics, s.ii, s.jj, Options{}),
               c10::Error);
  auto empty = torch::zeros({0}, torch::kLong);
  auto out = DenseBAStep(torch::zeros({1, 0, 4, 5, 2}, kD), torch::zeros({1, 0, 4, 5, 2}, kD), {}, s.poses, s.disps,
                         s.intrinsics, empty, empty, Options{});
  EXPECT_TRUE(out.second.equal(s.disps));
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
