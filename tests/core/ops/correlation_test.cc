// Tests of the correlation ops and pyramids against brute-force dot products with bilinear sampling.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "core/ops/corr_pyramid.h"
#include "core/ops/correlation.h"

namespace d3flow {
namespace ops {
namespace {

const auto kD = torch::TensorOptions().dtype(torch::kFloat64);

// Bilinear sample with zero padding per corner of map(y, x) at (x, y).
template <typename F>
double Bilinear(F map, int h, int w, double x, double y) {
  const double fx = std::floor(x), fy = std::floor(y);
  const double dx = x - fx, dy = y - fy;
  double s = 0;
  for (int cy = 0; cy < 2; ++cy)
    for (int cx = 0; cx < 2; ++cx) {
      const int xi = static_cast<int>(fx) + cx, yi = static_cast<int>(fy) + cy;
      if (xi < 0 || yi < 0 || xi >= w || yi >= h) continue;
      s += (cx ? dx : 1 - dx) * (cy ? dy : 1 - dy) * map(yi, xi);
    }
  return s;
}

// Coordinates spread over and beyond the target image: [N, 2, h1, w1].
torch::Tensor RandomCoords(int64_t n, int64_t h1, int64_t w1, int64_t h2, int64_t w2) {
  auto x = torch::rand({n, 1, h1, w1}, kD) * (w2 + 12) - 6;
  auto y = torch::rand({n, 1, h1, w1}, kD) * (h2 + 12) - 6;
  return torch::cat({x, y}, 1);
}

TEST(CorrIndex, EqualsBruteForceBilinearIncludingOutside) {
  torch::manual_seed(0);
  const int64_t n = 2, h1 = 3, w1 = 4, h2 = 5, w2 = 6;
  const int r = 2, rd = 2 * r + 1;
  auto vol = torch::randn({n, h1, w1, h2, w2}, kD);
  auto coords = RandomCoords(n, h1, w1, h2, w2);
  coords[0][0][0][0] = -3.5;  // window partly outside
  coords[0][0][0][1] = 100.0;  // fully outside
  auto out = CorrIndex(vol, coords, r);
  ASSERT_EQ(out.sizes(), torch::IntArrayRef({n, rd, rd, h1, w1}));
  auto va = vol.accessor<double, 5>();
  auto ca = coords.accessor<double, 4>();
  auto oa = out.accessor<double, 5>();
  double max_err = 0;
  for (int k = 0; k < n; ++k)
    for (int y = 0; y < h1; ++y)
      for (int x = 0; x < w1; ++x)
        for (int i = 0; i < rd; ++i)
          for (int j = 0; j < rd; ++j) {
            const double ref = Bilinear([&](int yy, int xx) { return va[k][y][x][yy][xx]; }, h2, w2,
                                        ca[k][0][y][x] - r + i, ca[k][1][y][x] - r + j);
            max_err = std::max(max_err, std::abs(ref - oa[k][i][j][y][x]));
          }
  EXPECT_LT(max_err, 1e-12);
  EXPECT_EQ(out[0].select(2, 0).select(2, 1).abs().max().item<double>(), 0.0);  // the far-outside pixel
}

// Brute force of the whole DROID pyramid: dot products of /4-scaled features, 2^l average pooling of the
// target map, lookup at coords / 2^l.
torch::Tensor BrutePyramid(const torch::Tensor& f1, const torch::Tensor& f2, const torch::Tensor& coords, int levels,
                           int r) {
  const int64_t b = f1.size(0), e = f1.size(1), c = f1.size(2), h = f1.size(3), w = f1.size(4);
  const int rd = 2 * r + 1;
  auto out = torch::zeros({b, e, levels * rd * rd, h, w}, kD);
  auto f1a = f1.accessor<double, 5>();
  auto f2a = f2.accessor<double, 5>();
  auto ca = coords.accessor<double, 5>();
  auto oa = out.accessor<double, 5>();
  for (int bb = 0; bb < b; ++bb)
    for (int ee = 0; ee < e; ++ee)
      for (int l = 0; l < levels; ++l) {
        const int s = 1 << l, hl = h / s, wl = w / s;
        for (int y = 0; y < h; ++y)
          for (int x = 0; x < w; ++x) {
            auto value = [&](int yy, int xx) {
              double acc = 0;
              for (int dy = 0; dy < s; ++dy)
                for (int dx = 0; dx < s; ++dx)
                  for (int ch = 0; ch < c; ++ch)
                    acc += f1a[bb][ee][ch][y][x] * f2a[bb][ee][ch][yy * s + dy][xx * s + dx];
              return acc / (16.0 * s * s);
            };
            for (int i = 0; i < rd; ++i)
              for (int j = 0; j < rd; ++j)
                oa[bb][ee][l * rd * rd + i * rd + j][y][x] =
                    Bilinear(value, hl, wl, ca[bb][ee][y][x][0] / s - r + i, ca[bb][ee][y][x][1] / s - r + j);
          }
      }
  return out;
}

TEST(CorrPyramid, EqualsBruteForceDotProducts) {
  torch::manual_seed(1);
  const int64_t b = 1, e = 2, c = 8, h = 8, w = 12;
  auto f1 = torch::randn({b, e, c, h, w}, kD);
  auto f2 = torch::randn({b, e, c, h, w}, kD);
  auto coords = RandomCoords(b * e, h, w, h, w).reshape({b, e, 2, h, w}).permute({0, 1, 3, 4, 2}).contiguous();
  CorrPyramid pyr(f1, f2, 3, 2);
  auto out = pyr.Lookup(coords);
  ASSERT_EQ(out.size(2), pyr.num_channels());
  auto ref = BrutePyramid(f1, f2, coords, 3, 2);
  EXPECT_LT((out - ref).abs().max().item<double>(), 1e-10);
}

TEST(CorrPyramid, DroidDefaultsGive196Channels) {
  auto f = torch::randn({1, 1, 16, 16, 16});
  CorrPyramid pyr(f, f);
  auto coords = torch::rand({1, 1, 16, 16, 2}) * 16;
  EXPECT_EQ(pyr.Lookup(coords).size(2), 196);
}

TEST(AltCorrPyramid, EqualsVolumePyramid) {
  torch::manual_seed(2);
  const int64_t b = 2, n = 3, c = 16, h = 8, w = 10;  // odd pooled sizes at level 2 and 3
  auto fmaps = torch::randn({b, n, c, h, w}, kD);
  auto ii = torch::tensor({0, 1, 2, 1}, torch::kLong), jj = torch::tensor({1, 0, 1, 2}, torch::kLong);
  const int64_t e = ii.size(0);
  auto coords = RandomCoords(b * e, h, w, h, w).reshape({b, e, 2, h, w}).permute({0, 1, 3, 4, 2}).contiguous();
  CorrPyramid vol(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, 3);
  AltCorrPyramid alt(fmaps, 4, 3);
  auto a = alt.Lookup(coords, ii, jj), v = vol.Lookup(coords);
  EXPECT_LT((a - v).abs().max().item<double>(), 1e-10);
}

// Stored levels (CorrPyramid::levels / FromLevels; the SLAM frontend's per-edge volumes, SlamOptions::
// frontend_corr): one pyramid per group of edges, their rows concatenated and index-selected as the factor graph
// does, then looked up through FromLevels -- the constructor's lookup over the same edges exactly, and the on-the-fly
// AltCorrPyramid's to float rounding (float32, as the SLAM keeps them; odd pooled sizes, a repeated frame and a
// (i, i) edge).
TEST(CorrPyramid, FromStoredLevelsEqualsTheConstructorAndAltLookup) {
  torch::manual_seed(7);
  const int64_t n = 4, c = 32, h = 9, w = 11;
  auto fmaps = torch::randn({1, n, c, h, w});
  auto ii = torch::tensor({0, 1, 2, 1, 3, 2}, torch::kLong), jj = torch::tensor({1, 0, 1, 2, 3, 0}, torch::kLong);
  const int64_t e = ii.size(0);
  auto coords = RandomCoords(e, h, w, h, w).to(torch::kFloat).reshape({1, e, 2, h, w}).permute({0, 1, 3, 4, 2})
                    .contiguous();
  CorrPyramid whole(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, 3);
  ASSERT_EQ(whole.levels().size(), size_t(4));
  for (int64_t l = 0; l < 4; ++l) {
    EXPECT_EQ(whole.levels()[size_t(l)].sizes(), (std::vector<int64_t>{e, h, w, h >> l, w >> l}));
    EXPECT_EQ(whole.levels()[size_t(l)].scalar_type(), torch::kFloat);
  }
  const auto ref = whole.Lookup(coords);
  // Edges added in two groups (rows concatenated), then reordered (index_select), as the factor graph keeps them.
  auto a = torch::arange(0, 4), b = torch::arange(4, e);
  CorrPyramid first(fmaps.index_select(1, ii.index({a})), fmaps.index_select(1, jj.index({a})), 4, 3);
  CorrPyramid second(fmaps.index_select(1, ii.index({b})), fmaps.index_select(1, jj.index({b})), 4, 3);
  auto order = torch::tensor({5, 0, 3, 1, 4, 2}, torch::kLong);
  std::vector<torch::Tensor> levels;
  for (size_t l = 0; l < 4; ++l)
    levels.push_back(torch::cat({first.levels()[l], second.levels()[l]}, 0).index_select(0, order));
  const auto stored = CorrPyramid::FromLevels(levels, 3);
  EXPECT_EQ(stored.num_channels(), 196);
  const auto got = stored.Lookup(coords.index_select(1, order));
  EXPECT_TRUE(torch::equal(got, ref.index_select(1, order)));
  // A narrowed range of rows (the operator's edge chunks) and batch > 1.
  std::vector<torch::Tensor> part;
  for (const auto& lv : whole.levels()) part.push_back(lv.narrow(0, 2, 3));
  EXPECT_TRUE(torch::equal(CorrPyramid::FromLevels(part, 3).Lookup(coords.narrow(1, 2, 3)), ref.narrow(1, 2, 3)));
  EXPECT_TRUE(torch::equal(CorrPyramid::FromLevels(whole.levels(), 3, 2).Lookup(coords.reshape({2, 3, h, w, 2})),
                           ref.reshape({2, 3, -1, h, w})));
  // The on-the-fly pyramid over all frames: the same correlation to float32 rounding.
  const auto alt = AltCorrPyramid(fmaps, 4, 3).Lookup(coords, ii, jj);
  EXPECT_LT((alt - ref).abs().max().item<double>(), 1e-5 * (1 + ref.abs().max().item<double>()));
  EXPECT_GT(ref.abs().max().item<double>(), 0.5);  // not trivially zero
  // Bad levels are named.
  EXPECT_THROW(CorrPyramid::FromLevels({}, 3), c10::Error);
  EXPECT_THROW(CorrPyramid::FromLevels({levels[0], levels[2]}, 3), c10::Error);  // level 1's sizes
  EXPECT_THROW(CorrPyramid::FromLevels({levels[0].to(torch::kHalf)}, 3), c10::Error);
  EXPECT_THROW(CorrPyramid::FromLevels({levels[0]}, 3, 4), c10::Error);  // 6 rows, batch 4
  EXPECT_THROW(CorrPyramid::FromLevels({levels[0].narrow(2, 0, 5)}, 3), c10::Error);  // not [N, h, w, h, w]
}

// SlamOptions::frontend_corr = "hybrid": level 0 on the fly (AltCorrPyramid with one level) and levels 1..3 stored
// per edge (CorrPyramid with first_level = 1, built from the pooled target features: level 0's volume is never
// made), their rows concatenated and index-selected as the factor graph does, the two channel blocks concatenated
// level-major -- the full stored pyramid's lookup and the 4-level on-the-fly lookup to float32 rounding (odd pooled
// sizes, a repeated frame and a (i, i) edge, coordinates beyond the target).
TEST(CorrPyramid, HybridLevelsEqualTheVolumeAndAltLookup) {
  torch::manual_seed(11);
  const int64_t n = 4, c = 32, h = 9, w = 11, r = 3, win = (2 * r + 1) * (2 * r + 1);
  auto fmaps = torch::randn({1, n, c, h, w});
  auto ii = torch::tensor({0, 1, 2, 1, 3, 2}, torch::kLong), jj = torch::tensor({1, 0, 1, 2, 3, 0}, torch::kLong);
  const int64_t e = ii.size(0);
  auto coords = RandomCoords(e, h, w, h, w).to(torch::kFloat).reshape({1, e, 2, h, w}).permute({0, 1, 3, 4, 2})
                    .contiguous();
  const CorrPyramid whole(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, r);
  const auto ref = whole.Lookup(coords);  // [1, E, 196, h, w]
  const auto alt4 = AltCorrPyramid(fmaps, 4, r).Lookup(coords, ii, jj);
  // The stored part: levels 1..3 only, their sizes and values those of the full pyramid's levels 1..3.
  const CorrPyramid upper(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, r, 1);
  ASSERT_EQ(upper.levels().size(), size_t(3));
  EXPECT_EQ(upper.first_level(), 1);
  EXPECT_EQ(upper.num_channels(), 3 * win);
  for (int64_t l = 1; l < 4; ++l) {
    const auto& lv = upper.levels()[size_t(l - 1)];
    EXPECT_EQ(lv.sizes(), (std::vector<int64_t>{e, h, w, h >> l, w >> l}));
    EXPECT_TRUE(torch::allclose(lv, whole.levels()[size_t(l)], 1e-5, 1e-5)) << "level " << l;
  }
  // The level-0 block alone: the full lookup's first 49 channels.
  const auto l0 = AltCorrPyramid(fmaps, 1, r).Lookup(coords, ii, jj);
  ASSERT_EQ(l0.sizes(), (std::vector<int64_t>{1, e, win, h, w}));
  EXPECT_LT((l0 - ref.narrow(2, 0, win)).abs().max().item<double>(), 1e-5 * (1 + ref.abs().max().item<double>()));
  // Edges added in two groups (rows concatenated), then reordered (index_select), as the factor graph keeps them.
  auto a = torch::arange(0, 4), b = torch::arange(4, e);
  CorrPyramid first(fmaps.index_select(1, ii.index({a})), fmaps.index_select(1, jj.index({a})), 4, r, 1);
  CorrPyramid second(fmaps.index_select(1, ii.index({b})), fmaps.index_select(1, jj.index({b})), 4, r, 1);
  auto order = torch::tensor({5, 0, 3, 1, 4, 2}, torch::kLong);
  std::vector<torch::Tensor> levels;
  for (size_t k = 0; k < 3; ++k)
    levels.push_back(torch::cat({first.levels()[k], second.levels()[k]}, 0).index_select(0, order));
  const auto stored = CorrPyramid::FromLevels(levels, r, 1, 1);
  EXPECT_EQ(stored.num_channels(), 3 * win);
  const auto co = coords.index_select(1, order);
  const auto hybrid = torch::cat({AltCorrPyramid(fmaps, 1, r).Lookup(co, ii.index_select(0, order),
                                                                     jj.index_select(0, order)),
                                  stored.Lookup(co)},
                                 2);
  ASSERT_EQ(hybrid.sizes(), (std::vector<int64_t>{1, e, 4 * win, h, w}));
  const double tol = 1e-5 * (1 + ref.abs().max().item<double>());
  EXPECT_LT((hybrid - ref.index_select(1, order)).abs().max().item<double>(), tol);
  EXPECT_LT((hybrid - alt4.index_select(1, order)).abs().max().item<double>(), tol);
  EXPECT_GT(ref.narrow(2, win, 3 * win).abs().max().item<double>(), 0.1);  // the stored levels are not trivially 0
  // A wrong channel order (the stored block first) is caught: the comparison can fail.
  const auto swapped = torch::cat({stored.Lookup(co), AltCorrPyramid(fmaps, 1, r).Lookup(co, ii.index_select(0, order),
                                                                                      jj.index_select(0, order))},
                                  2);
  EXPECT_GT((swapped - ref.index_select(1, order)).abs().max().item<double>(), 10 * tol);
  // Bad first levels and sizes are named.
  EXPECT_THROW(CorrPyramid(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, r, 4), c10::Error);
  EXPECT_THROW(CorrPyramid(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, r, -1), c10::Error);
  EXPECT_THROW(CorrPyramid::FromLevels(levels, r, 1, 0), c10::Error);       // level 1's sizes as level 0
  EXPECT_THROW(CorrPyramid::FromLevels(levels, r, 1, 6), c10::Error);       // 6 + 3 > 8 levels
  EXPECT_THROW(CorrPyramid::FromLevels(whole.levels(), r, 1, 1), c10::Error);  // level 0 given as level 1
}

// Central differences of L = sum(out * g) w.r.t. a few entries of x against autograd.
template <typename F>
double MaxGradError(torch::Tensor x, F fn, int probes = 40) {
  x = x.detach().clone().set_requires_grad(true);
  auto out = fn(x);
  auto g = torch::randn(out.sizes(), kD);
  (out * g).sum().backward();
  auto analytic = x.grad().reshape(-1);
  auto flat = x.detach().reshape(-1);
  const double h = 1e-6;
  double max_err = 0;
  for (int p = 0; p < probes; ++p) {
    const int64_t idx = torch::randint(flat.numel(), {1}, torch::kLong).item<int64_t>();
    auto xp = flat.clone(), xm = flat.clone();
    xp[idx] += h;
    xm[idx] -= h;
    const double lp = (fn(xp.reshape(x.sizes())) * g).sum().template item<double>();
    const double lm = (fn(xm.reshape(x.sizes())) * g).sum().template item<double>();
    max_err = std::max(max_err, std::abs((lp - lm) / (2 * h) - analytic[idx].item<double>()));
  }
  return max_err;
}

TEST(CorrGradients, NumericalCheckDouble) {
  torch::manual_seed(3);
  const int64_t b = 1, n = 2, c = 4, h = 6, w = 8;
  auto fmaps = torch::randn({b, n, c, h, w}, kD);
  auto ii = torch::tensor({0, 1}, torch::kLong), jj = torch::tensor({1, 0}, torch::kLong);
  auto coords = RandomCoords(b * 2, h, w, h, w).reshape({b, 2, 2, h, w}).permute({0, 1, 3, 4, 2}).contiguous();
  // Volume pyramid: gradient through corr_index, avg_pool and the matmul.
  const double err_vol = MaxGradError(fmaps, [&](const torch::Tensor& f) {
    return CorrPyramid(f.index_select(1, ii), f.index_select(1, jj), 2, 2).Lookup(coords);
  });
  // Alt variant: gradients to both feature maps from the alt_corr backward kernel.
  const double err_alt = MaxGradError(fmaps, [&](const torch::Tensor& f) {
    return AltCorrPyramid(f, 2, 2).Lookup(coords, ii, jj);
  });
  std::cout << "max |numeric - analytic| gradient: volume " << err_vol << ", alt " << err_alt << "\n";
  EXPECT_LT(err_vol, 1e-7);
  EXPECT_LT(err_alt, 1e-7);
  // The raw op on its own volume.
  auto vol = torch::randn({2, 3, 4, 5, 6}, kD);
  auto c2 = RandomCoords(2, 3, 4, 5, 6);
  EXPECT_LT(MaxGradError(vol, [&](const torch::Tensor& v) { return CorrIndex(v, c2, 2); }), 1e-7);
}

TEST(CorrIndex, NonContiguousEmptyAndBadInput) {
  auto vol = torch::randn({2, 3, 4, 5, 6}, kD);
  auto coords = RandomCoords(2, 3, 4, 5, 6);
  auto vt = vol.permute({0, 2, 1, 3, 4}).contiguous().permute({0, 2, 1, 3, 4});  // same values, strided
  ASSERT_FALSE(vt.is_contiguous());
  EXPECT_TRUE(torch::allclose(CorrIndex(vt, coords, 1), CorrIndex(vol, coords, 1)));
  auto empty = CorrIndex(torch::zeros({0, 3, 4, 5, 6}, kD), torch::zeros({0, 2, 3, 4}, kD), 3);
  EXPECT_EQ(empty.sizes(), torch::IntArrayRef({0, 7, 7, 3, 4}));
  auto nan_coords = coords.clone();
  nan_coords[0][0][0][0] = std::nan("");
  EXPECT_EQ(CorrIndex(vol, nan_coords, 1)[0].select(2, 0).select(2, 0).abs().sum().item<double>(), 0.0);
  EXPECT_THROW(CorrIndex(vol, coords.to(torch::kFloat32), 1), c10::Error);           // dtype mismatch
  EXPECT_THROW(CorrIndex(vol, coords.slice(2, 0, 2), 1), c10::Error);                // shape mismatch
  EXPECT_THROW(CorrIndex(vol.to(torch::kInt32), coords.to(torch::kInt32), 1), c10::Error);
  EXPECT_THROW(AltCorr(torch::zeros({2, 3, 4, 8}), torch::zeros({2, 5, 6, 7}), torch::zeros({2, 2, 3, 4}), 1),
               c10::Error);  // channel mismatch
}

// The fused all-level lookup against the per-level AltCorr ops it replaces in the SLAM: the same pyramid levels,
// per edge the source map of frame ii and the target maps of frame jj, coordinates halved per level.
torch::Tensor PerLevelReference(const std::vector<torch::Tensor>& levels, const torch::Tensor& coords,
                                const torch::Tensor& ii, const torch::Tensor& jj, int64_t r) {
  const int64_t b = levels[0].size(0), e = ii.size(0), h = levels[0].size(2), w = levels[0].size(3);
  const int64_t c = levels[0].size(4);
  auto f1 = levels[0].index_select(1, ii).reshape({b * e, h, w, c});
  std::vector<torch::Tensor> out;
  for (size_t l = 0; l < levels.size(); ++l) {
    auto f2 = levels[l].index_select(1, jj).reshape({b * e, levels[l].size(2), levels[l].size(3), c});
    auto cl = (coords.permute({0, 1, 4, 2, 3}).reshape({b * e, 2, h, w}) / double(1 << l)).contiguous();
    out.push_back(AltCorr(f1, f2, cl, r).reshape({b, e, -1, h, w}));
  }
  return torch::cat(out, 2);
}

std::vector<torch::Tensor> RandomLevels(int64_t b, int64_t n, int64_t c, int64_t h, int64_t w, int64_t nl,
                                        torch::Dtype dtype) {
  std::vector<torch::Tensor> lv;
  for (int64_t l = 0; l < nl; ++l) lv.push_back(torch::randn({b, n, h >> l, w >> l, c}, torch::dtype(dtype)));
  return lv;
}

TEST(AltCorrLevels, EqualsPerLevelAltCorrBitForBit) {
  torch::manual_seed(5);
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    for (int64_t r : {0, 1, 3, 4}) {
      for (int64_t nl : {1, 4}) {
        const int64_t b = 2, n = 4, c = 40, h = 9, w = 11;  // odd sizes: 9x11 -> 4x5 -> 2x2 -> 1x1
        auto lv = RandomLevels(b, n, c, h, w, nl, dtype);
        auto ii = torch::tensor({0, 1, 2, 3, 2, 1}, torch::kLong), jj = torch::tensor({1, 0, 3, 3, 0, 2}, torch::kLong);
        auto coords = (torch::rand({b, 6, h, w, 2}, torch::dtype(dtype)) * (w + 14) - 7).contiguous();
        coords[0][0][0][0][0] = std::nan("");
        coords[1][2][3][4][1] = std::numeric_limits<double>::infinity();
        coords[0][3][1][1][0] = -100.0;  // window entirely left of every level
        auto fused = AltCorrLevels(lv, coords, ii, jj, r), ref = PerLevelReference(lv, coords, ii, jj, r);
        ASSERT_EQ(fused.sizes(), ref.sizes());
        EXPECT_TRUE(torch::equal(fused, ref)) << "dtype " << dtype << " r " << r << " levels " << nl
                                              << " max diff " << (fused - ref).abs().max().item<double>();
        EXPECT_EQ(fused[0][0].select(1, 0).select(1, 0).abs().sum().item<double>(), 0.0);  // NaN -> all zero
      }
    }
  }
}

TEST(AltCorrLevels, PyramidUsesItWithoutGradientAndKeepsAutogradWithIt) {
  torch::manual_seed(6);
  const int64_t b = 1, n = 3, c = 24, h = 8, w = 12, e = 4;
  auto fmaps = torch::randn({b, n, c, h, w}, kD);
  auto ii = torch::tensor({0, 1, 2, 0}, torch::kLong), jj = torch::tensor({1, 2, 0, 2}, torch::kLong);
  auto coords = (torch::rand({b, e, h, w, 2}, kD) * 20 - 4).contiguous();
  torch::Tensor no_grad;
  {
    torch::NoGradGuard ng;
    no_grad = AltCorrPyramid(fmaps).Lookup(coords, ii, jj);
  }
  auto f = fmaps.clone().set_requires_grad(true);
  auto with_grad = AltCorrPyramid(f).Lookup(coords, ii, jj);
  ASSERT_TRUE(with_grad.requires_grad());
  with_grad.sum().backward();
  EXPECT_GT(f.grad().abs().sum().item<double>(), 0.0);
  EXPECT_TRUE(torch::equal(no_grad, with_grad.detach()));
  // The brute-force volume pyramid agrees with the fused path too.
  CorrPyramid vol(fmaps.index_select(1, ii), fmaps.index_select(1, jj), 4, 3);
  EXPECT_LT((vol.Lookup(coords) - no_grad).abs().max().item<double>(), 1e-10);
}

// Half storage (SlamOptions::corr_half): float16 levels, float32 coords and arithmetic. Exactly the float32 lookup
// on the levels converted back to float32 (the same products in the same order), float32 out; through the
// pyramid, within float16's rounding of the pooled levels of the float32 pyramid.
TEST(AltCorrLevels, HalfStorageIsTheFloatLookupOnTheRoundedLevels) {
  torch::manual_seed(7);
  for (int64_t r : {0, 3, 4}) {
    const int64_t b = 1, n = 4, c = 128, h = 9, w = 11;
    auto half = RandomLevels(b, n, c, h, w, 4, torch::kFloat32);
    for (auto& l : half) l = l.to(torch::kHalf);
    std::vector<torch::Tensor> back;
    for (const auto& l : half) back.push_back(l.to(torch::kFloat32));
    auto ii = torch::tensor({0, 1, 2, 3, 2}, torch::kLong), jj = torch::tensor({1, 0, 3, 3, 0}, torch::kLong);
    auto coords = (torch::rand({b, 5, h, w, 2}) * (w + 14) - 7).contiguous();
    coords[0][0][0][0][0] = std::nan("");
    auto got = AltCorrLevels(half, coords, ii, jj, r), ref = AltCorrLevels(back, coords, ii, jj, r);
    EXPECT_EQ(got.scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::equal(got, ref)) << "r " << r << " max diff " << (got - ref).abs().max().item<double>();
  }
  // The pyramid: float32 fmaps pooled in float32, each level rounded to float16 once.
  const int64_t n = 3, c = 128, h = 16, w = 20, e = 4;
  auto fmaps = torch::randn({1, n, c, h, w});
  auto ii = torch::tensor({0, 1, 2, 0}, torch::kLong), jj = torch::tensor({1, 2, 0, 2}, torch::kLong);
  auto coords = (torch::rand({1, e, h, w, 2}) * 24 - 2).contiguous();
  torch::NoGradGuard ng;
  auto f32 = AltCorrPyramid(fmaps).Lookup(coords, ii, jj);
  auto f16 = AltCorrPyramid(fmaps, 4, 3, /*half_storage=*/true).Lookup(coords, ii, jj);
  ASSERT_EQ(f16.sizes(), f32.sizes());
  EXPECT_EQ(f16.scalar_type(), torch::kFloat32);
  const double err = (f16 - f32).abs().max().item<double>(), mag = f32.abs().max().item<double>();
  EXPECT_LT(err, 3e-3 * mag) << "max diff " << err << " of " << mag;
  EXPECT_GT(err, 0.0);  // it did round (the test would not see a half path that silently kept float32)
  EXPECT_THROW(AltCorrPyramid(fmaps.to(torch::kFloat64), 4, 3, true), c10::Error);
}

TEST(AltCorrLevels, BadInputIsNamed) {
  auto lv = RandomLevels(1, 2, 8, 6, 6, 2, torch::kFloat64);
  auto coords = torch::zeros({1, 1, 6, 6, 2}, kD);
  auto ok = torch::tensor({0}, torch::kLong);
  auto message = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const c10::Error& e) {
      return std::string(e.what_without_backtrace());
    }
    return std::string("no error");
  };
  EXPECT_NE(message([&] { AltCorrLevels(lv, coords, ok, torch::tensor({2}, torch::kLong), 3); })
                .find("edge 0 (0, 2) outside the 2 frames"),
            std::string::npos);
  EXPECT_NE(message([&] { AltCorrLevels(lv, coords, ok, ok, 5); }).find("radius must be in [0, 4]"),
            std::string::npos);
  EXPECT_NE(message([&] { AltCorrLevels({lv[0], lv[1].transpose(2, 3)}, coords, ok, ok, 3); })
                .find("levels[1] must be contiguous"),
            std::string::npos);
  EXPECT_NE(message([&] { AltCorrLevels(lv, coords.slice(2, 0, 3), ok, ok, 3); }).find("coords must be [B, E, h, w, 2]"),
            std::string::npos);
  EXPECT_NE(message([&] { AltCorrLevels(RandomLevels(1, 2, 300, 4, 4, 1, torch::kFloat64), coords.slice(2, 0, 4).slice(3, 0, 4), ok, ok, 3); })
                .find("at most 256 channels"),
            std::string::npos);
  std::vector<torch::Tensor> hv{lv[0].to(torch::kHalf), lv[1].to(torch::kHalf)};
  EXPECT_NE(message([&] { AltCorrLevels(hv, coords, ok, ok, 3); }).find("float16 levels need float32 coords"),
            std::string::npos);
  auto empty = AltCorrLevels(lv, torch::zeros({1, 0, 6, 6, 2}, kD), torch::zeros({0}, torch::kLong),
                             torch::zeros({0}, torch::kLong), 3);
  EXPECT_EQ(empty.sizes(), torch::IntArrayRef({1, 0, 98, 6, 6}));
}

// SetAltCorrLevelsKernel (the CUDA kernel choice, "warp" by default): names other than warp / tiled are refused,
// naming both; the CPU kernel ignores the choice (bit for bit the same result, float32 and float16 storage).
TEST(AltCorrLevels, KernelChoiceIsWarpOrTiledAndTheCpuIgnoresIt) {
  EXPECT_EQ(GetAltCorrLevelsKernel(), "warp");
  try {
    SetAltCorrLevelsKernel("fast");
    FAIL() << "accepted 'fast'";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what_without_backtrace()).find("must be warp or tiled, got 'fast'"), std::string::npos)
        << e.what_without_backtrace();
  }
  EXPECT_EQ(GetAltCorrLevelsKernel(), "warp");  // unchanged by the refusal
  torch::manual_seed(11);
  for (bool half : {false, true}) {
    auto lv = RandomLevels(1, 3, 40, 9, 13, 4, torch::kFloat32);
    if (half)
      for (auto& l : lv) l = l.to(torch::kHalf);
    auto ii = torch::tensor({0, 1, 2}, torch::kLong), jj = torch::tensor({1, 2, 0}, torch::kLong);
    auto coords = (torch::rand({1, 3, 9, 13, 2}) * 20 - 4).contiguous();
    auto warp = AltCorrLevels(lv, coords, ii, jj, 3);
    SetAltCorrLevelsKernel("tiled");
    EXPECT_EQ(GetAltCorrLevelsKernel(), "tiled");
    auto tiled = AltCorrLevels(lv, coords, ii, jj, 3);
    SetAltCorrLevelsKernel("warp");
    EXPECT_TRUE(torch::equal(warp, tiled)) << "half " << half;
  }
  EXPECT_EQ(GetAltCorrLevelsKernel(), "warp");
}

}  // namespace
}  // namespace ops
}  // namespace d3flow
