// Launcher of the fused induced-coordinates kernel (induced_coords_kernel.cu; per-pixel arithmetic:
// induced_coords.cuh). Torch-free, so the kernel file compiles with nvcc alone; the tensor-facing wrapper is
// induced_coords_cuda.cc.
#pragma once

#include <cstdint>

#include <cuda_runtime_api.h>

#include "core/ba/cuda/induced_coords.cuh"

namespace d3flow {
namespace ba {
namespace cuda {

// coords / valid of every (edge, pixel) of `a` (layouts in induced_coords.cuh) in one launch; returns the launch
// status. Instantiated for float and double; e * ht * wd == 0 launches nothing.
template <typename T>
cudaError_t LaunchInducedCoords(const InducedArgs<T>& a, cudaStream_t stream);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
