// net::UpdateGraphCache with CUDA graphs (compiled only with D3FLOW_WITH_CUDA; the header says what it does and
// when it runs eagerly). at::cuda::CUDAGraph's API used here -- CUDAGraph(), capture_begin(pool), capture_end(),
// replay(), graph_pool_handle() -- is the same in LibTorch 1.13 and 2.x (2.x adds defaulted arguments: the capture
// mode, cudaStreamCaptureModeGlobal as in 1.13, which is safe here because the SLAM calls the network from one
// thread).
//
// One memory pool for every graph of a cache (graph_pool_handle(), passed to each capture_begin) so that memory does
// not grow by a private pool per shape. Sharing is safe with this cache's discipline, although the graphs are
// replayed in any order (ATen's note asks for the capture order only for graphs that read each other's outputs):
//   - a graph reads only its static inputs and the module's parameters, both allocated outside the pool before any
//     capture, so no graph's inputs can alias another graph's memory;
//   - each graph's static outputs stay referenced by the cache, so no later capture is handed their blocks; what
//     later captures may reuse are the blocks of earlier graphs' intermediates, which are dead once their replay
//     has finished;
//   - every call copies its inputs in, replays and clones the outputs on the one current stream, in that order, so
//     no two replays overlap and no replay can overwrite a result the caller holds (it holds the clones).
#include <array>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <ATen/ATen.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>

#include "common/error.h"
#include "core/net/update_graphs.h"
#include "core/ops/cuda/graph_capture.h"

namespace d3flow {
namespace net {


struct UpdateGraphCache::Impl {
  // One shape's graph. Member order matters at destruction: the static outputs (pool blocks) go before the graph.
  struct Graph {
    std::unique_ptr<at::cuda::CUDAGraph> graph;
    std::array<at::Tensor, 5> in;  // views [1, n_b, C, h, w] of the family's buffers (n_b: the bucket's edges)
    UpdateOutput out;              // the captured pass's outputs, overwritten by every replay
  };
  // The static input buffers of one family (device, dtype, h, w, the five channel counts): [1, max_edges, C, h, w]
  // each, allocated outside the pool and zeroed (the padding edges of a bucket start finite); a graph of n_b edges
  // reads their first n_b edges (contiguous: B = 1). The graphs of a family share them: every call copies its own n_e
  // edges in just before its replay on the same stream (edges n_e..n_b-1 keep what an earlier call left).
  std::map<std::vector<int64_t>, std::array<at::Tensor, 5>> families;
  std::map<std::vector<int64_t>, std::unique_ptr<Graph>> graphs;
  cuda_graphs::SharedPool pool;
  int64_t replays = 0, edges = 0, padded = 0;
};

bool HaveUpdateGraphs() { return true; }

UpdateGraphCache::UpdateGraphCache(UpdateModule module, UpdateGraphOptions opts)
    : module_(std::move(module)), opts_(opts), impl_(std::make_unique<Impl>()) {
  D3FLOW_CHECK_OPTION(opts_.max_graphs >= 0, "UpdateGraphOptions", "max_graphs", std::to_string(opts_.max_graphs));
  D3FLOW_CHECK_OPTION(opts_.max_edges >= 1, "UpdateGraphOptions", "max_edges", std::to_string(opts_.max_edges));
  D3FLOW_CHECK_OPTION(opts_.edge_bucket >= 1, "UpdateGraphOptions", "edge_bucket", std::to_string(opts_.edge_bucket));
}

UpdateGraphCache::~UpdateGraphCache() = default;

UpdateGraphStats UpdateGraphCache::stats() const {
  UpdateGraphStats s;
  s.graphs = int64_t(impl_->graphs.size());
  s.replays = impl_->replays;
  s.eager = eager_;
  s.edges = impl_->edges;
  s.padded = impl_->padded;
  return s;
}

void UpdateGraphCache::Clear() {
  impl_->graphs.clear();
  impl_->families.clear();
}

UpdateOutput UpdateGraphCache::ForwardEdges(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                                            const at::Tensor& motion, const at::Tensor& dyn) {
  if (!EagerReason(net, inp, corr, motion, dyn).empty()) {
    ++eager_;
    return module_->ForwardEdges(net, inp, corr, motion, dyn);
  }
  const std::array<const at::Tensor*, 5> xs{&net, &inp, &corr, &motion, &dyn};
  const auto dev = net.device();
  const int64_t n_e = net.size(1), h = net.size(3), w = net.size(4);
  std::vector<int64_t> family{int64_t(dev.index()), int64_t(net.scalar_type()), h, w};
  for (const at::Tensor* x : xs) {
    // ForwardEdges' contract: every input [B, n_e, C, h, w]; a mismatch is its error to report, eagerly.
    if (x->size(0) != 1 || x->size(1) != n_e || x->size(3) != h || x->size(4) != w) {
      ++eager_;
      return module_->ForwardEdges(net, inp, corr, motion, dyn);
    }
    family.push_back(x->size(2));
  }
  const int64_t n_b = BucketEdges(n_e, opts_);
  std::vector<int64_t> key = family;
  key.push_back(n_b);

  c10::cuda::CUDAGuard device_guard(dev);
  Impl& m = *impl_;
  auto it = m.graphs.find(key);
  Impl::Graph* g = nullptr;
  if (it != m.graphs.end()) {
    g = it->second.get();
    for (size_t k = 0; k < xs.size(); ++k) g->in[k].narrow(1, 0, n_e).copy_(*xs[k]);
  } else {
    if (int64_t(m.graphs.size()) >= opts_.max_graphs) {
      ++eager_;
      return module_->ForwardEdges(net, inp, corr, motion, dyn);
    }
    auto fam = m.families.find(family);
    if (fam == m.families.end()) {
      std::array<at::Tensor, 5> bufs;
      for (size_t k = 0; k < xs.size(); ++k)
        bufs[k] = at::zeros({1, opts_.max_edges, xs[k]->size(2), h, w}, xs[k]->options());
      fam = m.families.emplace(family, std::move(bufs)).first;
    }
    auto owned = std::make_unique<Impl::Graph>();
    g = owned.get();
    for (size_t k = 0; k < xs.size(); ++k) {
      g->in[k] = fam->second[k].narrow(1, 0, n_b);
      g->in[k].narrow(1, 0, n_e).copy_(*xs[k]);
    }
    // Warm-up (twice) and capture on a side stream, the clean-up after a failed capture: core/ops/cuda/graph_capture.h.
    // A failed capture is an error of the call (this cache does not fall back to the eager pass).
    const std::string error = cuda_graphs::CaptureOnSideStream(
        &g->graph, m.pool.Get(), dev.index(),
        [&] {
          for (int k = 0; k < 2; ++k) (void)module_->ForwardEdges(g->in[0], g->in[1], g->in[2], g->in[3], g->in[4]);
        },
        [&] { g->out = module_->ForwardEdges(g->in[0], g->in[1], g->in[2], g->in[3], g->in[4]); });
    if (!error.empty()) throw std::runtime_error("net::UpdateGraphCache: capturing the update pass failed: " + error);
    m.graphs.emplace(std::move(key), std::move(owned));
  }
  // replay() launches on the current stream, after the copies above; the clones follow it on the same stream.
  g->graph->replay();
  ++m.replays;
  m.edges += n_e;
  m.padded += n_b - n_e;
  // The first n_e edges of each output ([1, n_b, ...], so the narrowed views are contiguous), cloned.
  auto first = [n_e](const at::Tensor& t) { return t.narrow(1, 0, n_e).clone(); };
  UpdateOutput r;
  r.net = first(g->out.net);
  r.delta = first(g->out.delta);
  r.weight = first(g->out.weight);
  r.dyn_flow = first(g->out.dyn_flow);
  r.mask_delta = first(g->out.mask_delta);
  return r;
}

}  // namespace net
}  // namespace d3flow
