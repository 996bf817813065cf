// Batched SE(3) and Sim(3) on tensors with autograd in the tangent space (lietorch's conventions).
//
// Storage (last dimension, any leading batch shape, float32 or float64, CPU or CUDA):
//   SE3  [..., 7] = tx ty tz qx qy qz qw            (unit quaternion, Hamilton, w last)
//   Sim3 [..., 8] = tx ty tz qx qy qz qw s          (s > 0; the transform is p -> s R p + t)
// Tangent vectors (first translation, then rotation, then log-scale):
//   se3  [..., 6] = tau(3) omega(3)                 sim3 [..., 7] = tau(3) omega(3) sigma(1)
// Hat maps: se3 xi^ = [[omega_x, tau], [0, 0]],  sim3 xi^ = [[omega_x + sigma I, tau], [0, 0]].
// Exp is the matrix exponential of xi^ (so Exp(tau, 0) translates by exactly tau).
//
// Perturbation side: LEFT.  Retr(X, xi) = Exp(xi) * X,  Adj(X) xi = Log(X Exp(xi) X^-1).
//
// Autograd: every function that takes a group element X returns, in backward, the gradient of the loss
// with respect to a left perturbation, dL/d delta at delta = 0 of L(Exp(delta) * X) -- a tangent vector.
// It is stored in a tensor of X's shape [..., 7] (or [..., 8]) whose first 6 (or 7) entries hold the
// tangent gradient and whose last entry is 0; TangentGrad() returns the meaningful part. Chaining group
// functions is therefore exact; gradients that arrive at plain (non-group) tensors (Exp's input, points,
// Adj's vector) are ordinary Euclidean gradients. Only group tensors made by these functions (or whose
// gradient you read through TangentGrad) should be optimised, with Retr -- never by adding to the storage.
//
// Numerics: Exp/Log use Taylor expansions for theta < 1e-4 (float64) / 1e-2 (float32); Log maps the
// quaternion to w >= 0 and uses atan2, so it is accurate up to theta = pi. The left Jacobians used by the
// backward of Exp and Log are summed as series of ad(xi) (40 terms, exact to rounding for |xi| <~ 2 pi).
// Throws c10::Error (TORCH_CHECK) on a wrong last dimension or on mismatched devices/dtypes.
#pragma once

#include <cstdint>
#include <vector>

#include <ATen/core/Tensor.h>
#include <c10/core/TensorOptions.h>

namespace d3flow {
namespace geo {

enum class Group { kSE3, kSim3 };

// Storage size (7 / 8) and tangent size (6 / 7).
// PyTorch loads its CUDA linear-algebra library (cusolver/magma wrappers) on the first CUDA solve of the process,
// and that load is not thread-safe: two SLAM jobs of `d3flow serve --workers 2` reaching their first Cholesky at
// the same time failed with "lazy wrapper should be called at most once" (H100, session 14). Called before every
// CUDA linalg op of d3flow (DBA Cholesky, Sim(3) log, the Log backward): the first one runs alone, the others wait
// for it; later calls cost one atomic load. No-op for CPU tensors.
void EnsureCudaLinalgLoaded(const at::Tensor& like);

int64_t EmbeddedDim(Group g);
int64_t TangentDim(Group g);

// Identity elements of shape batch + [embedded].
at::Tensor Identity(Group g, at::IntArrayRef batch, const c10::TensorOptions& opts);
// Exp: [..., tangent] -> [..., embedded].  Log: [..., embedded] -> [..., tangent] (rotation angle in [0, pi]).
at::Tensor Exp(Group g, const at::Tensor& xi);
at::Tensor Log(Group g, const at::Tensor& x);
at::Tensor Inv(Group g, const at::Tensor& x);
// Composition x * y (apply y first). Broadcasts batch dimensions.
at::Tensor Mul(Group g, const at::Tensor& x, const at::Tensor& y);
// x applied to 3-D points p [..., 3] -> [..., 3]: R p + t (SE3), s R p + t (Sim3).
at::Tensor Act(Group g, const at::Tensor& x, const at::Tensor& p);
// x applied to homogeneous points P [..., 4] = (X, Y, Z, W) -> (R [X Y Z] + t W, W) (Sim3: s R).
// With P = (u', v', 1, d) (normalised pixel and inverse depth d) this transforms a point at depth 1/d.
at::Tensor Act4(Group g, const at::Tensor& x, const at::Tensor& P);
// Adjoint action on tangent vectors: Adj(x) a, and its transpose Adj(x)^T a (for covectors/Jacobian rows).
at::Tensor Adj(Group g, const at::Tensor& x, const at::Tensor& a);
at::Tensor AdjT(Group g, const at::Tensor& x, const at::Tensor& a);
// Left retraction Exp(xi) * x.
at::Tensor Retr(Group g, const at::Tensor& x, const at::Tensor& xi);
// 4x4 homogeneous matrices [..., 4, 4] ([[sR, t], [0, 1]]). FromMatrix is not differentiable; it
// re-orthonormalises nothing, so pass (near-)rotation matrices; the scale of Sim3 is cbrt(det(sR)).
at::Tensor ToMatrix(Group g, const at::Tensor& x);
at::Tensor FromMatrix(Group g, const at::Tensor& m);
// Geodesic interpolation: Exp(alpha * Log(y * x^-1)) * x; alpha [...] (or a 0-dim tensor) in [0, 1].
at::Tensor Interpolate(Group g, const at::Tensor& x, const at::Tensor& y, const at::Tensor& alpha);
// The tangent part [..., tangent] of a gradient that autograd stored for a group tensor.
at::Tensor TangentGrad(Group g, const at::Tensor& grad);
// Dense matrices, for tests and solvers: Adj(x) [..., d, d]; ad(xi) [..., d, d]; left Jacobian Jl(xi).
at::Tensor AdjMatrix(Group g, const at::Tensor& x);
at::Tensor ad(Group g, const at::Tensor& xi);
at::Tensor LeftJacobian(Group g, const at::Tensor& xi);

// Quaternion helpers on [..., 4] = (x, y, z, w).
at::Tensor QuatMul(const at::Tensor& a, const at::Tensor& b);
at::Tensor QuatRotate(const at::Tensor& q, const at::Tensor& v);
at::Tensor QuatToMatrix(const at::Tensor& q);           // [..., 3, 3]
at::Tensor MatrixToQuat(const at::Tensor& r);           // [..., 4], w >= 0

}  // namespace geo
}  // namespace d3flow
