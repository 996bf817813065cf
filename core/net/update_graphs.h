// CUDA graphs of the update network's per-edge pass (UpdateModuleImpl::ForwardEdges; issue 18). At 240x320 on an
// H100 that pass costs 5.0 ms per call for ~433 ATen ops, 904 calls per 200 frames, and half precision does not
// speed it up: it is bound by the host's kernel launches, not by the GPU. A graph captures the pass once per input
// shape and replays all its kernels with one launch.
//
// Per call: the five inputs are copied into static input buffers, the graph of the call's edge-count bucket
// (UpdateGraphOptions::edge_bucket) is replayed on the current stream, and CLONES of the static outputs' first n
// edges are returned (a later replay of the same graph overwrites its static
// outputs, so the caller must never hold them). A shape seen for the first time is run eagerly once on a side stream
// (warm-up: cuDNN's algorithm choice, lazy initialisation, the allocator's blocks), then captured there; capture
// fences with host synchronisations (rare), a replay adds none.
//
// Eager (exactly module->ForwardEdges) instead of a graph: CPU tensors, grad mode on, autocast on (its weight-cast
// cache would be captured as stale addresses), B != 1, no edges or more than max_edges edges (the backend's global
// BA with hundreds of edges), mixed dtypes / devices, and a new shape once max_graphs graphs exist (no eviction: the
// frontend's shapes repeat). A build without CUDA (D3FLOW_WITH_CUDA=OFF) always runs eagerly (HaveUpdateGraphs()).
//
// The graphs hold the module's parameters by address: the cache is bound to one module, which must not be moved to
// another device or have its parameter tensors replaced while the cache lives (copying new values into them in
// place is fine; Clear() drops every graph).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <ATen/core/Tensor.h>

#include "core/net/update.h"

namespace d3flow {
namespace net {

struct UpdateGraphOptions {
  int64_t max_graphs = 32;  // at most this many captured shapes; new shapes beyond run eagerly (>= 0)
  int64_t max_edges = 128;  // calls with more edges run eagerly (>= 1)
  // Edge-count buckets (>= 1): a call of n edges replays the graph captured for BucketEdges(n) >= n edges, its first
  // n edges holding the call's inputs and the rest whatever the static buffers hold (zeros or an earlier call's
  // edges: every edge's result depends on that edge's inputs only, UpdateModule::ForwardEdges), and returns the
  // first n edges' outputs. The frontend's edge count changes from call to call (its window and the keyframe
  // removals), so exact shapes repeat too little for a capture per shape to pay (session 26: the graphs no faster,
  // +1.4 GB); with buckets of 16 at most max_edges / 16 graphs answer every call, for at most 15 padded edges of GPU
  // work per call. 1 = exact shapes, as before.
  int64_t edge_bucket = 16;
};

// The edge count a call of n edges (1 <= n <= max_edges) is padded to: n rounded up to a multiple of edge_bucket,
// at most max_edges.
int64_t BucketEdges(int64_t n, const UpdateGraphOptions& opts);

struct UpdateGraphStats {
  int64_t graphs = 0;    // captured shapes
  int64_t replays = 0;   // calls answered by a graph (including each capture's first replay)
  int64_t eager = 0;     // calls run eagerly (not eligible, or the cache full)
  int64_t edges = 0;     // edges of the calls answered by a graph
  int64_t padded = 0;    // padding edges those calls' graphs computed in addition (UpdateGraphOptions::edge_bucket)
};

class UpdateGraphCache {
 public:
  // Throws InvalidArgument naming UpdateGraphOptions::<field> for out-of-range options. A failed capture throws
  // std::runtime_error "net::UpdateGraphCache: capturing the update pass failed: ..." after the allocator clean-up
  // (core/ops/cuda/graph_capture.h); an error of the eager warm-up propagates as it is.
  explicit UpdateGraphCache(UpdateModule module, UpdateGraphOptions opts = {});
  ~UpdateGraphCache();
  UpdateGraphCache(const UpdateGraphCache&) = delete;
  UpdateGraphCache& operator=(const UpdateGraphCache&) = delete;

  // module->ForwardEdges(net, inp, corr, motion, dyn), through the shape's graph when eligible (see above). The
  // returned tensors are the caller's (fresh clones), with ForwardEdges' shapes and dtypes; agg is empty.
  UpdateOutput ForwardEdges(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                            const at::Tensor& motion, const at::Tensor& dyn);
  UpdateGraphStats stats() const;
  const UpdateGraphOptions& options() const { return opts_; }
  // Drops every graph and its memory (the next call of each shape captures again).
  void Clear();

  // Why a call with these inputs would not be eligible for a graph ("" when it is), before the cache-full check:
  // "cpu", "grad mode", "autocast", "batch", "edges", "dtype/device". For the stats and the tests.
  std::string EagerReason(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                          const at::Tensor& motion, const at::Tensor& dyn) const;

 private:
  struct Impl;
  UpdateModule module_;
  UpdateGraphOptions opts_;
  std::unique_ptr<Impl> impl_;  // the graphs (CUDA builds only)
  int64_t eager_ = 0;
};

// True when this build can capture graphs (D3FLOW_WITH_CUDA); otherwise UpdateGraphCache always runs eagerly.
bool HaveUpdateGraphs();

}  // namespace net
}  // namespace d3flow
