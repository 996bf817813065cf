// The CUDA DBA assembly kernel against the ATen assembly, and full DBA steps on CUDA against CPU (label cuda; only
// built with D3FLOW_WITH_CUDA and run on the GPU machine with `ctest -L cuda`; no skips).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/ba/ba_assembly.h"
#include "core/ba/dba.h"
#include "tests/core/ba/ba_test_problem.h"

namespace d3flow {
namespace ba {
namespace {

using testing::Problem;

const torch::Device kCuda(torch::kCUDA, 0);

// max |a - b| / max(1, max |b|)
double RelDiff(const torch::Tensor& a, const torch::Tensor& b) {
  auto bc = b.to(torch::kCPU, torch::kFloat64), ac = a.to(torch::kCPU, torch::kFloat64);
  return (ac - bc).abs().max().item<double>() / std::max(1.0, bc.abs().max().item<double>());
}

std::vector<Problem> Problems() {
  std::vector<Problem> ps;
  ps.push_back(testing::MakeProblem(2, 6, 5, 7, 1));  // 35 px: fewer pixels than threads, ragged warps
  std::vector<int64_t> ii, jj;
  testing::BandGraph(12, 3, 48, &ii, &jj);             // the frontend's 12-frame, 48-edge graph at 30x40
  ps.push_back(testing::MakeProblemOnGraph(1, 12, 30, 40, ii, jj, 2));
  return ps;
}

TEST(BAAssemblyCuda, KernelMatchesATenAssembly) {
  ASSERT_TRUE(HaveAssemblyKernel());
  ASSERT_TRUE(torch::cuda::is_available());
  torch::NoGradGuard ng;
  for (const auto& p64 : Problems()) {
    for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
      const double tol = dtype == torch::kFloat64 ? 1e-11 : 2e-4;
      auto p = p64.To(kCuda, dtype);
      auto ref = AssembleEdgesATen(p64.target, p64.weight, p64.poses, p64.disps, p64.intrinsics, p64.ii, p64.jj,
                                   1e-3, true);  // CPU float64
      auto aten = AssembleEdgesATen(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, 1e-3, true);
      auto kern = AssembleEdgesCuda(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, 1e-3, true);
      const char* names[] = {"H", "v", "Ez", "C", "w"};
      const torch::Tensor* k[] = {&kern.H, &kern.v, &kern.Ez, &kern.C, &kern.w};
      const torch::Tensor* a[] = {&aten.H, &aten.v, &aten.Ez, &aten.C, &aten.w};
      const torch::Tensor* r[] = {&ref.H, &ref.v, &ref.Ez, &ref.C, &ref.w};
      for (int t = 0; t < 5; ++t) {
        ASSERT_EQ(k[t]->sizes(), r[t]->sizes()) << names[t];
        EXPECT_EQ(k[t]->scalar_type(), dtype);
        const double dk = RelDiff(*k[t], *r[t]), da = RelDiff(*a[t], *r[t]);
        std::cout << "assembly " << names[t] << " (" << dtype << ", E = " << p.ii.size(0) << ", hw = "
                  << p.disps.size(2) * p.disps.size(3) << "): kernel vs CPU f64 " << dk << ", ATen CUDA vs CPU f64 "
                  << da << "\n";
        EXPECT_LT(dk, tol) << names[t];
      }
      // H-only launch writes the same pose blocks.
      auto konly = AssembleEdgesCuda(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, 1e-3, false);
      EXPECT_FALSE(konly.Ez.defined());
      EXPECT_TRUE(konly.H.equal(kern.H));
      EXPECT_TRUE(konly.v.equal(kern.v));
    }
  }
}

TEST(BAAssemblyCuda, StepOnCudaMatchesCpu) {
  for (const auto& p64 : Problems()) {
    for (int64_t fixedp : {1, 2}) {
      Options opts;
      opts.fixedp = fixedp;
      torch::NoGradGuard ng;
      auto cpu = DenseBAStep(p64.target, p64.weight, p64.eta, p64.poses, p64.disps, p64.intrinsics, p64.ii, p64.jj,
                             opts);
      auto cpu_mo = MotionOnlyBAStep(p64.target, p64.weight, p64.poses, p64.disps, p64.intrinsics, p64.ii, p64.jj, opts);
      for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
        // float32: the 6P x 6P Cholesky and the 1/C amplify rounding; tolerances relative to max |value|.
        const double tol_p = dtype == torch::kFloat64 ? 1e-9 : 1e-3, tol_d = tol_p;  // CPU float32: ~3e-6
        auto p = p64.To(kCuda, dtype);
        for (auto backend : {Backend::kAuto, Backend::kSparseKernel, Backend::kSparseATen, Backend::kDenseReference}) {
          auto g = DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts, backend);
          const double dp = RelDiff(g.first, cpu.first), dd = RelDiff(g.second, cpu.second);
          std::cout << "step fixedp " << fixedp << " " << dtype << " backend " << static_cast<int>(backend)
                    << " E = " << p.ii.size(0) << ": poses " << dp << ", disps " << dd << "\n";
          EXPECT_LT(dp, tol_p);
          EXPECT_LT(dd, tol_d);
          EXPECT_TRUE(g.first.is_cuda() && g.second.is_cuda());
        }
        auto mo = MotionOnlyBAStep(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
        EXPECT_LT(RelDiff(mo, cpu_mo), tol_p);
      }
    }
  }
}

TEST(BAAssemblyCuda, GradientRequestUsesDifferentiablePath) {
  // kAuto with inputs that require grad must stay differentiable on CUDA (ATen assembly, not the kernel).
  auto p = testing::MakeProblem(1, 4, 4, 5, 3).To(kCuda, torch::kFloat64);
  auto t = p.target.clone().set_requires_grad(true);
  Options opts;
  auto out = DenseBAStep(t, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts);
  ASSERT_TRUE(out.second.requires_grad());
  out.second.sum().backward();
  EXPECT_GT(t.grad().abs().max().item<double>(), 0.0);
  // The kernel itself never builds a graph.
  auto k = DenseBAStep(t, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts, Backend::kSparseKernel);
  EXPECT_FALSE(k.second.requires_grad());
}

TEST(BAAssemblyCuda, EmptyAndNonContiguousInputs) {
  auto p = testing::MakeProblem(1, 4, 6, 8, 4).To(kCuda, torch::kFloat32);
  auto empty = torch::zeros({0}, torch::TensorOptions().dtype(torch::kLong).device(kCuda));
  auto z = torch::zeros({1, 0, 6, 8, 2}, p.target.options());
  auto e = AssembleEdgesCuda(z, z, p.poses, p.disps, p.intrinsics, empty, empty, 1e-3, true);
  EXPECT_EQ(e.H.size(1), 0);
  // A transposed-then-transposed-back (non-contiguous) target gives the same terms.
  auto tnc = p.target.transpose(2, 3).contiguous().transpose(2, 3);
  ASSERT_FALSE(tnc.is_contiguous());
  auto a = AssembleEdgesCuda(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, 1e-3, true);
  auto b = AssembleEdgesCuda(tnc, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, 1e-3, true);
  EXPECT_TRUE(a.H.equal(b.H) && a.Ez.equal(b.Ez) && a.w.equal(b.w));
}

}  // namespace
}  // namespace ba
}  // namespace d3flow
