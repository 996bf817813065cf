// The build-independent half of net::CallGraphCache (call_graphs.h): eligibility and the eager-only implementation
// of a build without CUDA. The graphs themselves: cuda/call_graphs_cuda.cc.
#include "core/net/call_graphs.h"

#include <ATen/core/grad_mode.h>

#include "common/error.h"
#include "core/ops/amp.h"

namespace d3flow {
namespace net {

std::string CallGraphCache::EagerReason(const std::vector<at::Tensor>& inputs) const {
  if (inputs.empty()) return "inputs";
  for (const auto& t : inputs)
    if (!t.defined()) return "inputs";
  if (!inputs[0].is_cuda()) return "cpu";
  if (at::GradMode::is_enabled()) return "grad mode";
  if (ops::AutocastEnabled(c10::DeviceType::CUDA)) return "autocast";
  for (const auto& t : inputs)
    if (t.device() != inputs[0].device()) return "device";
  if (disabled_) return "disabled";
  return "";
}

#ifndef D3FLOW_HAVE_CUDA
struct CallGraphCache::Impl {};

bool HaveCallGraphs() { return false; }

CallGraphCache::CallGraphCache(std::string name, int64_t max_graphs) : name_(std::move(name)), max_graphs_(max_graphs) {
  D3FLOW_CHECK_OPTION(max_graphs_ >= 0, "CallGraphCache", "max_graphs", std::to_string(max_graphs_));
}
CallGraphCache::~CallGraphCache() = default;

std::vector<at::Tensor> CallGraphCache::Run(const std::vector<at::Tensor>& inputs, const Fn& fn, int64_t /*tag*/) {
  ++eager_;
  return fn(inputs);
}

CallGraphStats CallGraphCache::stats() const {
  CallGraphStats s;
  s.eager = eager_;
  return s;
}

void CallGraphCache::Clear() {}
#endif

}  // namespace net
}  // namespace d3flow
