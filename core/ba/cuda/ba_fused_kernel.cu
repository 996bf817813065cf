// CUDA kernels of the fused no-grad DBA step (ba::Options::fused_step): four launches per step after the assembly
// kernel, each running the __host__ __device__ functions of ba_fused_terms.cuh that the CPU path
// (core/ba/fused_step.cc) runs in host loops:
//   DepthKernel  one thread per (batch, source group, pixel)            DepthPixel
//   SchurKernel  one block per (slot pair, batch), a thread per entry   SchurEntry
//   SolveKernel  one block per batch: scatters, damping, Cholesky       SystemZero ... CholeskySubstitute
//                (the 6P x 6P matrix in the global workspace; one __syncthreads per phase and two per column)
//   DispKernel   one thread per (batch, frame, pixel)                   DispPixel
// Torch-free: compiles with nvcc alone (the tensor wrapper is ba_fused_cuda.cc).
#include "core/ba/cuda/ba_fused_kernel.h"

namespace d3flow {
namespace ba {
namespace cuda {
namespace {

constexpr int kPixelThreads = 256;
constexpr int kSchurThreads = 64;  // >= kSchurEntries
constexpr int kSolveThreads = 256;

template <typename T>
__global__ void DepthKernel(FusedArgs<T> a) {
  const int64_t k = int64_t(blockIdx.x) * kPixelThreads + threadIdx.x;
  if (k >= a.batch * a.M * a.hw) return;
  const int64_t p = k % a.hw, m = (k / a.hw) % a.M, b = k / (a.hw * a.M);
  DepthPixel(a, b, m, p);
}

template <typename T>
__global__ void SchurKernel(FusedArgs<T> a) {
  const int64_t pair = blockIdx.x, b = blockIdx.y, nm = a.nmax;
  const int64_t m = pair / (nm * nm), r = (pair / nm) % nm, s = pair % nm;
  if (threadIdx.x >= kSchurEntries || !SchurPairUsed(a, m, r, s)) return;
  SchurEntry(a, b, m, r, s, static_cast<int>(threadIdx.x));
}

template <typename T>
__global__ void SolveKernel(FusedArgs<T> a) {
  const int64_t b = blockIdx.x, n6 = a.P * 6;
  const int t = threadIdx.x, nt = blockDim.x;
  SystemZero(a, b, t, nt);
  __syncthreads();
  SystemScatterEdges(a, b, t, nt);
  __syncthreads();
  SystemDamp(a, b, t, nt);
  __syncthreads();
  SystemScatterSchur(a, b, t, nt);
  __syncthreads();
  T* S = a.S + b * n6 * n6;
  __shared__ int ok;
  if (t == 0) ok = 1;
  __syncthreads();
  for (int64_t j = 0; j < n6; ++j) {
    if (t == 0 && !CholeskyPivot(S, n6, j)) ok = 0;
    __syncthreads();
    if (!ok) break;  // uniform: every thread reads the same flag after the barrier
    for (int64_t i = j + 1 + t; i < n6; i += nt) CholeskyBelow(S, n6, j, i);
    __syncthreads();
  }
  if (t == 0) {
    a.ok[b] = ok;
    CholeskySubstitute(a, b);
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
cudaError_t LaunchFusedStep(const FusedArgs<T>& a, cudaStream_t stream) {
  if (a.batch == 0) return cudaSuccess;
  cudaError_t err;
  if (a.M * a.hw > 0) {
    DepthKernel<T><<<Blocks(a.batch * a.M * a.hw, kPixelThreads), kPixelThreads, 0, stream>>>(a);
    if ((err = cudaGetLastError()) != cudaSuccess) return err;
  }
  if (a.P > 0) {
    const int64_t pairs = a.M * a.nmax * a.nmax;
    if (pairs > 0) {
      SchurKernel<T><<<dim3(static_cast<unsigned>(pairs), static_cast<unsigned>(a.batch)), kSchurThreads, 0,
                       stream>>>(a);
      if ((err = cudaGetLastError()) != cudaSuccess) return err;
    }
    SolveKernel<T><<<static_cast<unsigned>(a.batch), kSolveThreads, 0, stream>>>(a);
    if ((err = cudaGetLastError()) != cudaSuccess) return err;
  }
  if (a.n * a.hw == 0) return cudaSuccess;
  DispKernel<T><<<Blocks(a.batch * a.n * a.hw, kPixelThreads), kPixelThreads, 0, stream>>>(a);
  return cudaGetLastError();
}

template cudaError_t LaunchFusedStep<float>(const FusedArgs<float>&, cudaStream_t);
template cudaError_t LaunchFusedStep<double>(const FusedArgs<double>&, cudaStream_t);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
