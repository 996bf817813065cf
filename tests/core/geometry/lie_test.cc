// Property and gradient tests for SE3/Sim3 tensors over {SE3, Sim3} x {float, double} (CPU, or CUDA when
// compiled with D3FLOW_TEST_CUDA): group axioms, exp/log near 0 and pi, adjoint, action vs 4x4 matrices,
// and autograd tangent gradients against central finite differences.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <functional>

#include "core/geometry/lie.h"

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

struct Param {
  Group group;
  torch::ScalarType dtype;
};
std::string ParamName(const testing::TestParamInfo<Param>& info) {
  return std::string(info.param.group == Group::kSE3 ? "SE3" : "Sim3") +
         (info.param.dtype == torch::kDouble ? "_double" : "_float");
}

class LieTest : public testing::TestWithParam<Param> {
 protected:
  void SetUp() override {
#ifdef D3FLOW_TEST_CUDA
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
#endif
    torch::manual_seed(7);
    g_ = GetParam().group;
    opts_ = torch::TensorOptions().dtype(GetParam().dtype).device(TestDevice());
    tol_ = GetParam().dtype == torch::kDouble ? 1e-9 : 2e-4;
  }
  // Random tangent vectors with rotation angle up to max_angle and moderate translation/scale.
  Tensor RandomTangent(int64_t n, double max_angle = 3.0) {
    auto d = TangentDim(g_);
    auto xi = torch::randn({n, d}, torch::kDouble);
    auto w = xi.narrow(-1, 3, 3);
    auto ang = torch::rand({n, 1}, torch::kDouble) * max_angle;
    xi.narrow(-1, 3, 3).copy_(w / w.norm(2, -1, true) * ang);
    if (g_ == Group::kSim3) xi.narrow(-1, 6, 1).mul_(0.3);
    return xi.to(opts_);
  }
  Tensor Random(int64_t n) { return Exp(g_, RandomTangent(n)); }
  double MaxDiff(const Tensor& a, const Tensor& b) { return (a - b).abs().max().item<double>(); }

  Group g_;
  torch::TensorOptions opts_;
  double tol_;
};

TEST_P(LieTest, ExpLogRoundTrip) {
  auto xi = RandomTangent(64, 3.0);
  EXPECT_LT(MaxDiff(Log(g_, Exp(g_, xi)), xi), 50 * tol_);
  auto x = Random(64);
  EXPECT_LT(MaxDiff(ToMatrix(g_, Exp(g_, Log(g_, x))), ToMatrix(g_, x)), 50 * tol_);
}

TEST_P(LieTest, NearZeroAndPi) {
  const double pi = std::acos(-1.0);
  std::vector<double> angles = {0.0, 1e-12, 1e-8, 1e-5, 9.99e-4, 1.001e-3, 1e-2, 0.5, pi - 1e-3, pi - 1e-6, pi};
  if (GetParam().dtype == torch::kFloat) angles = {0.0, 1e-8, 1e-5, 1e-3, 1e-2, 0.5, pi - 1e-2, pi - 1e-3};
  for (double a : angles) {
    auto xi = torch::zeros({1, TangentDim(g_)}, torch::kDouble);
    xi[0][0] = 0.3;
    xi[0][1] = -0.2;
    xi[0][2] = 0.5;
    auto axis = torch::tensor({1.0, -2.0, 0.5}, torch::kDouble);
    xi[0].narrow(0, 3, 3).copy_(axis / axis.norm() * a);
    if (g_ == Group::kSim3) xi[0][6] = 0.1;
    xi = xi.to(opts_);
    auto x = Exp(g_, xi);
    auto back = Log(g_, x);
    ASSERT_TRUE(torch::isfinite(back).all().item<bool>()) << "angle " << a;
    // At exactly pi the axis sign is ambiguous: compare the group elements, which are unique.
    EXPECT_LT(MaxDiff(ToMatrix(g_, Exp(g_, back)), ToMatrix(g_, x)), 20 * tol_) << "angle " << a;
    if (a < pi - 1e-4) {
      EXPECT_LT(MaxDiff(back, xi), 100 * tol_) << "angle " << a;
    }
    // Exp(xi) must agree with the 4x4 matrix exponential of the hat matrix.
    auto xd = xi.to(torch::kDouble).cpu();
    auto hat = torch::zeros({4, 4}, torch::kDouble);
    auto w = xd[0].narrow(0, 3, 3);
    hat[0][1] = -w[2];
    hat[0][2] = w[1];
    hat[1][0] = w[2];
    hat[1][2] = -w[0];
    hat[2][0] = -w[1];
    hat[2][1] = w[0];
    if (g_ == Group::kSim3) hat.narrow(0, 0, 3).narrow(1, 0, 3).add_(torch::eye(3, torch::kDouble) * xd[0][6]);
    hat.narrow(0, 0, 3).select(1, 3).copy_(xd[0].narrow(0, 0, 3));
    auto ref = torch::matrix_exp(hat);
    EXPECT_LT(MaxDiff(ToMatrix(g_, x)[0].to(torch::kDouble).cpu(), ref), 20 * tol_) << "angle " << a;
  }
}

TEST_P(LieTest, InverseAndIdentity) {
  auto x = Random(32);
  auto e = Mul(g_, x, Inv(g_, x));
  auto id = Identity(g_, {32}, opts_);
  EXPECT_LT(MaxDiff(ToMatrix(g_, e), ToMatrix(g_, id)), 10 * tol_);
  EXPECT_LT(MaxDiff(ToMatrix(g_, Mul(g_, Inv(g_, x), x)), ToMatrix(g_, id)), 10 * tol_);
  EXPECT_LT(MaxDiff(Log(g_, id), torch::zeros({32, TangentDim(g_)}, opts_)), tol_);
}

TEST_P(LieTest, ComposeMatchesMatrices) {
  auto x = Random(16), y = Random(16);
  auto lhs = ToMatrix(g_, Mul(g_, x, y));
  auto rhs = torch::matmul(ToMatrix(g_, x), ToMatrix(g_, y));
  EXPECT_LT(MaxDiff(lhs, rhs), 10 * tol_);
  EXPECT_LT(MaxDiff(ToMatrix(g_, FromMatrix(g_, ToMatrix(g_, x))), ToMatrix(g_, x)), 20 * tol_);
}

TEST_P(LieTest, ActMatchesMatrixProduct) {
  auto x = Random(16);
  auto p = torch::randn({16, 3}, opts_);
  auto m = ToMatrix(g_, x);
  auto ph = torch::cat({p, torch::ones({16, 1}, opts_)}, -1);
  auto ref = torch::matmul(m, ph.unsqueeze(-1)).squeeze(-1);
  EXPECT_LT(MaxDiff(Act(g_, x, p), ref.narrow(-1, 0, 3)), 10 * tol_);
  auto P = torch::randn({16, 4}, opts_);
  EXPECT_LT(MaxDiff(Act4(g_, x, P), torch::matmul(m, P.unsqueeze(-1)).squeeze(-1)), 10 * tol_);
  // Broadcasting a pose over many points.
  auto many = torch::randn({16, 5, 3}, opts_);
  auto out = Act(g_, x.unsqueeze(1), many);
  EXPECT_EQ(out.sizes(), many.sizes());
  EXPECT_LT(MaxDiff(out.select(1, 2), Act(g_, x, many.select(1, 2))), 10 * tol_);
}

TEST_P(LieTest, AdjointProperty) {
  auto x = Random(16);
  auto xi = RandomTangent(16, 1.0) * 0.5;
  // Exp(Adj(X) xi) = X Exp(xi) X^-1
  auto lhs = ToMatrix(g_, Exp(g_, Adj(g_, x, xi)));
  auto rhs = ToMatrix(g_, Mul(g_, Mul(g_, x, Exp(g_, xi)), Inv(g_, x)));
  EXPECT_LT(MaxDiff(lhs, rhs), 20 * tol_);
  // Adj as a matrix, and AdjT as its transpose.
  auto am = AdjMatrix(g_, x);
  EXPECT_LT(MaxDiff(Adj(g_, x, xi), torch::matmul(am, xi.unsqueeze(-1)).squeeze(-1)), 20 * tol_);
  EXPECT_LT(MaxDiff(AdjT(g_, x, xi), torch::matmul(am.transpose(-1, -2), xi.unsqueeze(-1)).squeeze(-1)), 20 * tol_);
  // ad(a) b = -ad(b) a (Lie bracket antisymmetry) and Adj(Exp(a)) = exp(ad(a)).
  auto a = RandomTangent(4, 1.0), b = RandomTangent(4, 1.0);
  auto ab = torch::matmul(ad(g_, a), b.unsqueeze(-1)).squeeze(-1);
  auto ba = torch::matmul(ad(g_, b), a.unsqueeze(-1)).squeeze(-1);
  EXPECT_LT(MaxDiff(ab, -ba), 10 * tol_);
  EXPECT_LT(MaxDiff(AdjMatrix(g_, Exp(g_, a)).to(torch::kDouble).cpu(),
                    torch::matrix_exp(ad(g_, a).to(torch::kDouble).cpu())),
            50 * tol_);
}

TEST_P(LieTest, InterpolateEndpointsAndMidpoint) {
  auto x = Random(8), y = Random(8);
  auto zero = torch::zeros({8}, opts_), one = torch::ones({8}, opts_), half = torch::full({8}, 0.5, opts_);
  EXPECT_LT(MaxDiff(ToMatrix(g_, Interpolate(g_, x, y, zero)), ToMatrix(g_, x)), 10 * tol_);
  EXPECT_LT(MaxDiff(ToMatrix(g_, Interpolate(g_, x, y, one)), ToMatrix(g_, y)), 100 * tol_);
  auto mid = Interpolate(g_, x, y, half);
  auto d1 = Log(g_, Mul(g_, mid, Inv(g_, x)));
  auto d2 = Log(g_, Mul(g_, y, Inv(g_, mid)));
  EXPECT_LT(MaxDiff(d1, d2), 100 * tol_);
}

TEST_P(LieTest, RejectsBadShapes) {
  EXPECT_THROW(Exp(g_, torch::zeros({3, 5}, opts_)), c10::Error);
  EXPECT_THROW(Log(g_, torch::zeros({3, 6}, opts_)), c10::Error);
  EXPECT_THROW(Act(g_, Random(2), torch::zeros({2, 4}, opts_)), c10::Error);
}

INSTANTIATE_TEST_SUITE_P(All, LieTest,
                         testing::Values(Param{Group::kSE3, torch::kDouble}, Param{Group::kSE3, torch::kFloat},
                                         Param{Group::kSim3, torch::kDouble}, Param{Group::kSim3, torch::kFloat}),
                         ParamName);

// ---- gradients vs central finite differences in the tangent space (double) --------------------------------

class LieGradTest : public testing::TestWithParam<Group> {
 protected:
  void SetUp() override {
#ifdef D3FLOW_TEST_CUDA
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
#endif
    torch::manual_seed(11);
    g_ = GetParam();
    opts_ = torch::TensorOptions().dtype(torch::kDouble).device(TestDevice());
  }
  Tensor RandomTangent(int64_t n, double scale = 1.0) {
    auto xi = torch::randn({n, TangentDim(g_)}, opts_) * scale;
    if (g_ == Group::kSim3) xi.narrow(-1, 6, 1).mul_(0.3);
    return xi;
  }
  // Inputs: group tensors (perturbed by retraction) and Euclidean tensors (perturbed additively).
  void CheckGradient(const std::function<Tensor(const std::vector<Tensor>&)>& f, std::vector<Tensor> inputs,
                     const std::vector<bool>& is_group, const char* what) {
    for (auto& t : inputs) t = t.detach().clone().requires_grad_(true);
    auto loss = f(inputs);
    loss.backward();
    const double eps = 1e-6;
    for (size_t k = 0; k < inputs.size(); ++k) {
      auto base = inputs[k].detach();
      auto analytic = is_group[k] ? TangentGrad(g_, inputs[k].grad()) : inputs[k].grad();
      ASSERT_TRUE(analytic.defined()) << what << ": no gradient for input " << k;
      auto flat_n = analytic.numel();
      auto numeric = torch::zeros({flat_n}, opts_);
      auto dims = analytic.sizes().vec();
      for (int64_t e = 0; e < flat_n; ++e) {
        auto delta = torch::zeros({flat_n}, opts_);
        delta[e] = eps;
        auto d = delta.view(dims);
        auto perturb = [&](double sign) {
          std::vector<Tensor> in;
          for (size_t m = 0; m < inputs.size(); ++m) in.push_back(inputs[m].detach());
          in[k] = is_group[k] ? Retr(g_, base, sign * d) : base + sign * d;
          torch::NoGradGuard ng;
          return f(in).item<double>();
        };
        numeric[e] = (perturb(1.0) - perturb(-1.0)) / (2 * eps);
      }
      auto a = analytic.reshape({-1});
      double err = (a - numeric).abs().max().item<double>();
      double scale = std::max(1.0, numeric.abs().max().item<double>());
      EXPECT_LE(err / scale, 1e-6) << what << ": input " << k << "\nanalytic " << a << "\nnumeric " << numeric;
    }
  }
  Group g_;
  torch::TensorOptions opts_;
};

TEST_P(LieGradTest, EachOperation) {
  auto w3 = [&](int64_t n, int64_t d) { return torch::randn({n, d}, opts_); };
  const int64_t n = 3;
  auto X = Exp(g_, RandomTangent(n)).detach(), Y = Exp(g_, RandomTangent(n)).detach();
  auto xi = RandomTangent(n);
  auto p = torch::randn({n, 3}, opts_), P = torch::randn({n, 4}, opts_), a = RandomTangent(n);
  auto c7 = w3(n, EmbeddedDim(g_)), c3 = w3(n, 3), c4 = w3(n, 4), ct = w3(n, TangentDim(g_));
  auto c44 = torch::randn({n, 4, 4}, opts_);
  // A group-valued output is read through Log so the loss is a smooth scalar of the element.
  CheckGradient([&](const std::vector<Tensor>& v) { return (Log(g_, Exp(g_, v[0])) * ct).sum(); }, {xi}, {false},
                "Log(Exp)");
  CheckGradient([&](const std::vector<Tensor>& v) { return (ToMatrix(g_, Exp(g_, v[0])) * c44).sum(); }, {xi},
                {false}, "ToMatrix(Exp)");
  CheckGradient([&](const std::vector<Tensor>& v) { return (Log(g_, v[0]) * ct).sum(); }, {X}, {true}, "Log");
  CheckGradient([&](const std::vector<Tensor>& v) { return (ToMatrix(g_, v[0]) * c44).sum(); }, {X}, {true},
                "ToMatrix");
  CheckGradient([&](const std::vector<Tensor>& v) { return (ToMatrix(g_, Inv(g_, v[0])) * c44).sum(); }, {X}, {true},
                "Inv");
  CheckGradient([&](const std::vector<Tensor>& v) { return (ToMatrix(g_, Mul(g_, v[0], v[1])) * c44).sum(); },
                {X, Y}, {true, true}, "Mul");
  CheckGradient([&](const std::vector<Tensor>& v) { return (Act(g_, v[0], v[1]) * c3).sum(); }, {X, p}, {true, false},
                "Act");
  CheckGradient([&](const std::vector<Tensor>& v) { return (Act4(g_, v[0], v[1]) * c4).sum(); }, {X, P},
                {true, false}, "Act4");
  CheckGradient([&](const std::vector<Tensor>& v) { return (Adj(g_, v[0], v[1]) * ct).sum(); }, {X, a}, {true, false},
                "Adj");
  CheckGradient([&](const std::vector<Tensor>& v) { return (AdjT(g_, v[0], v[1]) * ct).sum(); }, {X, a},
                {true, false}, "AdjT");
  CheckGradient([&](const std::vector<Tensor>& v) { return (ToMatrix(g_, Retr(g_, v[0], v[1])) * c44).sum(); },
                {X, xi}, {true, false}, "Retr");
  (void)c7;
}

TEST_P(LieGradTest, CompositeExpression) {
  const int64_t n = 2;
  auto X = Exp(g_, RandomTangent(n)).detach(), Y = Exp(g_, RandomTangent(n)).detach();
  auto xi = RandomTangent(n, 0.5);
  auto p = torch::randn({n, 4, 3}, opts_);
  auto ct = torch::randn({n, TangentDim(g_)}, opts_);
  auto cp = torch::randn({n, 4, 3}, opts_);
  auto f = [&](const std::vector<Tensor>& v) {
    auto rel = Mul(g_, v[1], Inv(g_, v[0]));                  // Y X^-1
    auto moved = Retr(g_, rel, v[2]);                          // Exp(xi) Y X^-1
    auto q = Act(g_, moved.unsqueeze(1), v[3]);               // broadcast over points
    auto z = Log(g_, Mul(g_, moved, v[0]));
    auto half = Interpolate(g_, v[0], v[1], torch::full({n}, 0.3, opts_));
    return (q * cp).sum() + (z * ct).sum() + (AdjT(g_, half, z) * ct).sum() + torch::sin(q).pow(2).sum();
  };
  CheckGradient(f, {X, Y, xi, p}, {true, true, false, false}, "composite");
}

INSTANTIATE_TEST_SUITE_P(All, LieGradTest, testing::Values(Group::kSE3, Group::kSim3),
                         [](const testing::TestParamInfo<Group>& i) {
                           return std::string(i.param == Group::kSE3 ? "SE3" : "Sim3");
                         });

TEST(LieGrad, GradientNearZeroAndPiIsFinite) {
#ifdef D3FLOW_TEST_CUDA
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
#endif
  const double pi = std::acos(-1.0);
  auto opts = torch::TensorOptions().dtype(torch::kDouble).device(TestDevice());
  for (double a : {0.0, 1e-9, 1e-4, pi - 1e-6}) {
    auto xi = torch::tensor({0.1, 0.2, 0.3, a, 0.0, 0.0}, opts).view({1, 6}).requires_grad_(true);
    auto loss = (Log(Group::kSE3, Exp(Group::kSE3, xi)) * torch::tensor({1.0, 2.0, 3.0, 4.0, 5.0, 6.0}, opts)).sum();
    loss.backward();
    ASSERT_TRUE(torch::isfinite(xi.grad()).all().item<bool>()) << "angle " << a;
    // d Log(Exp(xi)) / d xi = I away from the cut locus
    EXPECT_LT((xi.grad() - torch::tensor({1.0, 2.0, 3.0, 4.0, 5.0, 6.0}, opts)).abs().max().item<double>(), 1e-6)
        << "angle " << a;
  }
}

}  // namespace
}  // namespace geo
}  // namespace d3flow
