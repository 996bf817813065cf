// SE(3) / Sim(3) tensor operations with tangent-space autograd (see lie.h for the conventions).
//
// Every public op is a torch::autograd::Function whose forward is plain tensor arithmetic (so it runs
// on any device and dtype) and whose backward returns left-perturbation (tangent) gradients for group
// arguments, padded with one zero to the storage size. Derivations, with delta the left perturbation:
//   Exp:   Exp(xi + dxi) = Exp(Jl(xi) dxi) Exp(xi)            -> g_xi = Jl(xi)^T g
//   Log:   Log(Exp(d) X) = Log(X) + Jl(Log X)^-1 d              -> g_X  = Jl^-T g
//   Inv:   (Exp(d) X)^-1 = Exp(-Adj(X^-1) d) X^-1               -> g_X  = -Adj(X^-1)^T g
//   Mul:   Exp(d) X Y -> g_X = g;   X Exp(d) Y = Exp(Adj(X) d) X Y -> g_Y = Adj(X)^T g
//   Act:   Exp(d) q = q + d_tau + d_omega x q (+ d_sigma q)     -> g_X = (g, q x g, q.g)
//   Adj:   Adj(Exp(d) X) a = b + ad(d) b = b - ad(b) d          -> g_X = -ad(b)^T g
//   AdjT:  Adj(Exp(d) X)^T a = b + Adj(X)^T ad(d)^T a           -> g_X = -ad(Adj(X) g)^T a
//   ToMatrix: M' = (I + d^) M                                   -> g_X = <G M^T, generators>
#include "core/geometry/lie.h"

#include <mutex>

#include <torch/torch.h>

#include <ATen/ExpandUtils.h>

namespace d3flow {
namespace geo {

void EnsureCudaLinalgLoaded(const at::Tensor& like) {
  if (!like.defined() || !like.is_cuda()) return;
  static std::once_flag once;
  std::call_once(once, [&] {
    const auto opt = like.options().dtype(at::kDouble);
    auto a = at::eye(2, opt) * 2.0;
    auto l = std::get<0>(at::linalg_cholesky_ex(a, /*upper=*/false, /*check_errors=*/false));
    auto x = at::cholesky_solve(at::ones({2, 1}, opt), l, /*upper=*/false) + at::linalg_solve(a, at::ones({2, 1}, opt));
    (void)x.sum().item<double>();  // the solve has run (and loaded the library) before anyone else goes on
  });
}

using torch::Tensor;
using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

namespace {

constexpr int kSeriesTerms = 40;   // series of ad(xi) / A: exact to rounding for |xi| <~ 2 pi
constexpr double kSmallAngle = 1e-3;  // Taylor branch threshold; coefficients are computed in float64

Group ToGroup(int64_t g) { return g == 0 ? Group::kSE3 : Group::kSim3; }
int64_t FromGroup(Group g) { return g == Group::kSE3 ? 0 : 1; }
const char* Name(Group g) { return g == Group::kSE3 ? "SE3" : "Sim3"; }

void CheckGroup(Group g, const Tensor& x, const char* what) {
  TORCH_CHECK(x.defined(), Name(g), ": ", what, " is undefined");
  TORCH_CHECK(x.dim() >= 1 && x.size(-1) == EmbeddedDim(g), Name(g), ": ", what, " must have last dimension ",
              EmbeddedDim(g), ", got shape ", x.sizes());
  TORCH_CHECK(x.is_floating_point(), Name(g), ": ", what, " must be floating point");
}
void CheckTangent(Group g, const Tensor& a, const char* what) {
  TORCH_CHECK(a.defined(), Name(g), ": ", what, " is undefined");
  TORCH_CHECK(a.dim() >= 1 && a.size(-1) == TangentDim(g), Name(g), ": ", what, " must have last dimension ",
              TangentDim(g), ", got shape ", a.sizes());
}
void CheckLast(const Tensor& a, int64_t n, const char* what) {
  TORCH_CHECK(a.defined() && a.dim() >= 1 && a.size(-1) == n, what, " must have last dimension ", n,
              ", got shape ", a.defined() ? a.sizes() : at::IntArrayRef{});
}
void CheckSame(const Tensor& a, const Tensor& b, const char* op) {
  TORCH_CHECK(a.device() == b.device(), op, ": tensors on different devices (", a.device(), " vs ", b.device(), ")");
  TORCH_CHECK(a.scalar_type() == b.scalar_type(), op, ": dtype mismatch (", a.scalar_type(), " vs ",
              b.scalar_type(), ")");
}

Tensor Sl(const Tensor& x, int64_t start, int64_t len) { return x.narrow(-1, start, len); }
Tensor Dot(const Tensor& a, const Tensor& b) { return (a * b).sum(-1, /*keepdim=*/true); }
Tensor Cross(const Tensor& a, const Tensor& b) {
  auto a0 = a.select(-1, 0), a1 = a.select(-1, 1), a2 = a.select(-1, 2);
  auto b0 = b.select(-1, 0), b1 = b.select(-1, 1), b2 = b.select(-1, 2);
  return torch::stack({a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0}, -1);
}
// [..., 3] -> [..., 3, 3] skew-symmetric matrix with Hat(a) b = a x b.
Tensor Hat(const Tensor& a) {
  auto x = a.select(-1, 0), y = a.select(-1, 1), z = a.select(-1, 2);
  auto o = torch::zeros_like(x);
  auto sizes = a.sizes().vec();
  sizes.back() = 3;
  sizes.push_back(3);
  return torch::stack({o, -z, y, z, o, -x, -y, x, o}, -1).reshape(sizes);
}
// torch::cat along the last dim after broadcasting the batch dims of all parts.
Tensor CatLast(std::vector<Tensor> parts) {
  at::DimVector batch(parts[0].sizes().begin(), parts[0].sizes().end() - 1);
  for (size_t i = 1; i < parts.size(); ++i) {
    auto sz = parts[i].sizes();
    batch = at::infer_size_dimvector(batch, sz.slice(0, sz.size() - 1));
  }
  for (auto& t : parts) {
    at::DimVector sz(batch);
    sz.push_back(t.size(-1));
    if (t.sizes() != at::IntArrayRef(sz)) t = t.expand(sz);
  }
  return torch::cat(parts, -1);
}
Tensor MatVec(const Tensor& m, const Tensor& v) { return torch::matmul(m, v.unsqueeze(-1)).squeeze(-1); }
Tensor Eye(int64_t n, const Tensor& like) { return torch::eye(n, like.options()); }

// ---- quaternion / SO(3) pieces --------------------------------------------------------------------------
Tensor QConj(const Tensor& q) { return torch::cat({-Sl(q, 0, 3), Sl(q, 3, 1)}, -1); }

// so(3) exp: omega [..., 3] (float64) -> unit quaternion [..., 4].
Tensor So3Exp(const Tensor& w) {
  auto th2 = Dot(w, w);
  auto th = th2.sqrt();
  auto small = th < kSmallAngle;
  auto th_safe = torch::where(small, torch::ones_like(th), th);
  auto imag = torch::where(small, 0.5 - th2 / 48.0 + th2 * th2 / 3840.0, (0.5 * th_safe).sin() / th_safe);
  auto real = torch::where(small, 1.0 - th2 / 8.0 + th2 * th2 / 384.0, (0.5 * th).cos());
  return torch::cat({imag * w, real}, -1);
}

// so(3) log: unit quaternion [..., 4] (float64) -> omega [..., 3] with |omega| in [0, pi].
Tensor So3Log(const Tensor& q_in) {
  auto q = torch::where(Sl(q_in, 3, 1) < 0, -q_in, q_in);
  auto v = Sl(q, 0, 3), w = Sl(q, 3, 1);
  auto n2 = Dot(v, v);
  auto n = n2.sqrt();
  auto small = n < kSmallAngle;
  auto n_safe = torch::where(small, torch::ones_like(n), n);
  auto w_safe = torch::where(small, w, torch::ones_like(w));
  // theta/n = 2 atan(n/w)/n = (2/w)(1 - x^2/3 + x^4/5 - x^6/7), x = n/w (w ~ 1 on this branch)
  auto x2 = n2 / (w_safe * w_safe);
  auto taylor = (2.0 / w_safe) * (1.0 - x2 / 3.0 + x2 * x2 / 5.0 - x2 * x2 * x2 / 7.0);
  auto exact = 2.0 * torch::atan2(n, w) / n_safe;
  return torch::where(small, taylor, exact) * v;
}

// ---- implementations without autograd ---------------------------------------------------------------------
struct Parts {
  Tensor t, q, s;  // s undefined for SE3; shaped [..., 1] for Sim3
};
Parts Split(Group g, const Tensor& x) {
  Parts p;
  p.t = Sl(x, 0, 3);
  p.q = Sl(x, 3, 4);
  if (g == Group::kSim3) p.s = Sl(x, 7, 1);
  return p;
}
Tensor Join(Group g, const Tensor& t, const Tensor& q, const Tensor& s) {
  if (g == Group::kSE3) return CatLast({t, q});
  return CatLast({t, q, s});
}
Tensor Pad(const Tensor& tangent) {
  auto sizes = tangent.sizes().vec();
  sizes.back() = 1;
  return torch::cat({tangent, torch::zeros(sizes, tangent.options())}, -1);
}
Tensor Tan(Group g, const Tensor& grad) { return Sl(grad, 0, TangentDim(g)); }
Tensor SumTo(const Tensor& grad, const Tensor& like) {
  if (grad.sizes() == like.sizes()) return grad;
  return at::sum_to(grad, like.sizes());
}

Tensor ExpImpl(Group g, const Tensor& xi) {
  auto xd = xi.to(torch::kDouble);
  auto tau = Sl(xd, 0, 3), w = Sl(xd, 3, 3);
  auto q = So3Exp(w);
  Tensor t, s;
  if (g == Group::kSE3) {
    auto th2 = Dot(w, w);
    auto th = th2.sqrt();
    auto small = th < kSmallAngle;
    auto th_safe = torch::where(small, torch::ones_like(th), th);
    auto half_sin = (0.5 * th_safe).sin();
    auto b = torch::where(small, 0.5 - th2 / 24.0 + th2 * th2 / 720.0, 2.0 * half_sin * half_sin / (th_safe * th_safe));
    auto c = torch::where(small, 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0,
                          (th_safe - th_safe.sin()) / (th_safe * th_safe * th_safe));
    auto wt = Cross(w, tau);
    t = tau + b * wt + c * Cross(w, wt);
  } else {
    auto sigma = Sl(xd, 6, 1);
    // t = W tau, W = sum_k A^k / (k+1)!, A = omega_x + sigma I (top-right block of exp(xi^)).
    auto term = tau;
    t = tau;
    for (int k = 1; k <= kSeriesTerms; ++k) {
      term = (Cross(w, term) + sigma * term) / static_cast<double>(k + 1);
      t = t + term;
    }
    s = sigma.exp();
  }
  return Join(g, t, q, s).to(xi.scalar_type());
}

// W = sum_k A^k/(k+1)! as a matrix [..., 3, 3] (float64), A = omega_x + sigma I.
Tensor Sim3W(const Tensor& w, const Tensor& sigma) {
  auto eye = Eye(3, w);
  auto a = Hat(w) + sigma.unsqueeze(-1) * eye;
  auto m = eye.expand(a.sizes()).clone();
  for (int k = kSeriesTerms; k >= 2; --k) m = eye + torch::matmul(a, m) / static_cast<double>(k);
  return m;
}

Tensor LogImpl(Group g, const Tensor& x) {
  auto xd = x.to(torch::kDouble);
  auto p = Split(g, xd);
  auto w = So3Log(p.q);
  Tensor tau;
  if (g == Group::kSE3) {
    auto th2 = Dot(w, w);
    auto th = th2.sqrt();
    auto small = th < kSmallAngle;
    auto th_safe = torch::where(small, torch::ones_like(th), th);
    auto half = 0.5 * th_safe;
    // V^-1 = I - 1/2 w_x + D w_x^2,  D = (1 - (th/2) cot(th/2)) / th^2
    auto d = torch::where(small, 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0,
                          (1.0 - half * half.cos() / half.sin()) / (th_safe * th_safe));
    auto wt = Cross(w, p.t);
    tau = p.t - 0.5 * wt + d * Cross(w, wt);
    return torch::cat({tau, w}, -1).to(x.scalar_type());
  }
  auto sigma = p.s.log();
  auto wm = Sim3W(w, sigma);
  EnsureCudaLinalgLoaded(wm);
  tau = at::linalg_solve(wm, p.t.unsqueeze(-1)).squeeze(-1);
  return torch::cat({tau, w, sigma}, -1).to(x.scalar_type());
}

Tensor InvImpl(Group g, const Tensor& x) {
  auto p = Split(g, x);
  auto qi = QConj(p.q);
  auto t = -QuatRotate(qi, p.t);
  if (g == Group::kSE3) return Join(g, t, qi, Tensor());
  auto si = 1.0 / p.s;
  return Join(g, si * t, qi, si);
}

Tensor MulImpl(Group g, const Tensor& x, const Tensor& y) {
  auto a = Split(g, x), b = Split(g, y);
  auto q = QuatMul(a.q, b.q);
  auto rt = QuatRotate(a.q, b.t);
  if (g == Group::kSE3) return Join(g, a.t + rt, q, Tensor());
  return Join(g, a.t + a.s * rt, q, a.s * b.s);
}

// R p (+ scale) without translation.
Tensor RotScale(Group g, const Parts& p, const Tensor& v) {
  auto r = QuatRotate(p.q, v);
  return g == Group::kSE3 ? r : p.s * r;
}
// (sR)^T v
Tensor RotScaleT(Group g, const Parts& p, const Tensor& v) {
  auto r = QuatRotate(QConj(p.q), v);
  return g == Group::kSE3 ? r : p.s * r;
}

Tensor ActImpl(Group g, const Tensor& x, const Tensor& pts) {
  auto p = Split(g, x);
  return RotScale(g, p, pts) + p.t;
}

Tensor Act4Impl(Group g, const Tensor& x, const Tensor& P) {
  auto p = Split(g, x);
  auto xyz = Sl(P, 0, 3), w = Sl(P, 3, 1);
  return CatLast({RotScale(g, p, xyz) + p.t * w, w});
}

// Adj(x) a:  SE3 (R tau + t x R omega, R omega);  Sim3 (sR tau + t x R omega - sigma t, R omega, sigma).
Tensor AdjImpl(Group g, const Tensor& x, const Tensor& a) {
  auto p = Split(g, x);
  auto tau = Sl(a, 0, 3), w = Sl(a, 3, 3);
  auto rw = QuatRotate(p.q, w);
  auto rt = RotScale(g, p, tau) + Cross(p.t, rw);
  if (g == Group::kSE3) return CatLast({rt, rw});
  auto sigma = Sl(a, 6, 1);
  return CatLast({rt - sigma * p.t, rw, sigma});
}

// Adj(x)^T a:  SE3 (R^T a_tau, R^T (a_omega + a_tau x t));  Sim3 (s R^T a_tau, ..., a_sigma - t . a_tau).
Tensor AdjTImpl(Group g, const Tensor& x, const Tensor& a) {
  auto p = Split(g, x);
  auto at_ = Sl(a, 0, 3), aw = Sl(a, 3, 3);
  auto qi = QConj(p.q);
  auto tau = RotScaleT(g, p, at_);
  auto w = QuatRotate(qi, aw + Cross(at_, p.t));
  if (g == Group::kSE3) return CatLast({tau, w});
  auto sigma = Sl(a, 6, 1) - Dot(p.t, at_);
  return CatLast({tau, w, sigma});
}

// ad(xi)^T v for tangent vectors (closed form):
//  SE3  ad = [[w_x, tau_x], [0, w_x]]                 -> ad^T v = (-w x v_t, -tau x v_t - w x v_w)
//  Sim3 ad = [[w_x + s I, tau_x, -tau], [0, w_x, 0], [0, 0, 0]]
//                                                     -> ad^T v = (-w x v_t + s v_t, -tau x v_t - w x v_w, -tau.v_t)
Tensor AdTApply(Group g, const Tensor& xi, const Tensor& v) {
  auto tau = Sl(xi, 0, 3), w = Sl(xi, 3, 3);
  auto vt = Sl(v, 0, 3), vw = Sl(v, 3, 3);
  auto wt = Cross(w, vt);
  auto r_w = -Cross(tau, vt) - Cross(w, vw);
  if (g == Group::kSE3) return CatLast({-wt, r_w});
  auto s = Sl(xi, 6, 1);
  return CatLast({-wt + s * vt, r_w, -Dot(tau, vt)});
}

Tensor AdMatrixImpl(Group g, const Tensor& xi) {
  auto tau = Sl(xi, 0, 3), w = Sl(xi, 3, 3);
  auto W = Hat(w), T = Hat(tau), Z = torch::zeros_like(W);
  if (g == Group::kSE3) {
    return torch::cat({torch::cat({W, T}, -1), torch::cat({Z, W}, -1)}, -2);
  }
  auto s = Sl(xi, 6, 1);
  auto eye = Eye(3, xi);
  auto top = torch::cat({W + s.unsqueeze(-1) * eye, T, -tau.unsqueeze(-1)}, -1);
  auto z1 = torch::zeros_like(tau.unsqueeze(-1));
  auto mid = torch::cat({Z, W, z1}, -1);
  auto bot = torch::zeros_like(top.narrow(-2, 0, 1));
  return torch::cat({top, mid, bot}, -2);
}

Tensor AdjMatrixImpl(Group g, const Tensor& x) {
  auto p = Split(g, x);
  auto R = QuatToMatrix(p.q);
  auto TR = torch::matmul(Hat(p.t), R);
  auto Z = torch::zeros_like(R);
  if (g == Group::kSE3) return torch::cat({torch::cat({R, TR}, -1), torch::cat({Z, R}, -1)}, -2);
  auto sR = p.s.unsqueeze(-1) * R;
  auto top = torch::cat({sR, TR, -p.t.unsqueeze(-1)}, -1);
  auto z1 = torch::zeros_like(p.t.unsqueeze(-1));
  auto mid = torch::cat({Z, R, z1}, -1);
  auto bot = torch::cat({torch::zeros_like(top.narrow(-2, 0, 1).narrow(-1, 0, 6)), torch::ones_like(p.s.unsqueeze(-1))},
                        -1);
  return torch::cat({top, mid, bot}, -2);
}

Tensor LeftJacobianImpl(Group g, const Tensor& xi) {
  auto xd = xi.to(torch::kDouble);
  auto a = AdMatrixImpl(g, xd);
  auto n = TangentDim(g);
  auto eye = Eye(n, xd);
  auto m = eye.expand(a.sizes()).clone();
  for (int k = kSeriesTerms; k >= 2; --k) m = eye + torch::matmul(a, m) / static_cast<double>(k);
  return m.to(xi.scalar_type());
}

Tensor ToMatrixImpl(Group g, const Tensor& x) {
  auto p = Split(g, x);
  auto R = QuatToMatrix(p.q);
  if (g == Group::kSim3) R = p.s.unsqueeze(-1) * R;
  auto top = torch::cat({R, p.t.unsqueeze(-1)}, -1);
  auto sizes = top.sizes().vec();
  sizes[sizes.size() - 2] = 1;
  auto bot = torch::zeros(sizes, x.options());
  bot.select(-1, 3).fill_(1.0);
  return torch::cat({top, bot}, -2);
}

// ---- autograd functions ----------------------------------------------------------------------------------
struct ExpFn : public torch::autograd::Function<ExpFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& xi, int64_t g) {
    ctx->saved_data["g"] = g;
    ctx->save_for_backward({xi});
    return ExpImpl(ToGroup(g), xi);
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto xi = ctx->get_saved_variables()[0];
    auto jl = LeftJacobianImpl(g, xi);
    return {MatVec(jl.transpose(-1, -2), Tan(g, go[0])), Tensor()};
  }
};

struct LogFn : public torch::autograd::Function<LogFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, int64_t g) {
    ctx->saved_data["g"] = g;
    auto xi = LogImpl(ToGroup(g), x);
    ctx->save_for_backward({xi});
    return xi;
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto xi = ctx->get_saved_variables()[0];
    auto jl = LeftJacobianImpl(g, xi.to(torch::kDouble));
    EnsureCudaLinalgLoaded(jl);
    auto gx = at::linalg_solve(jl.transpose(-1, -2), go[0].to(torch::kDouble).unsqueeze(-1)).squeeze(-1);
    return {Pad(gx.to(xi.scalar_type())), Tensor()};
  }
};

struct InvFn : public torch::autograd::Function<InvFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, int64_t g) {
    ctx->saved_data["g"] = g;
    auto y = InvImpl(ToGroup(g), x);
    ctx->save_for_backward({y});
    return y;
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto y = ctx->get_saved_variables()[0];
    return {Pad(-AdjTImpl(g, y, Tan(g, go[0]))), Tensor()};
  }
};

struct MulFn : public torch::autograd::Function<MulFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, const Tensor& y, int64_t g) {
    ctx->saved_data["g"] = g;
    ctx->save_for_backward({x, y});
    return MulImpl(ToGroup(g), x, y);
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto saved = ctx->get_saved_variables();
    auto gt = Tan(g, go[0]);
    auto gy = Pad(AdjTImpl(g, saved[0], gt));
    return {SumTo(Pad(gt), saved[0]), SumTo(gy, saved[1]), Tensor()};
  }
};

struct ActFn : public torch::autograd::Function<ActFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, const Tensor& pts, int64_t g) {
    ctx->saved_data["g"] = g;
    auto q = ActImpl(ToGroup(g), x, pts);
    ctx->save_for_backward({x, pts, q});
    return q;
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &pts = saved[1], &q = saved[2];
    auto gq = go[0];
    auto gp = RotScaleT(g, Split(g, x), gq);
    Tensor gx = g == Group::kSE3 ? CatLast({gq, Cross(q, gq)}) : CatLast({gq, Cross(q, gq), Dot(q, gq)});
    return {SumTo(Pad(gx), x), SumTo(gp, pts), Tensor()};
  }
};

struct Act4Fn : public torch::autograd::Function<Act4Fn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, const Tensor& P, int64_t g) {
    ctx->saved_data["g"] = g;
    auto Q = Act4Impl(ToGroup(g), x, P);
    ctx->save_for_backward({x, P, Q});
    return Q;
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &P = saved[1], &Q = saved[2];
    auto p = Split(g, x);
    auto gxyz = Sl(go[0], 0, 3), gw = Sl(go[0], 3, 1);
    auto qxyz = Sl(Q, 0, 3), qw = Sl(Q, 3, 1);
    auto gP = CatLast({RotScaleT(g, p, gxyz), Dot(p.t, gxyz) + gw});
    Tensor gx = g == Group::kSE3 ? CatLast({qw * gxyz, Cross(qxyz, gxyz)})
                                 : CatLast({qw * gxyz, Cross(qxyz, gxyz), Dot(qxyz, gxyz)});
    return {SumTo(Pad(gx), x), SumTo(gP, P), Tensor()};
  }
};

struct AdjFn : public torch::autograd::Function<AdjFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, const Tensor& a, int64_t g) {
    ctx->saved_data["g"] = g;
    auto b = AdjImpl(ToGroup(g), x, a);
    ctx->save_for_backward({x, a, b});
    return b;
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &a = saved[1], &b = saved[2];
    auto ga = AdjTImpl(g, x, go[0]);
    auto gx = -AdTApply(g, b, go[0]);
    return {SumTo(Pad(gx), x), SumTo(ga, a), Tensor()};
  }
};

struct AdjTFn : public torch::autograd::Function<AdjTFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, const Tensor& a, int64_t g) {
    ctx->saved_data["g"] = g;
    ctx->save_for_backward({x, a});
    return AdjTImpl(ToGroup(g), x, a);
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &a = saved[1];
    auto adj_g = AdjImpl(g, x, go[0]);
    auto gx = -AdTApply(g, adj_g, a);
    return {SumTo(Pad(gx), x), SumTo(adj_g, a), Tensor()};
  }
};

struct ToMatrixFn : public torch::autograd::Function<ToMatrixFn> {
  static Tensor forward(AutogradContext* ctx, const Tensor& x, int64_t g) {
    ctx->saved_data["g"] = g;
    auto m = ToMatrixImpl(ToGroup(g), x);
    ctx->save_for_backward({m});
    return m;
  }
  static variable_list backward(AutogradContext* ctx, variable_list go) {
    auto g = ToGroup(ctx->saved_data["g"].toInt());
    auto m = ctx->get_saved_variables()[0];
    auto a = torch::matmul(go[0], m.transpose(-1, -2));
    auto at_ = [&](int i, int j) { return a.select(-2, i).select(-1, j); };
    std::vector<Tensor> parts = {at_(0, 3), at_(1, 3), at_(2, 3), at_(2, 1) - at_(1, 2), at_(0, 2) - at_(2, 0),
                                 at_(1, 0) - at_(0, 1)};
    if (g == Group::kSim3) parts.push_back(at_(0, 0) + at_(1, 1) + at_(2, 2));
    return {Pad(torch::stack(parts, -1)), Tensor()};
  }
};

}  // namespace

int64_t EmbeddedDim(Group g) { return g == Group::kSE3 ? 7 : 8; }
int64_t TangentDim(Group g) { return g == Group::kSE3 ? 6 : 7; }

Tensor QuatMul(const Tensor& a, const Tensor& b) {
  auto av = Sl(a, 0, 3), aw = Sl(a, 3, 1), bv = Sl(b, 0, 3), bw = Sl(b, 3, 1);
  auto v = aw * bv + bw * av + Cross(av, bv);
  auto w = aw * bw - Dot(av, bv);
  return CatLast({v, w});
}

Tensor QuatRotate(const Tensor& q, const Tensor& v) {
  auto u = Sl(q, 0, 3), w = Sl(q, 3, 1);
  auto shape = at::infer_size_dimvector(u.sizes(), v.sizes());
  auto ue = u.expand(shape);
  auto t = 2.0 * Cross(ue, v.expand(shape));
  return v + w * t + Cross(ue, t);
}

Tensor QuatToMatrix(const Tensor& q) {
  auto x = q.select(-1, 0), y = q.select(-1, 1), z = q.select(-1, 2), w = q.select(-1, 3);
  auto sizes = q.sizes().vec();
  sizes.back() = 3;
  sizes.push_back(3);
  return torch::stack({1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),   //
                       2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),   //
                       2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)},  //
                      -1)
      .reshape(sizes);
}

Tensor MatrixToQuat(const Tensor& r) {
  TORCH_CHECK(r.dim() >= 2 && r.size(-1) == 3 && r.size(-2) == 3, "MatrixToQuat: expected [..., 3, 3], got ",
              r.sizes());
  auto e = [&](int i, int j) { return r.select(-2, i).select(-1, j); };
  auto r00 = e(0, 0), r11 = e(1, 1), r22 = e(2, 2);
  auto tr = r00 + r11 + r22;
  // Shepperd: take the largest of (tr, r00, r11, r22) as the pivot for numerical stability.
  auto c0w = (1 + tr).clamp_min(1e-12).sqrt() * 0.5;
  auto q0 = torch::stack({(e(2, 1) - e(1, 2)) / (4 * c0w), (e(0, 2) - e(2, 0)) / (4 * c0w),
                          (e(1, 0) - e(0, 1)) / (4 * c0w), c0w}, -1);
  auto c1x = (1 + r00 - r11 - r22).clamp_min(1e-12).sqrt() * 0.5;
  auto q1 = torch::stack({c1x, (e(0, 1) + e(1, 0)) / (4 * c1x), (e(0, 2) + e(2, 0)) / (4 * c1x),
                          (e(2, 1) - e(1, 2)) / (4 * c1x)}, -1);
  auto c2y = (1 - r00 + r11 - r22).clamp_min(1e-12).sqrt() * 0.5;
  auto q2 = torch::stack({(e(0, 1) + e(1, 0)) / (4 * c2y), c2y, (e(1, 2) + e(2, 1)) / (4 * c2y),
                          (e(0, 2) - e(2, 0)) / (4 * c2y)}, -1);
  auto c3z = (1 - r00 - r11 + r22).clamp_min(1e-12).sqrt() * 0.5;
  auto q3 = torch::stack({(e(0, 2) + e(2, 0)) / (4 * c3z), (e(1, 2) + e(2, 1)) / (4 * c3z), c3z,
                          (e(1, 0) - e(0, 1)) / (4 * c3z)}, -1);
  auto which = torch::stack({tr, r00, r11, r22}, -1).argmax(-1);  // [...]
  auto all = torch::stack({q0, q1, q2, q3}, -2);                   // [..., 4, 4]
  auto sizes = which.sizes().vec();
  sizes.push_back(1);
  sizes.push_back(4);
  auto idx = which.unsqueeze(-1).unsqueeze(-1).expand(sizes);
  auto q = all.gather(-2, idx).squeeze(-2);
  q = q / q.norm(2, -1, true);
  return torch::where(Sl(q, 3, 1) < 0, -q, q);
}

Tensor Identity(Group g, at::IntArrayRef batch, const c10::TensorOptions& opts) {
  auto sizes = batch.vec();
  sizes.push_back(EmbeddedDim(g));
  auto x = torch::zeros(sizes, opts);
  x.select(-1, 6).fill_(1.0);
  if (g == Group::kSim3) x.select(-1, 7).fill_(1.0);
  return x;
}

Tensor Exp(Group g, const Tensor& xi) {
  CheckTangent(g, xi, "xi");
  return ExpFn::apply(xi, FromGroup(g));
}
Tensor Log(Group g, const Tensor& x) {
  CheckGroup(g, x, "x");
  return LogFn::apply(x, FromGroup(g));
}
Tensor Inv(Group g, const Tensor& x) {
  CheckGroup(g, x, "x");
  return InvFn::apply(x, FromGroup(g));
}
Tensor Mul(Group g, const Tensor& x, const Tensor& y) {
  CheckGroup(g, x, "x");
  CheckGroup(g, y, "y");
  CheckSame(x, y, "Mul");
  return MulFn::apply(x, y, FromGroup(g));
}
Tensor Act(Group g, const Tensor& x, const Tensor& p) {
  CheckGroup(g, x, "x");
  CheckLast(p, 3, "Act: points");
  CheckSame(x, p, "Act");
  return ActFn::apply(x, p, FromGroup(g));
}
Tensor Act4(Group g, const Tensor& x, const Tensor& P) {
  CheckGroup(g, x, "x");
  CheckLast(P, 4, "Act4: homogeneous points");
  CheckSame(x, P, "Act4");
  return Act4Fn::apply(x, P, FromGroup(g));
}
Tensor Adj(Group g, const Tensor& x, const Tensor& a) {
  CheckGroup(g, x, "x");
  CheckTangent(g, a, "a");
  CheckSame(x, a, "Adj");
  return AdjFn::apply(x, a, FromGroup(g));
}
Tensor AdjT(Group g, const Tensor& x, const Tensor& a) {
  CheckGroup(g, x, "x");
  CheckTangent(g, a, "a");
  CheckSame(x, a, "AdjT");
  return AdjTFn::apply(x, a, FromGroup(g));
}
Tensor Retr(Group g, const Tensor& x, const Tensor& xi) { return Mul(g, Exp(g, xi), x); }
Tensor ToMatrix(Group g, const Tensor& x) {
  CheckGroup(g, x, "x");
  return ToMatrixFn::apply(x, FromGroup(g));
}
Tensor FromMatrix(Group g, const Tensor& m_in) {
  TORCH_CHECK(m_in.dim() >= 2 && m_in.size(-1) == 4 && m_in.size(-2) == 4, Name(g),
              "::FromMatrix: expected [..., 4, 4], got ", m_in.sizes());
  auto m = m_in.detach();
  auto sr = m.narrow(-2, 0, 3).narrow(-1, 0, 3);
  auto t = m.narrow(-2, 0, 3).select(-1, 3);
  if (g == Group::kSE3) return torch::cat({t, MatrixToQuat(sr)}, -1);
  auto s = at::linalg_det(sr).unsqueeze(-1);
  s = s.sign() * s.abs().pow(1.0 / 3.0);
  TORCH_CHECK((s > 0).all().item<bool>(), "Sim3::FromMatrix: det(sR) must be > 0");
  return torch::cat({t, MatrixToQuat(sr / s.unsqueeze(-1)), s}, -1);
}
Tensor Interpolate(Group g, const Tensor& x, const Tensor& y, const Tensor& alpha) {
  auto d = Log(g, Mul(g, y, Inv(g, x)));
  auto a = alpha.dim() == 0 ? alpha : alpha.unsqueeze(-1);
  return Mul(g, Exp(g, a.to(d.scalar_type()) * d), x);
}
Tensor TangentGrad(Group g, const Tensor& grad) {
  CheckGroup(g, grad, "grad");
  return Tan(g, grad);
}
Tensor AdjMatrix(Group g, const Tensor& x) {
  CheckGroup(g, x, "x");
  return AdjMatrixImpl(g, x);
}
Tensor ad(Group g, const Tensor& xi) {
  CheckTangent(g, xi, "xi");
  return AdMatrixImpl(g, xi);
}
Tensor LeftJacobian(Group g, const Tensor& xi) {
  CheckTangent(g, xi, "xi");
  return LeftJacobianImpl(g, xi);
}

}  // namespace geo
}  // namespace d3flow
