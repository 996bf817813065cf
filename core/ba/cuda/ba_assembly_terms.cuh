// The arithmetic of the CUDA DBA assembly kernel, per edge and per pixel, as __host__ __device__ functions: the
// kernel (ba_assembly_kernel.cu) runs them on the GPU, and tests/core/ba/ba_assembly_emulation_test.cc runs the
// same code on the host against the ATen assembly. Torch-free and CUDA-runtime-free.
//
// Same arithmetic as geo::ProjectiveTransform: lietorch's quaternion rotation (t = 2 u x v; v + w t + u x t),
// G = T_j T_i^-1, X1 = G (X0, 1, d), DROID's Z clamp (Z < kMinDepth / 2 -> 1) and validity (Z1 > kMinDepth),
// Jj = d(u, v)/dX1 * [[D I, -[X1]_x], [0, 0]] with the unclamped Z, Ji = -Adj(G)^T Jj, Jz = d(u, v)/dX1 (t, 1).
#pragma once

#include <cstdint>

#include "core/ba/cuda/ba_assembly_args.h"

#ifdef __CUDACC__
#define D3FLOW_HD __host__ __device__
#define D3FLOW_UNROLL _Pragma("unroll")
#else
#define D3FLOW_HD
#define D3FLOW_UNROLL
#endif

namespace d3flow {
namespace ba {
namespace cuda {

constexpr int kTri = 21;                        // upper triangle of a 6x6 block
constexpr int kAcc = kTri + 36 + kTri + 6 + 6;  // accumulators: Hii (tri), Hij, Hjj (tri), vi, vj = 90

template <typename T>
D3FLOW_HD inline void Cross3(const T a[3], const T b[3], T out[3]) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

// geo::QuatRotate with q = (x, y, z, w).
template <typename T>
D3FLOW_HD inline void QuatRotate3(const T q[4], const T v[3], T out[3]) {
  const T u[3] = {q[0], q[1], q[2]};
  T t[3];
  Cross3(u, v, t);
  t[0] *= T(2), t[1] *= T(2), t[2] *= T(2);
  T ut[3];
  Cross3(u, t, ut);
  for (int k = 0; k < 3; ++k) out[k] = v[k] + q[3] * t[k] + ut[k];
}

template <typename T>
D3FLOW_HD inline void QuatMul4(const T a[4], const T b[4], T out[4]) {
  const T av[3] = {a[0], a[1], a[2]}, bv[3] = {b[0], b[1], b[2]};
  T c[3];
  Cross3(av, bv, c);
  for (int k = 0; k < 3; ++k) out[k] = a[3] * bv[k] + b[3] * av[k] + c[k];
  out[3] = a[3] * b[3] - (av[0] * bv[0] + av[1] * bv[1] + av[2] * bv[2]);
}

// G = T_j T_i^-1 of two poses (tx ty tz qx qy qz qw): T_i^-1 = (-R_i^T t_i, conj(q_i)), then G = (q_j q_i^-1,
// t_j + R_j t_i^-1), as geo::Inv / geo::Mul compute it (the DBA assembly and the fused induced coordinates).
template <typename T>
D3FLOW_HD inline void RelativePose(const T pi[7], const T pj[7], T q[4], T t[3]) {
  const T qi_inv[4] = {-pi[3], -pi[4], -pi[5], pi[6]};
  const T ti[3] = {pi[0], pi[1], pi[2]};
  T ti_inv[3];
  QuatRotate3(qi_inv, ti, ti_inv);
  ti_inv[0] = -ti_inv[0], ti_inv[1] = -ti_inv[1], ti_inv[2] = -ti_inv[2];
  const T qj[4] = {pj[3], pj[4], pj[5], pj[6]};
  QuatMul4(qj, qi_inv, q);
  T rt[3];
  QuatRotate3(qj, ti_inv, rt);
  for (int c = 0; c < 3; ++c) t[c] = pj[c] + rt[c];
}

// Per-edge constants: the relative pose G_ij = T_j T_i^-1 and frame i's intrinsics and data.
template <typename T>
struct EdgeSetup {
  T q[4], qc[4], t[3];  // rotation of G, its conjugate (R^T), translation
  T fx, fy, cx, cy;
  const T* disps;   // [hw] of frame i
  const T* target;  // [hw, 2] of this edge
  const T* weight;  // [hw, 2]
  int64_t edge;     // bt * E + k: index of the edge's output rows
};

template <typename T>
D3FLOW_HD inline EdgeSetup<T> MakeEdgeSetup(const AssemblyArgs<T>& a, int64_t bt, int64_t k) {
  const int64_t hw = a.ht * a.wd;
  const int64_t i = a.ii[k], j = a.jj[k];
  const T* pi = a.poses + (bt * a.n + i) * 7;
  const T* pj = a.poses + (bt * a.n + j) * 7;
  EdgeSetup<T> s;
  RelativePose(pi, pj, s.q, s.t);
  s.qc[0] = -s.q[0], s.qc[1] = -s.q[1], s.qc[2] = -s.q[2], s.qc[3] = s.q[3];
  const T* K = a.intrinsics + (bt * a.n + i) * 4;  // frame ii's intrinsics for both views (DROID)
  s.fx = K[0], s.fy = K[1], s.cx = K[2], s.cy = K[3];
  s.edge = bt * a.e + k;
  s.disps = a.disps + (bt * a.n + i) * hw;
  s.target = a.target + s.edge * hw * 2;
  s.weight = a.weight + s.edge * hw * 2;
  return s;
}

// Pixel p of the edge: adds its contribution to acc[kAcc] and, with a.with_depth, writes Ei, Ej, C, w at p.
template <typename T>
D3FLOW_HD inline void AccumulatePixel(const AssemblyArgs<T>& a, const EdgeSetup<T>& s, int64_t p, T acc[kAcc]) {
  const int64_t hw = a.ht * a.wd;
  const T u = static_cast<T>(p % a.wd), vv = static_cast<T>(p / a.wd);
  const T d = s.disps[p];
  const T x0[3] = {(u - s.cx) / s.fx, (vv - s.cy) / s.fy, T(1)};
  T x1[3];
  QuatRotate3(s.q, x0, x1);
  const T X = x1[0] + s.t[0] * d, Y = x1[1] + s.t[1] * d, Zr = x1[2] + s.t[2] * d, D = d;
  const T valid = (Zr > T(kMinDepth) && T(1) > T(kMinDepth)) ? T(1) : T(0);
  const T Z = Zr < T(0.5 * kMinDepth) ? T(1) : Zr;
  const T zi = T(1) / Z;
  const T px = s.fx * (X * zi) + s.cx, py = s.fy * (Y * zi) + s.cy;
  // d(u, v)/d(X, Y, Z) = [[a00, 0, a02], [0, a11, a12]]
  const T a00 = s.fx * zi, a02 = -s.fx * X * zi * zi, a11 = s.fy * zi, a12 = -s.fy * Y * zi * zi;
  const T Jju[6] = {a00 * D, T(0), a02 * D, a02 * Y, a00 * Zr - a02 * X, -a00 * Y};
  const T Jjv[6] = {T(0), a11 * D, a12 * D, -a11 * Zr + a12 * Y, -a12 * X, a11 * X};
  // Ji rows = -(R^T a_t, R^T (a_w + a_t x t)) for the rows a = (a_t, a_w) of Jj
  T Jiu[6], Jiv[6];
  for (int row = 0; row < 2; ++row) {
    const T* jr = row == 0 ? Jju : Jjv;
    T* ir = row == 0 ? Jiu : Jiv;
    const T at_[3] = {jr[0], jr[1], jr[2]};
    T c[3], aw[3], r1[3], r2[3];
    Cross3(at_, s.t, c);
    for (int m = 0; m < 3; ++m) aw[m] = jr[3 + m] + c[m];
    QuatRotate3(s.qc, at_, r1);
    QuatRotate3(s.qc, aw, r2);
    for (int m = 0; m < 3; ++m) ir[m] = -r1[m], ir[3 + m] = -r2[m];
  }
  const T Jzu = a00 * s.t[0] + a02 * s.t[2], Jzv = a11 * s.t[1] + a12 * s.t[2];
  const T ru = s.target[2 * p] - px, rv = s.target[2 * p + 1] - py;
  const T wu = a.weight_scale * valid * s.weight[2 * p], wv = a.weight_scale * valid * s.weight[2 * p + 1];

  int l = 0;
D3FLOW_UNROLL
  for (int m = 0; m < 6; ++m)
D3FLOW_UNROLL
    for (int c = m; c < 6; ++c) acc[l++] += wu * Jiu[m] * Jiu[c] + wv * Jiv[m] * Jiv[c];
D3FLOW_UNROLL
  for (int m = 0; m < 6; ++m)
D3FLOW_UNROLL
    for (int c = 0; c < 6; ++c) acc[l++] += wu * Jiu[m] * Jju[c] + wv * Jiv[m] * Jjv[c];
D3FLOW_UNROLL
  for (int m = 0; m < 6; ++m)
D3FLOW_UNROLL
    for (int c = m; c < 6; ++c) acc[l++] += wu * Jju[m] * Jju[c] + wv * Jjv[m] * Jjv[c];
D3FLOW_UNROLL
  for (int m = 0; m < 6; ++m) acc[l++] += wu * Jiu[m] * ru + wv * Jiv[m] * rv;
D3FLOW_UNROLL
  for (int m = 0; m < 6; ++m) acc[l++] += wu * Jju[m] * ru + wv * Jjv[m] * rv;

  if (a.with_depth) {
    T* ez = a.Ez + s.edge * 12 * hw + p;
D3FLOW_UNROLL
    for (int m = 0; m < 6; ++m) {
      ez[m * hw] = wu * Jiu[m] * Jzu + wv * Jiv[m] * Jzv;
      ez[(6 + m) * hw] = wu * Jju[m] * Jzu + wv * Jjv[m] * Jzv;
    }
    a.C[s.edge * hw + p] = wu * Jzu * Jzu + wv * Jzv * Jzv;
    a.w[s.edge * hw + p] = wu * ru * Jzu + wv * rv * Jzv;
  }
}

// Writes accumulator l (summed over the edge's pixels) to its place(s) in H [4, 6, 6] / v [2, 6] of the edge.
template <typename T>
D3FLOW_HD inline void WriteSum(const AssemblyArgs<T>& a, int64_t edge, int l, T s) {
  T* H = a.H + edge * 144;
  T* v = a.v + edge * 12;
  if (l < kTri || (l >= kTri + 36 && l < 2 * kTri + 36)) {
    const int base = l < kTri ? 0 : kTri + 36, blk = l < kTri ? 0 : 3;  // Hii or Hjj
    int r = l - base, m = 0;
    while (r >= 6 - m) r -= 6 - m, ++m;  // triangular index -> (m, c), c >= m
    const int c = m + r;
    H[blk * 36 + m * 6 + c] = s;
    H[blk * 36 + c * 6 + m] = s;
  } else if (l < kTri + 36) {
    const int m = (l - kTri) / 6, c = (l - kTri) % 6;
    H[36 + m * 6 + c] = s;  // Hij
    H[72 + c * 6 + m] = s;  // Hji = Hij^T
  } else {
    v[l - (2 * kTri + 36)] = s;  // vi (0..5), vj (6..11)
  }
}

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
