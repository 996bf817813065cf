// CPU <-> CUDA parity of the correlation ops and pyramids (skipped when no GPU is visible).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "core/ops/corr_pyramid.h"
#include "core/ops/correlation.h"

namespace d3flow {
namespace ops {
namespace {

TEST(CorrelationCuda, MatchesCpuForwardAndBackward) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  torch::manual_seed(0);
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    const double tol = dtype == torch::kFloat32 ? 1e-4 : 1e-10;
    const int64_t b = 1, n = 3, c = 32, h = 12, w = 16;
    auto fmaps = torch::randn({b, n, c, h, w}, torch::TensorOptions().dtype(dtype));
    auto ii = torch::tensor({0, 1, 2, 0}, torch::kLong), jj = torch::tensor({1, 2, 0, 2}, torch::kLong);
    auto coords = (torch::rand({b, 4, h, w, 2}, torch::TensorOptions().dtype(dtype)) * 24 - 4);
    auto g = torch::randn({b, 4, 196, h, w}, torch::TensorOptions().dtype(dtype));
    auto run = [&](torch::Device dev, bool alt) {
      auto f = fmaps.to(dev).detach().set_requires_grad(true);
      torch::Tensor out = alt ? AltCorrPyramid(f).Lookup(coords.to(dev), ii, jj)
                              : CorrPyramid(f.index_select(1, ii.to(dev)), f.index_select(1, jj.to(dev))).Lookup(coords.to(dev));
      (out * g.to(dev)).sum().backward();
      return std::make_pair(out.cpu(), f.grad().cpu());
    };
    for (bool alt : {false, true}) {
      auto cpu = run(torch::kCPU, alt), gpu = run(torch::kCUDA, alt);
      EXPECT_LT((cpu.first - gpu.first).abs().max().item<double>(), tol) << "alt=" << alt;
      EXPECT_LT((cpu.second - gpu.second).abs().max().item<double>(), tol * 10) << "alt=" << alt;
    }
  }
  auto empty = CorrIndex(torch::zeros({0, 3, 4, 5, 6}, torch::kCUDA), torch::zeros({0, 2, 3, 4}, torch::kCUDA), 3);
  EXPECT_EQ(empty.size(1), 7);
}

// The fused all-level kernel (the SLAM's lookup) on the GPU against the per-level CPU ops, at a test size and at the
// frontend's real size (48 edges, 30x40 grid, 128 channels, 4 levels, radius 3).
TEST(CorrelationCuda, FusedLevelsMatchCpuPerLevel) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  torch::manual_seed(1);
  struct Case { int64_t n, e, c, h, w; };
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    const double tol = dtype == torch::kFloat32 ? 2e-4 : 1e-10;
    for (Case k : {Case{3, 5, 40, 9, 11}, Case{12, 48, 128, 30, 40}}) {
      auto fmaps = torch::randn({1, k.n, k.c, k.h, k.w}, torch::dtype(dtype)) * 0.5;
      auto ii = torch::randint(k.n, {k.e}, torch::kLong), jj = torch::randint(k.n, {k.e}, torch::kLong);
      auto coords = (torch::rand({1, k.e, k.h, k.w, 2}, torch::dtype(dtype)) * (k.w + 10) - 5).contiguous();
      coords[0][0][0][0][0] = std::nan("");
      torch::NoGradGuard ng;
      auto cpu = AltCorrPyramid(fmaps).Lookup(coords, ii, jj);
      AltCorrPyramid gpu_pyr(fmaps.cuda());
      auto gpu = gpu_pyr.Lookup(coords.cuda(), ii.cuda(), jj.cuda()).cpu();
      ASSERT_EQ(cpu.sizes(), gpu.sizes());
      EXPECT_LT((cpu - gpu).abs().max().item<double>(), tol * (1 + cpu.abs().max().item<double>()))
          << "dtype " << dtype << " edges " << k.e;
      EXPECT_EQ(gpu[0][0].select(1, 0).select(1, 0).abs().sum().item<double>(), 0.0);
    }
  }
}

// Half storage on CUDA: the same numbers as the CPU's half-storage lookup (float32 arithmetic on float16 levels)
// and as the CUDA float32 lookup on the levels converted back, at the SLAM's size (12 frames, 48 edges, 30x40).
TEST(CorrelationCuda, HalfStorageMatchesCpuAndTheFloatLookup) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  torch::manual_seed(2);
  const int64_t n = 12, e = 48, c = 128, h = 30, w = 40;
  std::vector<torch::Tensor> half, back, half_gpu, back_gpu;
  for (int64_t l = 0; l < 4; ++l) {
    half.push_back((torch::randn({1, n, h >> l, w >> l, c}) * 0.3).to(torch::kHalf));
    back.push_back(half.back().to(torch::kFloat32));
    half_gpu.push_back(half.back().cuda());
    back_gpu.push_back(back.back().cuda());
  }
  auto ii = torch::randint(n, {e}, torch::kLong), jj = torch::randint(n, {e}, torch::kLong);
  auto coords = (torch::rand({1, e, h, w, 2}) * (w + 10) - 5).contiguous();
  auto cpu = AltCorrLevels(half, coords, ii, jj, 3);
  auto gpu = AltCorrLevels(half_gpu, coords.cuda(), ii.cuda(), jj.cuda(), 3);
  auto gpu_f32 = AltCorrLevels(back_gpu, coords.cuda(), ii.cuda(), jj.cuda(), 3);
  EXPECT_EQ(gpu.scalar_type(), torch::kFloat32);
  const double mag = 1 + cpu.abs().max().item<double>();
  EXPECT_LT((gpu.cpu() - cpu).abs().max().item<double>(), 2e-4 * mag);
  EXPECT_LT((gpu - gpu_f32).abs().max().item<double>(), 1e-6 * mag);  // the same products, in the same order
}

// Restores the process-wide alt_corr_levels kernel on scope exit.
struct KernelChoice {
  explicit KernelChoice(const std::string& name) : saved(GetAltCorrLevelsKernel()) { SetAltCorrLevelsKernel(name); }
  ~KernelChoice() { SetAltCorrLevelsKernel(saved); }
  std::string saved;
};

// Coordinates [1, e, h, w, 2] at level 0. kind 0: smooth flow (a shifted grid with a slowly varying offset, per edge:
// the tiled kernel's staged path), 1: uniformly random over the map and past its borders (incoherent: mostly the
// path with global reads), 2: smooth flow pushed against and past the borders (windows partly or wholly outside,
// including the edge where the window just misses the map), with a few NaN / inf entries.
torch::Tensor TestCoords(int kind, int64_t e, int64_t h, int64_t w, int64_t r) {
  auto gy = torch::arange(h, torch::kFloat32).view({1, 1, h, 1}).expand({1, e, h, w});
  auto gx = torch::arange(w, torch::kFloat32).view({1, 1, 1, w}).expand({1, e, h, w});
  auto ph = torch::arange(e, torch::kFloat32).view({1, e, 1, 1});
  if (kind == 1) {
    auto x = torch::rand({1, e, h, w}) * (w + 2 * r + 8) - (r + 4);
    auto y = torch::rand({1, e, h, w}) * (h + 2 * r + 8) - (r + 4);
    return torch::stack({x, y}, -1).contiguous();
  }
  auto x = gx + 2.5 * torch::sin(gy / 7 + ph) + 0.37 * ph - 1.3 + 0.2 * torch::rand({1, e, h, w});
  auto y = gy + 1.5 * torch::cos(gx / 9 - ph) + 0.21 * ph - 0.7 + 0.2 * torch::rand({1, e, h, w});
  if (kind == 2) {  // edges alternately pushed past the left/top and the right/bottom borders
    auto sign = (torch::arange(e) % 2).to(torch::kFloat32).view({1, e, 1, 1}) * 2 - 1;
    x = x + sign * (0.6 * w + r);
    y = y + sign * (0.5 * h + r);
  }
  auto c = torch::stack({x, y}, -1).contiguous();
  if (kind == 2) {
    c[0][0][0][0][0] = std::nan("");
    c[0][e - 1][h - 1][w - 1][1] = std::numeric_limits<float>::infinity();
    c[0][0][h / 2][w / 2][0] = static_cast<float>(-r - 1) - 0.5f;  // floor(x) + r + 1 < 0: no window at level 0
    c[0][0][h / 2][w / 2 + 1][0] = static_cast<float>(w + r) + 0.25f;  // floor(x) - r = w: taps all outside
  }
  return c;
}

// The tiled kernel (SetAltCorrLevelsKernel("tiled")) against the CPU reference and the warp kernel: test sizes and the
// SLAM's 240x808 grid (30x101, 4 levels, radius 3 and 4, 128 channels), a channel count that is no multiple of the
// kernel's 16-channel chunk (40) and 96, radii 0-4, smooth / random / border coordinates, float32 and float16 storage.
TEST(CorrelationCuda, TiledLevelsMatchCpuAndTheWarpKernel) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  EXPECT_EQ(GetAltCorrLevelsKernel(), "warp");  // the default
  torch::manual_seed(3);
  struct Case { int64_t n, e, c, h, w, r, nl; };
  const std::vector<Case> cases{{3, 5, 40, 9, 11, 3, 4},    {8, 24, 128, 30, 101, 3, 4}, {8, 16, 128, 30, 101, 4, 4},
                                {6, 12, 96, 30, 101, 3, 4}, {4, 7, 128, 13, 21, 0, 2},    {4, 7, 128, 13, 21, 1, 3},
                                {4, 7, 128, 13, 21, 2, 3},  {2, 3, 256, 8, 8, 4, 1},      {5, 9, 128, 30, 40, 3, 4}};
  for (const Case& k : cases) {
    for (bool half : {false, true}) {
      std::vector<torch::Tensor> lv, lv_gpu;
      for (int64_t l = 0; l < k.nl; ++l) {
        auto t = torch::randn({1, k.n, std::max<int64_t>(k.h >> l, 1), std::max<int64_t>(k.w >> l, 1), k.c}) * 0.3;
        if (half) t = t.to(torch::kHalf);
        lv.push_back(t);
        lv_gpu.push_back(t.cuda());
      }
      auto ii = torch::randint(k.n, {k.e}, torch::kLong), jj = torch::randint(k.n, {k.e}, torch::kLong);
      for (int kind : {0, 1, 2}) {
        SCOPED_TRACE("n " + std::to_string(k.n) + " e " + std::to_string(k.e) + " c " + std::to_string(k.c) + " " +
                     std::to_string(k.h) + "x" + std::to_string(k.w) + " r " + std::to_string(k.r) + " levels " +
                     std::to_string(k.nl) + (half ? " half" : " float") + " coords kind " + std::to_string(kind));
        auto coords = TestCoords(kind, k.e, k.h, k.w, k.r);
        auto cpu = AltCorrLevels(lv, coords, ii, jj, k.r);
        torch::Tensor warp, tiled;
        {
          KernelChoice kc("warp");
          warp = AltCorrLevels(lv_gpu, coords.cuda(), ii.cuda(), jj.cuda(), k.r).cpu();
        }
        {
          KernelChoice kc("tiled");
          tiled = AltCorrLevels(lv_gpu, coords.cuda(), ii.cuda(), jj.cuda(), k.r).cpu();
        }
        ASSERT_EQ(tiled.sizes(), cpu.sizes());
        EXPECT_EQ(tiled.scalar_type(), torch::kFloat32);
        EXPECT_TRUE(torch::isfinite(tiled).all().item<bool>());
        const double mag = 1 + cpu.abs().max().item<double>();
        EXPECT_LT((tiled - cpu).abs().max().item<double>(), 2e-4 * mag);
        EXPECT_LT((tiled - warp).abs().max().item<double>(), 5e-5 * mag);
        // Structural zeros stay exactly zero: the entries whose bilinear corners with a nonzero weight all lie
        // outside the target map (or whose window is empty). They are found with all-ones features on the CPU
        // (every inside tap is then c > 0 and the weights are >= 0, so such an entry is 0 and no other is), not as
        // cpu == 0: on the first GPU run (session 30, H200) the float16-storage case at r = 4 with random coordinates
        // had entries where the CPU's sum is exactly 0 and the tiled kernel's is not (3.3e-8 in all), which a
        // rounding difference of the dot products (fused multiply-adds on the GPU) can give at an accidental zero.
        std::vector<torch::Tensor> ones;
        for (const auto& t : lv) ones.push_back(torch::ones_like(t, t.options().dtype(torch::kFloat32)));
        const auto structural = AltCorrLevels(ones, coords, ii, jj, k.r) == 0;
        EXPECT_EQ(tiled.masked_select(structural).abs().sum().item<double>(), 0.0);
        EXPECT_EQ(cpu.masked_select(structural).abs().sum().item<double>(), 0.0);
        if (kind == 2) {  // the NaN pixel: an all-zero window
          EXPECT_EQ(tiled[0][0].select(1, 0).select(1, 0).abs().sum().item<double>(), 0.0);
        }
      }
    }
  }
  EXPECT_EQ(GetAltCorrLevelsKernel(), "warp");
}

// Tiled, half storage: the tiled float32 lookup on the levels converted to float32 (the same products in
// the same order), as the warp kernel's half storage is; float64 levels run the warp kernel under "tiled".
TEST(CorrelationCuda, TiledHalfStorageIsTheFloatLookupAndFloat64KeepsTheWarpKernel) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  torch::manual_seed(4);
  const int64_t n = 12, e = 48, c = 128, h = 30, w = 101;
  std::vector<torch::Tensor> half, back, dbl;
  for (int64_t l = 0; l < 4; ++l) {
    half.push_back((torch::randn({1, n, h >> l, w >> l, c}) * 0.3).to(torch::kHalf).cuda());
    back.push_back(half.back().to(torch::kFloat32));
    dbl.push_back(half.back().to(torch::kFloat64));
  }
  auto ii = torch::randint(n, {e}, torch::kLong).cuda(), jj = torch::randint(n, {e}, torch::kLong).cuda();
  for (int kind : {0, 1}) {
    auto coords = TestCoords(kind, e, h, w, 3).cuda();
    KernelChoice kc("tiled");
    auto got = AltCorrLevels(half, coords, ii, jj, 3), ref = AltCorrLevels(back, coords, ii, jj, 3);
    EXPECT_LT((got - ref).abs().max().item<double>(), 1e-6 * (1 + ref.abs().max().item<double>())) << "coords kind "
                                                                                                      << kind;
    auto d = AltCorrLevels(dbl, coords.to(torch::kFloat64), ii, jj, 3);
    EXPECT_EQ(d.scalar_type(), torch::kFloat64);
    auto d_cpu = AltCorrLevels(std::vector<torch::Tensor>{dbl[0].cpu(), dbl[1].cpu(), dbl[2].cpu(), dbl[3].cpu()},
                               coords.to(torch::kFloat64).cpu(), ii.cpu(), jj.cpu(), 3);
    EXPECT_LT((d.cpu() - d_cpu).abs().max().item<double>(), 1e-10 * (1 + d_cpu.abs().max().item<double>()));
  }
}

}  // namespace
}  // namespace ops
}  // namespace d3flow
