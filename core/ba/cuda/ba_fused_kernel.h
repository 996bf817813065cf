// Launcher of the fused no-grad DBA step's kernels (ba_fused_kernel.cu; arithmetic: ba_fused_terms.cuh). Torch-free,
// so the kernel file compiles with nvcc alone; the tensor-facing wrapper is ba_fused_cuda.cc.
#pragma once

#include <cuda_runtime_api.h>

#include "core/ba/cuda/ba_fused_terms.cuh"

namespace d3flow {
namespace ba {
namespace cuda {

// Runs steps 1-4 of ba_fused_terms.cuh on `stream` (4 launches: depth terms, Schur blocks (a block-wide pixel
// reduction per slot pair), the pose system with its Cholesky solve (one thread block per batch; the matrix in
// dynamic shared memory when it fits the device's opt-in limit and force_global_solve is false, else in the global
// workspace), the disparity update): from the per-edge terms a.H, a.v, a.Ez, a.C, a.w to a.dx and a.out_disps.
// events (optional, 4): recorded after the depth, Schur, solve and disparity kernels (benchmarks); solve_shared
// (optional): whether the solve used shared memory. Returns the first failing status. Instantiated for float and
// double.
template <typename T>
cudaError_t LaunchFusedStep(const FusedArgs<T>& a, cudaStream_t stream, bool force_global_solve = false,
                            cudaEvent_t* events = nullptr, bool* solve_shared = nullptr);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
