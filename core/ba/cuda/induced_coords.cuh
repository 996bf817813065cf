// The arithmetic of the fused induced-coordinates kernel (induced_coords_kernel.cu), per edge and per pixel, as
// __host__ __device__ functions: the kernel runs them on the GPU, ba::InducedCoordsHost (induced_coords.cc) and
// tests/core/ba/induced_coords_test.cc run the same code on the host against geo::ProjectiveTransform. Torch-free
// and CUDA-runtime-free.
//
// What geo::ProjectiveTransform(poses, disps, intr, src, dst, /*jacobian=*/false) returns for the layouts of
// slam::FactorGraph::InducedCoords / DistanceOneWay (every edge's source frame i supplies disparities and
// intrinsics for both views): G = T_j T_i^-1 (lietorch's quaternion product and rotation), X0 = ((u - cx) / fx,
// (v - cy) / fy, 1, d), X1 = G X0 = (R X0[0:3] + t d, d), DROID's Z clamp (Z1 < kMinDepth / 2 -> 1) and validity
// (Z1 > kMinDepth; X0's Z is 1, so its test always passes), coords = (fx X1 / Z + cx, fy Y1 / Z + cy).
#pragma once

#include <cstdint>

#include "core/ba/cuda/ba_assembly_terms.cuh"  // QuatRotate3, RelativePose, D3FLOW_HD, kMinDepth

namespace d3flow {
namespace ba {
namespace cuda {

// Inputs and outputs, all contiguous. poses [n, 7] T_cw (tx ty tz qx qy qz qw), disps [n, ht * wd], intrinsics
// [n, 4] (fx fy cx cy), ii / jj [e] int64 in [0, n); coords [e, ht * wd, 2], valid [e, ht * wd] (1 / 0).
template <typename T>
struct InducedArgs {
  const T* poses = nullptr;
  const T* disps = nullptr;
  const T* intrinsics = nullptr;
  const int64_t* ii = nullptr;
  const int64_t* jj = nullptr;
  int64_t n = 0, e = 0, ht = 0, wd = 0;
  // Edges with ii == jj (stereo, FactorGraph::InducedCoords): the target pose is TranslationX(stereo_tx) * T_i
  // (the right camera, stereo_tx = -baseline) instead of T_j.
  bool stereo_self_edges = false;
  T stereo_tx = T(0);
  // The relative pose keeps only its translation (FactorGraph::DistanceOneWay's translation-only flow).
  bool translation_only = false;
  T* coords = nullptr;
  T* valid = nullptr;
};

// Per-edge constants: G = T_j T_i^-1 and frame i's intrinsics and disparities.
template <typename T>
struct InducedEdge {
  T q[4], t[3];
  T fx, fy, cx, cy;
  const T* disps;  // [ht * wd] of frame i
};

template <typename T>
D3FLOW_HD inline InducedEdge<T> MakeInducedEdge(const InducedArgs<T>& a, int64_t k) {
  const int64_t i = a.ii[k], j = a.jj[k];
  const T* pi = a.poses + i * 7;
  T pj[7];
  for (int c = 0; c < 7; ++c) pj[c] = a.poses[j * 7 + c];
  if (a.stereo_self_edges && i == j) {
    // TranslationX(tx) * T_i: identity rotation, so the quaternion is T_i's and the translation t_i + (tx, 0, 0)
    // (what geo::Mul gives: lietorch's rotation by the identity quaternion is exact).
    pj[0] = a.stereo_tx + pi[0];
  }
  InducedEdge<T> s;
  RelativePose(pi, pj, s.q, s.t);  // G = T_j T_i^-1
  if (a.translation_only) s.q[0] = T(0), s.q[1] = T(0), s.q[2] = T(0), s.q[3] = T(1);
  const T* K = a.intrinsics + i * 4;  // frame ii's intrinsics for both views (DROID)
  s.fx = K[0], s.fy = K[1], s.cx = K[2], s.cy = K[3];
  s.disps = a.disps + i * a.ht * a.wd;
  return s;
}

// Pixel p (row p / wd, column p % wd) of edge k: coords[k, p] and valid[k, p].
template <typename T>
D3FLOW_HD inline void InducedPixel(const InducedArgs<T>& a, const InducedEdge<T>& s, int64_t k, int64_t p) {
  const T u = static_cast<T>(p % a.wd), v = static_cast<T>(p / a.wd);
  const T d = s.disps[p];
  const T x0[3] = {(u - s.cx) / s.fx, (v - s.cy) / s.fy, T(1)};
  T x1[3];
  QuatRotate3(s.q, x0, x1);
  const T X = x1[0] + s.t[0] * d, Y = x1[1] + s.t[1] * d, Zr = x1[2] + s.t[2] * d;
  const T Z = Zr < T(0.5 * kMinDepth) ? T(1) : Zr;
  const T zi = T(1) / Z;
  const int64_t o = k * a.ht * a.wd + p;
  a.coords[2 * o] = s.fx * (X * zi) + s.cx;
  a.coords[2 * o + 1] = s.fy * (Y * zi) + s.cy;
  a.valid[o] = Zr > T(kMinDepth) ? T(1) : T(0);
}

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
