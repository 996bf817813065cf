#include "core/slam/profile.h"

#include <atomic>
#include <chrono>
#include <map>
#include <mutex>

#include <torch/cuda.h>

namespace d3flow {
namespace slam {
namespace profile {
namespace {

std::atomic<bool> g_on{false};
std::atomic<bool> g_sync{false};
std::mutex g_mu;
std::vector<StageTime> g_stages;          // order of first use
std::map<std::string, size_t> g_index;    // stage -> position in g_stages
thread_local std::vector<std::string> t_stack;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

void Sync() {
  if (g_sync.load(std::memory_order_relaxed)) torch::cuda::synchronize();
}

}  // namespace

void Enable(bool sync_cuda) {
  g_sync = sync_cuda && torch::cuda::is_available();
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
  t0_ = Now();
}

Scope::~Scope() {
  if (!on_) return;
  Sync();
  const double dt = Now() - t0_;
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
}

}  // namespace profile
}  // namespace slam
}  // namespace d3flow
