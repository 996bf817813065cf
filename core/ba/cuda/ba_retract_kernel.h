// Launcher of the CUDA pose-update kernel (ba_retract_kernel.cu; per-pose arithmetic: se3_retract.cuh). Torch-free,
// so the kernel file compiles with nvcc alone; the tensor-facing wrapper is in ba_assembly_cuda.cc.
#pragma once

#include <cstdint>

#include <cuda_runtime_api.h>

namespace d3flow {
namespace ba {
namespace cuda {

// out[b, fixed + p] = Exp(dx[b, p]) * poses[b, fixed + p] for p < P, all contiguous: poses, out [batch, n, 7],
// dx [batch, P, 6], P = n - fixed. The fixed poses of `out` are not written. One thread per (batch, free pose);
// returns the launch status. Instantiated for float and double; batch * P == 0 launches nothing.
template <typename T>
cudaError_t LaunchRetract(const T* poses, const T* dx, T* out, int64_t batch, int64_t n, int64_t fixed,
                          cudaStream_t stream);

}  // namespace cuda
}  // namespace ba
}  // namespace d3flow
