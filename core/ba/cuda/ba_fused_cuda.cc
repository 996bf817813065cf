// Tensor-facing wrapper of the fused no-grad DBA step's CUDA kernels (compiled only with D3FLOW_WITH_CUDA): one
// workspace allocation, the assembly kernel writing into it, the four fused kernels (ba_fused_kernel.cu) and the
// pose-update kernel, all on the current stream (capturable into the SLAM's CUDA graphs: no host synchronisation,
// except while a SetFusedKernelTimer timer is set, for benchmarks).
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>

#include "core/ba/ba_assembly.h"
#include "core/ba/cuda/ba_assembly_kernel.h"
#include "core/ba/cuda/ba_fused_kernel.h"
#include "core/ba/cuda/ba_retract_kernel.h"
#include "core/ba/fused_step.h"
#include "core/ba/fused_step_args.h"

namespace d3flow {
namespace ba {

bool HaveFusedStepKernel() { return true; }

double CudaEventTimeMs(const std::function<void()>& fn, int repeats, int device_index) {
  TORCH_CHECK(repeats >= 1, "ba::CudaEventTimeMs: repeats must be >= 1");
  c10::cuda::CUDAGuard guard(static_cast<c10::DeviceIndex>(device_index));
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream(static_cast<c10::DeviceIndex>(device_index)).stream();
  cudaEvent_t e0, e1;
  C10_CUDA_CHECK(cudaEventCreate(&e0));
  C10_CUDA_CHECK(cudaEventCreate(&e1));
  C10_CUDA_CHECK(cudaEventRecord(e0, stream));
  for (int r = 0; r < repeats; ++r) fn();
  C10_CUDA_CHECK(cudaEventRecord(e1, stream));
  C10_CUDA_CHECK(cudaEventSynchronize(e1));
  float ms = 0;
  C10_CUDA_CHECK(cudaEventElapsedTime(&ms, e0, e1));
  C10_CUDA_CHECK(cudaEventDestroy(e0));
  C10_CUDA_CHECK(cudaEventDestroy(e1));
  return static_cast<double>(ms) / repeats;
}

std::pair<at::Tensor, at::Tensor> FusedStepCuda(const FusedLayout& L, const at::Tensor& target,
                                                const at::Tensor& weight, const at::Tensor& eta,
                                                const at::Tensor& poses, const at::Tensor& disps,
                                                const at::Tensor& intrinsics, const Options& opts) {
  TORCH_CHECK(disps.is_cuda(), "ba::FusedStepCuda: CUDA tensors expected, got ", disps.device());
  TORCH_CHECK(disps.scalar_type() == at::kFloat || disps.scalar_type() == at::kDouble,
              "ba::FusedStepCuda: float32 or float64 expected, got ", disps.scalar_type());
  const int64_t b = disps.size(0), hw = disps.size(2) * disps.size(3);
  TORCH_CHECK(L.e <= 2147483647 && b <= 65535 && L.M * L.nmax * L.nmax <= 2147483647,
              "ba::FusedStepCuda: grid too large (E = ", L.e, ", B = ", b, ")");
  c10::cuda::CUDAGuard guard(disps.device());
  detail::FusedTensors t;
  t.target = target.contiguous(), t.weight = weight.contiguous(), t.poses = poses.contiguous();
  t.disps = disps.contiguous(), t.intrinsics = intrinsics.contiguous();
  if (eta.defined()) t.eta = eta.contiguous();
  const detail::FusedWorkspace W = detail::MakeFusedWorkspace(b, L.e, hw, L.P, L.M, L.nmax);
  t.ws = at::empty({W.total}, disps.options());
  t.out_disps = at::empty(disps.sizes(), disps.options());
  at::Tensor new_poses = poses;
  if (L.P > 0) new_poses = poses.clone(at::MemoryFormat::Contiguous);
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream(disps.device().index()).stream();
  AT_DISPATCH_FLOATING_TYPES(disps.scalar_type(), "ba_fused_step_cuda", [&] {
    cuda::AssemblyArgs<scalar_t> as;
    cuda::FusedArgs<scalar_t> a;
    detail::FillFusedArgs(L, t, W, opts, &as, &a);
    const bool force_global = GetFusedSolveMemory() == FusedSolveMemory::kGlobal;
    FusedKernelTimes* timer = b > 0 ? GetFusedKernelTimer() : nullptr;
    cudaEvent_t ev[7];
    if (timer != nullptr) {
      for (auto& e : ev) C10_CUDA_CHECK(cudaEventCreate(&e));
      C10_CUDA_CHECK(cudaEventRecord(ev[0], stream));
    }
    C10_CUDA_CHECK(cuda::LaunchAssembly<scalar_t>(as, stream));
    if (timer != nullptr) C10_CUDA_CHECK(cudaEventRecord(ev[1], stream));
    bool shared = false;
    C10_CUDA_CHECK(
        cuda::LaunchFusedStep<scalar_t>(a, stream, force_global, timer != nullptr ? ev + 2 : nullptr, &shared));
    if (L.P > 0) {
      scalar_t* out = new_poses.data_ptr<scalar_t>();
      C10_CUDA_CHECK(cuda::LaunchRetract<scalar_t>(out, a.dx, out, b, L.n, L.fixed, stream));
    }
    if (timer != nullptr) {
      C10_CUDA_CHECK(cudaEventRecord(ev[6], stream));
      C10_CUDA_CHECK(cudaEventSynchronize(ev[6]));
      float ms[6];
      for (int k = 0; k < 6; ++k) C10_CUDA_CHECK(cudaEventElapsedTime(&ms[k], ev[k], ev[k + 1]));
      timer->assembly += ms[0], timer->depth += ms[1], timer->schur += ms[2], timer->solve += ms[3];
      timer->disp += ms[4], timer->retract += ms[5];
      timer->steps += 1;
      timer->solve_shared = shared;
      for (auto& e : ev) C10_CUDA_CHECK(cudaEventDestroy(e));
    }
  });
  return {new_poses, t.out_disps};
}

}  // namespace ba
}  // namespace d3flow
