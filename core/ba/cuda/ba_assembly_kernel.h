// Launcher of the CUDA DBA assembly kernel (ba_assembly_kernel.cu). Torch-free, so the kernel file compiles with
// nvcc alone; the tensor-facing wrapper is ba_assembly_cuda.cc. Terms and layouts: core/ba/ba_assembly.h.
#pragma once

#include <cuda_runtime_api.h>

#include "core/ba/cuda/ba_assembly_args.h"

namespace d3flow {
namespace ba {
namespace cuda {

// One thread block per (edge, batch); returns the launch status (cudaGetLastError after the launch).
// Instantiated for float and double. a.e == 0 or a.batch == 0 launches nothing.
template <typename T>
cudaError_t LaunchAssembly(const AssemblyArgs<T>& a, cudaStream_t stream);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
