// Update module pieces: GradientClip, ConvGRU, GraphAgg, UpdateModule (DROID droid_net.py / modules/gru.py
// semantics plus the D3Flow heads).
#include "core/net/update.h"

#include <algorithm>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "common/error.h"
#include "core/ops/device_memory.h"

namespace d3flow {
namespace net {
namespace {

constexpr double kGradClip = 0.01;

class GradClipFunction : public torch::autograd::Function<GradClipFunction> {
 public:
  static at::Tensor forward(torch::autograd::AutogradContext* /*ctx*/, const at::Tensor& x) { return x.view_as(x); }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* /*ctx*/,
                                                 const torch::autograd::variable_list& g) {
    auto gx = at::where(at::isnan(g[0]), at::zeros_like(g[0]), g[0]);
    return {gx.clamp(-kGradClip, kGradClip)};
  }
};

torch::nn::Conv2d Conv(int64_t in, int64_t out, int64_t k) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).padding(k / 2));
}
torch::nn::ReLU Relu() { return torch::nn::ReLU(torch::nn::ReLUOptions().inplace(true)); }

// Conv 3x3 128->128, ReLU, Conv 3x3 128->2, GradientClip: DROID's delta/weight head (weight without Sigmoid).
torch::nn::Sequential Head() { return torch::nn::Sequential(Conv(128, 128, 3), Relu(), Conv(128, 2, 3), GradientClip()); }

void ZeroLastConv(torch::nn::Sequential& seq, size_t index) {
  torch::NoGradGuard ng;
  auto conv = seq[index]->as<torch::nn::Conv2d>();
  conv->weight.zero_();
  conv->bias.zero_();
}

// [B*E, 2, h, w] head output -> [B, E, h, w, 2].
at::Tensor ToEdgeVectors(const at::Tensor& x, int64_t b, int64_t e) {
  return x.reshape({b, e, x.size(1), x.size(2), x.size(3)}).permute({0, 1, 3, 4, 2}).contiguous();
}

}  // namespace

at::Tensor GradientClipImpl::forward(const at::Tensor& x) { return GradClipFunction::apply(x); }

ConvGRUImpl::ConvGRUImpl(int64_t h, int64_t i) {
  convz_ = register_module("convz", Conv(h + i, h, 3));
  convr_ = register_module("convr", Conv(h + i, h, 3));
  convq_ = register_module("convq", Conv(h + i, h, 3));
  w_ = register_module("w", Conv(h, h, 1));
  convz_glo_ = register_module("convz_glo", Conv(h, h, 1));
  convr_glo_ = register_module("convr_glo", Conv(h, h, 1));
  convq_glo_ = register_module("convq_glo", Conv(h, h, 1));
}

at::Tensor ConvGRUImpl::forward(const at::Tensor& net, const std::vector<at::Tensor>& inputs) {
  auto inp = at::cat(inputs, 1);
  auto net_inp = at::cat({net, inp}, 1);
  auto glo = (at::sigmoid(w_->forward(net)) * net).mean({2, 3}, /*keepdim=*/true);
  auto z = at::sigmoid(convz_->forward(net_inp) + convz_glo_->forward(glo));
  auto r = at::sigmoid(convr_->forward(net_inp) + convr_glo_->forward(glo));
  auto q = at::tanh(convq_->forward(at::cat({r * net, inp}, 1)) + convq_glo_->forward(glo));
  return (1 - z) * net + z * q;
}

GraphAggImpl::GraphAggImpl() {
  conv1_ = register_module("conv1", Conv(128, 128, 3));
  conv2_ = register_module("conv2", Conv(128, 128, 3));
  eta_ = register_module("eta", torch::nn::Sequential(Conv(128, 1, 3), GradientClip(), torch::nn::Softplus()));
  upmask_ = register_module("upmask", torch::nn::Sequential(Conv(128, kUpmaskChannels, 1)));
}

GraphAggOutput GraphAggImpl::forward(const at::Tensor& net, const at::Tensor& ii, int64_t edge_chunk) {
  TORCH_CHECK(edge_chunk >= 0, "GraphAgg: edge_chunk must be >= 0 (0 = all edges at once), got ", edge_chunk);
  const int64_t b = net.size(0), e = net.size(1), ch = net.size(2), h = net.size(3), w = net.size(4);
  GraphAggOutput out;
  auto uniq = at::_unique2(ii.to(at::kLong), /*sorted=*/true, /*return_inverse=*/true, /*return_counts=*/true);
  out.frames = ops::HostToDevice(std::get<0>(uniq), net.device());  // host ii (the SLAM): no synchronisation
  out.inverse = ops::HostToDevice(std::get<1>(uniq), net.device());
  auto counts = ops::HostToDevice(std::get<2>(uniq).to(net.scalar_type()), net.device());
  const int64_t m = out.frames.size(0);
  const int64_t k = edge_chunk > 0 ? std::min(edge_chunk, e) : e;
  at::Tensor x;
  if (k >= e) {
    x = at::relu(conv1_->forward(net.reshape({b * e, ch, h, w}))).reshape({b, e, 128, h, w});
    // scatter_mean over the edges leaving each frame.
    x = at::zeros({b, m, 128, h, w}, x.options()).index_add(1, out.inverse, x);
  } else {
    // The same sum accumulated chunk by chunk, in place (autograd records index_add_ on the fresh zeros): only one
    // chunk's conv1 output and one [B, M, 128, h, w] sum exist at a time.
    x = at::zeros({b, m, 128, h, w}, net.options());
    for (int64_t s = 0; s < e; s += k) {
      const int64_t n = std::min(k, e - s);
      auto y = at::relu(conv1_->forward(net.narrow(1, s, n).reshape({b * n, ch, h, w}))).reshape({b, n, 128, h, w});
      // y.to: under autocast conv1 returns fp16/bf16 while the sum has the hidden state's dtype (the SLAM keeps it
      // fp32); a no-op otherwise.
      x.index_add_(1, out.inverse.narrow(0, s, n), y.to(x.scalar_type()));
    }
  }
  x = x / counts.view({1, m, 1, 1, 1});
  x = at::relu(conv2_->forward(x.reshape({b * m, 128, h, w})));
  out.eta = 0.01 * eta_->forward(x).reshape({b, m, h, w});
  out.upmask = upmask_->forward(x).reshape({b, m, kUpmaskChannels, h, w});
  return out;
}

UpdateModuleImpl::UpdateModuleImpl(int64_t corr_channels) {
  corr_encoder_ = register_module(
      "corr_encoder", torch::nn::Sequential(Conv(corr_channels, 128, 1), Relu(), Conv(128, 128, 3), Relu()));
  flow_encoder_ =
      register_module("flow_encoder", torch::nn::Sequential(Conv(4, 128, 7), Relu(), Conv(128, 64, 3), Relu()));
  dyn_encoder_ = register_module("dyn_encoder", torch::nn::Sequential(Conv(4, 128, 7), Relu(), Conv(128, 64, 3)));
  weight_ = register_module("weight", Head());
  delta_ = register_module("delta", Head());
  dyn_flow_ = register_module("dyn_flow", Head());
  mask_ = register_module("mask", Head());
  gru_ = register_module("gru", ConvGRU(kHiddenDim, 128 + 128 + 64));
  agg_ = register_module("agg", GraphAgg());
}

void UpdateModuleImpl::ZeroDynamicEncoderOutput() { ZeroLastConv(dyn_encoder_, 2); }
void UpdateModuleImpl::ZeroDynamicHeads() {
  ZeroLastConv(dyn_flow_, 2);
  ZeroLastConv(mask_, 2);
}

UpdateOutput UpdateModuleImpl::ForwardEdges(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                                            const at::Tensor& motion, const at::Tensor& dyn) {
  TORCH_CHECK(net.dim() == 5 && net.size(2) == kHiddenDim, "UpdateModule: net must be [B, E, 128, h, w], got ",
              net.sizes());
  const int64_t b = net.size(0), n_e = net.size(1), h = net.size(3), w = net.size(4);
  // [B, n_e, C, h, w] -> [B * n_e, C, h, w] (a view for contiguous inputs).
  auto flat = [&](const at::Tensor& t) { return t.reshape({b * n_e, t.size(2), h, w}); };
  UpdateOutput out;
  auto c = corr_encoder_->forward(flat(corr));
  auto f = flow_encoder_->forward(flat(motion)) + dyn_encoder_->forward(flat(dyn));
  auto n = gru_->forward(flat(net), {flat(inp), c, f});
  c = at::Tensor();
  f = at::Tensor();
  out.delta = ToEdgeVectors(delta_->forward(n), b, n_e);
  out.weight = ToEdgeVectors(weight_->forward(n), b, n_e);
  out.dyn_flow = ToEdgeVectors(dyn_flow_->forward(n), b, n_e);
  out.mask_delta = ToEdgeVectors(mask_->forward(n), b, n_e);
  out.net = n.reshape({b, n_e, kHiddenDim, h, w});
  return out;
}

GraphAggOutput UpdateModuleImpl::Aggregate(const at::Tensor& net, const at::Tensor& ii) {
  TORCH_CHECK(net.dim() == 5 && net.size(2) == kHiddenDim, "UpdateModule: net must be [B, E, 128, h, w], got ",
              net.sizes());
  const int64_t e = net.size(1);
  TORCH_CHECK(ii.numel() == e, "UpdateModule: ii must have E = ", e, " entries, got ", ii.numel());
  const int64_t k = ChunkFor(e, net.size(3), net.size(4));
  return agg_->forward(net, ii, k < e ? k : 0);
}

UpdateOutput UpdateModuleImpl::forward(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                                       const at::Tensor& motion, const at::Tensor& dyn, const at::Tensor& ii) {
  TORCH_CHECK(net.dim() == 5 && net.size(2) == kHiddenDim, "UpdateModule: net must be [B, E, 128, h, w], got ",
              net.sizes());
  const int64_t e = net.size(1), h = net.size(3), w = net.size(4);
  TORCH_CHECK(ii.numel() == e, "UpdateModule: ii must have E = ", e, " entries, got ", ii.numel());
  const int64_t k = ChunkFor(e, h, w);
  if (k >= e) {
    UpdateOutput out = ForwardEdges(net, inp, corr, motion, dyn);
    out.agg = Aggregate(out.net, ii);
    return out;
  }
  std::vector<at::Tensor> nets, deltas, weights, dyn_flows, mask_deltas;
  for (int64_t s = 0; s < e; s += k) {
    const int64_t n_e = std::min(k, e - s);
    auto part = [&](const at::Tensor& t) { return t.narrow(1, s, n_e); };
    auto o = ForwardEdges(part(net), part(inp), part(corr), part(motion), part(dyn));
    nets.push_back(o.net);
    deltas.push_back(o.delta);
    weights.push_back(o.weight);
    dyn_flows.push_back(o.dyn_flow);
    mask_deltas.push_back(o.mask_delta);
  }
  UpdateOutput out;
  out.delta = at::cat(deltas, 1);
  out.weight = at::cat(weights, 1);
  out.dyn_flow = at::cat(dyn_flows, 1);
  out.mask_delta = at::cat(mask_deltas, 1);
  out.net = at::cat(nets, 1);
  nets.clear();
  out.agg = Aggregate(out.net, ii);
  return out;
}

int64_t UpdateModuleImpl::ChunkFor(int64_t e, int64_t h, int64_t w) const {
  int64_t k = edge_chunk_ > 0 ? std::min(edge_chunk_, e) : e;
  if (edge_pixels_ > 0) k = std::min(k, std::max<int64_t>(1, edge_pixels_ / std::max<int64_t>(1, h * w)));
  return std::max<int64_t>(1, k);
}

void UpdateModuleImpl::SetEdgePixels(int64_t edge_pixels) {
  if (edge_pixels < 0)
    throw InvalidArgument("UpdateModule: edge-pixel budget must be >= 0 (0 = off), got " +
                          std::to_string(edge_pixels));
  edge_pixels_ = edge_pixels;
}

void UpdateModuleImpl::SetEdgeChunk(int64_t edges) {
  if (edges < 0)
    throw InvalidArgument("UpdateModule: edge chunk must be >= 0 (0 = all edges at once), got " +
                          std::to_string(edges));
  edge_chunk_ = edges;
}

}  // namespace net
}  // namespace d3flow
