// k-means++ seeding and Lloyd iterations on tensors.
#include "core/dino/kmeans.h"

#include <torch/torch.h>

#include <algorithm>

#include "common/error.h"

namespace d3flow {
namespace dino {

namespace {

uint64_t SplitMix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
double Uniform(uint64_t seed, uint64_t counter) {
  return double(SplitMix(seed * 0x100000001B3ull + counter) >> 11) * (1.0 / 9007199254740992.0);
}

// Squared distances [N,K].
at::Tensor SqDist(const at::Tensor& x, const at::Tensor& c) {
  const at::Tensor x2 = (x * x).sum(1, true), c2 = (c * c).sum(1).unsqueeze(0);
  return (x2 - 2 * torch::matmul(x, c.t()) + c2).clamp_min(0);
}

}  // namespace

void KMeansOptions::Validate() const {
  const std::string o = "KMeansOptions";
  D3FLOW_CHECK_OPTION(k >= 1 && k <= 4096, o, "k", std::to_string(k));
  D3FLOW_CHECK_OPTION(max_iters >= 0, o, "max_iters", std::to_string(max_iters));
}

at::Tensor AssignClusters(const at::Tensor& x, const at::Tensor& centroids) {
  return SqDist(x, centroids).argmin(1);
}

KMeansResult KMeans(const at::Tensor& x_in, const KMeansOptions& o, const at::Tensor& init) {
  o.Validate();
  TORCH_CHECK(x_in.dim() == 2 && x_in.size(0) >= 1, "KMeans: x must be [N,D] with N >= 1, got ", x_in.sizes());
  torch::NoGradGuard ng;
  const at::Tensor x = x_in.to(torch::kFloat).contiguous();
  const int64_t N = x.size(0);
  const int64_t K = std::min<int64_t>(o.k, N);
  at::Tensor c;
  if (init.defined()) {
    TORCH_CHECK(init.dim() == 2 && init.size(1) == x.size(1), "KMeans: init must be [K,", x.size(1), "], got ",
                init.sizes());
    c = init.to(x.device(), torch::kFloat).clone();
  } else {
    std::vector<int64_t> idx;
    idx.push_back(int64_t(SplitMix(o.seed) % uint64_t(N)));
    at::Tensor d2 = SqDist(x, x.index_select(0, torch::tensor(idx, torch::kLong).to(x.device()))).squeeze(1);
    for (int64_t j = 1; j < K; ++j) {
      const at::Tensor cum = d2.to(torch::kDouble).cumsum(0).cpu();
      const double total = cum[N - 1].item<double>();
      int64_t pick = 0;
      if (total > 0) {
        const double r = Uniform(o.seed, uint64_t(j)) * total;
        const double* p = cum.data_ptr<double>();
        pick = std::min<int64_t>(N - 1, int64_t(std::upper_bound(p, p + N, r) - p));
      } else {
        pick = int64_t(SplitMix(o.seed + uint64_t(j)) % uint64_t(N));
      }
      idx.push_back(pick);
      d2 = torch::minimum(d2, SqDist(x, x.slice(0, pick, pick + 1)).squeeze(1));
    }
    c = x.index_select(0, torch::tensor(idx, torch::kLong).to(x.device())).clone();
  }
  KMeansResult r;
  at::Tensor labels;
  for (int it = 0; it < o.max_iters; ++it) {
    const at::Tensor nl = AssignClusters(x, c);
    const bool same = labels.defined() && torch::equal(nl, labels);
    labels = nl;
    r.iters = it + 1;
    if (same) break;
    const at::Tensor onehot = torch::one_hot(labels, c.size(0)).to(torch::kFloat);  // [N,K]
    const at::Tensor counts = onehot.sum(0);                                          // [K]
    const at::Tensor sums = torch::matmul(onehot.t(), x);                            // [K,D]
    const at::Tensor empty = counts == 0;
    c = torch::where(empty.unsqueeze(1), c, sums / counts.clamp_min(1).unsqueeze(1));
    if (empty.any().item<bool>()) {
      const at::Tensor dist = SqDist(x, c).gather(1, labels.unsqueeze(1)).squeeze(1);
      const at::Tensor order = dist.argsort(0, /*descending=*/true).cpu();
      const at::Tensor e = empty.cpu();
      int64_t next = 0;
      for (int64_t j = 0; j < c.size(0); ++j)
        if (e[j].item<bool>()) c[j] = x[order[next++].item<int64_t>()];
    }
  }
  if (!labels.defined()) labels = AssignClusters(x, c);
  r.centroids = c;
  r.labels = labels;
  r.inertia = SqDist(x, c).gather(1, labels.unsqueeze(1)).sum().item<double>();
  return r;
}

}  // namespace dino
}  // namespace d3flow
