// ba::StepGraphCache with CUDA graphs (compiled only with D3FLOW_WITH_CUDA; step_graphs.h says what it does, when
// it runs eagerly and why the shared pool is safe). at::cuda::CUDAGraph's API used here -- CUDAGraph(),
// capture_begin(pool), capture_end(), replay(), graph_pool_handle() -- is the same in LibTorch 1.13 and 2.x, as in
// core/net/cuda/update_graphs_cuda.cc (the capture mode defaults to cudaStreamCaptureModeGlobal: the SLAM runs its
// BA from one thread).
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

#include <ATen/ATen.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <cuda_runtime_api.h>

#include "common/error.h"
#include "common/log.h"
#include "core/ba/step_graphs.h"
#include "core/ops/cuda/graph_capture.h"

namespace d3flow {
namespace ba {

namespace {


int64_t Bits(double v) {
  int64_t b = 0;
  static_assert(sizeof(b) == sizeof(v), "double is 64 bits");
  std::memcpy(&b, &v, sizeof(b));
  return b;
}

void PushSizes(std::vector<int64_t>* key, const at::Tensor& t) {
  if (!t.defined()) {
    key->push_back(-1);
    return;
  }
  key->push_back(t.dim());
  for (int64_t s : t.sizes()) key->push_back(s);
}

at::Tensor StaticLike(const at::Tensor& t) {
  return t.defined() ? at::empty(t.sizes(), t.options().memory_format(at::MemoryFormat::Contiguous)) : at::Tensor();
}

}  // namespace

struct StepGraphCache::Impl {
  // One key's graph. Member order matters at destruction: the outputs (pool blocks) go before the graph.
  struct Graph {
    std::unique_ptr<at::cuda::CUDAGraph> graph;
    // Static inputs (allocated outside the pool): target, weight, eta (undefined when absent), poses, disps,
    // intrinsics, tie index, tie tx (undefined without virtual frames); the plan's index tensors (PlanIndexTensors'
    // order) and the plan that reads them.
    std::vector<at::Tensor> in;
    std::vector<at::Tensor> index;
    StepPlan plan;
    at::Tensor poses, disps;  // the captured loop's outputs, overwritten by every replay
  };
  std::map<std::vector<int64_t>, std::unique_ptr<Graph>> graphs;
  cuda_graphs::SharedPool pool;
  int64_t replays = 0, failures = 0;
};

bool HaveStepGraphs() { return true; }

StepGraphCache::StepGraphCache(StepGraphOptions opts) : opts_(opts), impl_(std::make_unique<Impl>()) {
  D3FLOW_CHECK_OPTION(opts_.max_graphs >= 0, "StepGraphOptions", "max_graphs", std::to_string(opts_.max_graphs));
  D3FLOW_CHECK_OPTION(opts_.max_edges >= 1, "StepGraphOptions", "max_edges", std::to_string(opts_.max_edges));
}

StepGraphCache::~StepGraphCache() = default;

StepGraphStats StepGraphCache::stats() const {
  StepGraphStats s;
  s.graphs = int64_t(impl_->graphs.size());
  s.replays = impl_->replays;
  s.eager = eager_;
  s.failures = impl_->failures;
  return s;
}

void StepGraphCache::Clear() { impl_->graphs.clear(); }

std::pair<at::Tensor, at::Tensor> StepGraphCache::Run(const StepPlan& plan, const at::Tensor& target,
                                                      const at::Tensor& weight, const at::Tensor& eta,
                                                      const at::Tensor& poses, const at::Tensor& disps,
                                                      const at::Tensor& intrinsics, const Options& opts,
                                                      int64_t steps, const VirtualTie& tie) {
  if (!EagerReason(plan, target, weight, eta, poses, disps, intrinsics, steps, tie).empty()) {
    ++eager_;
    return RunStepsEager(plan, target, weight, eta, poses, disps, intrinsics, opts, steps, tie);
  }
  const int64_t nv = tie.nv();
  const std::vector<const at::Tensor*> xs{&target, &weight, &eta, &poses, &disps, &intrinsics,
                                          nv > 0 ? &tie.index : nullptr, nv > 0 ? &tie.tx : nullptr};
  const std::vector<at::Tensor> index = PlanIndexTensors(plan);
  const auto dev = disps.device();
  // The key: every size and baked-in scalar of the captured kernels (step_graphs.h).
  std::vector<int64_t> key{int64_t(dev.index()), int64_t(disps.scalar_type()), steps, nv};
  for (int64_t s : PlanShape(plan)) key.push_back(s);
  for (const at::Tensor* x : xs) PushSizes(&key, x ? *x : at::Tensor());
  for (double v : {opts.lm, opts.ep, opts.weight_scale, opts.min_disp, opts.max_disp}) key.push_back(Bits(v));
  key.push_back(opts.fixedp);
  key.push_back(opts.fused_step ? 1 : 0);  // another implementation captured (ba::Options::fused_step)

  c10::cuda::CUDAGuard device_guard(dev);
  Impl& m = *impl_;
  auto copy_in = [&](Impl::Graph* g) {
    for (size_t k = 0; k < xs.size(); ++k)
      if (xs[k] != nullptr && xs[k]->defined()) g->in[k].copy_(*xs[k]);
    for (size_t k = 0; k < index.size(); ++k) g->index[k].copy_(index[k]);
  };
  auto run_static = [&](Impl::Graph* g) {
    VirtualTie t;
    if (nv > 0) t.index = g->in[6], t.tx = g->in[7];
    return RunStepsEager(g->plan, g->in[0], g->in[1], g->in[2], g->in[3], g->in[4], g->in[5], opts, steps, t);
  };

  auto it = m.graphs.find(key);
  Impl::Graph* g = nullptr;
  if (it != m.graphs.end()) {
    g = it->second.get();
    copy_in(g);
  } else {
    if (int64_t(m.graphs.size()) >= opts_.max_graphs) {
      ++eager_;
      return RunStepsEager(plan, target, weight, eta, poses, disps, intrinsics, opts, steps, tie);
    }
    auto owned = std::make_unique<Impl::Graph>();
    g = owned.get();
    for (const at::Tensor* x : xs) g->in.push_back(x ? StaticLike(*x) : at::Tensor());
    for (const at::Tensor& t : index) g->index.push_back(StaticLike(t));
    g->plan = PlanWithIndexTensors(plan, g->index);
    copy_in(g);
    // Warm-up (once; an error of it is the eager loop's own and propagates) and capture on a side stream, the
    // clean-up after a failed capture: core/ops/cuda/graph_capture.h.
    const std::string error = cuda_graphs::CaptureOnSideStream(
        &g->graph, m.pool.Get(), dev.index(), [&] { (void)run_static(g); },
        [&] { std::tie(g->poses, g->disps) = run_static(g); });
    if (!error.empty()) {
      // Never stop the SLAM for a capture failure: disable the cache (logged once) and run this call eagerly.
      ++m.failures;
      disabled_ = true;
      owned.reset();
      m.graphs.clear();
      D3FLOW_LOG(kWarning) << "ba::StepGraphCache: capturing the DBA steps failed, running them eagerly from now on ("
                           << error.substr(0, error.find('\n')) << ")";
      ++eager_;
      return RunStepsEager(plan, target, weight, eta, poses, disps, intrinsics, opts, steps, tie);
    }
    // The warm-up may have written the static poses in place (the re-tie after a step with no free pose): copy
    // the inputs again before the first replay.
    copy_in(g);
    m.graphs.emplace(std::move(key), std::move(owned));
  }
  // replay() launches on the current stream, after the copies above; the clones follow it on the same stream.
  g->graph->replay();
  ++m.replays;
  return {g->poses.clone(), g->disps.clone()};
}

}  // namespace ba
}  // namespace d3flow
