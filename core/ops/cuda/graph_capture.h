// The capture step shared by the CUDA graph caches that disable themselves on a failed capture
// (net::CallGraphCache, core/net/cuda/call_graphs_cuda.cc; ba::StepGraphCache, core/ba/cuda/step_graphs_cuda.cc):
// warm-up and capture on a side stream, and the allocator clean-up after a failed capture. Header-only; included
// only by host-compiled CUDA sources (built with D3FLOW_WITH_CUDA).
#pragma once

#include <exception>
#include <memory>
#include <string>

#include <ATen/ATen.h>
#include <ATen/cuda/CUDAGraph.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAGuard.h>
#include <c10/cuda/CUDAStream.h>
#include <cuda_runtime_api.h>

namespace d3flow {
namespace cuda_graphs {

using PoolId = decltype(at::cuda::graph_pool_handle());

// One memory pool for every graph of a cache, made at the first capture (not at construction: a cache that never
// captures takes no pool).
class SharedPool {
 public:
  const PoolId& Get() {
    if (!made_) {
      id_ = at::cuda::graph_pool_handle();
      made_ = true;
    }
    return id_;
  }

 private:
  PoolId id_{};
  bool made_ = false;
};

// After a failed capture, the caching allocator must stop routing allocations to the graph's pool. LibTorch 1.13's
// capture_end tells the allocator before it calls cudaStreamEndCapture, so a failing end leaves nothing behind; some
// 2.x releases call cudaStreamEndCapture first and throw before CUDACachingAllocator::endAllocateToPool, leaving
// the pool's routing entry active (with a filter that points at the CUDAGraph). EndAllocateToPool calls
// endAllocateToPool(device, pool) where this LibTorch declares it (found by unqualified lookup through the
// using-directive; absent in 1.13, where the long overload is chosen) and ignores its error when capture_end has
// already done it (newer releases).
namespace pool_cleanup {
using namespace c10::cuda::CUDACachingAllocator;
template <typename Pool>
auto EndAllocateToPool(int, c10::DeviceIndex device, const Pool& pool) -> decltype(endAllocateToPool(device, pool),
                                                                                  void()) {
  try {
    endAllocateToPool(device, pool);
  } catch (...) {
  }
}
template <typename Pool>
void EndAllocateToPool(long, c10::DeviceIndex, const Pool&) {}
}  // namespace pool_cleanup

// Runs warm() and then captures capture() into a new *graph (memory pool `pool`) on a side stream of device `dev`:
// capture is not allowed on the legacy default stream, and the warm-up must run on the capturing stream so that
// the allocator's, cuBLAS' and cuDNN's per-stream state exists before the capture. Host fences order it against the
// current stream (the caller's input copies before, its replay after). An error of warm() is the eager
// computation's own and propagates. Returns "" on success (the side stream synchronised), else the capture's
// error, after the clean-up: the capture ended so the stream leaves capture mode, the CUDA error a refused launch
// leaves pending cleared, the pool's allocator routing ended, and the failed CUDAGraph leaked on purpose (once per
// run: the caller then disables its cache), so that nothing the allocator or ATen's capture registry still holds
// can dangle; *graph is null then.
template <typename Warm, typename Capture>
std::string CaptureOnSideStream(std::unique_ptr<at::cuda::CUDAGraph>* graph, const PoolId& pool,
                                c10::DeviceIndex dev, Warm&& warm, Capture&& capture) {
  c10::cuda::getCurrentCUDAStream(dev).synchronize();
  c10::cuda::CUDAStream side = c10::cuda::getStreamFromPool(/*isHighPriority=*/false, dev);
  c10::cuda::CUDAStreamGuard stream_guard(side);
  warm();
  side.synchronize();
  std::string error;
  try {
    *graph = std::make_unique<at::cuda::CUDAGraph>();
    (*graph)->capture_begin(pool);
    try {
      capture();
    } catch (...) {
      // End the capture so that the stream leaves capture mode; the first error is the one to report.
      try {
        (*graph)->capture_end();
      } catch (...) {
      }
      throw;
    }
    (*graph)->capture_end();
  } catch (const std::exception& ex) {
    error = ex.what();
    if (error.empty()) error = "unknown capture error";
  }
  if (!error.empty()) {
    (void)cudaGetLastError();  // a launch refused during capture leaves its error pending
    pool_cleanup::EndAllocateToPool(0, dev, pool);
    (void)graph->release();  // leaked on purpose (above)
    return error;
  }
  side.synchronize();
  return error;
}

}  // namespace cuda_graphs
}  // namespace d3flow
