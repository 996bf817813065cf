// CUDA kernel of the DBA's pose update (no grad): one thread per (batch, free pose) running Se3Retract
// (se3_retract.cuh, the same code the host path and tests/core/ba/dba_fast_test.cc run). One launch instead of
// geo::Retr's dozens of small ATen ops. Torch-free: compiles with nvcc alone.
#include "core/ba/cuda/ba_retract_kernel.h"
#include "core/ba/cuda/se3_retract.cuh"

namespace d3flow {
namespace ba {
namespace cuda {
namespace {

constexpr int kRetractThreads = 128;

template <typename T>
__global__ void RetractKernel(const T* poses, const T* dx, T* out, int64_t batch, int64_t n, int64_t fixed) {
  const int64_t P = n - fixed;
  const int64_t k = int64_t(blockIdx.x) * kRetractThreads + threadIdx.x;
  if (k >= batch * P) return;
  const int64_t b = k / P, p = k % P;
  const int64_t row = b * n + fixed + p;
  Se3Retract(dx + k * 6, poses + row * 7, out + row * 7);
}

}  // namespace

template <typename T>
cudaError_t LaunchRetract(const T* poses, const T* dx, T* out, int64_t batch, int64_t n, int64_t fixed,
                          cudaStream_t stream) {
  const int64_t total = batch * (n - fixed);
  if (total <= 0) return cudaSuccess;
  const int64_t blocks = (total + kRetractThreads - 1) / kRetractThreads;
  RetractKernel<T><<<static_cast<unsigned>(blocks), kRetractThreads, 0, stream>>>(poses, dx, out, batch, n, fixed);
  return cudaGetLastError();
}

template cudaError_t LaunchRetract<float>(const float*, const float*, float*, int64_t, int64_t, int64_t, cudaStream_t);
template cudaError_t LaunchRetract<double>(const double*, const double*, double*, int64_t, int64_t, int64_t,
                                           cudaStream_t);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
