// The build-independent half of net::UpdateGraphCache (update_graphs.h): options, eligibility, stats, and the
// eager-only implementation of a build without CUDA. The graphs themselves: cuda/update_graphs_cuda.cc.
#include "core/net/update_graphs.h"

#include <algorithm>

#include <ATen/core/grad_mode.h>

#include "common/error.h"
#include "core/ops/amp.h"

namespace d3flow {
namespace net {

std::string UpdateGraphCache::EagerReason(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                                          const at::Tensor& motion, const at::Tensor& dyn) const {
  for (const at::Tensor* t : {&net, &inp, &corr, &motion, &dyn})
    if (!t->defined() || t->dim() != 5) return "shape";  // ForwardEdges itself reports the error
  if (!net.is_cuda()) return "cpu";
  if (at::GradMode::is_enabled()) return "grad mode";
  if (ops::AutocastEnabled(c10::DeviceType::CUDA)) return "autocast";
  for (const at::Tensor* t : {&inp, &corr, &motion, &dyn})
    if (t->device() != net.device() || t->scalar_type() != net.scalar_type()) return "dtype/device";
  if (net.size(0) != 1) return "batch";
  if (net.size(1) < 1 || net.size(1) > opts_.max_edges) return "edges";
  return "";
}

int64_t BucketEdges(int64_t n, const UpdateGraphOptions& opts) {
  const int64_t b = opts.edge_bucket;
  return std::min(opts.max_edges, (n + b - 1) / b * b);
}

#ifndef D3FLOW_HAVE_CUDA
struct UpdateGraphCache::Impl {};

bool HaveUpdateGraphs() { return false; }

UpdateGraphCache::UpdateGraphCache(UpdateModule module, UpdateGraphOptions opts)
    : module_(std::move(module)), opts_(opts) {
  D3FLOW_CHECK_OPTION(opts_.max_graphs >= 0, "UpdateGraphOptions", "max_graphs", std::to_string(opts_.max_graphs));
  D3FLOW_CHECK_OPTION(opts_.max_edges >= 1, "UpdateGraphOptions", "max_edges", std::to_string(opts_.max_edges));
  D3FLOW_CHECK_OPTION(opts_.edge_bucket >= 1, "UpdateGraphOptions", "edge_bucket", std::to_string(opts_.edge_bucket));
}
UpdateGraphCache::~UpdateGraphCache() = default;

UpdateOutput UpdateGraphCache::ForwardEdges(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                                            const at::Tensor& motion, const at::Tensor& dyn) {
  ++eager_;
  return module_->ForwardEdges(net, inp, corr, motion, dyn);
}

UpdateGraphStats UpdateGraphCache::stats() const {
  UpdateGraphStats s;
  s.eager = eager_;
  return s;
}

void UpdateGraphCache::Clear() {}
#endif

}  // namespace net
}  // namespace d3flow
