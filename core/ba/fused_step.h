// The fused no-grad DBA step (ba::Options::fused_step, opt-in): FastStep's system (core/ba/dba.cc) computed by a
// handful of custom loops instead of ~450 ATen ops. The arithmetic is the __host__ __device__ functions of
// core/ba/cuda/ba_fused_terms.cuh (and ba_assembly_terms.cuh for the per-edge terms, se3_retract.cuh for the pose
// update): on CUDA tensors six kernel launches per step (assembly, depth terms, Schur blocks, the pose system with
// its Cholesky solve, the disparities, the pose update; ba_fused_cuda.cc), on CPU tensors the same functions in host
// loops (fused_step.cc; the kernels' parallel reductions and solve with cuda_order = true) -- so the CPU tests check
// the code the kernels run. Used by DenseBAStep's no-grad path when
// opts.fused_step is set; equal to FastStep to rounding (tests/core/ba/dba_fused_test.cc).
#pragma once

#include <cstdint>
#include <functional>
#include <utility>

#include <ATen/core/Tensor.h>

#include "core/ba/dba.h"

namespace d3flow {
namespace ba {

// The fused step solves the 6P x 6P pose system in one thread block per batch (a right-looking Cholesky, the matrix
// in shared memory when it fits): meant for the frontend's windows. DenseBAStep takes it only for P <=
// kFusedMaxFreePoses free poses (the default step beyond: larger systems, e.g. the backend's global BA over all
// keyframes, keep cuSOLVER / LAPACK). Not yet timed on a GPU since the kernels were parallelised (d3flow bench-dba).
constexpr int64_t kFusedMaxFreePoses = 32;

// The plan's sizes and device index tensors (dba.cc's SparseLayout, on the data's device, int64, contiguous).
struct FusedLayout {
  int64_t n = 0, e = 0, P = 0, fixed = 0, M = 0, nmax = 0;
  at::Tensor ii, jj, kx, kk, ez_slot, slot_pose, pair_idx, hidx, vidx;
};

// One step; inputs as DenseBAStep's (checked by the caller), no autograd. Returns (poses, disps).
// FusedStepHost: CPU tensors; emulated_threads > 1 runs the solve kernel's phases as that many "threads" one after
// the other (the kernel's strided split of the work, for tests; the same result bit for bit). FusedStepCuda: CUDA tensors (throws c10::Error in a build without the CUDA kernels).
std::pair<at::Tensor, at::Tensor> FusedStepHost(const FusedLayout& L, const at::Tensor& target,
                                                const at::Tensor& weight, const at::Tensor& eta,
                                                const at::Tensor& poses, const at::Tensor& disps,
                                                const at::Tensor& intrinsics, const Options& opts,
                                                int emulated_threads = 1, bool cuda_order = false);
std::pair<at::Tensor, at::Tensor> FusedStepCuda(const FusedLayout& L, const at::Tensor& target,
                                                const at::Tensor& weight, const at::Tensor& eta,
                                                const at::Tensor& poses, const at::Tensor& disps,
                                                const at::Tensor& intrinsics, const Options& opts);
// True when this build has the fused kernels (D3FLOW_WITH_CUDA).
bool HaveFusedStepKernel();

// FusedStepHost's cuda_order = true runs the CUDA kernels' parallel form instead (phase by phase, their thread
// counts: the Schur blocks' block-wide reduction over the pixels in the kernel's order, the chained scatters, the
// right-looking Cholesky, the one-warp substitutions; emulated_threads = the solve block's thread count, any value
// gives the same result bit for bit). For tests: the CUDA kernels' logic checked on the CPU.

// Where the CUDA solve kernel keeps the 6P x 6P matrix: kAuto = in (dynamic) shared memory when it fits the
// device's opt-in limit per block, else in the global workspace; kGlobal = always global (tests of the fallback).
// Process-wide.
enum class FusedSolveMemory { kAuto, kGlobal };
void SetFusedSolveMemory(FusedSolveMemory m);
FusedSolveMemory GetFusedSolveMemory();

// Per-kernel CUDA event times of FusedStepCuda (d3flow bench-dba): while a timer is set, every FusedStepCuda call
// records events around its launches, synchronises and adds the elapsed ms (not capturable: benchmarks only).
struct FusedKernelTimes {
  double assembly = 0, depth = 0, schur = 0, solve = 0, disp = 0, retract = 0;
  int64_t steps = 0;
  bool solve_shared = false;  // the last step's solve kept the matrix in shared memory
};
void SetFusedKernelTimer(FusedKernelTimes* t);  // nullptr: off
FusedKernelTimes* GetFusedKernelTimer();
// Mean ms per call of fn() over `repeats` calls, by CUDA events on the current stream of CUDA device
// `device_index` (bench-dba; throws in a build without the CUDA kernels).
double CudaEventTimeMs(const std::function<void()>& fn, int repeats, int device_index);

namespace detail {
// The workspace of one fused step in one buffer of T: sizes in elements, offsets of every array.
struct FusedWorkspace {
  int64_t H = 0, v = 0, Ez = 0, C = 0, w = 0, Q = 0, wm = 0, Epad = 0, Sg = 0, EQw = 0, S = 0, y = 0, ok = 0, dx = 0;
  int64_t link_head = 0, link_next = 0, col = 0, z = 0;
  int64_t total = 0;
};
inline FusedWorkspace MakeFusedWorkspace(int64_t b, int64_t e, int64_t hw, int64_t P, int64_t M, int64_t nmax) {
  FusedWorkspace w;
  int64_t off = 0;
  auto take = [&](int64_t n) {
    const int64_t o = off;
    off += (n + 7) / 8 * 8;  // 8-element alignment of every array
    return o;
  };
  const int64_t ns = M * nmax;
  w.H = take(b * e * 144), w.v = take(b * e * 12), w.Ez = take(b * e * 12 * hw), w.C = take(b * e * hw);
  w.w = take(b * e * hw), w.Q = take(b * M * hw), w.wm = take(b * M * hw), w.Epad = take(b * ns * 6 * hw);
  w.Sg = take(b * ns * nmax * 36), w.EQw = take(b * ns * 6), w.S = take(b * 36 * P * P), w.y = take(b * 6 * P);
  w.ok = take(b), w.dx = take(b * 6 * P);
  const int64_t links = 6 * e + M * nmax * nmax + M * nmax;  // cuda::SolveLinkCount (int32 in T-sized slots)
  w.link_head = take(b * links), w.link_next = take(b * links), w.col = take(b * 6 * P), w.z = take(b * 6 * P);
  w.total = off;
  return w;
}
}  // namespace detail

}  // namespace ba
}  // namespace d3flow
