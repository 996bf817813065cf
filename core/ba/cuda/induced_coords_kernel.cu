// CUDA kernel of the SLAM's induced coordinates (issue 18): one thread per (edge, pixel) running MakeInducedEdge /
// InducedPixel (induced_coords.cuh, the code ba::InducedCoordsHost and tests/core/ba/induced_coords_test.cc run on
// the host). One launch instead of the ~700 small ATen ops of geo::ProjectiveTransform on FactorGraph's stacked
// layout. Torch-free: compiles with nvcc alone.
#include "core/ba/cuda/induced_coords_kernel.h"

namespace d3flow {
namespace ba {
namespace cuda {
namespace {

constexpr int kInducedThreads = 256;
constexpr int64_t kMaxGridY = 65535;

// blockIdx.x: a block of pixels; blockIdx.y (strided by gridDim.y when E > 65535): the edge. Every thread
// recomputes its edge's relative pose (a quaternion product and two rotations) rather than sharing it through
// shared memory: it is a few dozen flops against the pixel's global reads and writes, and needs no barrier.
template <typename T>
__global__ void InducedCoordsKernel(InducedArgs<T> a) {
  const int64_t hw = a.ht * a.wd;
  const int64_t p = int64_t(blockIdx.x) * kInducedThreads + threadIdx.x;
  if (p >= hw) return;
  for (int64_t k = blockIdx.y; k < a.e; k += gridDim.y) {
    const InducedEdge<T> s = MakeInducedEdge(a, k);
    InducedPixel(a, s, k, p);
  }
}

}  // namespace

template <typename T>
cudaError_t LaunchInducedCoords(const InducedArgs<T>& a, cudaStream_t stream) {
  const int64_t hw = a.ht * a.wd;
  if (a.e <= 0 || hw <= 0) return cudaSuccess;
  const int64_t bx = (hw + kInducedThreads - 1) / kInducedThreads;
  const int64_t by = a.e < kMaxGridY ? a.e : kMaxGridY;
  const dim3 grid(static_cast<unsigned>(bx), static_cast<unsigned>(by));
  InducedCoordsKernel<T><<<grid, kInducedThreads, 0, stream>>>(a);
  return cudaGetLastError();
}

template cudaError_t LaunchInducedCoords<float>(const InducedArgs<float>&, cudaStream_t);
template cudaError_t LaunchInducedCoords<double>(const InducedArgs<double>&, cudaStream_t);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
