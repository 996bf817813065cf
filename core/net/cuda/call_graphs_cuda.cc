// net::CallGraphCache with CUDA graphs (compiled only with D3FLOW_WITH_CUDA; call_graphs.h says what it does and
// when it runs eagerly). at::cuda::CUDAGraph's API used here -- CUDAGraph(), capture_begin(pool), capture_end(),
// replay(), graph_pool_handle() -- is the same in LibTorch 1.13 and 2.x, as in update_graphs_cuda.cc (the capture
// mode defaults to cudaStreamCaptureModeGlobal: the SLAM calls the network from one thread).
//
// One memory pool for every graph of a cache. Sharing is safe with this cache's discipline (as UpdateGraphCache's):
// a graph reads only its static inputs (allocated outside the pool) and tensors that outlive the cache; each
// graph's static outputs stay referenced, so no later capture is handed their blocks; every call copies its inputs
// in, replays and clones the outputs on the one current stream, so no two replays overlap and no replay overwrites
// a result the caller holds (it holds the clones).
//
// A capture failure (an operation that is not capturable, a host synchronisation inside fn) disables the cache,
// logged once, and the call runs eagerly -- the SLAM never stops for it (ba::StepGraphCache's policy, whose
// allocator clean-up after a failed capture it shares: core/ops/cuda/graph_capture.h).
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <ATen/ATen.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <cuda_runtime_api.h>

#include "common/error.h"
#include "common/log.h"
#include "core/net/call_graphs.h"
#include "core/ops/cuda/graph_capture.h"

namespace d3flow {
namespace net {

namespace {


// A static buffer like t: same sizes, dtype and device, and t's strides where they are dense (a channels-last
// input stays so); contiguous otherwise (an expanded or overlapping view).
at::Tensor StaticLike(const at::Tensor& t) {
  if (t.is_non_overlapping_and_dense()) return at::empty_strided(t.sizes(), t.strides(), t.options());
  return at::empty(t.sizes(), t.options());
}

}  // namespace

struct CallGraphCache::Impl {
  // One signature's graph. Member order matters at destruction: the static outputs (pool blocks) go before the
  // graph.
  struct Graph {
    std::unique_ptr<at::cuda::CUDAGraph> graph;
    std::vector<at::Tensor> in;   // static inputs, allocated outside the pool
    std::vector<at::Tensor> out;  // the captured call's outputs, overwritten by every replay
  };
  std::map<std::vector<int64_t>, std::unique_ptr<Graph>> graphs;
  cuda_graphs::SharedPool pool;
  int64_t replays = 0, failures = 0;
};

bool HaveCallGraphs() { return true; }

CallGraphCache::CallGraphCache(std::string name, int64_t max_graphs)
    : name_(std::move(name)), max_graphs_(max_graphs), impl_(std::make_unique<Impl>()) {
  D3FLOW_CHECK_OPTION(max_graphs_ >= 0, "CallGraphCache", "max_graphs", std::to_string(max_graphs_));
}

CallGraphCache::~CallGraphCache() = default;

CallGraphStats CallGraphCache::stats() const {
  CallGraphStats s;
  s.graphs = int64_t(impl_->graphs.size());
  s.replays = impl_->replays;
  s.eager = eager_;
  s.failures = impl_->failures;
  return s;
}

void CallGraphCache::Clear() { impl_->graphs.clear(); }

std::vector<at::Tensor> CallGraphCache::Run(const std::vector<at::Tensor>& inputs, const Fn& fn, int64_t tag) {
  if (!EagerReason(inputs).empty()) {
    ++eager_;
    return fn(inputs);
  }
  const auto dev = inputs[0].device();
  std::vector<int64_t> key{tag, int64_t(dev.index())};
  for (const auto& t : inputs) {
    key.push_back(int64_t(t.scalar_type()));
    key.push_back(t.dim());
    for (int64_t s : t.sizes()) key.push_back(s);
    for (int64_t s : t.strides()) key.push_back(s);
  }
  c10::cuda::CUDAGuard device_guard(dev);
  Impl& m = *impl_;
  auto it = m.graphs.find(key);
  Impl::Graph* g = nullptr;
  if (it != m.graphs.end()) {
    g = it->second.get();
    for (size_t k = 0; k < inputs.size(); ++k) g->in[k].copy_(inputs[k]);
  } else {
    if (int64_t(m.graphs.size()) >= max_graphs_) {
      ++eager_;
      return fn(inputs);
    }
    auto owned = std::make_unique<Impl::Graph>();
    g = owned.get();
    for (const auto& t : inputs) {
      g->in.push_back(StaticLike(t));
      g->in.back().copy_(t);
    }
    // Warm-up (twice) and capture on a side stream, the clean-up after a failed capture: core/ops/cuda/graph_capture.h.
    const std::string error = cuda_graphs::CaptureOnSideStream(
        &g->graph, m.pool.Get(), dev.index(),
        [&] {
          for (int k = 0; k < 2; ++k) (void)fn(g->in);
        },
        [&] { g->out = fn(g->in); });
    if (!error.empty()) {
      g->out.clear();
      ++m.failures;
      disabled_ = true;
      owned.reset();
      m.graphs.clear();
      D3FLOW_LOG(kWarning) << "net::CallGraphCache(" << name_ << "): capture failed, running eagerly from now on ("
                           << error.substr(0, error.find('\n')) << ")";
      ++eager_;
      return fn(inputs);
    }
    m.graphs.emplace(std::move(key), std::move(owned));
  }
  // replay() launches on the current stream, after the copies above; the clones follow it on the same stream.
  g->graph->replay();
  ++m.replays;
  std::vector<at::Tensor> r;
  r.reserve(g->out.size());
  for (const auto& t : g->out) r.push_back(t.defined() ? t.clone() : t);
  return r;
}

}  // namespace net
}  // namespace d3flow
