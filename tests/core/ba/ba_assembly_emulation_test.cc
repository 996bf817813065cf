// The CUDA assembly kernel's arithmetic (core/ba/cuda/ba_assembly_terms.cuh, the same __host__ __device__ code the
// kernel runs) executed on the host, pixel by pixel and summed sequentially, against AssembleEdgesATen. Runs in
// every build, so the kernel's Jacobians, layouts and block mapping are checked without a GPU; the GPU-only parts
// (launch, warp/shared-memory reduction) are covered by dba_cuda_test (label cuda).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/ba/ba_assembly.h"
#include "core/ba/cuda/ba_assembly_terms.cuh"
#include "tests/core/ba/ba_test_problem.h"

namespace d3flow {
namespace ba {
namespace {

template <typename T>
EdgeTerms EmulateKernel(const testing::Problem& p, double weight_scale, bool with_depth) {
  const int64_t b = p.disps.size(0), n = p.disps.size(1), h = p.disps.size(2), w = p.disps.size(3);
  const int64_t e = p.ii.size(0), hw = h * w;
  auto tg = p.target.contiguous(), wg = p.weight.contiguous(), ps = p.poses.contiguous(), ds = p.disps.contiguous(),
       ks = p.intrinsics.contiguous(), ii = p.ii.contiguous(), jj = p.jj.contiguous();
  auto opt = p.disps.options();
  EdgeTerms out;
  out.H = torch::full({b, e, 4, 6, 6}, std::nan(""), opt);  // NaN: every entry must be written
  out.v = torch::full({b, e, 2, 6}, std::nan(""), opt);
  out.Ez = torch::full({b, e, 2, 6, hw}, std::nan(""), opt);
  out.C = torch::full({b, e, hw}, std::nan(""), opt);
  out.w = torch::full({b, e, hw}, std::nan(""), opt);
  cuda::AssemblyArgs<T> a;
  a.target = tg.data_ptr<T>(), a.weight = wg.data_ptr<T>(), a.poses = ps.data_ptr<T>();
  a.disps = ds.data_ptr<T>(), a.intrinsics = ks.data_ptr<T>();
  a.ii = ii.data_ptr<int64_t>(), a.jj = jj.data_ptr<int64_t>();
  a.batch = b, a.n = n, a.e = e, a.ht = h, a.wd = w;
  a.weight_scale = static_cast<T>(weight_scale);
  a.with_depth = with_depth;
  a.H = out.H.data_ptr<T>(), a.v = out.v.data_ptr<T>();
  a.Ez = out.Ez.data_ptr<T>(), a.C = out.C.data_ptr<T>(), a.w = out.w.data_ptr<T>();
  for (int64_t bt = 0; bt < b; ++bt)
    for (int64_t k = 0; k < e; ++k) {
      const auto s = cuda::MakeEdgeSetup(a, bt, k);
      T acc[cuda::kAcc] = {};
      for (int64_t px = 0; px < hw; ++px) cuda::AccumulatePixel(a, s, px, acc);
      for (int l = 0; l < cuda::kAcc; ++l) cuda::WriteSum(a, s.edge, l, acc[l]);
    }
  return out;
}

double RelDiff(const torch::Tensor& a, const torch::Tensor& b) {
  auto ad = a.to(torch::kFloat64), bd = b.to(torch::kFloat64);
  return (ad - bd).abs().max().item<double>() / std::max(1.0, bd.abs().max().item<double>());
}

TEST(BAAssemblyEmulation, KernelArithmeticMatchesATen) {
  std::vector<int64_t> ii, jj;
  testing::BandGraph(6, 2, 100, &ii, &jj);
  ii.push_back(2), jj.push_back(2);  // self edge
  std::vector<testing::Problem> problems{testing::MakeProblem(2, 5, 4, 6, 21),
                                         testing::MakeProblemOnGraph(1, 6, 7, 9, ii, jj, 22)};
  // A point behind the minimum depth: invalid (zero weight) and the clamped Z of Proj.
  problems[0].disps[0][1][0][0] = -3.0;
  for (const auto& p : problems) {
    auto ref = AssembleEdgesATen(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, 1e-3, true);
    auto emu = EmulateKernel<double>(p, 1e-3, true);
    const char* names[] = {"H", "v", "Ez", "C", "w"};
    const torch::Tensor* r[] = {&ref.H, &ref.v, &ref.Ez, &ref.C, &ref.w};
    const torch::Tensor* m[] = {&emu.H, &emu.v, &emu.Ez, &emu.C, &emu.w};
    for (int t = 0; t < 5; ++t) {
      const double d = RelDiff(*m[t], *r[t]);
      std::cout << "kernel arithmetic (host, float64) vs ATen, " << names[t] << ": " << d << "\n";
      EXPECT_LT(d, 1e-12) << names[t];
      EXPECT_GT(r[t]->abs().max().item<double>(), 0.0) << names[t];
    }
    auto p32 = p.To(torch::kCPU, torch::kFloat32);
    auto emu32 = EmulateKernel<float>(p32, 1e-3, true);
    EXPECT_LT(RelDiff(emu32.H, ref.H), 1e-4);
    EXPECT_LT(RelDiff(emu32.Ez, ref.Ez), 1e-4);
  }
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
