// The fused no-grad DBA step on the CPU: the kernels' functions (cuda/ba_assembly_terms.cuh, cuda/ba_fused_terms.cuh,
// cuda/se3_retract.cuh) in host loops, one "thread" at a time, in the order the kernels' barriers impose.
#include "core/ba/fused_step.h"

#include <ATen/ATen.h>
#include <ATen/Dispatch.h>

#include <vector>

#include "core/ba/ba_assembly.h"
#include "core/ba/cuda/ba_assembly_terms.cuh"
#include "core/ba/fused_step_args.h"

namespace d3flow {
namespace ba {

#ifndef D3FLOW_HAVE_CUDA
bool HaveFusedStepKernel() { return false; }

std::pair<at::Tensor, at::Tensor> FusedStepCuda(const FusedLayout&, const at::Tensor&, const at::Tensor&,
                                                const at::Tensor&, const at::Tensor&, const at::Tensor&,
                                                const at::Tensor&, const Options&) {
  TORCH_CHECK(false, "ba::FusedStepCuda: this build has no CUDA kernels (configure with D3FLOW_WITH_CUDA=ON)");
}

double CudaEventTimeMs(const std::function<void()>&, int, int) {
  TORCH_CHECK(false, "ba::CudaEventTimeMs: this build has no CUDA kernels (configure with D3FLOW_WITH_CUDA=ON)");
}
#endif

namespace {
FusedSolveMemory g_solve_memory = FusedSolveMemory::kAuto;
FusedKernelTimes* g_kernel_timer = nullptr;
}  // namespace

void SetFusedSolveMemory(FusedSolveMemory m) { g_solve_memory = m; }
FusedSolveMemory GetFusedSolveMemory() { return g_solve_memory; }
void SetFusedKernelTimer(FusedKernelTimes* t) { g_kernel_timer = t; }
FusedKernelTimes* GetFusedKernelTimer() { return g_kernel_timer; }

namespace {

// The Schur kernel's block: kSchurThreads partial sums, a shuffle tree per warp, the warps in order.
template <typename T>
void SchurCudaOrder(const cuda::FusedArgs<T>& a, int64_t bt, int64_t m, int64_t r, int64_t s) {
  constexpr int nt = cuda::kSchurThreads, K = cuda::kSchurEntries;
  std::vector<T> part(static_cast<size_t>(nt) * K);
  for (int t = 0; t < nt; ++t) cuda::SchurPartial(a, bt, m, r, s, t, nt, &part[t * K]);
  for (int w = 0; w < nt / 32; ++w)
    for (int off = 16; off >= 1; off /= 2)
      for (int lane = 0; lane + off < 32; ++lane)
        for (int l = 0; l < K; ++l) part[(w * 32 + lane) * K + l] += part[(w * 32 + lane + off) * K + l];
  for (int l = 0; l < K; ++l) {
    T v = part[l];
    for (int w = 1; w < nt / 32; ++w) v += part[(w * 32) * K + l];
    cuda::SchurStore(a, bt, m, r, s, l, v);
  }
}

// The solve kernel of one batch, phase by phase (nt threads; the substitutions on one warp).
template <typename T>
void SolveCudaOrder(const cuda::FusedArgs<T>& a, int64_t bt, int nt) {
  const int64_t n6 = a.P * 6, lc = cuda::SolveLinkCount(a.e, a.M, a.nmax);
  T* S = a.S + bt * n6 * n6;
  T* y = a.y + bt * n6;
  T* col = a.col + bt * n6;
  T* z = a.z + bt * n6;
  int* head = a.link_head + bt * lc;
  int* next = a.link_next + bt * lc;
  for (int t = 0; t < nt; ++t) cuda::SolveLinksZero(a, head, next, S, y, t, nt);
  for (int t = 0; t < nt; ++t) cuda::SolveScatterEdges(a, bt, head, next, S, y, t, nt);
  for (int t = 0; t < nt; ++t) cuda::SolveDamp(a, S, t, nt);
  for (int t = 0; t < nt; ++t) cuda::SolveScatterSchur(a, bt, head, next, S, y, t, nt);
  int ok = 1;
  for (int64_t j = 0; j < n6; ++j) {
    if (!(S[j * n6 + j] > T(0))) {
      ok = 0;
      break;
    }
    for (int t = 0; t < nt; ++t) cuda::CholScaleColumn(S, col, n6, j, t, nt);
    for (int t = 0; t < nt; ++t) cuda::CholTrailing(S, col, n6, j, t, nt);
  }
  a.ok[bt] = ok;
  T* x = a.dx + bt * n6;
  if (!ok) {
    for (int64_t i = 0; i < n6; ++i) x[i] = T(0);
    return;
  }
  constexpr int ws = cuda::kSubstituteThreads;
  for (int64_t j = 0; j < n6; ++j)
    for (int t = 0; t < ws; ++t) cuda::ForwardColumn(S, y, z, n6, j, t, ws);
  for (int64_t i = n6 - 1; i >= 0; --i)
    for (int t = 0; t < ws; ++t) cuda::BackColumn(S, z, x, n6, i, t, ws);
}

template <typename T>
void RunHost(const cuda::AssemblyArgs<T>& as, const cuda::FusedArgs<T>& a, int nt, bool cuda_order) {
  const int64_t b = a.batch, hw = a.hw, nm = a.nmax;
  // The assembly kernel: one block per (edge, batch); its pixel sums, in pixel order.
  for (int64_t bt = 0; bt < b; ++bt)
    for (int64_t k = 0; k < as.e; ++k) {
      const auto s = cuda::MakeEdgeSetup(as, bt, k);
      T acc[cuda::kAcc] = {};
      for (int64_t p = 0; p < hw; ++p) cuda::AccumulatePixel(as, s, p, acc);
      for (int l = 0; l < cuda::kAcc; ++l) cuda::WriteSum(as, s.edge, l, acc[l]);
    }
  for (int64_t bt = 0; bt < b; ++bt)
    for (int64_t m = 0; m < a.M; ++m)
      for (int64_t p = 0; p < hw; ++p) cuda::DepthPixel(a, bt, m, p);
  if (a.P > 0 && cuda_order) {
    for (int64_t bt = 0; bt < b; ++bt)
      for (int64_t m = 0; m < a.M; ++m)
        for (int64_t r = 0; r < nm; ++r)
          for (int64_t s = 0; s < nm; ++s)
            if (cuda::SchurPairUsed(a, m, r, s)) SchurCudaOrder(a, bt, m, r, s);
    for (int64_t bt = 0; bt < b; ++bt) SolveCudaOrder(a, bt, nt);
  } else if (a.P > 0) {
    for (int64_t bt = 0; bt < b; ++bt)
      for (int64_t m = 0; m < a.M; ++m)
        for (int64_t r = 0; r < nm; ++r)
          for (int64_t s = 0; s < nm; ++s) {
            if (!cuda::SchurPairUsed(a, m, r, s)) continue;
            for (int l = 0; l < cuda::kSchurEntries; ++l) cuda::SchurEntry(a, bt, m, r, s, l);
          }
    const int64_t n6 = a.P * 6;
    for (int64_t bt = 0; bt < b; ++bt) {
      // The solve kernel's phases, each run by "threads" t = 0..nt-1 in turn (a barrier between phases).
      for (int t = 0; t < nt; ++t) cuda::SystemZero(a, bt, t, nt);
      for (int t = 0; t < nt; ++t) cuda::SystemScatterEdges(a, bt, t, nt);
      for (int t = 0; t < nt; ++t) cuda::SystemDamp(a, bt, t, nt);
      for (int t = 0; t < nt; ++t) cuda::SystemScatterSchur(a, bt, t, nt);
      T* S = a.S + bt * n6 * n6;
      int ok = 1;
      for (int64_t j = 0; j < n6 && ok; ++j) {
        if (!cuda::CholeskyPivot(S, n6, j)) {
          ok = 0;
          break;
        }
        for (int t = 0; t < nt; ++t)
          for (int64_t i = j + 1 + t; i < n6; i += nt) cuda::CholeskyBelow(S, n6, j, i);
      }
      a.ok[bt] = ok;
      cuda::CholeskySubstitute(a, bt);
    }
  }
  for (int64_t bt = 0; bt < b; ++bt)
    for (int64_t f = 0; f < a.n; ++f)
      for (int64_t p = 0; p < hw; ++p) cuda::DispPixel(a, bt, f, p);
}

}  // namespace

std::pair<at::Tensor, at::Tensor> FusedStepHost(const FusedLayout& L, const at::Tensor& target,
                                                const at::Tensor& weight, const at::Tensor& eta,
                                                const at::Tensor& poses, const at::Tensor& disps,
                                                const at::Tensor& intrinsics, const Options& opts,
                                                int emulated_threads, bool cuda_order) {
  TORCH_CHECK(emulated_threads >= 1, "ba::FusedStepHost: emulated_threads must be >= 1");
  TORCH_CHECK(disps.is_cpu(), "ba::FusedStepHost: CPU tensors expected, got ", disps.device());
  TORCH_CHECK(disps.scalar_type() == at::kFloat || disps.scalar_type() == at::kDouble,
              "ba::FusedStepHost: float32 or float64 expected, got ", disps.scalar_type());
  const int64_t b = disps.size(0), hw = disps.size(2) * disps.size(3);
  detail::FusedTensors t;
  t.target = target.contiguous(), t.weight = weight.contiguous(), t.poses = poses.contiguous();
  t.disps = disps.contiguous(), t.intrinsics = intrinsics.contiguous();
  if (eta.defined()) t.eta = eta.contiguous();
  const detail::FusedWorkspace W = detail::MakeFusedWorkspace(b, L.e, hw, L.P, L.M, L.nmax);
  t.ws = at::empty({W.total}, disps.options());
  t.out_disps = at::empty(disps.sizes(), disps.options());
  AT_DISPATCH_FLOATING_TYPES(disps.scalar_type(), "ba_fused_step_host", [&] {
    cuda::AssemblyArgs<scalar_t> as;
    cuda::FusedArgs<scalar_t> a;
    detail::FillFusedArgs(L, t, W, opts, &as, &a);
    RunHost(as, a, emulated_threads, cuda_order);
  });
  if (L.P == 0) return {poses, t.out_disps};
  auto dx = t.ws.narrow(0, W.dx, b * 6 * L.P).view({b, L.P * 6});
  return {RetractPosesHost(poses, dx, L.fixed), t.out_disps};
}

}  // namespace ba
}  // namespace d3flow
