// The arithmetic of the fused no-grad DBA step (ba::Options::fused_step), as __host__ __device__ functions: the CUDA
// kernels (ba_fused_kernel.cu) run them with one thread per work item, and the CPU path (core/ba/fused_step.cc) runs
// exactly the same functions in host loops (thread 0 of 1). Torch-free and CUDA-runtime-free.
//
// It is FastStep's system (core/ba/dba.cc) in the same sparse slot layout, with the per-edge terms of the assembly
// (ba_assembly.h, EdgeTerms) as input:
//   1. DepthPixel (per batch, source group m, pixel p): C = sum_k C_k + 1e-7 (+ eta), Q = 1 / C, w = sum_k w_k,
//      and the slot rows of the pose-depth coupling Epad[m, slot] = sum of the Ez of the edges in that slot.
//   2. SchurEntry (per batch, slot pair (r, s) of group m, entry l of 42): Sg[r, s](i, j) = sum_p E_ri Q E_sj
//      (l < 36) and, for s == 0, EQw[r](i) = sum_p E_ri (Q w) (36 <= l < 42).
//   3. The pose system of one batch (SystemScatter*, Damp*, Cholesky*, Solve*): S = scatter(H) (blocks touching a
//      fixed pose dropped), diag += diag * lm + ep, S -= scatter(Sg); y = scatter(v) - scatter(EQw); in-place
//      left-looking Cholesky of the 6P x 6P matrix (a batch whose pivot is not > 0 -- LAPACK's potrf test -- is not
//      positive definite and gets dx = 0, as CholeskySolve), forward and back substitution.
//   4. DispPixel (per batch, frame, pixel): d + Q (w - sum_slots E . dx) for source frames, then DROID's clamps
//      (d > max_disp -> 0, d >= min_disp) on every frame, as FastStep applies them to the whole tensor.
// The pose update Exp(dx) T of the free frames is se3_retract.cuh (ba::RetractPosesHost / RetractPosesCuda).
// Same order of every sum as FastStep's scatters (edge order); the pixel sums of Sg and EQw and the Cholesky run
// sequentially, where FastStep's matmul / LAPACK block them: equal to rounding.
// The CUDA kernels run the parallel form further down (SchurPartial / SchurStore, Solve*, Chol*, *Column): the pixel
// sums as a block-wide reduction, the scatters by chains (same edge order), a right-looking Cholesky and one-warp
// substitutions -- another rounding order than the host loops above, the same to rounding; FusedStepHost's
// cuda_order emulates it on the CPU.
#pragma once

#include <cmath>
#include <cstdint>

#ifdef __CUDACC__
#define D3FLOW_FHD __host__ __device__
#else
#define D3FLOW_FHD
#endif

namespace d3flow {
namespace ba {
namespace cuda {

template <typename T>
D3FLOW_FHD inline T FusedSqrt(T x) {
#ifdef __CUDA_ARCH__
  return ::sqrt(x);
#else
  return std::sqrt(x);
#endif
}

constexpr int kSchurEntries = 42;  // 36 entries of Sg[r, s] + 6 of EQw[r]

// Raw pointers (contiguous) and sizes of one fused step; the workspace arrays are written by the step.
template <typename T>
struct FusedArgs {
  int64_t batch = 0, n = 0, e = 0, hw = 0;
  int64_t P = 0, fixed = 0, M = 0, nmax = 0;  // free poses, fixed poses, source groups, slots per group
  T lm = T(0), ep = T(0), min_disp = T(0), max_disp = T(0);
  // The plan's layout (dba.cc's SparseLayout): kx [M], kk [E], ez_slot [2E], slot_pose [M nmax], pair_idx
  // [M nmax nmax], hidx [4E], vidx [2E].
  const int64_t *kx = nullptr, *kk = nullptr, *ez_slot = nullptr, *slot_pose = nullptr, *pair_idx = nullptr,
                *hidx = nullptr, *vidx = nullptr;
  // Per-edge terms: H [B, E, 4, 6, 6], v [B, E, 2, 6], Ez [B, E, 2, 6, hw], C, w [B, E, hw].
  const T *H = nullptr, *v = nullptr, *Ez = nullptr, *C = nullptr, *w = nullptr;
  const T* eta = nullptr;    // [B, N, hw] or null
  const T* disps = nullptr;  // [B, N, hw]
  // Workspace.
  T* Q = nullptr;     // [B, M, hw]
  T* wm = nullptr;    // [B, M, hw]
  T* Epad = nullptr;  // [B, M nmax, 6, hw]
  T* Sg = nullptr;    // [B, M nmax nmax, 36]
  T* EQw = nullptr;   // [B, M nmax, 6]
  T* S = nullptr;     // [B, 6P, 6P] (its lower triangle becomes the Cholesky factor)
  T* y = nullptr;     // [B, 6P] (becomes the solution)
  int* ok = nullptr;  // [B] 1 = positive definite
  // Workspace of the parallel solve (kernels, FusedStepHost's cuda_order): per batch SolveLinkCount ints each, and
  // 6P values each.
  int *link_head = nullptr, *link_next = nullptr;
  T *col = nullptr, *z = nullptr;
  // Outputs.
  T* dx = nullptr;         // [B, 6P]
  T* out_disps = nullptr;  // [B, N, hw]
};

// 1. Depth block of source group m at pixel p of batch b.
template <typename T>
D3FLOW_FHD inline void DepthPixel(const FusedArgs<T>& a, int64_t b, int64_t m, int64_t p) {
  const int64_t hw = a.hw, nm = a.nmax, ns = a.M * nm;
  T* ep = a.Epad + ((b * ns + m * nm) * 6) * hw + p;
  for (int64_t l = 0; l < nm * 6; ++l) ep[l * hw] = T(0);
  T c = T(0), w = T(0);
  for (int64_t k = 0; k < a.e; ++k) {
    if (a.kk[k] != m) continue;
    c += a.C[(b * a.e + k) * hw + p];
    w += a.w[(b * a.e + k) * hw + p];
    for (int side = 0; side < 2; ++side) {
      const int64_t slot = a.ez_slot[2 * k + side];
      if (slot >= ns) continue;  // a fixed pose
      const T* ez = a.Ez + ((b * a.e + k) * 12 + side * 6) * hw + p;
      T* dst = a.Epad + ((b * ns + slot) * 6) * hw + p;
      for (int i = 0; i < 6; ++i) dst[i * hw] += ez[i * hw];
    }
  }
  c += T(1e-7);
  if (a.eta != nullptr) c += a.eta[(b * a.n + a.kx[m]) * hw + p];
  a.Q[(b * a.M + m) * hw + p] = T(1) / c;
  a.wm[(b * a.M + m) * hw + p] = w;
}

// Whether slot pair (r, s) of group m contributes (both slots hold free poses).
template <typename T>
D3FLOW_FHD inline bool SchurPairUsed(const FusedArgs<T>& a, int64_t m, int64_t r, int64_t s) {
  return a.pair_idx[(m * a.nmax + r) * a.nmax + s] < a.P * a.P;
}

// 2. Entry l (< kSchurEntries) of slot pair (r, s) of group m, batch b: a sum over the hw pixels.
template <typename T>
D3FLOW_FHD inline void SchurEntry(const FusedArgs<T>& a, int64_t b, int64_t m, int64_t r, int64_t s, int l) {
  const int64_t hw = a.hw, nm = a.nmax, ns = a.M * nm;
  const T* Q = a.Q + (b * a.M + m) * hw;
  if (l < 36) {
    const int i = l / 6, j = l % 6;
    const T* er = a.Epad + ((b * ns + m * nm + r) * 6 + i) * hw;
    const T* es = a.Epad + ((b * ns + m * nm + s) * 6 + j) * hw;
    T acc = T(0);
    for (int64_t p = 0; p < hw; ++p) acc += (er[p] * Q[p]) * es[p];
    a.Sg[((b * ns + m * nm + r) * nm + s) * 36 + l] = acc;
  } else if (s == 0) {
    const int i = l - 36;
    const T* er = a.Epad + ((b * ns + m * nm + r) * 6 + i) * hw;
    const T* w = a.wm + (b * a.M + m) * hw;
    T acc = T(0);
    for (int64_t p = 0; p < hw; ++p) acc += er[p] * (Q[p] * w[p]);
    a.EQw[(b * ns + m * nm + r) * 6 + i] = acc;
  }
}

// 3a. S = 0, y = 0 (entries t, t + nt, ...).
template <typename T>
D3FLOW_FHD inline void SystemZero(const FusedArgs<T>& a, int64_t b, int t, int nt) {
  const int64_t n6 = a.P * 6;
  T* S = a.S + b * n6 * n6;
  T* y = a.y + b * n6;
  for (int64_t l = t; l < n6 * n6; l += nt) S[l] = T(0);
  for (int64_t l = t; l < n6; l += nt) y[l] = T(0);
}

// Element (i, j) of 6x6 block `dest` (= pi * P + pj) of S.
template <typename T>
D3FLOW_FHD inline T& BlockEntry(const FusedArgs<T>& a, T* S, int64_t dest, int i, int j) {
  const int64_t n6 = a.P * 6, pi = dest / a.P, pj = dest % a.P;
  return S[(pi * 6 + i) * n6 + pj * 6 + j];
}

// 3b. The pose blocks and gradients of the edges (entry l < 36 of every block, l < 6 of every gradient), in edge
// order. Thread t owns entries l = t, t + nt, ... of every block, so no two threads write one element.
template <typename T>
D3FLOW_FHD inline void SystemScatterEdges(const FusedArgs<T>& a, int64_t b, int t, int nt) {
  const int64_t n6 = a.P * 6, PP = a.P * a.P;
  T* S = a.S + b * n6 * n6;
  T* y = a.y + b * n6;
  for (int l = t; l < 36; l += nt) {
    for (int64_t h = 0; h < 4 * a.e; ++h) {
      const int64_t dest = a.hidx[h];
      if (dest < PP) BlockEntry(a, S, dest, l / 6, l % 6) += a.H[(b * 4 * a.e + h) * 36 + l];
    }
  }
  for (int l = t; l < 6; l += nt) {
    for (int64_t g = 0; g < 2 * a.e; ++g) {
      const int64_t dest = a.vidx[g];
      if (dest < a.P) y[dest * 6 + l] += a.v[(b * 2 * a.e + g) * 6 + l];
    }
  }
}

// 3c. FastStep's damping on the diagonal: S_dd += S_dd * lm + ep.
template <typename T>
D3FLOW_FHD inline void SystemDamp(const FusedArgs<T>& a, int64_t b, int t, int nt) {
  const int64_t n6 = a.P * 6;
  T* S = a.S + b * n6 * n6;
  for (int64_t d = t; d < n6; d += nt) {
    T& s = S[d * n6 + d];
    s += s * a.lm + a.ep;
  }
}

// 3d. The Schur correction: S -= scatter(Sg), y -= scatter(EQw), in slot order.
template <typename T>
D3FLOW_FHD inline void SystemScatterSchur(const FusedArgs<T>& a, int64_t b, int t, int nt) {
  const int64_t n6 = a.P * 6, PP = a.P * a.P, ns = a.M * a.nmax;
  T* S = a.S + b * n6 * n6;
  T* y = a.y + b * n6;
  for (int l = t; l < 36; l += nt) {
    for (int64_t pr = 0; pr < ns * a.nmax; ++pr) {
      const int64_t dest = a.pair_idx[pr];
      if (dest < PP) BlockEntry(a, S, dest, l / 6, l % 6) -= a.Sg[(b * ns * a.nmax + pr) * 36 + l];
    }
  }
  for (int l = t; l < 6; l += nt) {
    for (int64_t sl = 0; sl < ns; ++sl) {
      const int64_t dest = a.slot_pose[sl];
      if (dest < a.P) y[dest * 6 + l] -= a.EQw[(b * ns + sl) * 6 + l];
    }
  }
}

// 3e. Left-looking Cholesky, column j: the pivot (one thread), then the entries below it (rows i > j, any thread).
// CholeskyPivot returns false when the pivot is not > 0 (or NaN): not positive definite.
template <typename T>
D3FLOW_FHD inline bool CholeskyPivot(T* S, int64_t n6, int64_t j) {
  T d = S[j * n6 + j];
  for (int64_t k = 0; k < j; ++k) d -= S[j * n6 + k] * S[j * n6 + k];
  if (!(d > T(0))) return false;
  S[j * n6 + j] = FusedSqrt(d);
  return true;
}
template <typename T>
D3FLOW_FHD inline void CholeskyBelow(T* S, int64_t n6, int64_t j, int64_t i) {
  T s = S[i * n6 + j];
  for (int64_t k = 0; k < j; ++k) s -= S[i * n6 + k] * S[j * n6 + k];
  S[i * n6 + j] = s / S[j * n6 + j];
}

// 3f. L z = y then L^T x = z in place in y (one thread), and dx = ok ? x : 0.
template <typename T>
D3FLOW_FHD inline void CholeskySubstitute(const FusedArgs<T>& a, int64_t b) {
  const int64_t n6 = a.P * 6;
  const T* L = a.S + b * n6 * n6;
  T* y = a.y + b * n6;
  T* dx = a.dx + b * n6;
  if (!a.ok[b]) {
    for (int64_t i = 0; i < n6; ++i) dx[i] = T(0);
    return;
  }
  for (int64_t i = 0; i < n6; ++i) {
    T s = y[i];
    for (int64_t k = 0; k < i; ++k) s -= L[i * n6 + k] * y[k];
    y[i] = s / L[i * n6 + i];
  }
  for (int64_t i = n6 - 1; i >= 0; --i) {
    T s = y[i];
    for (int64_t k = i + 1; k < n6; ++k) s -= L[k * n6 + i] * y[k];
    y[i] = s / L[i * n6 + i];
  }
  for (int64_t i = 0; i < n6; ++i) dx[i] = y[i];
}

// ---- The parallel form the CUDA kernels run (ba_fused_kernel.cu); the CPU emulates it with
// FusedStepHost(..., cuda_order = true), phase by phase, so its logic is tested without a GPU. ----
constexpr int kSchurThreads = 128;  // threads per Schur block (a block-wide reduction over the pixels)
constexpr int kSolveThreads = 256;  // threads per solve block
constexpr int kSubstituteThreads = 32;  // one warp substitutes

// 2'. Thread t's partial sums (of nt threads) of the 42 entries of slot pair (r, s): pixels t, t + nt, ...;
// entries 36.. only for s == 0. The kernel then sums the threads by warp shuffles (lane + 16, + 8, ... + 1) and
// the warps in order (SchurReduceOrder).
template <typename T>
D3FLOW_FHD inline void SchurPartial(const FusedArgs<T>& a, int64_t b, int64_t m, int64_t r, int64_t s, int t, int nt,
                                    T acc[kSchurEntries]) {
  const int64_t hw = a.hw, nm = a.nmax, ns = a.M * nm;
  const T* Q = a.Q + (b * a.M + m) * hw;
  const T* w = a.wm + (b * a.M + m) * hw;
  const T* er = a.Epad + ((b * ns + m * nm + r) * 6) * hw;
  const T* es = a.Epad + ((b * ns + m * nm + s) * 6) * hw;
  for (int l = 0; l < kSchurEntries; ++l) acc[l] = T(0);
  const bool with_w = (s == 0);
  for (int64_t p = t; p < hw; p += nt) {
    const T q = Q[p];
    T eq[6], e2[6];
    for (int i = 0; i < 6; ++i) eq[i] = er[i * hw + p] * q, e2[i] = es[i * hw + p];
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) acc[i * 6 + j] += eq[i] * e2[j];
    if (with_w) {
      const T qw = q * w[p];
      for (int i = 0; i < 6; ++i) acc[36 + i] += er[i * hw + p] * qw;
    }
  }
}
// Where the reduced entry l of pair (r, s) goes (false: not written, l >= 36 with s != 0).
template <typename T>
D3FLOW_FHD inline void SchurStore(const FusedArgs<T>& a, int64_t b, int64_t m, int64_t r, int64_t s, int l, T v) {
  const int64_t nm = a.nmax, ns = a.M * nm;
  if (l < 36) a.Sg[((b * ns + m * nm + r) * nm + s) * 36 + l] = v;
  else if (s == 0) a.EQw[(b * ns + m * nm + r) * 6 + (l - 36)] = v;
}

// 3'. The solve of one batch, phase by phase (a barrier between phases), thread t of nt. The scatters walk, per
// destination, the chain of the index entries with that destination in index order (SolveLinks: head flag and next
// index), so every S / y entry is owned by one thread and summed in FastStep's (edge / slot) order; no atomics.
// Work arrays (int32, per batch): links [4E + 2E + M nmax nmax + M nmax] heads, the same count of nexts.
D3FLOW_FHD inline int64_t SolveLinkCount(int64_t e, int64_t M, int64_t nmax) {
  return 6 * e + M * nmax * nmax + M * nmax;
}
// Entries with a destination >= limit (a fixed pose, an unused slot pair) are no one's: no head, no scan.
D3FLOW_FHD inline void LinkOne(const int64_t* idx, int64_t n, int64_t i, int64_t limit, int* head, int* next) {
  const int64_t d = idx[i];
  if (d >= limit) {
    head[i] = 0;
    next[i] = -1;
    return;
  }
  int h = 1;
  for (int64_t k = 0; k < i; ++k)
    if (idx[k] == d) {
      h = 0;
      break;
    }
  int nx = -1;
  for (int64_t k = i + 1; k < n; ++k)
    if (idx[k] == d) {
      nx = static_cast<int>(k);
      break;
    }
  head[i] = h;
  next[i] = nx;
}
// Phase A: the links and S = 0, y = 0.
template <typename T>
D3FLOW_FHD inline void SolveLinksZero(const FusedArgs<T>& a, int* head, int* next, T* S, T* y, int t, int nt) {
  const int64_t e4 = 4 * a.e, e2 = 2 * a.e, np = a.M * a.nmax * a.nmax, ns = a.M * a.nmax;
  const int64_t total = e4 + e2 + np + ns, PP = a.P * a.P;
  for (int64_t i = t; i < total; i += nt) {
    if (i < e4) LinkOne(a.hidx, e4, i, PP, head, next);
    else if (i < e4 + e2) LinkOne(a.vidx, e2, i - e4, a.P, head + e4, next + e4);
    else if (i < e4 + e2 + np) LinkOne(a.pair_idx, np, i - e4 - e2, PP, head + e4 + e2, next + e4 + e2);
    else LinkOne(a.slot_pose, ns, i - e4 - e2 - np, a.P, head + e4 + e2 + np, next + e4 + e2 + np);
  }
  const int64_t n6 = a.P * 6;
  for (int64_t l = t; l < n6 * n6; l += nt) S[l] = T(0);
  for (int64_t l = t; l < n6; l += nt) y[l] = T(0);
}
template <typename T>
D3FLOW_FHD inline T& SolveEntry(const FusedArgs<T>& a, T* S, int64_t dest, int l) {
  const int64_t n6 = a.P * 6, pi = dest / a.P, pj = dest % a.P;
  return S[(pi * 6 + l / 6) * n6 + pj * 6 + l % 6];
}
// Phase B: S = scatter(H), y = scatter(v) (work items: chain head x entry).
template <typename T>
D3FLOW_FHD inline void SolveScatterEdges(const FusedArgs<T>& a, int64_t b, const int* head, const int* next, T* S,
                                         T* y, int t, int nt) {
  const int64_t e4 = 4 * a.e, e2 = 2 * a.e, PP = a.P * a.P;
  for (int64_t q = t; q < (e4 + e2) * 36; q += nt) {
    const int64_t i = q / 36;
    const int l = static_cast<int>(q % 36);
    if (i < e4) {
      if (!head[i] || a.hidx[i] >= PP) continue;
      T acc = T(0);
      for (int64_t h = i; h >= 0; h = next[h]) acc += a.H[(b * e4 + h) * 36 + l];
      SolveEntry(a, S, a.hidx[i], l) = acc;
    } else {
      const int64_t g0 = i - e4;
      if (l >= 6 || !head[e4 + g0] || a.vidx[g0] >= a.P) continue;
      T acc = T(0);
      for (int64_t g = g0; g >= 0; g = next[e4 + g]) acc += a.v[(b * e2 + g) * 6 + l];
      y[a.vidx[g0] * 6 + l] = acc;
    }
  }
}
// Phase C: the damping (SystemDamp on S).
template <typename T>
D3FLOW_FHD inline void SolveDamp(const FusedArgs<T>& a, T* S, int t, int nt) {
  const int64_t n6 = a.P * 6;
  for (int64_t d = t; d < n6; d += nt) {
    T& s = S[d * n6 + d];
    s += s * a.lm + a.ep;
  }
}
// Phase D: S -= scatter(Sg), y -= scatter(EQw).
template <typename T>
D3FLOW_FHD inline void SolveScatterSchur(const FusedArgs<T>& a, int64_t b, const int* head, const int* next, T* S,
                                         T* y, int t, int nt) {
  const int64_t e6 = 6 * a.e, np = a.M * a.nmax * a.nmax, ns = a.M * a.nmax, PP = a.P * a.P;
  const int* hp = head + e6;
  const int* np_ = next + e6;
  const int* hs = head + e6 + np;
  const int* ns_ = next + e6 + np;
  for (int64_t q = t; q < (np + ns) * 36; q += nt) {
    const int64_t i = q / 36;
    const int l = static_cast<int>(q % 36);
    if (i < np) {
      if (!hp[i] || a.pair_idx[i] >= PP) continue;
      T& dst = SolveEntry(a, S, a.pair_idx[i], l);
      T acc = dst;
      for (int64_t pr = i; pr >= 0; pr = np_[pr]) acc -= a.Sg[(b * np + pr) * 36 + l];
      dst = acc;
    } else {
      const int64_t s0 = i - np;
      if (l >= 6 || !hs[s0] || a.slot_pose[s0] >= a.P) continue;
      T& dst = y[a.slot_pose[s0] * 6 + l];
      T acc = dst;
      for (int64_t sl = s0; sl >= 0; sl = ns_[sl]) acc -= a.EQw[(b * ns + sl) * 6 + l];
      dst = acc;
    }
  }
}
// Right-looking Cholesky of the lower triangle, column j (the caller checks S[j, j] > 0 first, on every thread):
// phase E1 scales the column below the pivot (into S and col), phase E2 writes the pivot and updates the trailing
// lower triangle, S[i, k] -= col[i] col[k] (j < k <= i).
template <typename T>
D3FLOW_FHD inline void CholScaleColumn(T* S, T* col, int64_t n6, int64_t j, int t, int nt) {
  const T ljj = FusedSqrt(S[j * n6 + j]);
  for (int64_t i = j + 1 + t; i < n6; i += nt) {
    const T v = S[i * n6 + j] / ljj;
    S[i * n6 + j] = v;
    col[i] = v;
  }
}
template <typename T>
D3FLOW_FHD inline void CholTrailing(T* S, const T* col, int64_t n6, int64_t j, int t, int nt) {
  if (t == 0) S[j * n6 + j] = FusedSqrt(S[j * n6 + j]);
  // Threads as a (nt / tw) x tw grid over (rows, columns) of the trailing triangle: no division per entry; every
  // entry gets one subtraction, so any nt gives the same bits.
  const int tw = nt < 32 ? nt : 32, rows = nt / tw;
  if (t >= rows * tw) return;
  for (int64_t i = j + 1 + t / tw; i < n6; i += rows) {
    const T ci = col[i];
    for (int64_t k = j + 1 + t % tw; k <= i; k += tw) S[i * n6 + k] -= ci * col[k];
  }
}
// Substitutions, one column per phase: forward L z = y (y updated in place below j), back L^T x = z (z updated in
// place above i); x is written to dx.
template <typename T>
D3FLOW_FHD inline void ForwardColumn(const T* L, T* y, T* z, int64_t n6, int64_t j, int t, int nt) {
  const T zj = y[j] / L[j * n6 + j];
  if (t == 0) z[j] = zj;
  for (int64_t i = j + 1 + t; i < n6; i += nt) y[i] -= L[i * n6 + j] * zj;
}
template <typename T>
D3FLOW_FHD inline void BackColumn(const T* L, T* z, T* x, int64_t n6, int64_t i, int t, int nt) {
  const T xi = z[i] / L[i * n6 + i];
  if (t == 0) x[i] = xi;
  for (int64_t k = t; k < i; k += nt) z[k] -= L[i * n6 + k] * xi;
}

// 4. The disparity of frame f at pixel p of batch b after the step, with the clamps.
template <typename T>
D3FLOW_FHD inline void DispPixel(const FusedArgs<T>& a, int64_t b, int64_t f, int64_t p) {
  const int64_t hw = a.hw, nm = a.nmax, ns = a.M * nm;
  T d = a.disps[(b * a.n + f) * hw + p];
  for (int64_t m = 0; m < a.M; ++m) {
    if (a.kx[m] != f) continue;
    T ex = T(0);
    if (a.P > 0) {
      for (int64_t r = 0; r < nm; ++r) {
        const int64_t pose = a.slot_pose[m * nm + r];
        if (pose >= a.P) continue;  // an empty slot (FastStep pads dx with a zero row)
        const T* er = a.Epad + ((b * ns + m * nm + r) * 6) * hw + p;
        const T* x = a.dx + (b * a.P + pose) * 6;
        for (int i = 0; i < 6; ++i) ex += x[i] * er[i * hw];
      }
    }
    const int64_t q = (b * a.M + m) * hw + p;
    d += (a.wm[q] - ex) * a.Q[q];
    break;
  }
  if (d > a.max_disp) d = T(0);
  if (d < a.min_disp) d = a.min_disp;
  a.out_disps[(b * a.n + f) * hw + p] = d;
}

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
