// DROID-SLAM's projective operations with analytic Jacobians (see projective.h).
#include "core/geometry/projective.h"

#include <torch/torch.h>

#include "core/geometry/lie.h"

namespace d3flow {
namespace geo {

using torch::Tensor;

Tensor CoordsGrid(int64_t ht, int64_t wd, const c10::TensorOptions& opts) {
  auto y = torch::arange(ht, opts);
  auto x = torch::arange(wd, opts);
  auto yy = y.view({ht, 1}).expand({ht, wd});
  auto xx = x.view({1, wd}).expand({ht, wd});
  return torch::stack({xx, yy}, -1);
}

namespace {
// intrinsics [B, N, 4] -> four [B, N, 1, 1] tensors
std::vector<Tensor> SplitIntrinsics(const Tensor& intrinsics) {
  auto k = intrinsics.unsqueeze(-2).unsqueeze(-2);  // [B, N, 1, 1, 4]
  return {k.select(-1, 0), k.select(-1, 1), k.select(-1, 2), k.select(-1, 3)};
}
void CheckPoseBatch(const Tensor& poses, const Tensor& disps, const Tensor& intrinsics) {
  TORCH_CHECK(poses.dim() == 3 && poses.size(-1) == 7, "poses must be [B, N, 7], got ", poses.sizes());
  TORCH_CHECK(disps.dim() == 4, "disps must be [B, N, H, W], got ", disps.sizes());
  TORCH_CHECK(intrinsics.dim() == 3 && intrinsics.size(-1) == 4, "intrinsics must be [B, N, 4], got ",
              intrinsics.sizes());
  TORCH_CHECK(poses.size(0) == disps.size(0) && poses.size(1) == disps.size(1) &&
                  intrinsics.size(0) == disps.size(0) && intrinsics.size(1) == disps.size(1),
              "poses ", poses.sizes(), ", disps ", disps.sizes(), " and intrinsics ", intrinsics.sizes(),
              " disagree on [B, N]");
}
}  // namespace

Tensor Iproj(const Tensor& disps, const Tensor& intrinsics) {
  TORCH_CHECK(disps.dim() == 4, "Iproj: disps must be [B, N, H, W], got ", disps.sizes());
  TORCH_CHECK(intrinsics.dim() == 3 && intrinsics.size(-1) == 4, "Iproj: intrinsics must be [B, N, 4], got ",
              intrinsics.sizes());
  auto ht = disps.size(2), wd = disps.size(3);
  auto k = SplitIntrinsics(intrinsics);
  auto grid = CoordsGrid(ht, wd, disps.options());
  auto u = grid.select(-1, 0), v = grid.select(-1, 1);
  auto X = (u - k[2]) / k[0];
  auto Y = (v - k[3]) / k[1];
  auto one = torch::ones_like(disps);
  return torch::stack({X.expand_as(disps), Y.expand_as(disps), one, disps}, -1);
}

Tensor Proj(const Tensor& Xs, const Tensor& intrinsics, Tensor* jp) {
  TORCH_CHECK(Xs.dim() == 5 && Xs.size(-1) == 4, "Proj: points must be [B, E, H, W, 4], got ", Xs.sizes());
  auto k = SplitIntrinsics(intrinsics);
  auto X = Xs.select(-1, 0), Y = Xs.select(-1, 1), Z = Xs.select(-1, 2), D = Xs.select(-1, 3);
  Z = torch::where(Z < 0.5 * kMinDepth, torch::ones_like(Z), Z);
  auto d = 1.0 / Z;
  auto x = k[0] * (X * d) + k[2];
  auto y = k[1] * (Y * d) + k[3];
  if (jp != nullptr) {
    auto o = torch::zeros_like(d);
    auto fx = k[0] * o + k[0], fy = k[1] * o + k[1];  // broadcast to [B, E, H, W]
    auto row0 = torch::stack({fx * d, o, -fx * X * d * d, o}, -1);
    auto row1 = torch::stack({o, fy * d, -fy * Y * d * d, o}, -1);
    *jp = torch::stack({row0, row1}, -2);
    (void)D;
  }
  return torch::stack({x, y}, -1);
}

Tensor RelativePoses(const Tensor& poses, const Tensor& ii, const Tensor& jj) {
  auto gi = poses.index_select(1, ii.to(torch::kLong).to(poses.device()));
  auto gj = poses.index_select(1, jj.to(torch::kLong).to(poses.device()));
  return Mul(Group::kSE3, gj, Inv(Group::kSE3, gi));
}

ProjectiveResult ProjectiveTransform(const Tensor& poses, const Tensor& disps, const Tensor& intrinsics,
                                     const Tensor& ii, const Tensor& jj, bool jacobian) {
  CheckPoseBatch(poses, disps, intrinsics);
  TORCH_CHECK(ii.dim() == 1 && jj.dim() == 1 && ii.size(0) == jj.size(0), "ii and jj must be [E] of equal length, got ",
              ii.sizes(), " and ", jj.sizes());
  auto dev = disps.device();
  auto iil = ii.to(torch::kLong).to(dev), jjl = jj.to(torch::kLong).to(dev);
  auto X0 = Iproj(disps.index_select(1, iil), intrinsics.index_select(1, iil));  // [B, E, H, W, 4]
  auto Gij = RelativePoses(poses, iil, jjl);                                    // [B, E, 7]
  auto G = Gij.unsqueeze(2).unsqueeze(2);                                       // [B, E, 1, 1, 7]
  auto X1 = Act4(Group::kSE3, G, X0);
  ProjectiveResult r;
  Tensor jp;
  r.coords = Proj(X1, intrinsics.index_select(1, iil), jacobian ? &jp : nullptr);
  r.valid = ((X1.select(-1, 2) > kMinDepth) & (X0.select(-1, 2) > kMinDepth)).to(disps.scalar_type()).unsqueeze(-1);
  if (jacobian) {
    // dX1 / d(left perturbation of T_j) for X1 = (X, Y, Z, D): [[D I, -[X]_x], [0, 0]]
    auto X = X1.select(-1, 0), Y = X1.select(-1, 1), Z = X1.select(-1, 2), D = X1.select(-1, 3);
    auto o = torch::zeros_like(D);
    auto ja = torch::stack({torch::stack({D, o, o, o, Z, -Y}, -1), torch::stack({o, D, o, -Z, o, X}, -1),
                            torch::stack({o, o, D, Y, -X, o}, -1), torch::stack({o, o, o, o, o, o}, -1)},
                           -2);                                           // [B, E, H, W, 4, 6]
    r.Jj = torch::matmul(jp, ja);                                         // [B, E, H, W, 2, 6]
    // T_ij = T_j T_i^-1: perturbing T_i by Exp(d) gives T_ij Exp(-d) = Exp(-Adj(T_ij) d) T_ij.
    r.Ji = -AdjT(Group::kSE3, G.unsqueeze(-2), r.Jj);
    // dX1 / dd = G_ij * (0, 0, 0, 1) = (t_ij, 1)
    auto e4 = torch::zeros({4}, disps.options());
    e4[3] = 1.0;
    auto jz = Act4(Group::kSE3, G, e4.expand({1, 1, 1, 1, 4}));           // [B, E, 1, 1, 4]
    r.Jz = torch::matmul(jp, jz.unsqueeze(-1));                          // [B, E, H, W, 2, 1]
  }
  return r;
}

std::tuple<Tensor, Tensor> InducedFlow(const Tensor& poses, const Tensor& disps, const Tensor& intrinsics,
                                       const Tensor& ii, const Tensor& jj) {
  auto r = ProjectiveTransform(poses, disps, intrinsics, ii, jj, false);
  auto grid = CoordsGrid(disps.size(2), disps.size(3), disps.options());
  return {r.coords - grid, r.valid};
}

}  // namespace geo
}  // namespace d3flow
