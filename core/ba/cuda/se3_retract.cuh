// The DBA's pose update T <- Exp(dxi) T (geo::Retr for SE3) per pose, as __host__ __device__ code: the CUDA kernel
// (ba_retract_kernel.cu) runs it on the GPU, the no-grad step (core/ba/dba.cc) runs it on the host for CPU tensors,
// and tests/core/ba/dba_fast_test.cc checks it against geo::Retr. Torch-free and CUDA-runtime-free.
//
// Same arithmetic as core/geometry/lie.cc: Exp in float64 (So3Exp and the SE3 V matrix, Taylor branch for
// theta < 1e-3), the 7-vector rounded to T, then MulImpl in T (lietorch's quaternion product and rotation).
#pragma once

#include <cmath>
#include <cstdint>

#include "core/ba/cuda/ba_assembly_terms.cuh"

namespace d3flow {
namespace ba {
namespace cuda {

constexpr double kRetractSmallAngle = 1e-3;  // = kSmallAngle of core/geometry/lie.cc

// out[7] = Exp(xi[6]) * x[7] (SE3, x = tx ty tz qx qy qz qw, xi = tau omega). out may alias x (x is read
// before out is written).
template <typename T>
D3FLOW_HD inline void Se3Retract(const T* xi, const T* x, T* out) {
  const double tau[3] = {double(xi[0]), double(xi[1]), double(xi[2])};
  const double w[3] = {double(xi[3]), double(xi[4]), double(xi[5])};
  const double th2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
  const double th = sqrt(th2);
  const bool small = th < kRetractSmallAngle;
  const double ts = small ? 1.0 : th;
  const double half_sin = sin(0.5 * ts);
  const double imag = small ? 0.5 - th2 / 48.0 + th2 * th2 / 3840.0 : half_sin / ts;
  const double real = small ? 1.0 - th2 / 8.0 + th2 * th2 / 384.0 : cos(0.5 * th);
  const double b = small ? 0.5 - th2 / 24.0 + th2 * th2 / 720.0 : 2.0 * half_sin * half_sin / (ts * ts);
  const double c = small ? 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0 : (ts - sin(ts)) / (ts * ts * ts);
  double wt[3], wwt[3];
  Cross3(w, tau, wt);
  Cross3(w, wt, wwt);
  // Exp(xi), rounded to T like ExpImpl's .to(xi.scalar_type()).
  T et[3], eq[4];
  for (int k = 0; k < 3; ++k) et[k] = T(tau[k] + b * wt[k] + c * wwt[k]);
  for (int k = 0; k < 3; ++k) eq[k] = T(imag * w[k]);
  eq[3] = T(real);
  // MulImpl(Exp(xi), x) in T.
  const T xq[4] = {x[3], x[4], x[5], x[6]};
  const T xt[3] = {x[0], x[1], x[2]};
  T rt[3], q[4];
  QuatMul4(eq, xq, q);
  QuatRotate3(eq, xt, rt);
  for (int k = 0; k < 3; ++k) out[k] = et[k] + rt[k];
  for (int k = 0; k < 4; ++k) out[3 + k] = q[k];
}

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
