// Dense bundle adjustment: linearisation, Schur-complement solve and retraction in batched torch ops.
#include "core/ba/dba.h"

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace ba {

void Options::Validate() const {
  D3FLOW_CHECK_OPTION(fixedp >= 0, "ba::Options", "fixedp", std::to_string(fixedp));
  D3FLOW_CHECK_OPTION(lm >= 0, "ba::Options", "lm", std::to_string(lm));
  D3FLOW_CHECK_OPTION(ep >= 0, "ba::Options", "ep", std::to_string(ep));
  D3FLOW_CHECK_OPTION(weight_scale > 0, "ba::Options", "weight_scale", std::to_string(weight_scale));
  D3FLOW_CHECK_OPTION(min_disp >= 0, "ba::Options", "min_disp", std::to_string(min_disp));
  D3FLOW_CHECK_OPTION(max_disp > min_disp, "ba::Options", "max_disp", std::to_string(max_disp));
}

at::Tensor MaskedWeight(const at::Tensor& confidence_logits, const at::Tensor& mask, double eta_mask) {
  return at::sigmoid(confidence_logits - (1.0 - mask) * eta_mask);
}

namespace {

constexpr int64_t kD = 6;  // se3 tangent size

struct System {
  at::Tensor H;   // [B, P*D, P*D] pose block (gauge frames removed)
  at::Tensor v;   // [B, P*D]
  at::Tensor E;   // [B, P*D, M*hw] pose-depth coupling (full step only)
  at::Tensor C;   // [B, M*hw] diagonal depth block
  at::Tensor w;   // [B, M*hw] depth right-hand side
  at::Tensor kx;  // [M] source frames whose depths are variables
  int64_t P = 0, M = 0;
};

void CheckInputs(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses, const at::Tensor& disps,
                 const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj, const Options& opts) {
  opts.Validate();
  TORCH_CHECK(disps.dim() == 4, "DBA: disps must be [B, N, h, w], got ", disps.sizes());
  const int64_t b = disps.size(0), n = disps.size(1), h = disps.size(2), w = disps.size(3);
  TORCH_CHECK(poses.dim() == 3 && poses.size(0) == b && poses.size(1) == n && poses.size(2) == 7,
              "DBA: poses must be [B, N, 7] = [", b, ", ", n, ", 7], got ", poses.sizes());
  TORCH_CHECK(intrinsics.dim() == 3 && intrinsics.size(0) == b && intrinsics.size(1) == n && intrinsics.size(2) == 4,
              "DBA: intrinsics must be [B, N, 4], got ", intrinsics.sizes());
  TORCH_CHECK(ii.dim() == 1 && jj.dim() == 1 && ii.size(0) == jj.size(0), "DBA: ii, jj must be [E], got ",
              ii.sizes(), " and ", jj.sizes());
  const int64_t e = ii.size(0);
  const std::vector<int64_t> edge_shape{b, e, h, w, 2};
  TORCH_CHECK(target.sizes() == at::IntArrayRef(edge_shape), "DBA: target must be [B, E, h, w, 2], got ",
              target.sizes());
  TORCH_CHECK(weight.sizes() == at::IntArrayRef(edge_shape), "DBA: weight must be [B, E, h, w, 2], got ",
              weight.sizes());
  for (const auto* t : {&target, &weight, &poses, &intrinsics}) {
    TORCH_CHECK(t->scalar_type() == disps.scalar_type() && t->device() == disps.device(),
                "DBA: all float inputs must share disps' dtype ", disps.scalar_type(), " and device ", disps.device());
  }
  if (e > 0) {
    TORCH_CHECK(ii.min().item<int64_t>() >= 0 && ii.max().item<int64_t>() < n && jj.min().item<int64_t>() >= 0 &&
                    jj.max().item<int64_t>() < n,
                "DBA: edge indices must be in [0, N = ", n, ")");
  }
}

System Assemble(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses, const at::Tensor& disps,
                const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj, const Options& opts,
                bool with_depth) {
  const int64_t b = disps.size(0), n = disps.size(1), h = disps.size(2), wd = disps.size(3), hw = h * wd;
  const int64_t e = ii.size(0);
  auto pt = geo::ProjectiveTransform(poses, disps, intrinsics, ii, jj, /*jacobian=*/true);
  auto r = (target - pt.coords).reshape({b, e, hw * 2, 1});
  auto wt = (opts.weight_scale * pt.valid * weight).reshape({b, e, hw * 2, 1});
  auto Ji = pt.Ji.reshape({b, e, hw * 2, kD});
  auto Jj = pt.Jj.reshape({b, e, hw * 2, kD});
  auto wJiT = (wt * Ji).transpose(2, 3);  // [B, E, D, 2hw]
  auto wJjT = (wt * Jj).transpose(2, 3);
  auto opt = disps.options();

  System s;
  s.P = n - std::min<int64_t>(opts.fixedp, n);
  const int64_t fixed = n - s.P;
  // Pose blocks over all N frames, then drop the gauge frames (equivalent to DROID's safe_scatter).
  auto H = at::zeros({b, n * n, kD, kD}, opt)
               .index_add(1, ii * n + ii, at::matmul(wJiT, Ji))
               .index_add(1, ii * n + jj, at::matmul(wJiT, Jj))
               .index_add(1, jj * n + ii, at::matmul(wJjT, Ji))
               .index_add(1, jj * n + jj, at::matmul(wJjT, Jj));
  H = H.reshape({b, n, n, kD, kD}).slice(1, fixed).slice(2, fixed);
  s.H = H.permute({0, 1, 3, 2, 4}).reshape({b, s.P * kD, s.P * kD});
  auto v = at::zeros({b, n, kD}, opt)
               .index_add(1, ii, at::matmul(wJiT, r).squeeze(-1))
               .index_add(1, jj, at::matmul(wJjT, r).squeeze(-1));
  s.v = v.slice(1, fixed).reshape({b, s.P * kD});
  if (!with_depth) return s;

  auto uniq = at::_unique2(ii, /*sorted=*/true, /*return_inverse=*/true, /*return_counts=*/false);
  s.kx = std::get<0>(uniq);
  auto kk = std::get<1>(uniq);
  s.M = s.kx.size(0);
  auto Jz = pt.Jz.reshape({b, e, hw, 2});
  auto wv = wt.reshape({b, e, hw, 2});
  auto rv = r.reshape({b, e, hw, 2});
  auto Ei = (wJiT.reshape({b, e, kD, hw, 2}) * Jz.unsqueeze(2)).sum(-1);  // [B, E, D, hw]
  auto Ej = (wJjT.reshape({b, e, kD, hw, 2}) * Jz.unsqueeze(2)).sum(-1);
  auto E = at::zeros({b, n * s.M, kD, hw}, opt).index_add(1, ii * s.M + kk, Ei).index_add(1, jj * s.M + kk, Ej);
  E = E.reshape({b, n, s.M, kD, hw}).slice(1, fixed);
  s.E = E.permute({0, 1, 3, 2, 4}).reshape({b, s.P * kD, s.M * hw});
  s.C = at::zeros({b, s.M, hw}, opt).index_add(1, kk, (wv * Jz * Jz).sum(-1)).reshape({b, s.M * hw});
  s.w = at::zeros({b, s.M, hw}, opt).index_add(1, kk, (wv * rv * Jz).sum(-1)).reshape({b, s.M * hw});
  return s;
}

at::Tensor Damp(const at::Tensor& H, const Options& opts) {
  return H + at::diag_embed(opts.ep + opts.lm * H.diagonal(0, -2, -1));
}

// Solves S x = y per batch by Cholesky; batches whose S is not positive definite get x = 0 (DROID).
at::Tensor CholeskySolve(const at::Tensor& S, const at::Tensor& y) {
  auto res = at::linalg_cholesky_ex(S, /*upper=*/false, /*check_errors=*/false);
  auto ok = (std::get<1>(res) == 0).to(S.scalar_type());  // [B]
  auto eye = at::eye(S.size(-1), S.options()).expand_as(S);
  auto L = at::where(ok.view({-1, 1, 1}) > 0, std::get<0>(res), eye);
  return at::cholesky_solve(y.unsqueeze(-1), L, /*upper=*/false).squeeze(-1) * ok.view({-1, 1});
}

at::Tensor RetractPoses(const at::Tensor& poses, const at::Tensor& dx, int64_t P) {
  const int64_t b = poses.size(0), n = poses.size(1);
  auto full = at::cat({at::zeros({b, n - P, kD}, poses.options()), dx.reshape({b, P, kD})}, 1);
  return geo::Retr(geo::Group::kSE3, poses, full);
}

}  // namespace

std::pair<at::Tensor, at::Tensor> DenseBAStep(const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses,
                                              const at::Tensor& disps, const at::Tensor& intrinsics,
                                              const at::Tensor& ii_in, const at::Tensor& jj_in, const Options& opts) {
  auto ii = ii_in.to(disps.device(), at::kLong), jj = jj_in.to(disps.device(), at::kLong);
  CheckInputs(target, weight, poses, disps, intrinsics, ii, jj, opts);
  if (ii.numel() == 0) return {poses, disps};
  const int64_t b = disps.size(0), h = disps.size(2), w = disps.size(3);
  System s = Assemble(target, weight, poses, disps, intrinsics, ii, jj, opts, /*with_depth=*/true);
  auto C = s.C + 1e-7;
  if (eta.defined()) {
    TORCH_CHECK(eta.sizes() == disps.sizes(), "DBA: eta must be [B, N, h, w] like disps, got ", eta.sizes());
    C = C + eta.index_select(1, s.kx).reshape({b, s.M * h * w});
  }
  auto Q = 1.0 / C;
  at::Tensor dz;
  at::Tensor new_poses = poses;
  if (s.P > 0) {
    auto EQ = s.E * Q.unsqueeze(1);
    auto S = Damp(s.H, opts) - at::matmul(EQ, s.E.transpose(1, 2));
    auto y = s.v - at::matmul(EQ, s.w.unsqueeze(-1)).squeeze(-1);
    auto dx = CholeskySolve(S, y);
    dz = Q * (s.w - at::matmul(s.E.transpose(1, 2), dx.unsqueeze(-1)).squeeze(-1));
    new_poses = RetractPoses(poses, dx, s.P);
  } else {
    dz = Q * s.w;
  }
  auto new_disps = disps.index_add(1, s.kx, dz.reshape({b, s.M, h, w}));
  new_disps = at::where(new_disps > opts.max_disp, at::zeros_like(new_disps), new_disps).clamp_min(opts.min_disp);
  return {new_poses, new_disps};
}

at::Tensor MotionOnlyBAStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii_in,
                            const at::Tensor& jj_in, const Options& opts) {
  auto ii = ii_in.to(disps.device(), at::kLong), jj = jj_in.to(disps.device(), at::kLong);
  CheckInputs(target, weight, poses, disps, intrinsics, ii, jj, opts);
  if (ii.numel() == 0) return poses;
  System s = Assemble(target, weight, poses, disps, intrinsics, ii, jj, opts, /*with_depth=*/false);
  if (s.P == 0) return poses;
  return RetractPoses(poses, CholeskySolve(Damp(s.H, opts), s.v), s.P);
}

}  // namespace ba
}  // namespace d3flow
