// k-means recovers planted clusters deterministically; saliency votes pick the planted foreground clusters;
// patch decisions come out at the configured resolution with the right geometry; DinoForeground end to end.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdio>
#include <map>
#include <set>

#include "common/error.h"
#include "core/dino/foreground.h"
#include "core/dino/kmeans.h"

namespace d3flow {
namespace dino {
namespace {

// K blobs in D dims, unit-norm centres, noise sigma; returns x [N,D] and the true label of each row.
std::pair<at::Tensor, at::Tensor> Blobs(int K, int per, int D, double sigma, uint64_t seed) {
  torch::manual_seed(seed);
  const at::Tensor centres = torch::nn::functional::normalize(torch::randn({K, D}),
                                                               torch::nn::functional::NormalizeFuncOptions().dim(1));
  const at::Tensor truth = torch::arange(K, torch::kLong).repeat_interleave(per);
  const at::Tensor x = centres.index_select(0, truth) + sigma * torch::randn({K * per, D});
  const at::Tensor perm = torch::randperm(K * per);
  return {x.index_select(0, perm), truth.index_select(0, perm)};
}

// Fraction of points whose predicted cluster's majority truth label is their own.
double Purity(const at::Tensor& pred, const at::Tensor& truth, int K) {
  std::map<int64_t, std::map<int64_t, int>> c;
  auto p = pred.accessor<int64_t, 1>(), t = truth.accessor<int64_t, 1>();
  for (int64_t i = 0; i < pred.size(0); ++i) c[p[i]][t[i]]++;
  int ok = 0;
  std::set<int64_t> used;
  for (auto& e : c) {
    int best = 0;
    int64_t arg = -1;
    for (auto& f : e.second)
      if (f.second > best) best = f.second, arg = f.first;
    ok += best;
    used.insert(arg);
  }
  return int(used.size()) == K ? double(ok) / double(pred.size(0)) : 0.0;
}

TEST(KMeans, RecoversPlantedClustersDeterministically) {
  const auto [x, truth] = Blobs(6, 400, 64, 0.08, 11);
  KMeansOptions o;
  o.k = 6;
  o.seed = 5;
  const KMeansResult a = KMeans(x, o), b = KMeans(x, o);
  const double purity = Purity(a.labels, truth, 6);
  std::printf("k-means: 6 planted clusters x 400 points in 64-D, sigma 0.08: purity %.4f in %d iterations\n",
              purity, a.iters);
  EXPECT_EQ(purity, 1.0);
  EXPECT_TRUE(torch::equal(a.labels, b.labels));
  EXPECT_TRUE(torch::equal(a.centroids, b.centroids));
  // Warm start from the solution converges at once to the same partition.
  const KMeansResult w = KMeans(x, o, a.centroids);
  EXPECT_TRUE(torch::equal(w.labels, a.labels));
  EXPECT_LE(w.iters, 2);
  // More clusters than points: K = N.
  o.k = 10;
  EXPECT_EQ(KMeans(x.slice(0, 0, 4), o).centroids.size(0), 4);
  o.k = 0;
  EXPECT_THROW(KMeans(x, o), InvalidArgument);
}

TEST(Foreground, SaliencyVotesSelectPlantedForeground) {
  // 8 frames x 300 patches; 5 descriptor clusters, clusters 1 and 3 are salient objects (saliency ~0.6),
  // the others background (~0.02); cluster 4 is salient in only 2 of 8 frames (a distractor below the vote).
  const int F = 8, N = 300, K = 5, D = 48;
  torch::manual_seed(2);
  const at::Tensor centres = torch::nn::functional::normalize(torch::randn({K, D}),
                                                               torch::nn::functional::NormalizeFuncOptions().dim(1));
  const at::Tensor truth = torch::randint(0, K, {F, N}, torch::kLong);
  const at::Tensor keys = centres.index_select(0, truth.flatten()).view({F, N, D}) + 0.05 * torch::randn({F, N, D});
  at::Tensor sal = 0.02 + 0.01 * torch::rand({F, N});
  const at::Tensor is_obj = (truth == 1) | (truth == 3);
  sal = torch::where(is_obj, 0.6 + 0.1 * torch::rand({F, N}), sal);
  sal.slice(0, 0, 2).masked_fill_(truth.slice(0, 0, 2) == 4, 0.5);
  KMeansOptions o;
  o.k = K;
  const KMeansResult km = KMeans(keys.view({F * N, D}), o);
  const at::Tensor labels = km.labels.view({F, N});
  const at::Tensor fg = SelectForegroundClusters(labels, sal, K, 0.065, 0.75);
  const at::Tensor pred = fg.index({labels});
  const double iou = (pred & is_obj).sum().item<double>() / (pred | is_obj).sum().item<double>();
  std::printf("planted foreground (2 of 5 clusters, 1 distractor salient in 2/8 frames): IoU %.4f, %lld clusters "
              "chosen\n", iou, (long long)fg.sum().item<int64_t>());
  EXPECT_EQ(iou, 1.0);
  EXPECT_EQ(fg.sum().item<int64_t>(), 2);
  // Capping the foreground at 25% of the patches keeps one of the two object clusters (~20% each).
  const at::Tensor capped = SelectForegroundClusters(labels, sal, K, 0.065, 0.75, 0.25);
  EXPECT_EQ(capped.sum().item<int64_t>(), 1);
  EXPECT_TRUE((capped & fg).equal(capped));
}

TEST(Foreground, PatchMaskGeometryAndResolution) {
  // One foreground patch (row 1, col 2) of a 3x4 grid, patch 8, stride 8, 32x24 input.
  at::Tensor fg = torch::zeros({1, 3, 4});
  fg[0][1][2] = 1;
  const at::Tensor m = PatchMaskToPrior(fg, 8, 8, 24, 32, 24, 32, /*bilinear=*/false);
  EXPECT_EQ(m.sizes(), (std::vector<int64_t>{1, 24, 32}));
  EXPECT_EQ(m.scalar_type(), torch::kUInt8);
  const at::Tensor expect = torch::ones({1, 24, 32}, torch::kUInt8);
  expect.slice(1, 8, 16).slice(2, 16, 24).fill_(0);
  EXPECT_TRUE(torch::equal(m, expect));
  // 2x the resolution: nearest gives the same square scaled; bilinear + 0.5 threshold rounds its corners
  // ((1-|dx|)(1-|dy|) >= 0.5 for an isolated patch) and stays inside it.
  const at::Tensor n2 = PatchMaskToPrior(fg, 8, 8, 24, 32, 48, 64, false);
  EXPECT_EQ(n2.sizes(), (std::vector<int64_t>{1, 48, 64}));
  EXPECT_EQ(int64_t((n2 == 0).sum().item<int64_t>()), int64_t(16 * 16));
  EXPECT_EQ((n2 == 0).slice(1, 16, 32).slice(2, 32, 48).sum().item<int64_t>(), 16 * 16);
  const at::Tensor b = PatchMaskToPrior(fg, 8, 8, 24, 32, 48, 64, true);
  const int64_t area = (b == 0).sum().item<int64_t>();
  std::printf("one foreground patch at 2x: nearest %d px, bilinear+threshold %lld px\n", 16 * 16, (long long)area);
  EXPECT_EQ((b == 0).slice(1, 16, 32).slice(2, 32, 48).sum().item<int64_t>(), area);  // inside the square
  EXPECT_GT(area, 16 * 16 / 2);
  EXPECT_EQ(b[0][24][40].item<int>(), 0);
  EXPECT_EQ(b[0][5][5].item<int>(), 1);
}

TEST(Foreground, MasksComeOutAtTheConfiguredResolution) {
  torch::NoGradGuard ng;
  DinoMaskOptions o;
  o.input_width = 64;
  o.input_height = 48;
  o.num_clusters = 4;
  o.window_frames = 2;
  DinoForeground fgd(DinoVit(VitConfig::Small16()), o, torch::kCPU);
  torch::manual_seed(4);
  const at::Tensor rgb = torch::randint(0, 256, {3, 60, 80, 3}, torch::kUInt8);
  const at::Tensor batch = fgd.SegmentFrames(rgb, 120, 160);
  EXPECT_EQ(batch.sizes(), (std::vector<int64_t>{3, 120, 160}));
  EXPECT_TRUE(((batch == 0) | (batch == 1)).all().item<bool>());
  for (int i = 0; i < 3; ++i) {
    const at::Tensor m = fgd.AddFrame(rgb[i], 60, 80);
    EXPECT_EQ(m.sizes(), (std::vector<int64_t>{60, 80}));
  }
  const auto f = fgd.Extract(rgb);
  EXPECT_EQ(f.grid_h, 3);  // 48 / 16
  EXPECT_EQ(f.grid_w, 4);
  EXPECT_LE(f.saliency.max().item<double>(), 1.0 + 1e-6);
  EXPECT_GE(f.saliency.min().item<double>(), 0.0);
  o.num_clusters = 1;
  EXPECT_THROW(DinoForeground(DinoVit(VitConfig::Small8()), o, torch::kCPU), InvalidArgument);
}

}  // namespace
}  // namespace dino
}  // namespace d3flow
