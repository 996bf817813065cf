// D3FlowNet: feature extraction and the unrolled update iterations (correlation, GRU, mask-weighted DBA).
#include "core/net/d3flow_net.h"

#include <memory>

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/projective.h"
#include "core/net/upsample.h"
#include "core/ops/corr_pyramid.h"
#include "core/ops/correlation.h"
#include "core/ops/device_memory.h"

namespace d3flow {
namespace net {

void D3FlowNetOptions::Validate() const {
  D3FLOW_CHECK_OPTION(corr_levels >= 1 && corr_levels <= 8, "D3FlowNetOptions", "corr_levels",
                      std::to_string(corr_levels));
  D3FLOW_CHECK_OPTION(corr_radius >= 0 && corr_radius <= 8, "D3FlowNetOptions", "corr_radius",
                      std::to_string(corr_radius));
  D3FLOW_CHECK_OPTION(ba_steps >= 0, "D3FlowNetOptions", "ba_steps", std::to_string(ba_steps));
  D3FLOW_CHECK_OPTION(eta_mask >= 0, "D3FlowNetOptions", "eta_mask", std::to_string(eta_mask));
  ba.Validate();
}

D3FlowNetImpl::D3FlowNetImpl(D3FlowNetOptions options) : options_(options) {
  options_.Validate();
  ops::EnsureOpsRegistered();
  fnet_ = register_module("fnet", BasicEncoder(128, /*instance_norm=*/true));
  cnet_ = register_module("cnet", BasicEncoder(256, /*instance_norm=*/false));
  const int64_t rd = 2 * options_.corr_radius + 1;
  update_ = register_module("update", UpdateModule(options_.corr_levels * rd * rd));
  if (options_.zero_init_dynamic_heads) update_->ZeroDynamicHeads();
}

void ParametersToChannelsLast(torch::nn::Module& m) {
  for (auto& p : m.parameters())
    if (p.dim() == 4) p.set_data(p.data().contiguous(at::MemoryFormat::ChannelsLast));
}

Features D3FlowNetImpl::ExtractFeatures(const at::Tensor& images) {
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3 && images.size(3) % 8 == 0 && images.size(4) % 8 == 0,
              "D3FlowNet: images must be [B, N, 3, H, W] with H, W multiples of 8, got ", images.sizes());
  auto opt = images.options();
  // Through pinned memory (a torch::tensor made on a CUDA device is a blocking copy): no host synchronisation.
  auto mean = ops::HostToDevice(torch::tensor({0.485, 0.456, 0.406}, opt.device(at::kCPU)), opt.device())
                  .view({1, 1, 3, 1, 1});
  auto std = ops::HostToDevice(torch::tensor({0.229, 0.224, 0.225}, opt.device(at::kCPU)), opt.device())
                 .view({1, 1, 3, 1, 1});
  return ExtractNormalized((images / 255.0 - mean) / std);
}

Features D3FlowNetImpl::ExtractNormalized(const at::Tensor& x) {
  Features f;
  f.fmaps = fnet_->forward(x);
  auto c = cnet_->forward(x);
  f.net = at::tanh(c.slice(2, 0, 128));
  f.inp = at::relu(c.slice(2, 128, 256));
  return f;
}

std::vector<IterationOutput> D3FlowNetImpl::Update(const Features& features, const at::Tensor& poses_in,
                                                   const at::Tensor& disps_in, const at::Tensor& intrinsics,
                                                   const at::Tensor& ii_in, const at::Tensor& jj_in,
                                                   int64_t num_iters) {
  TORCH_CHECK(num_iters >= 0, "D3FlowNet::Update: num_iters must be >= 0, got ", num_iters);
  const auto dev = features.fmaps.device();
  auto ii = ii_in.to(dev, at::kLong), jj = jj_in.to(dev, at::kLong);
  const int64_t b = disps_in.size(0), n = disps_in.size(1), h = disps_in.size(2), w = disps_in.size(3);
  const int64_t e = ii.size(0);
  TORCH_CHECK(features.fmaps.size(1) == n && features.fmaps.size(3) == h && features.fmaps.size(4) == w,
              "D3FlowNet::Update: disps ", disps_in.sizes(), " do not match the features ", features.fmaps.sizes());
  const auto opt = disps_in.options();
  // Mixed-precision training runs this under autocast (bf16): the encoders and the update operator may compute in
  // bf16, but the correlation ops and the geometry -- the DBA's Cholesky/Schur solve, induced flow, upsampling --
  // stay in the geometry's dtype (disps_in's) with autocast off. Without autocast these casts are no-ops.
  const auto gdt = disps_in.scalar_type();

  std::unique_ptr<ops::CorrPyramid> vol;
  std::unique_ptr<ops::AltCorrPyramid> alt;
  {
    c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::autocast_dispatch_keyset);
    const auto fmaps = features.fmaps.to(gdt);
    if (options_.alt_corr) {
      alt = std::make_unique<ops::AltCorrPyramid>(fmaps, options_.corr_levels, options_.corr_radius);
    } else {
      vol = std::make_unique<ops::CorrPyramid>(fmaps.index_select(1, ii), fmaps.index_select(1, jj),
                                               options_.corr_levels, options_.corr_radius);
    }
  }
  auto net = features.net.index_select(1, ii);
  auto inp = features.inp.index_select(1, ii);
  auto coords0 = geo::CoordsGrid(h, w, opt);  // [h, w, 2]

  auto poses = poses_in, disps = disps_in;
  auto coords1 = std::get<0>(geo::InducedFlow(poses, disps, intrinsics, ii, jj)) + coords0;
  auto target = coords1;
  auto dyn_flow = at::zeros({b, e, h, w, 2}, opt);
  // SF (no dynamic branch): logits of a fully static mask; MaskedWeight gets exactly M_d = 1 below.
  constexpr double kStaticLogit = 20.0;
  auto mask_logits =
      at::full({b, e, h, w, 2}, options_.dynamic_branch ? options_.initial_mask_logit : kStaticLogit, opt);

  std::vector<IterationOutput> outs;
  for (int64_t k = 0; k < num_iters; ++k) {
    poses = poses.detach();
    disps = disps.detach();
    coords1 = coords1.detach();
    target = target.detach();
    dyn_flow = dyn_flow.detach();
    mask_logits = mask_logits.detach();

    auto static_flow = coords1 - coords0;
    auto optical_flow = static_flow + dyn_flow;
    auto lookup = coords0 + optical_flow;
    auto corr = alt ? alt->Lookup(lookup, ii, jj) : vol->Lookup(lookup);
    auto motion = at::cat({optical_flow, target - coords1}, -1).permute({0, 1, 4, 2, 3}).clamp(-64.0, 64.0);
    auto dyn = at::cat({static_flow.clamp(-64.0, 64.0), at::sigmoid(mask_logits)}, -1).permute({0, 1, 4, 2, 3});
    auto up = update_->forward(net, inp, corr, motion, dyn, ii);
    net = up.net;
    c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::autocast_dispatch_keyset);  // fp32 to the iteration's end
    for (at::Tensor* t : {&up.delta, &up.weight, &up.dyn_flow, &up.mask_delta, &up.agg.eta, &up.agg.upmask}) {
      if (t->defined()) *t = t->to(gdt);
    }

    IterationOutput o;
    target = coords1 + up.delta;
    at::Tensor weight;
    if (options_.dynamic_branch) {
      dyn_flow = up.dyn_flow;
      mask_logits = mask_logits + up.mask_delta;
      weight = ba::MaskedWeight(up.weight, at::sigmoid(mask_logits), options_.eta_mask);
    } else {
      weight = ba::MaskedWeight(up.weight, at::ones_like(up.weight), options_.eta_mask);
    }
    // GraphAgg's per-frame outputs scattered to all N frames (frames without outgoing edges: eta 0, uniform mask).
    auto eta = at::zeros({b, n, h, w}, opt).index_copy(1, up.agg.frames, up.agg.eta);
    for (int64_t s = 0; s < options_.ba_steps; ++s) {
      std::tie(poses, disps) =
          ba::DenseBAStep(target, weight, eta, poses, disps, intrinsics, ii, jj, options_.ba);
    }
    auto pt = geo::InducedFlow(poses, disps, intrinsics, ii, jj);
    coords1 = std::get<0>(pt) + coords0;
    o.poses = poses;
    o.disps = disps;
    o.static_flow = std::get<0>(pt);
    o.dynamic_flow = dyn_flow;
    o.optical_flow = o.static_flow + dyn_flow;
    o.confidence = up.weight;
    o.mask_logits = mask_logits;
    o.weight = weight;
    o.target = target;
    o.valid = std::get<1>(pt);
    o.eta = eta;
    if (options_.upsample) {
      auto frame_mask = at::zeros({b, n, kUpmaskChannels, h, w}, opt).index_copy(1, up.agg.frames, up.agg.upmask);
      auto edge_mask = frame_mask.index_select(1, ii);
      o.disps_up = ConvexUpsample(disps.unsqueeze(-1), frame_mask).squeeze(-1);
      o.static_flow_up = ConvexUpsample(o.static_flow, edge_mask, kUpsampleFactor);
      o.dynamic_flow_up = ConvexUpsample(dyn_flow, edge_mask, kUpsampleFactor);
      o.optical_flow_up = o.static_flow_up + o.dynamic_flow_up;
      o.mask_logits_up = ConvexUpsample(mask_logits, edge_mask);
    }
    outs.push_back(std::move(o));
  }
  return outs;
}

std::vector<IterationOutput> D3FlowNetImpl::forward(const at::Tensor& images, const at::Tensor& poses,
                                                    const at::Tensor& disps, const at::Tensor& intrinsics,
                                                    const at::Tensor& ii, const at::Tensor& jj, int64_t num_iters) {
  return Update(ExtractFeatures(images), poses, disps, intrinsics, ii, jj, num_iters);
}

}  // namespace net
}  // namespace d3flow
