// CUDA graphs of a fixed-shape per-frame computation (SlamOptions::encoder_graphs: the SLAM's encoder pass of each
// new frame and its motion filter's flow estimate; issue 18: at 240x320 on an H100 the two cost 4.8 ms (~670 ATen
// ops) and 2.7 ms (~413 ops) per frame, bound by the host's kernel launches; their shapes are fixed for a sequence).
// A graph captures the computation once per input signature and replays all its kernels with one launch.
//
// Run(inputs, fn, tag): the inputs are copied into the signature's static input buffers (allocated outside the
// graph pool), the graph is replayed on the current stream, and CLONES of its static outputs are returned -- a later
// replay overwrites the static outputs, so the caller never holds them (the SLAM keeps an encoded frame's features
// in its keyframe store and its filler cache; one device copy per output, ~0.6 MB each at 240x320 in float32). A
// signature seen for the first time is run eagerly twice on a side stream (warm-up: cuDNN's algorithm choice, lazy
// initialisation, the allocator's blocks), then captured there; capture fences with host synchronisations (once per
// signature), a replay adds none.
//
// fn's contract (the caller's): the same computation for the same (signature, tag); it reads only its inputs and
// tensors that outlive the cache and are never replaced (the module's parameters, constants made before the first
// call -- nothing it allocates itself from the host, such as a pinned-memory upload: the graph would replay the
// copy from a host block that has since been reused); it does not synchronise the host (no item(), no host copy).
// Its outputs may alias its inputs (they are cloned).
//
// Eager (exactly fn(inputs)) instead: CPU tensors, grad mode on, autocast on (its weight-cast cache would be
// captured as stale addresses), inputs on different devices or undefined, a new signature once max_graphs graphs
// exist, a build without CUDA (HaveCallGraphs()), and after a capture failure: the cache then disables itself
// (logged once, naming the cache) and the run goes on eagerly.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace net {

struct CallGraphStats {
  int64_t graphs = 0;    // captured signatures
  int64_t replays = 0;   // calls answered by a graph (including each capture's first replay)
  int64_t eager = 0;     // calls run eagerly (not eligible, the cache full or disabled)
  int64_t failures = 0;  // failed captures (the first disables the cache)
};

class CallGraphCache {
 public:
  using Fn = std::function<std::vector<at::Tensor>(const std::vector<at::Tensor>&)>;
  // name: for the log line of a capture failure. Throws InvalidArgument naming CallGraphCache::max_graphs < 0.
  explicit CallGraphCache(std::string name, int64_t max_graphs = 4);
  ~CallGraphCache();
  CallGraphCache(const CallGraphCache&) = delete;
  CallGraphCache& operator=(const CallGraphCache&) = delete;

  // fn(inputs), through the graph of the inputs' signature (shapes, strides, dtypes, device) and `tag` when
  // eligible (see above). The returned tensors are the caller's (fresh clones; undefined outputs stay undefined).
  std::vector<at::Tensor> Run(const std::vector<at::Tensor>& inputs, const Fn& fn, int64_t tag = 0);
  CallGraphStats stats() const;
  const std::string& name() const { return name_; }
  // Drops every graph and its memory (the next call of each signature captures again).
  void Clear();

  // Why a call with these inputs would run eagerly ("" when it would use a graph), before the cache-full check:
  // "inputs", "cpu", "grad mode", "autocast", "device", "disabled". For the stats and the tests.
  std::string EagerReason(const std::vector<at::Tensor>& inputs) const;

 private:
  struct Impl;
  std::string name_;
  int64_t max_graphs_;
  std::unique_ptr<Impl> impl_;  // the graphs (CUDA builds only)
  int64_t eager_ = 0;
  bool disabled_ = false;
};

// True when this build can capture graphs (D3FLOW_WITH_CUDA); otherwise CallGraphCache always runs eagerly.
bool HaveCallGraphs();

}  // namespace net
}  // namespace d3flow
