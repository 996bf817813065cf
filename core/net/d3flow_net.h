// D3FlowNet: DROID's encoders + the dynamic update module + the mask-weighted DBA layer, unrolled for K update
// iterations over a frame graph (paper §3.2-3.3, Fig. 2). One forward returns every iteration's estimates.
//
// Per iteration k (coords0 = pixel grid, coords1 = induced coordinates of (G, d), all at 1/8 resolution):
//   F_s = coords1 - coords0,  F_o = F_s + F_d,  M_d = sigmoid(mask_logits)
//   corr  = pyramid lookup at coords0 + F_o                          [B, E, 196, h, w]
//   motion = clamp(cat(F_o, target - coords1), +-64)                 (DROID's flow_encoder input; F_o for flow)
//   dyn    = cat(clamp(F_s, +-64), M_d)                              (new dyn_encoder)
//   GRU -> r_s, w (logits), F_d (assigned), dM_d (added to mask_logits), eta, upmask
//   target = coords1 + r_s;  w_d = sigmoid(w - (1 - M_d) eta_mask);  ba_steps x DenseBAStep(G, d)
//   coords1 <- induced coordinates of the new (G, d);  outputs F_s, F_d, F_o = F_s + F_d, w, mask_logits.
// As in DROID the state (G, d, coords1, target, F_d, mask_logits) is detached at the start of each iteration, so
// each iteration's outputs carry gradients of that iteration only; the hidden state net is not detached.
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include "core/ba/dba.h"
#include "core/net/extractor.h"
#include "core/net/update.h"

namespace d3flow {
namespace net {

struct D3FlowNetOptions {
  int64_t corr_levels = 4;          // pyramid levels, in [1, 8]
  int64_t corr_radius = 3;          // lookup radius, in [0, 8] (196 channels at 4/3 -> DROID's corr_encoder)
  bool alt_corr = false;            // on-the-fly correlation (no volume) for long graphs
  int64_t ba_steps = 2;             // DBA steps per update iteration, >= 0 (DROID: 2)
  double eta_mask = 10.0;           // eta in w_d = sigmoid(w - (1 - M_d) eta), >= 0 (paper: 10)
  double initial_mask_logit = 0.0;  // mask logits at iteration 0 ("M_d starts at 0": logits 0)
  bool upsample = true;             // also return the full-resolution (x8) fields
  // false = the paper's SF ablation: no dynamic branch. F_d stays 0 (F_o = F_s), M_d stays 1 (every pixel static,
  // w_d = sigmoid(w)); the dynamic-flow and mask heads still run (same parameters) but their outputs are unused.
  bool dynamic_branch = true;
  // Random initialisation with the dynamic-flow and mask heads' last convolutions at zero (F_d = 0, mask logits at
  // initial_mask_logit): a random F_d of a few pixels makes the artificial mask M_art = [|F_s - F_o| <= 0.5 px]
  // "dynamic" everywhere, the mask loss then drives M_d to 0, the DBA weights sigmoid(w - 10) vanish and the
  // geometry never learns (measured with `d3flow overfit`, docs/training.md). Loaded weights overwrite it.
  bool zero_init_dynamic_heads = true;
  ba::Options ba{/*fixedp=*/2};     // DROID's training forward fixes 2 frames
  // Throws d3flow::InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

struct Features {
  at::Tensor fmaps;  // [B, N, 128, h, w] correlation features (fnet)
  at::Tensor net;    // [B, N, 128, h, w] initial hidden state, tanh (cnet[:128])
  at::Tensor inp;    // [B, N, 128, h, w] context, relu (cnet[128:])
};

// One iteration's estimates. Edge fields are [B, E, h, w, 2] in 1/8-resolution pixels; "_up" fields are the
// convex-upsampled full-resolution versions [B, E, 8h, 8w, 2] in full-resolution pixels (flows x8), using the
// upsampling mask of the edge's source frame.
struct IterationOutput {
  at::Tensor poses;        // [B, N, 7] SE3 T_cw after the DBA steps
  at::Tensor disps;        // [B, N, h, w] inverse depth
  at::Tensor static_flow;  // F_s: induced flow of (poses, disps)
  at::Tensor dynamic_flow; // F_d
  at::Tensor optical_flow; // F_o = F_s + F_d
  at::Tensor confidence;   // w (logits)
  at::Tensor mask_logits;  // M_d = sigmoid(mask_logits), 1 = static
  at::Tensor weight;       // w_d used by the DBA
  at::Tensor target;       // coords1_before + r_s, [B, E, h, w, 2] absolute coordinates
  at::Tensor valid;        // [B, E, h, w, 1] depth validity of the induced correspondences
  at::Tensor eta;          // [B, N, h, w] DBA depth damping (0 for frames without outgoing edges)
  at::Tensor disps_up;     // [B, N, 8h, 8w]
  at::Tensor static_flow_up, dynamic_flow_up, optical_flow_up, mask_logits_up;  // [B, E, 8h, 8w, 2]
};

class D3FlowNetImpl : public torch::nn::Module {
 public:
  explicit D3FlowNetImpl(D3FlowNetOptions options = {});

  // images: [B, N, 3, H, W] float RGB in [0, 255] (H, W multiples of 8), any device. DROID reads BGR and flips
  // to RGB; we take RGB directly. Normalised by the ImageNet mean/std.
  Features ExtractFeatures(const at::Tensor& images);
  // ExtractFeatures after its normalisation: x = (images / 255 - mean) / std, made by the caller (the SLAM's encoder
  // graph, whose captured pass must not upload the mean and std from the host at each call).
  Features ExtractNormalized(const at::Tensor& x);

  // K update iterations. poses [B, N, 7] T_cw; disps [B, N, h, w] (h = H/8); intrinsics [B, N, 4] at 1/8
  // resolution; ii, jj [E] int64 edges (source, target). Float inputs share the features' dtype and device.
  std::vector<IterationOutput> Update(const Features& features, const at::Tensor& poses, const at::Tensor& disps,
                                      const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj,
                                      int64_t num_iters);

  std::vector<IterationOutput> forward(const at::Tensor& images, const at::Tensor& poses, const at::Tensor& disps,
                                       const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj,
                                       int64_t num_iters);

  const D3FlowNetOptions& options() const { return options_; }
  // Set by LoadCheckpoint from the checkpoint (SF-ablation weights run without the dynamic branch).
  void set_dynamic_branch(bool on) { options_.dynamic_branch = on; }
  UpdateModule& update() { return update_; }

 private:
  D3FlowNetOptions options_;
  BasicEncoder fnet_{nullptr}, cnet_{nullptr};
  UpdateModule update_{nullptr};
};
TORCH_MODULE(D3FlowNet);

// Every 4-d parameter of `m` (the convolution weights) in channels-last (NHWC) layout, in place (LibTorch's
// Module::to takes no memory format). cuDNN then runs those convolutions in NHWC and returns NHWC activations; the
// values and every shape stay the same (issue 18's SlamOptions::channels_last and bench-net --slam-pass).
void ParametersToChannelsLast(torch::nn::Module& m);

}  // namespace net
}  // namespace d3flow
