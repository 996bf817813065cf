// Deterministic k-means (k-means++ seeding from a counter hash of the seed, Lloyd iterations) on torch tensors,
// CPU or CUDA. Used to cluster DINO key descriptors.
#pragma once

#include <cstdint>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace dino {

struct KMeansOptions {
  int k = 10;
  int max_iters = 30;  // Lloyd iterations; stops earlier when no label changes
  uint64_t seed = 0;
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

struct KMeansResult {
  at::Tensor centroids;  // [K,D] float32, device of x
  at::Tensor labels;     // [N] int64, device of x
  double inertia = 0;    // sum of squared distances to the assigned centroid
  int iters = 0;         // Lloyd iterations run
};

// x: [N,D] float32, N >= 1, any device. init: optional [K,D] warm start (e.g. the previous frame's centroids);
// without it k-means++ seeding. K is min(k, N). Same inputs and seed give the same labels on a device: seeding
// draws happen on the CPU from a 64-bit counter hash, centroid sums are one-hot matmuls (no atomics). An empty
// cluster is moved to the point farthest from its centroid.
KMeansResult KMeans(const at::Tensor& x, const KMeansOptions& options, const at::Tensor& init = at::Tensor());

// Nearest centroid of each row: x [N,D], centroids [K,D] -> [N] int64.
at::Tensor AssignClusters(const at::Tensor& x, const at::Tensor& centroids);

}  // namespace dino
}  // namespace d3flow
