// CUDA kernel of the per-edge DBA terms (core/ba/ba_assembly.h), in the layout of DROID-SLAM's projective
// transform kernel: one thread block per (edge, batch); each thread runs AccumulatePixel (ba_assembly_terms.cuh)
// over a strided set of the edge's pixels, writing the per-pixel terms (Ei, Ej, C, w) and accumulating the 6x6
// blocks and gradients in registers; the block reduces the 90 sums with warp shuffles and one shared-memory row
// per warp. Torch-free: compiles with nvcc alone (the tensor wrapper is ba_assembly_cuda.cc).
#include "core/ba/cuda/ba_assembly_kernel.h"
#include "core/ba/cuda/ba_assembly_terms.cuh"

namespace d3flow {
namespace ba {
namespace cuda {
namespace {

constexpr int kThreads = 256;
constexpr int kWarps = kThreads / 32;

template <typename T>
__device__ inline T WarpSum(T x) {
#pragma unroll
  for (int off = 16; off > 0; off >>= 1) x += __shfl_down_sync(0xffffffffu, x, off);
  return x;
}

template <typename T>
__global__ void __launch_bounds__(kThreads) AssemblyKernel(AssemblyArgs<T> a) {
  const int64_t k = blockIdx.x, bt = blockIdx.y;
  const int64_t hw = a.ht * a.wd;
  const EdgeSetup<T> s = MakeEdgeSetup(a, bt, k);  // a few flops, evaluated by every thread

  T acc[kAcc];
#pragma unroll
  for (int l = 0; l < kAcc; ++l) acc[l] = T(0);
  for (int64_t p = threadIdx.x; p < hw; p += kThreads) AccumulatePixel(a, s, p, acc);

  __shared__ T red[kWarps][kAcc];
  const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5;
#pragma unroll
  for (int l = 0; l < kAcc; ++l) {
    const T v = WarpSum(acc[l]);
    if (lane == 0) red[warp][l] = v;
  }
  __syncthreads();
  if (threadIdx.x < kAcc) {
    T sum = T(0);
    for (int wp = 0; wp < kWarps; ++wp) sum += red[wp][threadIdx.x];
    WriteSum(a, s.edge, static_cast<int>(threadIdx.x), sum);
  }
}

}  // namespace

template <typename T>
cudaError_t LaunchAssembly(const AssemblyArgs<T>& a, cudaStream_t stream) {
  if (a.e == 0 || a.batch == 0) return cudaSuccess;
  const dim3 grid(static_cast<unsigned>(a.e), static_cast<unsigned>(a.batch));
  AssemblyKernel<T><<<grid, kThreads, 0, stream>>>(a);
  return cudaGetLastError();
}

template cudaError_t LaunchAssembly<float>(const AssemblyArgs<float>&, cudaStream_t);
template cudaError_t LaunchAssembly<double>(const AssemblyArgs<double>&, cudaStream_t);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
