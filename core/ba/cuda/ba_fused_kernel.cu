// CUDA kernels of the fused no-grad DBA step (ba::Options::fused_step): four launches per step after the assembly
// kernel, each running __host__ __device__ functions of ba_fused_terms.cuh (the CPU path, core/ba/fused_step.cc,
// runs the same functions in host loops; FusedStepHost(..., cuda_order = true) emulates these kernels' parallel
// order phase by phase):
//   DepthKernel  one thread per (batch, source group, pixel)                 DepthPixel
//   SchurKernel  one block of kSchurThreads per (slot pair, batch): threads  SchurPartial, SchurStore
//                over the pixels, 42 partial sums each, warp shuffles, the
//                warps summed in order by shared memory (deterministic)
//   SolveKernel  one block of kSolveThreads per batch: chained scatters      SolveLinksZero ... BackColumn
//                (every S / y entry owned by one thread, edge order), the
//                damping, the right-looking Cholesky (all threads on every
//                column: scale, then the trailing triangle; 2 barriers per
//                column), the substitutions on one warp (__syncwarp per
//                column); the 6P x 6P matrix in dynamic shared memory when
//                it fits (cudaFuncSetAttribute beyond 48 KB), else global
//   DispKernel   one thread per (batch, frame, pixel)                        DispPixel
// Torch-free: compiles with nvcc alone (the tensor wrapper is ba_fused_cuda.cc).
#include "core/ba/cuda/ba_fused_kernel.h"

#include <atomic>

namespace d3flow {
namespace ba {
namespace cuda {
namespace {

constexpr int kPixelThreads = 256;
constexpr int kMaxDevices = 64;

template <typename T>
__global__ void DepthKernel(FusedArgs<T> a) {
  const int64_t k = int64_t(blockIdx.x) * kPixelThreads + threadIdx.x;
  if (k >= a.batch * a.M * a.hw) return;
  const int64_t p = k % a.hw, m = (k / a.hw) % a.M, b = k / (a.hw * a.M);
  DepthPixel(a, b, m, p);
}

template <typename T>
__global__ void __launch_bounds__(kSchurThreads) SchurKernel(FusedArgs<T> a) {
  const int64_t pair = blockIdx.x, b = blockIdx.y, nm = a.nmax;
  const int64_t m = pair / (nm * nm), r = (pair / nm) % nm, s = pair % nm;
  if (!SchurPairUsed(a, m, r, s)) return;  // uniform over the block
  const int t = threadIdx.x, lane = t & 31, warp = t >> 5;
  T acc[kSchurEntries];
  SchurPartial(a, b, m, r, s, t, kSchurThreads, acc);
#pragma unroll
  for (int l = 0; l < kSchurEntries; ++l)
#pragma unroll
    for (int off = 16; off >= 1; off /= 2) acc[l] += __shfl_down_sync(0xffffffffu, acc[l], off);
  __shared__ T red[kSchurThreads / 32][kSchurEntries];
  if (lane == 0)
#pragma unroll
    for (int l = 0; l < kSchurEntries; ++l) red[warp][l] = acc[l];
  __syncthreads();
  if (t < kSchurEntries) {
    T v = red[0][t];
    for (int w = 1; w < kSchurThreads / 32; ++w) v += red[w][t];
    SchurStore(a, b, m, r, s, t, v);
  }
}

extern __shared__ __align__(16) unsigned char fused_solve_smem[];

template <typename T, bool kShared>
__global__ void __launch_bounds__(kSolveThreads) SolveKernel(FusedArgs<T> a) {
  const int64_t b = blockIdx.x, n6 = a.P * 6, lc = SolveLinkCount(a.e, a.M, a.nmax);
  const int t = threadIdx.x, nt = blockDim.x;
  T* smem = reinterpret_cast<T*>(fused_solve_smem);
  T* S = kShared ? smem : a.S + b * n6 * n6;
  T* y = kShared ? smem + n6 * n6 : a.y + b * n6;
  T* col = kShared ? smem + n6 * n6 + n6 : a.col + b * n6;
  T* z = kShared ? smem + n6 * n6 + 2 * n6 : a.z + b * n6;
  int* head = a.link_head + b * lc;
  int* next = a.link_next + b * lc;
  SolveLinksZero(a, head, next, S, y, t, nt);
  __syncthreads();
  SolveScatterEdges(a, b, head, next, S, y, t, nt);
  __syncthreads();
  SolveDamp(a, S, t, nt);
  __syncthreads();
  SolveScatterSchur(a, b, head, next, S, y, t, nt);
  __syncthreads();
  bool ok = true;
  for (int64_t j = 0; j < n6; ++j) {
    if (!(S[j * n6 + j] > T(0))) {  // every thread reads the same pivot after the barrier: a uniform break
      ok = false;
      break;
    }
    CholScaleColumn(S, col, n6, j, t, nt);
    __syncthreads();
    CholTrailing(S, col, n6, j, t, nt);
    __syncthreads();
  }
  if (t == 0) a.ok[b] = ok ? 1 : 0;
  T* x = a.dx + b * n6;
  if (!ok) {
    for (int64_t i = t; i < n6; i += nt) x[i] = T(0);
    return;
  }
  if (t < kSubstituteThreads) {
    for (int64_t j = 0; j < n6; ++j) {
      ForwardColumn(S, y, z, n6, j, t, kSubstituteThreads);
      __syncwarp();
    }
    for (int64_t i = n6 - 1; i >= 0; --i) {
      BackColumn(S, z, x, n6, i, t, kSubstituteThreads);
      __syncwarp();
    }
  }
}

template <typename T>
__global__ void DispKernel(FusedArgs<T> a) {
  const int64_t k = int64_t(blockIdx.x) * kPixelThreads + threadIdx.x;
  if (k >= a.batch * a.n * a.hw) return;
  const int64_t p = k % a.hw, f = (k / a.hw) % a.n, b = k / (a.hw * a.n);
  DispPixel(a, b, f, p);
}

unsigned Blocks(int64_t total, int threads) { return static_cast<unsigned>((total + threads - 1) / threads); }

}  // namespace

template <typename T>
cudaError_t LaunchFusedStep(const FusedArgs<T>& a, cudaStream_t stream, bool force_global_solve, cudaEvent_t* events,
                            bool* solve_shared) {
  if (a.batch == 0) return cudaSuccess;
  cudaError_t err;
  if (a.M * a.hw > 0) {
    DepthKernel<T><<<Blocks(a.batch * a.M * a.hw, kPixelThreads), kPixelThreads, 0, stream>>>(a);
    if ((err = cudaGetLastError()) != cudaSuccess) return err;
  }
  if (events != nullptr && (err = cudaEventRecord(events[0], stream)) != cudaSuccess) return err;
  if (a.P > 0) {
    const int64_t pairs = a.M * a.nmax * a.nmax;
    if (pairs > 0) {
      SchurKernel<T><<<dim3(static_cast<unsigned>(pairs), static_cast<unsigned>(a.batch)), kSchurThreads, 0,
                       stream>>>(a);
      if ((err = cudaGetLastError()) != cudaSuccess) return err;
    }
    if (events != nullptr && (err = cudaEventRecord(events[1], stream)) != cudaSuccess) return err;
    const int64_t n6 = a.P * 6;
    const size_t smem = static_cast<size_t>(n6 * n6 + 3 * n6) * sizeof(T);
    bool shared = false;
    if (!force_global_solve) {
      int dev = 0, optin = 0;
      if ((err = cudaGetDevice(&dev)) != cudaSuccess) return err;
      if ((err = cudaDeviceGetAttribute(&optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, dev)) != cudaSuccess)
        return err;
      shared = smem <= static_cast<size_t>(optin);
      if (shared && smem > 48 * 1024) {
        // Raised once per device to the opt-in limit (the first, eager step; nothing to do later, e.g. while a graph
        // captures): the attribute only permits launches up to that size.
        static std::atomic<bool> raised[kMaxDevices];
        if (dev >= kMaxDevices || !raised[dev].load()) {
          if ((err = cudaFuncSetAttribute(SolveKernel<T, true>, cudaFuncAttributeMaxDynamicSharedMemorySize, optin)) !=
              cudaSuccess)
            return err;
          if (dev < kMaxDevices) raised[dev].store(true);
        }
      }
    }
    if (solve_shared != nullptr) *solve_shared = shared;
    if (shared)
      SolveKernel<T, true><<<static_cast<unsigned>(a.batch), kSolveThreads, smem, stream>>>(a);
    else
      SolveKernel<T, false><<<static_cast<unsigned>(a.batch), kSolveThreads, 0, stream>>>(a);
    if ((err = cudaGetLastError()) != cudaSuccess) return err;
    if (events != nullptr && (err = cudaEventRecord(events[2], stream)) != cudaSuccess) return err;
  }
  if (a.P == 0 && events != nullptr) {
    if ((err = cudaEventRecord(events[1], stream)) != cudaSuccess) return err;
    if ((err = cudaEventRecord(events[2], stream)) != cudaSuccess) return err;
  }
  if (a.n * a.hw > 0) {
    DispKernel<T><<<Blocks(a.batch * a.n * a.hw, kPixelThreads), kPixelThreads, 0, stream>>>(a);
    if ((err = cudaGetLastError()) != cudaSuccess) return err;
  }
  if (events != nullptr && (err = cudaEventRecord(events[3], stream)) != cudaSuccess) return err;
  return cudaSuccess;
}

template cudaError_t LaunchFusedStep<float>(const FusedArgs<float>&, cudaStream_t, bool, cudaEvent_t*, bool*);
template cudaError_t LaunchFusedStep<double>(const FusedArgs<double>&, cudaStream_t, bool, cudaEvent_t*, bool*);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
