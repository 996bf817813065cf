#include "core/slam/profile.h"

#include <atomic>
#include <cstring>
#include <memory>
#include <chrono>
#include <map>
#include <mutex>

#include <ATen/record_function.h>
#include <torch/cuda.h>

#include "core/ops/device_memory.h"

namespace d3flow {
namespace slam {
namespace profile {
namespace {

std::atomic<bool> g_on{false};
std::atomic<bool> g_sync{false};
std::atomic<int> g_mem_device{-1};          // >= 0: track the CUDA peak of every stage on this device
std::mutex g_mu;
std::vector<StageTime> g_stages;          // order of first use
std::map<std::string, size_t> g_index;    // stage -> position in g_stages
thread_local std::vector<std::string> t_stack;
thread_local int64_t t_ops = 0, t_syncs = 0;
thread_local std::vector<int64_t> t_peak;  // running peak of each open scope (memory tracking on)

bool IsCuda(const c10::IValue& v) { return v.isTensor() && v.toTensor().defined() && v.toTensor().is_cuda(); }
bool IsUnpinnedHost(const c10::IValue& v) {
  return v.isTensor() && v.toTensor().defined() && v.toTensor().device().is_cpu() && !v.toTensor().is_pinned();
}

// Counts the ops of threads that have an open Scope (the observer is installed once and stays; it returns at once
// while profiling is off or outside every Scope).
std::unique_ptr<at::ObserverContext> OnOp(const at::RecordFunction& fn) {
  if (!g_on.load(std::memory_order_relaxed) || t_stack.empty()) return nullptr;
  ++t_ops;
  const char* name = fn.name();
  if (std::strcmp(name, "aten::_local_scalar_dense") == 0) {
    const auto in = fn.inputs();
    if (!in.empty() && IsCuda(in[0])) ++t_syncs;
  } else if (std::strcmp(name, "aten::copy_") == 0) {
    const auto in = fn.inputs();  // (self, src, non_blocking)
    if (in.size() >= 2 && ((IsCuda(in[0]) && IsUnpinnedHost(in[1])) || (IsUnpinnedHost(in[0]) && IsCuda(in[1]))))
      ++t_syncs;
  }
  return nullptr;
}

void InstallObserver() {
  static std::once_flag once;
  std::call_once(once, [] {
    at::addGlobalCallback(at::RecordFunctionCallback(&OnOp).needsInputs(true).scopes({at::RecordScope::FUNCTION}));
  });
}

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void Sync() {
  if (g_sync.load(std::memory_order_relaxed)) torch::cuda::synchronize();
}

}  // namespace

void Enable(bool sync_cuda, int memory_device) {
  InstallObserver();
  g_sync = sync_cuda && torch::cuda::is_available();
  g_mem_device = (memory_device >= 0 && ops::CudaMemoryStatsBuilt() && torch::cuda::is_available() &&
                  memory_device < int(torch::cuda::device_count()))
                     ? memory_device
                     : -1;
  g_on = true;
}
void Disable() { g_on = false; }
bool Enabled() { return g_on.load(std::memory_order_relaxed); }

std::vector<StageTime> Snapshot() {
  std::lock_guard<std::mutex> l(g_mu);
  return g_stages;
}

void Reset() {
  std::lock_guard<std::mutex> l(g_mu);
  g_stages.clear();
  g_index.clear();
}

Scope::Scope(const char* stage) {
  if (!g_on.load(std::memory_order_relaxed)) return;
  on_ = true;
  t_stack.push_back(t_stack.empty() ? std::string(stage) : t_stack.back() + "/" + stage);
  depth_ = t_stack.size();
  Sync();
  ops0_ = t_ops;
  syncs0_ = t_syncs;
  const int dev = g_mem_device.load(std::memory_order_relaxed);
  if (dev >= 0) {
    // The enclosing scope's peak so far is folded into its running maximum before the reset.
    if (!t_peak.empty()) t_peak.back() = std::max(t_peak.back(), ops::CudaMemory(dev).allocated_peak);
    ops::ResetCudaPeak(dev);
    t_peak.push_back(ops::CudaMemory(dev).allocated);
    mem_ = true;
  }
  t0_ = Now();
}

Scope::~Scope() {
  if (!on_) return;
  const int64_t ops = t_ops - ops0_, syncs = t_syncs - syncs0_;  // before Sync(): its own ops are not the stage's
  Sync();
  const double dt = Now() - t0_;
  int64_t peak = 0;
  if (mem_ && !t_peak.empty()) {
    const int dev = g_mem_device.load(std::memory_order_relaxed);
    peak = t_peak.back();
    t_peak.pop_back();
    if (dev >= 0) {
      peak = std::max(peak, ops::CudaMemory(dev).allocated_peak);
      ops::ResetCudaPeak(dev);
    }
    if (!t_peak.empty()) t_peak.back() = std::max(t_peak.back(), peak);
  }
  if (t_stack.size() != depth_) return;  // unbalanced (cannot happen with scopes); drop rather than misattribute
  const std::string name = t_stack.back();
  t_stack.pop_back();
  std::lock_guard<std::mutex> l(g_mu);
  auto it = g_index.find(name);
  if (it == g_index.end()) {
    it = g_index.emplace(name, g_stages.size()).first;
    g_stages.push_back({name, 0.0, 0});
  }
  g_stages[it->second].seconds += dt;
  g_stages[it->second].calls += 1;
  g_stages[it->second].ops += ops;
  g_stages[it->second].host_syncs += syncs;
  g_stages[it->second].peak_bytes = std::max(g_stages[it->second].peak_bytes, peak);
}

}  // namespace profile
}  // namespace slam
}  // namespace d3flow
