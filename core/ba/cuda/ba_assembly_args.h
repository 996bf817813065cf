// Arguments of the CUDA DBA assembly kernel: raw pointers and sizes, plain C++ (no torch, no CUDA runtime) so the
// kernel's arithmetic (ba_assembly_terms.cuh) also compiles on the host. Terms and layouts: core/ba/ba_assembly.h.
#pragma once

#include <cstdint>

namespace d3flow {
namespace ba {
namespace cuda {

// Must equal geo::kMinDepth (checked by a static_assert in ba_assembly_cuda.cc).
constexpr double kMinDepth = 0.2;

// All pointers are contiguous device arrays of one dtype T (float or double), except ii/jj (int64).
template <typename T>
struct AssemblyArgs {
  const T* target = nullptr;      // [B, E, hw, 2] target pixel (u, v) in frame jj of every pixel of frame ii
  const T* weight = nullptr;      // [B, E, hw, 2]
  const T* poses = nullptr;       // [B, N, 7] SE3 T_cw (tx ty tz qx qy qz qw)
  const T* disps = nullptr;       // [B, N, hw] inverse depth
  const T* intrinsics = nullptr;  // [B, N, 4] fx fy cx cy (pixels of the hw grid)
  const int64_t* ii = nullptr;    // [E]
  const int64_t* jj = nullptr;    // [E]
  int64_t batch = 0, n = 0, e = 0, ht = 0, wd = 0;
  T weight_scale = T(1e-3);
  bool with_depth = true;  // false: only H and v are written
  T* H = nullptr;    // [B, E, 4, 6, 6] Hii, Hij, Hji, Hjj (fully written)
  T* v = nullptr;    // [B, E, 2, 6] vi, vj
  T* Ez = nullptr;   // [B, E, 2, 6, hw] Ei, Ej
  T* C = nullptr;    // [B, E, hw]
  T* w = nullptr;    // [B, E, hw]
};

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
