// Random DBA problems shared by the sparse-vs-dense and CUDA tests (built in float64 on CPU; convert with To).
#pragma once

#include <cstdint>
#include <cstdlib>
#include <vector>

#include <torch/torch.h>

#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace ba {
namespace testing {

struct Problem {
  torch::Tensor target, weight, eta, poses, disps, intrinsics, ii, jj;
  Problem To(const torch::Device& dev, torch::Dtype dtype) const {
    auto c = [&](const torch::Tensor& t) { return t.to(dev, dtype); };
    return {c(target), c(weight), c(eta), c(poses), c(disps), c(intrinsics), ii.to(dev), jj.to(dev)};
  }
};

// Random poses (0.1 apart along x plus 5 % noise), disparities in [0.3, 1.1], targets = true coords + 0.5 px noise,
// weights in [0, 1), eta in [1e-3, 1.1e-2], for the edge lists ii, jj.
inline Problem MakeProblemOnGraph(int64_t b, int64_t n, int64_t h, int64_t w, const std::vector<int64_t>& ii,
                                  const std::vector<int64_t>& jj, uint64_t seed) {
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  torch::manual_seed(seed);
  Problem p;
  auto xi = 0.05 * torch::randn({b, n, 6}, f64);
  xi.select(2, 0) += 0.1 * torch::arange(n, f64);
  p.poses = geo::Exp(geo::Group::kSE3, xi);
  p.disps = 0.3 + 0.8 * torch::rand({b, n, h, w}, f64);
  p.intrinsics = torch::tensor({w * 0.9, w * 0.9, w / 2.0, h / 2.0}, f64).view({1, 1, 4}).repeat({b, n, 1});
  p.intrinsics = p.intrinsics * (1.0 + 0.02 * torch::rand({b, n, 4}, f64));
  p.ii = torch::tensor(ii, torch::kLong);
  p.jj = torch::tensor(jj, torch::kLong);
  const int64_t e = p.ii.size(0);
  auto coords = geo::ProjectiveTransform(p.poses, p.disps, p.intrinsics, p.ii, p.jj).coords;
  p.target = (coords + 0.5 * torch::randn({b, e, h, w, 2}, f64)).detach();
  p.weight = torch::rand({b, e, h, w, 2}, f64);
  p.eta = 1e-3 + 1e-2 * torch::rand({b, n, h, w}, f64);
  return p;
}

// Several edges per source frame; frame N-1 (and N-2 when N > 4) has no outgoing edges; three edges repeat and
// one is a self edge (i == j).
inline Problem MakeProblem(int64_t b, int64_t n, int64_t h, int64_t w, uint64_t seed) {
  std::vector<int64_t> ii, jj;
  const int64_t sources = n > 4 ? n - 2 : n - 1;
  for (int64_t i = 0; i < sources; ++i)
    for (int64_t j = 0; j < n; ++j)
      if (j != i && (std::abs(i - j) <= 2 || (i + j) % 3 == 0)) ii.push_back(i), jj.push_back(j);
  ii.push_back(0), jj.push_back(1);
  ii.push_back(1), jj.push_back(0);
  ii.push_back(sources - 1), jj.push_back(n - 1);
  ii.push_back(1), jj.push_back(1);
  return MakeProblemOnGraph(b, n, h, w, ii, jj, seed);
}

// Both directions of the pairs with 1 <= |i - j| <= radius, nearest first, at most max_edges edges.
inline void BandGraph(int64_t n, int64_t radius, int64_t max_edges, std::vector<int64_t>* ii, std::vector<int64_t>* jj) {
  ii->clear(), jj->clear();
  for (int64_t d = 1; d <= radius && d < n; ++d)
    for (int64_t i = 0; i + d < n; ++i)
      for (int s = 0; s < 2; ++s)
        if (static_cast<int64_t>(ii->size()) < max_edges) {
          ii->push_back(s ? i + d : i);
          jj->push_back(s ? i : i + d);
        }
}

}  // namespace testing
}  // namespace ba
}  // namespace d3flow
