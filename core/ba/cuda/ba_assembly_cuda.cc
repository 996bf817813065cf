// Tensor-facing wrapper of the CUDA DBA assembly kernel (compiled only with D3FLOW_WITH_CUDA): checks, contiguous
// inputs, device guard, current stream, dtype dispatch, launch check.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <c10/cuda/CUDAException.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>

#include "core/ba/ba_assembly.h"
#include "core/ba/cuda/ba_assembly_kernel.h"
#include "core/ba/cuda/ba_retract_kernel.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace ba {

static_assert(cuda::kMinDepth == geo::kMinDepth, "ba_assembly_kernel.h: kMinDepth must equal geo::kMinDepth");

bool HaveAssemblyKernel() { return true; }

EdgeTerms AssembleEdgesCuda(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, double weight_scale, bool with_depth) {
  TORCH_CHECK(disps.is_cuda(), "ba::AssembleEdgesCuda: tensors must be CUDA, got ", disps.device());
  TORCH_CHECK(disps.scalar_type() == at::kFloat || disps.scalar_type() == at::kDouble,
              "ba::AssembleEdgesCuda: float32 or float64 expected, got ", disps.scalar_type());
  TORCH_CHECK(disps.dim() == 4 && poses.dim() == 3 && intrinsics.dim() == 3 && target.dim() == 5 &&
                  weight.sizes() == target.sizes() && ii.dim() == 1 && jj.sizes() == ii.sizes(),
              "ba::AssembleEdgesCuda: shapes as in ba::DenseBAStep expected");
  const int64_t b = disps.size(0), n = disps.size(1), h = disps.size(2), w = disps.size(3), e = ii.size(0);
  TORCH_CHECK(target.size(0) == b && target.size(1) == e && target.size(2) == h && target.size(3) == w &&
                  target.size(4) == 2 && poses.size(0) == b && poses.size(1) == n && poses.size(2) == 7 &&
                  intrinsics.size(0) == b && intrinsics.size(1) == n && intrinsics.size(2) == 4,
              "ba::AssembleEdgesCuda: target ", target.sizes(), ", poses ", poses.sizes(), ", intrinsics ",
              intrinsics.sizes(), " disagree with disps ", disps.sizes(), " and E = ", e);
  for (const auto* t : {&target, &weight, &poses, &intrinsics}) {
    TORCH_CHECK(t->device() == disps.device() && t->scalar_type() == disps.scalar_type(),
                "ba::AssembleEdgesCuda: all float inputs must share disps' dtype and device");
  }
  c10::cuda::CUDAGuard guard(disps.device());
  auto tg = target.contiguous(), wg = weight.contiguous(), ps = poses.contiguous(), ds = disps.contiguous(),
       ks = intrinsics.contiguous();
  auto iic = ii.to(disps.device(), at::kLong).contiguous(), jjc = jj.to(disps.device(), at::kLong).contiguous();
  auto opt = disps.options();
  EdgeTerms out;
  out.H = at::empty({b, e, 4, 6, 6}, opt);
  out.v = at::empty({b, e, 2, 6}, opt);
  if (with_depth) {
    out.Ez = at::empty({b, e, 2, 6, h * w}, opt);
    out.C = at::empty({b, e, h * w}, opt);
    out.w = at::empty({b, e, h * w}, opt);
  }
  if (b == 0 || e == 0) return out;
  TORCH_CHECK(e <= 2147483647 && b <= 65535, "ba::AssembleEdgesCuda: grid too large (E = ", e, ", B = ", b, ")");
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream(disps.device().index()).stream();
  AT_DISPATCH_FLOATING_TYPES(disps.scalar_type(), "ba_assembly_cuda", [&] {
    cuda::AssemblyArgs<scalar_t> a;
    a.target = tg.data_ptr<scalar_t>();
    a.weight = wg.data_ptr<scalar_t>();
    a.poses = ps.data_ptr<scalar_t>();
    a.disps = ds.data_ptr<scalar_t>();
    a.intrinsics = ks.data_ptr<scalar_t>();
    a.ii = iic.data_ptr<int64_t>();
    a.jj = jjc.data_ptr<int64_t>();
    a.batch = b, a.n = n, a.e = e, a.ht = h, a.wd = w;
    a.weight_scale = static_cast<scalar_t>(weight_scale);
    a.with_depth = with_depth;
    a.H = out.H.data_ptr<scalar_t>();
    a.v = out.v.data_ptr<scalar_t>();
    if (with_depth) {
      a.Ez = out.Ez.data_ptr<scalar_t>();
      a.C = out.C.data_ptr<scalar_t>();
      a.w = out.w.data_ptr<scalar_t>();
    }
    C10_CUDA_CHECK(cuda::LaunchAssembly<scalar_t>(a, stream));
  });
  return out;
}

at::Tensor RetractPosesCuda(const at::Tensor& poses, const at::Tensor& dx, int64_t fixed) {
  TORCH_CHECK(poses.is_cuda(), "ba::RetractPosesCuda: CUDA tensors expected, got ", poses.device());
  TORCH_CHECK(poses.dim() == 3 && poses.size(2) == 7, "ba::RetractPosesCuda: poses must be [B, N, 7], got ",
              poses.sizes());
  const int64_t b = poses.size(0), n = poses.size(1);
  TORCH_CHECK(fixed >= 0 && fixed <= n, "ba::RetractPosesCuda: fixed = ", fixed, " outside [0, N = ", n, "]");
  TORCH_CHECK(dx.numel() == b * (n - fixed) * 6 && dx.dim() >= 1 && dx.size(0) == b,
              "ba::RetractPosesCuda: dx must hold [B, N - fixed, 6], got ", dx.sizes());
  TORCH_CHECK(dx.scalar_type() == poses.scalar_type() && dx.device() == poses.device(),
              "ba::RetractPosesCuda: poses and dx must share dtype and device");
  TORCH_CHECK(poses.scalar_type() == at::kFloat || poses.scalar_type() == at::kDouble,
              "ba::RetractPosesCuda: float32 or float64 expected, got ", poses.scalar_type());
  c10::cuda::CUDAGuard guard(poses.device());
  auto out = poses.clone(at::MemoryFormat::Contiguous);
  auto dxc = dx.contiguous();
  if (b * (n - fixed) == 0) return out;
  cudaStream_t stream = c10::cuda::getCurrentCUDAStream(poses.device().index()).stream();
  AT_DISPATCH_FLOATING_TYPES(poses.scalar_type(), "ba_retract_cuda", [&] {
    // out starts as a copy of poses; every thread reads its own free row and overwrites it (Se3Retract reads x
    // before it writes out).
    C10_CUDA_CHECK(cuda::LaunchRetract<scalar_t>(out.data_ptr<scalar_t>(), dxc.data_ptr<scalar_t>(),
                                                 out.data_ptr<scalar_t>(), b, n, fixed, stream));
  });
  return out;
}

}  // namespace ba
}  // namespace d3flow
